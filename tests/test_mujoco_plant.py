"""Tests of the MuJoCo plant: fast path = Python path, determinism, effects, the loop and CLI."""

from __future__ import annotations

import argparse
import itertools
import json

import mujoco
import numpy as np
import pytest

from bws_mj.commands.effect_flags import add_effect_args, effect_options
from bws_mj.errors import ScenarioError
from bws_mj.loop import simulate
from bws_mj.params import ParamSet, load_params
from bws_mj.plants.mujoco.effects import EFFECTS
from bws_mj.plants.mujoco.kernels import gauss
from bws_mj.plants.mujoco.plant import MujocoPlant, replay_pose, scene_model
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

P = ParamSet()
RATE_HZ = 500e3  # Table 1 gains are stable above ~220 kHz
SHORT = Scenario("constant", "full", 0.003)


class PythonPath:
    """Wraps a MujocoPlant without its kernels, so the loop takes the Python driver."""

    name = "mujoco"

    def __init__(self, plant: MujocoPlant):
        self.plant = plant

    def reset(self, zp0):
        self.plant.reset(zp0)

    def measure(self, zp):
        return self.plant.measure(zp)

    def advance(self, u, z0, z1):
        self.plant.advance(u, z0, z1)

    def extras(self):
        return self.plant.extras()


def _run(plant, controller="model-based", scenario=SHORT, rate=RATE_HZ, **opts):
    return simulate(
        RunSpec.of(P, scenario, controller, plant=plant, control_rate_hz=rate, log_rate_hz=50e3,
                   plant_options=opts or None),
        progress=False,
    )


GAINS_2KHZ = load_params("rate_2khz")  # the shipped 2 kHz gain set

# (controller, parameters, plant options, control rate [Hz], duration [s])
CASES = [
    ("model-based", P, {}, RATE_HZ, 0.003),
    ("adaptive", P, {"screw": "gear"}, RATE_HZ, 0.003),
    ("model-based", P, {"substeps": 2, "force_noise": True, "force_quantization": True, "seed": 7},
     RATE_HZ, 0.003),
    ("model-based", GAINS_2KHZ, {"measurement_delay": True, "substeps": 5, "force_noise": True},
     20e3, 0.1),
    ("adaptive", P, {"compliant": True, "rope_damping": True, "friction": True, "torque_limit": True,
                     "trolley1_mass": True}, RATE_HZ, 0.003),
]


@pytest.mark.parametrize("controller,params,opts,rate,duration", CASES,
                         ids=[str(i) for i in range(len(CASES))])
def test_fast_path_equals_python_path(controller, params, opts, rate, duration):
    sc = Scenario("constant", "partial", duration)
    runs = []
    for plant in (MujocoPlant(params, 1 / rate, **opts), PythonPath(MujocoPlant(params, 1 / rate, **opts))):
        runs.append(simulate(
            RunSpec.of(params, sc, controller, plant=plant, control_rate_hz=rate, log_rate_hz=50e3),
            progress=False,
        ))
    fast, slow = runs
    assert fast.metrics["ended"] == slow.metrics["ended"] == "completed"
    assert fast.metrics["control_steps"] == slow.metrics["control_steps"]
    assert fast.data.shape == slow.data.shape and fast.data.shape[0] > 2
    np.testing.assert_array_equal(fast.data, slow.data)
    for key in ("max_abs_torque_Nm", "max_force_error_N", "rms_force_error_N", "min_rope_force_N"):
        assert fast.metrics[key] == slow.metrics[key]


def test_fast_path_is_deterministic_and_chunk_independent():
    a = _run("mujoco", scenario=Scenario("constant", "none", 0.004), force_noise=True, seed=3)
    b = _run("mujoco", scenario=Scenario("constant", "none", 0.004), force_noise=True, seed=3)
    np.testing.assert_array_equal(a.data, b.data)
    c = _run("mujoco", scenario=Scenario("constant", "none", 0.004), force_noise=True, seed=4)
    assert not np.array_equal(a.data, c.data)
    # The same run in two chunks of run_chunk equals one chunk (the loop chunks long runs).
    from bws_mj.loop.mujoco_driver import run_mujoco_chunk
    from bws_mj.loop.period import N_COLS, new_accumulator, new_signals
    from controllers import make_controller

    sv = Scenario("constant", "none", 0.004).vector(P)
    outs = []
    for splits in ([0, 2000], [0, 777, 2000]):
        pl = MujocoPlant(P, 1 / RATE_HZ, force_noise=True, seed=3)
        ctrl = make_controller("model-based", P, 1 / RATE_HZ)
        pl.reset(np.zeros(3))
        log = np.full((2000, N_COLS), np.nan)
        acc, sig = new_accumulator(), new_signals()
        for k0, k1 in itertools.pairwise(splits):
            got = run_mujoco_chunk(pl.kernels(), ctrl, sv, sig, 1 / RATE_HZ, k0, k1, log, 1, acc,
                                   0.0, 1.0)
            assert got == -1
        outs.append(log)
    np.testing.assert_array_equal(outs[0], outs[1])


def test_noise_is_standard_normal_and_seeded():
    x = np.array([gauss(11, k) for k in range(20000)])
    assert abs(x.mean()) < 0.03 and abs(x.std() - 1.0) < 0.03
    assert gauss(11, 5) == gauss(11, 5) and gauss(11, 5) != gauss(12, 5)


def test_closed_loop_agrees_with_lumped_where_its_assumptions_hold():
    sc = Scenario("constant", "full", 0.02)
    mj = _run("mujoco", scenario=sc)
    lp = _run("lumped", scenario=sc)
    df = mj["force_N"] - lp["force_N"]
    assert np.sqrt(np.mean(df**2)) <= 0.01 * 300.0
    da = mj["motor_angle_rad"] - lp["motor_angle_rad"]
    span = np.ptp(lp["motor_angle_rad"])
    assert np.sqrt(np.mean(da**2)) <= 0.01 * span
    np.testing.assert_allclose(mj["torso_z_m"], lp["torso_z_m"], atol=1e-12)


def test_substeps_must_divide_the_control_period():
    p = P.replace({"multibody": {"timestep_s": 3e-6}})
    with pytest.raises(ScenarioError, match="whole number of physics steps"):
        MujocoPlant(p, 1e-5)
    pl = MujocoPlant(P.replace({"multibody": {"timestep_s": 2.5e-6}}), 1e-5)
    assert pl.substeps == 4 and pl.model.opt.timestep == pytest.approx(2.5e-6)
    # Automatic: the fewest substeps with a step <= max_timestep_s (50 us).
    assert MujocoPlant(P, 2e-6).substeps == 1
    assert MujocoPlant(P, 5e-4).substeps == 10
    assert MujocoPlant(P, 1e-3).substeps == 20
    assert MujocoPlant(P, 1e-3, substeps=3).substeps == 3
    with pytest.raises(ScenarioError, match="substeps"):
        MujocoPlant(P, 1e-5, substeps=0)
    with pytest.raises(ScenarioError, match="valid"):
        MujocoPlant(P, 1e-5, springy_rope=True)


def test_torque_limit_clips_the_applied_torque():
    pl = MujocoPlant(P, 1 / RATE_HZ, torque_limit=True)
    r = _run(pl, scenario=Scenario("constant", "full", 0.001))
    assert r.metrics["max_abs_torque_Nm"] > P.multibody.servo_torque_limit_nm  # controller asks more
    pl.measure(np.zeros(3))
    pl.advance(1e3, 0.0, 0.0)
    assert pl.data.ctrl[pl.model.actuator("servo").id] == P.multibody.servo_torque_limit_nm


def test_compliant_patient_is_pushed_by_the_rope():
    sc = Scenario("constant", "full", 0.05)
    kin = _run("mujoco", scenario=sc)
    comp = _run("mujoco", scenario=sc, compliant=True)
    z_ref = comp["torso_z_ref_m"]
    dev = np.abs(comp["torso_z_m"] - z_ref)
    assert np.all(np.abs(kin["torso_z_m"] - kin["torso_z_ref_m"]) < 1e-12)
    # Legs (20 kN/m) carry m g - 300 N; while the rope force builds up the torso sinks.
    assert 1e-4 < dev.max() < 0.03
    assert np.all(np.isfinite(comp["force_N"]))


def test_effect_switches_parse_to_plant_options():
    ap = argparse.ArgumentParser()
    add_effect_args(ap)
    default = effect_options(ap.parse_args([]))
    assert default == {k: v[0] for k, v in EFFECTS.items()}
    opts = effect_options(ap.parse_args(["--friction", "--no-rope-slack", "--screw", "gear",
                                         "--compliant-patient", "--substeps", "3"]))
    assert opts["friction"] and not opts["rope_slack"] and opts["compliant"] and opts["screw"] == "gear"
    assert opts["substeps"] == 3
    MujocoPlant(P, 3e-5, **opts)  # every parsed option is a valid keyword


def test_replay_pose_and_sensors():
    m = scene_model(P)
    d = mujoco.MjData(m)
    replay_pose(d, 3.0, 3.0 * P.device.r_m_per_rad, 0.004, 0.01)
    assert d.sensor("motor_angle").data[0] == pytest.approx(3.0)
    assert d.sensor("trolley1_x").data[0] == pytest.approx(3.0 * P.device.r_m_per_rad)
    assert d.sensor("trolley2_x").data[0] == pytest.approx(0.004)
    z_nom = m.body_pos[m.body("torso").id, 2]
    assert d.sensor("torso_position").data[2] == pytest.approx(z_nom + 0.01)
    l0 = m.tendon_lengthspring[m.tendon("rope").id, 1]
    assert d.sensor("rope_length").data[0] == pytest.approx(l0 + 2 * 0.004 - 0.01, abs=1e-9)
    mc = scene_model(P, compliant=True, screw="gear")
    dc = mujoco.MjData(mc)
    replay_pose(dc, 3.0, 3.0 * P.device.r_m_per_rad, 0.004, -0.02)
    assert dc.sensor("motor_angle").data[0] == pytest.approx(3.0)
    assert dc.sensor("torso_position").data[2] == pytest.approx(z_nom - 0.02)


def test_bws_simulate_plant_mujoco_end_to_end(tmp_path):
    from bws_mj.cli import main

    out = tmp_path / "run"
    rc = main(["simulate", "--plant", "mujoco", "--duration", "0.05", "--out", str(out),
               "--rope-damping", "--force-noise", "--seed", "5"])
    assert rc == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["plant"] == "mujoco" and metrics["ended"] == "completed"
    assert metrics["control_steps"] == 25000
    lines = (out / "timeseries.csv").read_text().splitlines()
    assert len(lines) > 40


def test_automatic_substeps_keep_agreement_at_2khz():
    """At 2 kHz one physics step per period is far off the exact lumped ZOH; the automatic
    substeps (h <= 50 us) bring it back."""
    sc = Scenario("constant", "partial", 2.0)
    lp = simulate(
        RunSpec.of(GAINS_2KHZ, sc, "model-based", plant="lumped", control_rate_hz=2000),
        progress=False,
    )
    auto = simulate(
        RunSpec.of(GAINS_2KHZ, sc, "model-based", plant="mujoco", control_rate_hz=2000),
        progress=False,
    )
    one = simulate(
        RunSpec.of(GAINS_2KHZ, sc, "model-based", plant="mujoco", control_rate_hz=2000,
                   plant_options={"substeps": 1}),
        progress=False,
    )
    rms = lambda r: float(np.sqrt(np.mean((r["force_N"] - lp["force_N"]) ** 2)))
    assert rms(auto) <= 0.01 * 300.0
    assert rms(one) > 0.1 * 300.0
