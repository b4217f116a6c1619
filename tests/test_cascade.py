"""The cascade controller: its linear model against its kernel, the notch at the device's
own mode, the design and its margins over the rope 0.5-2x, anti-windup, the compiled
loops (lumped, MuJoCo) and the dm_control policy."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest

from analysis import cascade_design as cd, loop_margins as lm
from bws_mj.errors import ParameterError
from bws_mj.loop import simulate
from bws_mj.params import ParamSet, load_params, shipped_gainsets
from bws_mj.params.cascade import (
    device_modes,
    device_resonance_rad_per_s,
    force_per_motor_angle,
)
from bws_mj.plants.lumped import state_space
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from controllers import kernel_cascade as kc
from controllers.cascade import CascadeController
from controllers.registry import make_controller

RATE = 1000.0
SET = "cascade_1khz"


@pytest.fixture(scope="module")
def gs() -> ParamSet:
    return load_params(SET)


def _gains(p: ParamSet) -> dict[str, float]:
    return {k: getattr(p.cascade, k) for k in cd.GAIN_KEYS}


# --------------------------------------------------------------------------- linear model


@pytest.mark.parametrize("rate", [RATE, 500.0])
def test_linear_model_is_the_kernel(gs, rate):
    # Two formulations: the kernel's arithmetic and (Ac, Bc, Cc, Dc), driven by the same
    # small random measurement about 300 N (reference constant, torque bound off).
    gains = dict(_gains(gs), torque_limit_nm=0.0)
    p = cd.with_gains(gs, gains)
    ctl = CascadeController(p, 1.0 / rate)
    Ac, Bc, Cc, Dc = cd.cascade_linear(p, gains, rate)
    b = np.concatenate([ctl.cfg["notch_b"][0], ctl.cfg["notch_a"][0]])
    rng = np.random.default_rng(7)
    f_d = 300.0
    ref = np.array([f_d, 0.0, 0.0])
    y0 = np.array([0.0, 0.0, f_d, 0.0, 0.0, 0.0, 0.0])
    scale = np.array([1e-3, 1e-2, 0.5, 50.0, 1e-4, 1e-3, 1e-2])  # z', z'' are not used
    x = np.zeros(Ac.shape[0])
    u_k, u_l = [], []
    for k in range(600):
        dy = rng.standard_normal(7) * scale
        if k == 0:  # the kernel starts its filters at rest at the first samples
            x[1], x[3], x[4] = dy[4], (1.0 - b[0]) * dy[2], (b[2] - b[4]) * dy[2]
        u_k.append(ctl.step(k / rate, y0 + dy, ref) - 2.0 * gs.device.r_m_per_rad * f_d)
        u_l.append(Cc @ x + Dc @ dy)
        x = Ac @ x + Bc @ dy
    u_k, u_l = np.array(u_k), np.array(u_l)
    assert np.ptp(u_k) > 1e-2  # a real response, not zeros
    np.testing.assert_allclose(u_k, u_l, rtol=0, atol=1e-9)


def test_linear_model_ignores_what_the_kernel_does_not_read(gs):
    Ac, Bc, Cc, Dc = cd.cascade_linear(gs, _gains(gs), RATE)
    assert Ac.shape == (6, 6) and Bc.shape == (6, 7) and Cc.shape == (6,) and Dc.shape == (7,)
    for j in (0, 3, 5, 6):  # theta_a, F', z', z'': not measured by the cascade
        assert not Bc[:, j].any() and Dc[j] == 0.0


# --------------------------------------------------------------------------- the notch


def test_resonance_is_the_plants_fastest_mode():
    for dev in (ParamSet().device,
                dataclasses.replace(ParamSet().device, spring_stiffness_n_per_m=2 * 96800.0),
                dataclasses.replace(ParamSet().device, trolley2_mass_kg=21.0)):
        A, _, _ = state_space(dev)
        np.testing.assert_allclose(np.sort_complex(device_modes(dev)),
                                   np.sort_complex(np.linalg.eigvals(A)), rtol=1e-12)
    w = device_resonance_rad_per_s(ParamSet().device)
    assert abs(w / (2 * math.pi) - 99.4) < 0.05  # Table 1: the 99.4 Hz mode
    heavy = dataclasses.replace(ParamSet().device, trolley2_mass_kg=4 * 10.5)
    assert device_resonance_rad_per_s(heavy) == pytest.approx(w / 2, rel=2e-3)  # sqrt(k/m)


def test_notch_gain_is_depth_over_width_at_its_centre_and_one_at_dc():
    w, T = device_resonance_rad_per_s(ParamSet().device), 1e-3
    b0, b1, b2, a1, a2 = kc.notch_coefficients(w, 0.1, 2.0, T)

    def gain(omega):
        q = np.exp(-1j * omega * T)
        return abs((b0 + b1 * q + b2 * q * q) / (1 + a1 * q + a2 * q * q))

    assert gain(0.0) == pytest.approx(1.0, rel=1e-12)
    assert gain(w) == pytest.approx(0.1 / 2.0, rel=1e-9)  # the prewarp keeps the centre
    ctl = CascadeController(ParamSet(), T)
    np.testing.assert_array_equal(np.concatenate([ctl.cfg["notch_b"][0], ctl.cfg["notch_a"][0]]),
                                  (b0, b1, b2, a1, a2))


def test_a_resonance_above_nyquist_is_refused():
    with pytest.raises(ParameterError, match="Nyquist"):
        CascadeController(ParamSet(), 1.0 / 150.0)


# --------------------------------------------------------------------------- design


def test_the_shipped_set_and_the_defaults_are_the_design(gs):
    designed = cd.design_cascade(ParamSet(), control_rate_hz=RATE, delay_periods=1)
    raw = tomllib.loads(shipped_gainsets()[SET].read_text(encoding="utf-8"))
    assert raw["design"]["controller"] == ["cascade"] and raw["design"]["control_rate_hz"] == RATE
    for k in cd.GAIN_KEYS:
        assert designed[k] == pytest.approx(raw["cascade"][k], rel=1e-12), k
        assert designed[k] == pytest.approx(getattr(ParamSet().cascade, k), rel=1e-12), k
    assert designed["torque_limit_nm"] == ParamSet().multibody.servo_torque_limit_nm


def test_design_follows_the_device_and_the_rate():
    p = ParamSet()
    d, w_res = p.cascade_design, device_resonance_rad_per_s(p.device)
    g1 = cd.design_cascade(p, control_rate_hz=1000.0, delay_periods=1)  # resonance-bound
    assert g1["velocity_gain_nms_per_rad"] == pytest.approx(
        p.device.rotor_inertia_kgm2 * d.velocity_resonance_ratio * w_res, rel=1e-12)
    g2 = cd.design_cascade(p, control_rate_hz=500.0, delay_periods=3)  # delay-bound: 7 ms
    assert g2["velocity_gain_nms_per_rad"] == pytest.approx(
        p.device.rotor_inertia_kgm2 * d.velocity_phase_rad / 7e-3, rel=1e-12)
    k_f = force_per_motor_angle(p.device)
    w_f = d.force_crossover_ratio * d.velocity_phase_rad / 7e-3
    assert g2["force_gain_rad_per_ns"] == pytest.approx(w_f / k_f, rel=1e-12)
    assert g2["force_integral_gain_rad_per_ns2"] == pytest.approx(
        w_f / k_f * d.pi_zero_ratio * w_f, rel=1e-12)
    heavy = dataclasses.replace(p, device=dataclasses.replace(p.device, rotor_inertia_kgm2=3.6e-4))
    g3 = cd.design_cascade(heavy, control_rate_hz=1000.0, delay_periods=1)
    assert g3["velocity_gain_nms_per_rad"] == pytest.approx(2 * g1["velocity_gain_nms_per_rad"],
                                                            rel=1e-3)  # w_res barely moves
    assert cd.design_cascade(p, control_rate_hz=1e3, delay_periods=0, torque_limit_nm=0)[
        "torque_limit_nm"] == 0.0


@pytest.mark.parametrize("kw,needle", [
    ({"control_rate_hz": math.nan, "delay_periods": 1}, "control_rate_hz"),
    ({"control_rate_hz": 0.0, "delay_periods": 1}, "control_rate_hz"),
    ({"control_rate_hz": 2e6, "delay_periods": 1}, "control_rate_hz"),
    ({"control_rate_hz": 1e3, "delay_periods": 0.5}, "delay_periods"),
    ({"control_rate_hz": 1e3, "delay_periods": -1}, "delay_periods"),
    ({"control_rate_hz": 1e3, "delay_periods": 1, "torque_limit_nm": -1.0}, "torque_limit_nm"),
])
def test_design_refuses_bad_input(kw, needle):
    with pytest.raises(ParameterError, match=needle):
        cd.design_cascade(ParamSet(), **kw)


def test_bad_cascade_gains_are_refused(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[cascade]\nnotch_depth = 0.5\nnotch_width = 0.1\n")
    with pytest.raises(ParameterError, match="cascade.notch_width"):
        load_params(f)
    f.write_text("[cascade]\nforce_gain_rad_per_ns = -1.0\n")
    with pytest.raises(ParameterError, match="cascade.force_gain_rad_per_ns"):
        load_params(f)


# --------------------------------------------------------------------------- margins


def _linear(p: ParamSet, rate: float = RATE) -> lm.LinearController:
    return lm.LinearController(*cd.cascade_linear(p, None, rate), 1.0 / rate)


def test_shipped_set_meets_the_margins_over_the_rope(gs):
    # The project's margin routine (the one bws design and rejudge use), rope 0.5-2x.
    t = lm.MarginTargets.of(gs)
    ms = lm.margins_over_rope(gs, _linear(gs), RATE, 1, t)
    assert next(m.rope_scale for m in ms) == 0.5 and ms[-1].rope_scale == 2.0
    for m in ms:
        assert not t.failures(m), (m.rope_scale, t.failures(m))
    w = lm.worst(ms)  # what the set's [design] records is what it has
    assert gs.design.margins_met
    assert w["phase_margin_deg"] == pytest.approx(gs.design.phase_margin_deg, rel=1e-9)
    assert w["modulus_margin"] == pytest.approx(gs.design.modulus_margin, rel=1e-9)
    for field in ("trolley2_mass_kg", "rotor_inertia_kgm2", "spring_stiffness_n_per_m"):
        for s in (0.8, 1.2):  # +-20 % on the other parameters, the controller nominal
            for k in (0.5, 2.0):
                plant = lm.sampled_plant(gs, RATE, 1, rope_scale=k, scales={field: s})
                m = lm.margins(plant, _linear(gs), points=1500)
                assert m.stable and m.phase_margin_deg >= 30.0, (field, s, k, m)


def test_gain_margin_is_where_the_closed_loop_turns_unstable(gs):
    # Oracle of the frequency-response margins: the loop gain scaled by the upper gain
    # margin puts a closed-loop pole on the unit circle; a little less keeps it inside.
    plant = lm.sampled_plant(gs, RATE, 1, rope_scale=2.0)
    lin = _linear(gs)
    m = lm.margins(plant, lin)

    def radius(k):
        return float(np.max(np.abs(np.linalg.eigvals(lm.closed_loop_matrix(plant, lin, k)))))

    k_gm = 10 ** (m.gain_margin_up_db / 20)
    assert radius(0.97 * k_gm) < 1.0 < radius(1.03 * k_gm)
    k_dn = 10 ** (-m.gain_margin_down_db / 20)
    assert radius(1.03 * k_dn) < 1.0 < radius(0.97 * k_dn)


# --------------------------------------------------------------------------- runs


def test_lumped_error_with_one_period_of_delay_meets_the_target(gs):
    # Issue target at 1 kHz with one period of delay: <= 3 N (window 5-8 s here, short).
    m = cd.lumped_error(gs, RATE, delay_periods=1, duration_s=8.0)
    assert m["stable"] and m["max_force_error_N"] <= 3.0, m
    assert m["max_abs_torque_Nm"] <= gs.cascade.torque_limit_nm + 1e-12
    assert m["max_abs_torque_window_Nm"] < 1.0  # within the limit after the start


def test_anti_windup_holds_the_integral_while_clipped():
    p = ParamSet()
    ctl = CascadeController(p, 1e-3, torque_limit_nm=0.5)
    meas = np.zeros(7)
    ref = np.array([300.0, 0.0, 0.0])  # a 300 N step: u far above 0.5 N m
    for k in range(50):
        assert ctl.step(k * 1e-3, meas, ref) == 0.5
    assert ctl.state["integral"][0] == 0.0  # e > 0 pushes u further up: no integration
    meas[2] = 300.5  # now e < 0 and u back inside the bound: it integrates again
    u = [ctl.step(0.05 + k * 1e-3, meas, ref) for k in range(300)]
    assert abs(u[-1]) < 0.5 and ctl.state["integral"][0] < 0.0
    free = CascadeController(p, 1e-3, torque_limit_nm=0.0)
    assert free.step(0.0, np.zeros(7), ref) > 0.5


def test_compiled_lumped_run_is_the_python_run(gs):
    sc = Scenario("constant", "partial", 0.5)
    compiled = simulate(RunSpec.of(gs, sc, "cascade"), progress=False)
    python = simulate(
        RunSpec.of(gs, sc, cd.DelayedController(CascadeController(gs, 1.0 / RATE), 0),
                   control_rate_hz=RATE),
        progress=False,
    )
    assert compiled.metrics["control_rate_hz"] == RATE
    np.testing.assert_array_equal(compiled["torque_Nm"], python["torque_Nm"])
    assert np.ptp(compiled["force_N"]) > 100.0


def test_mujoco_run_and_policy_are_the_same_arithmetic(gs):
    from bws_mj import suite

    T = 0.3
    env = suite.load("hold_force", params=gs, control_rate_hz=RATE, time_limit=T,
                     effects={"torque_limit": True}, compensation="partial")
    policy = suite.controller_policy(env, "cascade")
    ts = env.reset()
    force = [env.physics.rope_force()]
    while True:
        ts = env.step(policy(ts))
        if ts.last():
            break
        force.append(env.physics.rope_force())
    run = simulate(
        RunSpec.of(gs, Scenario("constant", "partial", T), "cascade", plant="mujoco",
                   control_rate_hz=RATE, log_rate_hz=RATE, plant_options={"torque_limit": True}),
        progress=False,
    )
    assert run.metrics["ended"] == "completed" and run.metrics["stable"]
    np.testing.assert_array_equal(np.array(force), run["force_N"])
    assert make_controller("cascade", gs, 1e-3).kernel() is not None
