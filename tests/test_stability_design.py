"""Tests of the gain sets for 1, 2, 5 kHz, the Lyapunov analysis and the a_hat_4 projection."""

from __future__ import annotations

import numpy as np
import pytest

from analysis import adaptive_safety as ads, gain_design as gd
from analysis.lyapunov import lyapunov_series, summarize
from bws_mj.loop import simulate
from bws_mj.params import ParamSet
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario


@pytest.mark.parametrize("name", ["rate_1khz", "rate_2khz", "rate_5khz"])
def test_shipped_gain_sets_meet_their_targets(name):
    ev = gd.evaluate(gd.load_gainset(name), sigmoid=False)
    assert ev["spectral_radius"] <= gd.RADIUS_TARGET
    assert ev["stable_run"]
    assert ev["max_force_error_after_5s_N"] <= gd.MAX_ERROR_TARGET_N
    assert ev["max_abs_torque_after_5s_Nm"] <= gd.MAX_TORQUE_TARGET_NM
    assert ev["minimum_stable_rate_hz"] < ev["control_rate_hz"]
    assert ev["meets_all"]


def test_paper_structure_at_1khz_misses_the_error_target():
    ev = gd.evaluate(gd.load_gainset("rate_1khz_paper_structure"), sigmoid=False)
    assert ev["spectral_radius"] <= gd.RADIUS_TARGET
    assert ev["max_force_error_after_5s_N"] > gd.MAX_ERROR_TARGET_N
    assert not ev["meets_all"]


@pytest.mark.parametrize("name", ["rate_2khz", "rate_1khz", "rate_1khz_paper_structure"])
def test_predicted_error_bound_matches_simulation(name):
    gs = gd.load_gainset(name)
    ev = gd.evaluate(gs, sigmoid=False)
    # The bound is the sum of harmonic amplitudes: never below the simulation, within 6 %.
    assert ev["max_force_error_after_5s_N"] <= ev["predicted_max_error_N"] * 1.001
    assert ev["max_force_error_after_5s_N"] >= 0.94 * ev["predicted_max_error_N"]


def test_disturbance_harmonics_of_eq_101():
    h = gd.disturbance_harmonics(ParamSet())
    # a4/2 = 150 N s/m, a8/2 = 5.25 kg, A = 8 mm, w = 2 pi: 7.72 N at 1 Hz, 16.48 N at 2 Hz.
    np.testing.assert_allclose([r["amplitude_N"] for r in h], [7.72, 16.48], atol=0.01)


def test_lyapunov_terms_balance_and_show_where_the_proof_is_not_exact(params):
    r = simulate(
        RunSpec.of(params, Scenario("constant", "partial", 0.4), "model-based",
                   control_rate_hz=params.design.control_rate_hz, log_rate_hz=50e3),
        progress=False,
    )
    s = lyapunov_series(r)
    sel = s["t_s"] > 0.05
    assert np.all(s["claimed_W"] <= 0.0)
    # Decomposition of L' closes once the log resolves the loop (after the first poles).
    assert np.sqrt(np.mean(s["residual_W"][sel] ** 2)) < 1e-3 * np.sqrt(np.mean(s["claimed_W"][sel] ** 2))
    summ = summarize(s, after_s=0.05)
    assert summ["fraction_L_dot_positive"] > 0.1  # hidden torso terms push L up
    # With full compensation the proof's dropped cross term is as large as the claimed decrease.
    rf = simulate(
        RunSpec.of(params, Scenario("constant", "full", 0.4), "model-based",
                   control_rate_hz=params.design.control_rate_hz, log_rate_hz=50e3),
        progress=False,
    )
    sf = summarize(lyapunov_series(rf), after_s=0.05)
    assert sf["max_cross_over_claimed"] > 0.5


def test_adaptive_lyapunov_includes_the_estimate_term(params):
    r = simulate(
        RunSpec.of(params, Scenario("constant", "full", 0.2), "adaptive",
                   control_rate_hz=params.design.control_rate_hz, log_rate_hz=50e3),
        progress=False,
    )
    s = lyapunov_series(r)
    assert np.all(s["L_J"] > s["L_s_J"])  # a~^T Gamma^-1 a~ > 0 with a_hat(0) = 0.5 a
    sel = s["t_s"] > 0.05
    assert np.sqrt(np.mean(s["residual_W"][sel] ** 2)) < 1e-2 * np.sqrt(np.mean(s["claimed_W"][sel] ** 2))


def test_projection_keeps_a_hat_4_above_its_floor(params):
    # A floor just below a_hat_4(0) = 150 N s/m makes the clip act within a short run.
    rows = ads.projection_study(params, compensations=("none",), duration_s=3.0, a4_min_ns_per_m=147.0)
    off, on = rows
    assert not off["projection"] and on["projection"]
    assert off["a_hat_4_min"] < 147.0  # the 40 s drift (~ -4.7 (N s/m)/s) is in the report
    assert on["a_hat_4_min"] >= 147.0


def test_a4_stability_floor_separates_stable_from_unstable(params):
    from bws_mj import stability as st

    f = ads.a4_stability_floor(params, rel_tol=1e-2)
    a = params.device.a_vector()
    est = a * 0.5
    est[5] = a[5]
    for a4, stable in ((f, True), (f / 1.02, False)):
        e = est.copy()
        e[3] = a4
        rho = np.max(np.abs(np.linalg.eigvals(st.sampled_map(params, "adaptive", ads.table1_rate_hz(), estimates=e))))
        assert (rho < 1.0) == stable
    assert 40.0 < f < 100.0


class _DelayedLumped:
    """Returns the lumped plant whose measurement is one control period old."""

    name = "lumped-delayed"

    def __init__(self, params, period_s):
        from bws_mj.plants.lumped import LumpedPlant

        self.inner = LumpedPlant(params.device, period_s)
        self.prev = None

    def reset(self, zp0):
        self.inner.reset(zp0)
        self.prev = None

    def measure(self, zp):
        now = self.inner.measure(zp)
        out = now if self.prev is None else self.prev
        self.prev = now
        return out

    def advance(self, u, z0, z1):
        self.inner.advance(u, z0, z1)

    def extras(self):
        return self.inner.extras()


@pytest.mark.parametrize("name,stable", [("rate_2khz", False), ("rate_2khz_delay_robust", True)])
def test_delay_map_predicts_the_delayed_simulation(name, stable):
    from bws_mj import stability as st

    gs = gd.load_gainset(name)
    rho = st.spectral_radius(gs.params, gs.controller_spec(), gs.control_rate_hz, measurement_delay=True)
    assert (rho < 1.0) == stable
    dt = 1.0 / gs.control_rate_hz
    ctrl = st.build_controller(gs.controller_spec(), gs.params, dt)
    r = simulate(
        RunSpec.of(gs.params, Scenario("constant", "partial", 6.0), ctrl,
                   plant=_DelayedLumped(gs.params, dt), control_rate_hz=gs.control_rate_hz),
        progress=False,
    )
    assert r.metrics["stable"] == stable
    if stable:
        assert r.metrics["max_force_error_N"] <= gd.MAX_ERROR_TARGET_N


@pytest.mark.parametrize("name", ["rate_2khz_delay_robust", "rate_5khz_delay_robust"])
def test_delay_robust_sets_meet_targets_with_and_without_delay(name):
    ev = gd.evaluate(gd.load_gainset(name), sigmoid=False)
    assert ev["meets_all"] and ev["meets_radius_with_delay"]


@pytest.mark.parametrize("name", ["rate_1khz", "rate_2khz_delay_robust"])
def test_torque_bound_with_anti_windup_holds_over_the_whole_run(name):
    gs = gd.load_gainset(name)
    assert gs.torque_limit_nm > 0
    ev = gd.evaluate(gs, sigmoid=False)
    assert ev["max_abs_torque_whole_run_Nm"] <= gs.torque_limit_nm + 1e-12
    assert ev["meets_torque_whole_run"] and ev["meets_all"]
    # Without anti-windup the same clip would be the plant's job; the unbounded law's
    # steady error is the same (the bound is active only during the start).
    import dataclasses

    # The same design without the bound (a design table given keeps the design stated).
    unbounded = gs.params.replace({"gains": {"torque_limit_nm": 0.0},
                                   "design": gs.params.to_dict()["design"]})
    free = gd.evaluate(dataclasses.replace(gs, params=unbounded), sigmoid=False)
    assert free["max_abs_torque_whole_run_Nm"] > 5.0
    assert ev["max_force_error_after_5s_N"] == pytest.approx(free["max_force_error_after_5s_N"], rel=0.02)
