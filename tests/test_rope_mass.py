"""Rope mass on the sectioned rope (issue 16, ``--rope-mass``) against closed forms
(docs/rope_model.md, "Rope mass"): the hanging harness section's first axial mode is the
fixed-mass bar's, beta tan(beta) = m_rope / M, omega_1 = beta c / L, c = sqrt(EA / rho A),
with the explicit node steps (no rope damping) and the backward-Euler ones (rope damping);
the backward-Euler steps never gain energy; halving the segments' length changes the
closed-loop force error little; with the mass off
the sectioned rope is what it was; slack segments carry nothing; deterministic; bad input is
refused naming the field."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from scipy.optimize import brentq

from bws_mj.errors import ParameterError
from bws_mj.loop import simulate
from bws_mj.params import ParamSet, load_params
from bws_mj.plants.mujoco import rope_nodes, rope_sections
from bws_mj.plants.mujoco.model import ModelOptions, build_model
from bws_mj.plants.mujoco.plant import MujocoPlant
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from tests.conftest import run_bws

P = ParamSet()
MASS = {"rope": "sectioned", "rope_mass": True}


def _first_mode_hz(segments: int, ratio: float, h: float = 2e-6,
                   damping_ns_per_m: float | None = None) -> tuple[float, float]:
    """Returns (measured, analytic) first axial mode [Hz] of the harness section hanging from
    the held fixed pulley with the compliant torso of mass M = m_rope / ratio at its end;
    without rope damping (the nodes' explicit steps) or with b_l = ``damping_ns_per_m``
    (their backward-Euler steps)."""
    rho_a = P.rope.linear_density_kg_m()
    probe = MujocoPlant(P, 5e-4, **MASS, pulley_inertia=True)
    length = probe.config[0]["rope"]["lu"][2]
    mass = rho_a * length / ratio
    p = P.replace({
        "rope": {"mass_segments": segments},
        # Legs that carry nothing: the torso hangs on the rope alone.
        "multibody": {"torso_mass_kg": mass, "leg_stiffness_n_per_m": 1e-12,
                      "leg_damping_ns_per_m": 1e-12},
        "reference": {"constant_force_n": mass * -float(probe.model.opt.gravity[2])},
    })
    damped = damping_ns_per_m is not None
    if damped:
        p = p.replace({"multibody": {"rope_damping_ns_per_m": damping_ns_per_m}})
    # Two-sided rope: a free oscillation around the hanging stretch need not stay taut.
    pl = MujocoPlant(p, h, **MASS, pulley_inertia=True, compliant=True, rope_slack=False,
                     rope_damping=damped)
    m, d = pl.model, pl.data
    pl.reset(np.zeros(3))
    held = [(m.jnt_qposadr[m.joint(n).id], m.jnt_dofadr[m.joint(n).id])
            for n in ("xw", "x1", "motor", "pulley_fixed_turn", "pulley_moving_turn")]
    qz = m.jnt_qposadr[m.joint("torso_z").id]
    d.qpos[qz] = -1e-6  # stretch the section evenly and let go
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    mujoco.mj_tendon(m, d)
    rope_nodes.init_rope_nodes(pl.config[0], pl.state[0], d.qpos, d.qvel, d.ten_length, d.ten_velocity, 0.0)
    z = []
    for _ in range(int(0.05 / h)):
        pl.measure(np.zeros(3))
        z.append(d.qpos[qz])
        pl.advance(0.0, 0.0, 0.0)
        for q, v in held:
            d.qpos[q] = 0.0
            d.qvel[v] = 0.0
    z = np.asarray(z) - np.mean(z)
    pad = 16 * len(z)
    spec = np.abs(np.fft.rfft(z * np.hanning(len(z)), pad))
    f = np.fft.rfftfreq(pad, h)
    measured = float(f[1 + np.argmax(spec[1:])])
    c = math.sqrt(pl.config[0]["rope"]["ea"] / rho_a)
    return measured, _beta(ratio) * c / length / (2 * math.pi)


@pytest.mark.parametrize("ratio", [0.1, 1.0, 5.0])
def test_first_axial_mode_of_the_hanging_section(ratio):
    """Fixed (the held fixed pulley) - mass (the torso) bar, default 4 segments: within 5 %."""
    measured, analytic = _first_mode_hz(int(P.rope.mass_segments), ratio)
    assert measured == pytest.approx(analytic, rel=0.05)
    if ratio >= 1.0:  # a rope as heavy as its end mass: the mode is the rope's, not the
        # massless rope's sqrt(EA / (L M)) = sqrt(ratio) c / L
        assert abs(measured / (analytic * math.sqrt(ratio) / _beta(ratio)) - 1.0) > 0.1


@pytest.mark.parametrize("ratio", [1.0, 5.0])
def test_first_axial_mode_with_backward_euler_nodes(ratio):
    """With rope damping the nodes take backward-Euler steps (2 of 12.5 us at h = 25 us);
    with a damping too small to matter (b_l = 1e-3 N s/m) the mode is the bar's within 5 %
    at this coarse step too (measured +0.4 % and +0.9 %)."""
    measured, analytic = _first_mode_hz(int(P.rope.mass_segments), ratio, h=2.5e-5,
                                        damping_ns_per_m=1e-3)
    assert measured == pytest.approx(analytic, rel=0.05)


def _chain_energy(pl: MujocoPlant) -> float:
    """Returns the rope nodes' kinetic energy, the segments' elastic energy and the nodes'
    potential energy in gravity [J] (ends held)."""
    pc, ps, d = pl.config[0], pl.state[0], pl.data
    n = int(pc["rope"]["nseg"])
    t, r, k, e = (np.zeros(3 * n) for _ in range(4))
    rope_sections._all_segments(pc, ps, d.qpos, d.qvel, d.ten_length, d.ten_velocity, 0.0, 1.0, t, r, k, e)
    energy = 0.5 * float(np.sum(k * e * e))
    for i in range(3):
        mass = pc["rope"]["rho_a"] * pc["rope"]["lu"][i] / n
        for j in range(n - 1):
            x = ps["rope"]["node_x"][i, j]
            v = ps["rope"]["node_v"][i, j]
            energy += 0.5 * mass * v * v - mass * pc["rope"]["g_along"][i] * x
    return energy


def test_backward_euler_nodes_never_gain_energy():
    """Every body held, the two-sided damped rope's nodes knocked out of equilibrium: the
    chain's energy falls at every physics step (backward Euler dissipates, never gains)."""
    pl = MujocoPlant(P, 2.5e-5, **MASS, pulley_inertia=True, compliant=True, rope_slack=False,
                     rope_damping=True)
    m, d = pl.model, pl.data
    pl.reset(np.zeros(3))
    held = [(m.jnt_qposadr[m.joint(n).id], m.jnt_dofadr[m.joint(n).id])
            for n in ("xw", "x1", "motor", "pulley_fixed_turn", "pulley_moving_turn", "torso_z")]
    q0 = [float(d.qpos[q]) for q, _ in held]
    n = int(pl.config[0]["rope"]["nseg"])
    for i in range(3):
        for j in range(n - 1):
            pl.state[0]["rope"]["node_x"][i, j] += 2e-5 * (-1) ** j
            pl.state[0]["rope"]["node_v"][i, j] = 0.05 * (j + 1)
    energy = []
    for _ in range(400):
        pl.measure(np.zeros(3))
        energy.append(_chain_energy(pl))
        pl.advance(0.0, 0.0, 0.0)
        for (q, v), q_held in zip(held, q0):
            d.qpos[q] = q_held
            d.qvel[v] = 0.0
    swing = max(energy) - min(energy)
    assert swing > 1e-3  # the knock is felt
    assert np.all(np.diff(energy) <= 1e-12 * swing)


def _beta(ratio: float) -> float:
    return brentq(lambda b: b * math.tan(b) - ratio, 1e-9, math.pi / 2 - 1e-9)


def test_mode_converges_with_the_segments():
    """The lumped chain's error falls as the segments shorten (O(1/n^2))."""
    errors = [abs(m / a - 1.0) for m, a in (_first_mode_hz(n, 5.0) for n in (2, 4))]
    assert errors[1] < 0.5 * errors[0]


def _max_error(segments: int, ctl: str, gains: str) -> float:
    g = load_params(gains).replace({"rope": {"mass_segments": segments}})
    sc = Scenario("constant", "partial", 4.0, window_start_s=2.0)
    r = simulate(
        RunSpec.of(g, sc, ctl, plant="mujoco", control_rate_hz=2000,
                   plant_options={**MASS, "pulley_inertia": True, "rope_damping": True,
                                  "substeps": 20}),
        progress=False,
    )
    assert r.metrics["ended"] == "completed"
    return float(r.metrics["max_force_error_N"])


@pytest.mark.parametrize("ctl,gains", [("force-integral", "rate_2khz_delay_robust"),
                                       ("adaptive", "adaptive_2khz")])
def test_halving_the_segments_changes_the_max_force_error_little(ctl, gains):
    """4 -> 8 segments per section (half the segment length; 4 is rope.mass_segments) at the
    same physics step: the closed-loop maximum force error changes by < 1 % (measured 0.005 %
    and 0.003 %; 2 -> 4 -> 8 -> 16 in docs/rope_model.md)."""
    coarse, fine = _max_error(4, ctl, gains), _max_error(8, ctl, gains)
    assert abs(fine - coarse) < 0.01 * coarse, (coarse, fine)


def test_mass_off_is_the_sectioned_rope_and_the_mass_is_deterministic():
    sc = Scenario("constant", "partial", 0.5)
    g = load_params("rate_2khz_delay_robust")
    runs = [simulate(
        RunSpec.of(g, sc, "force-integral", plant="mujoco", control_rate_hz=2000,
                   plant_options=opts),
        progress=False,
    )
            for opts in ({"rope": "sectioned"}, {"rope": "tendon"},
                         {**MASS, "rope_damping": True}, {**MASS, "rope_damping": True},
                         {"rope": "sectioned", "rope_damping": True})]
    assert all(r.metrics["ended"] == "completed" for r in runs)
    f = [r["force_N"] for r in runs]
    ref = g.reference.constant_force_n
    assert float(np.sqrt(np.mean((f[0] - f[1]) ** 2))) <= 1e-3 * ref
    np.testing.assert_array_equal(f[2], f[3])  # same run, same bits
    # With rope damping the mass changes the run, but little (0.07 kg of rope, 300 N); an
    # undamped massive rope rings (docs/rope_model.md, "Rope mass").
    assert 0.0 < float(np.abs(f[2] - f[4]).max()) < 0.01 * ref


@pytest.mark.parametrize("damping", [False, True])
def test_slack_segments_carry_nothing_and_no_warnings(capfd, damping):
    """Rope loaded, then unloaded (drive pulled back 2.2 mm): a segment whose stretch is <= 0
    reads 0 N, no segment ever pushes, and the unloaded harness reads 0 N most of the time
    (the free nodes of a slack chain knock its segments taut now and then: there is no sag);
    with the explicit node steps and with the backward-Euler ones (rope damping)."""
    pl = MujocoPlant(P, 5e-5, **MASS, pulley_inertia=True, rope_damping=damping)
    m, d = pl.model, pl.data
    pl.reset(np.zeros(3))
    qx = m.jnt_qposadr[m.joint("xw").id]
    n = 3 * int(P.rope.mass_segments)
    t, r, k_, e = (np.zeros(n) for _ in range(4))
    harness, slack_read, worst_push = [], 0, 0.0
    for k in range(3000):
        d.qpos[qx] = 2e-4 - 2.2e-3 * min(max((k - 1000) / 400, 0.0), 1.0)  # 5.5 cm/s back
        d.qvel[:] = 0.0
        y = pl.measure(np.zeros(3))
        rope_sections._all_segments(pl.config[0], pl.state[0], d.qpos, d.qvel, d.ten_length, d.ten_velocity, 0.0,
                        1.0, t, r, k_, e)
        slack_read += int(np.any(t[e <= 0.0] != 0.0))
        worst_push = min(worst_push, float(t.min()))
        harness.append(y[2])
        pl.advance(0.0, 0.0, 0.0)
    h = np.asarray(harness)
    assert h[:1000].max() > 100.0  # taut first
    assert slack_read == 0 and worst_push == 0.0
    assert np.mean(h[-1000:] == 0.0) > 0.5
    assert "MuJoCo warning" not in capfd.readouterr().err


def test_end_masses_ride_on_trolley_2():
    """The half segments at the moving pulley's ends are on trolley 2 (the rest on nodes)."""
    base = build_model(P, options=ModelOptions(rope="sectioned", visual=False))
    mass = build_model(P, options=ModelOptions(rope="sectioned", visual=False, rope_mass=True))
    pl = MujocoPlant(P, 5e-5, **MASS)
    n = P.rope.mass_segments
    extra = P.rope.linear_density_kg_m() * (pl.config[0]["rope"]["lu"][0] + pl.config[0]["rope"]["lu"][1]) / (2 * n)
    b = base.body("trolley2").id
    assert mass.body_mass[b] - base.body_mass[b] == pytest.approx(extra, rel=1e-9)


@pytest.mark.parametrize(
    "values,needle",
    [
        ({"diameter_m": 0.0}, "rope.diameter_m must be > 0"),
        ({"fibre_density_kg_m3": -1.0}, "rope.fibre_density_kg_m3 must be > 0"),
        ({"fill_factor": 0.0}, "rope.fill_factor must be > 0"),
        ({"fill_factor": 1.5}, "rope.fill_factor must be in (0, 1]"),
        ({"mass_segments": 1.0}, "rope.mass_segments must be a whole number in [2, 16]"),
        ({"mass_segments": 3.5}, "rope.mass_segments must be a whole number in [2, 16]"),
    ],
)
def test_bad_rope_mass_parameters_name_the_field(values, needle):
    with pytest.raises(ParameterError) as exc:
        P.replace({"rope": values})
    assert needle in str(exc.value)


def test_cli_rope_mass_needs_the_sectioned_rope_and_good_density(tmp_path):
    r = run_bws("simulate", "--plant", "mujoco", "--rope-mass", "--duration", "0.01",
                "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "--rope sectioned" in r.stderr and "Traceback" not in r.stderr
    f = tmp_path / "p.toml"
    f.write_text("[rope]\nfibre_density_kg_m3 = 0\n")
    r = run_bws("simulate", "--plant", "mujoco", "--rope", "sectioned", "--rope-mass",
                "--duration", "0.01", "--params", str(f), "--out", str(tmp_path / "o2"))
    assert r.returncode == 2, r.stderr
    assert "rope.fibre_density_kg_m3" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o2").exists()
