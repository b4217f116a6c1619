"""Tests of bws_mj.stability and `bws stability`: eigenvalues, sampled map, minimum rate."""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis.gain_design import gainset_names, load_gainset
from analysis.stability_report import minimum_rate_section
from bws_mj import stability as st
from bws_mj.cli import main
from bws_mj.loop import simulate
from bws_mj.params import ParamSet, load_params
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

FD_SCALES = np.array([1e-3, 1e-6, 1e-3, 1e-6, 1e-3])


def _match(a: np.ndarray, b: np.ndarray) -> float:
    """Returns the largest relative distance from each eigenvalue of a to its nearest in b."""
    return max(float(np.min(np.abs(b - x)) / max(abs(x), 1e-12)) for x in a)


@pytest.mark.parametrize("gains", [None, "rate_2khz", {"lambda_a": 7.0, "k_da": 0.3, "lambda_p": 40.0, "k_dp": 0.05}])
def test_continuous_eigenvalues_match_finite_difference_linearisation(gains):
    """Table 1, the shipped 2 kHz gain set, and an arbitrary set of gains."""
    p = ParamSet().replace({"gains": gains}) if isinstance(gains, dict) else load_params(gains)
    A = st.continuous_matrix(p)
    J = st.finite_difference_jacobian(lambda x: st.closed_loop_rhs(0.0, x, p), np.zeros(5), FD_SCALES)
    np.testing.assert_allclose(J, A, rtol=1e-6, atol=1e-6 * np.abs(A).max())
    ev = st.continuous_eigenvalues(p)  # scipy on the assembled matrix
    assert _match(ev, np.linalg.eigvals(J)) < 1e-6


def test_continuous_eigenvalues_are_the_error_dynamics_poles(params):
    ev = np.sort(st.continuous_eigenvalues(params).real)
    pred = np.sort(list(st.predicted_continuous_poles(params).values()))
    np.testing.assert_allclose(ev, pred, rtol=1e-6)
    # Table 1: -4e5, -2e4, -k_s/b_s, -1, -1 [1/s], all real.
    np.testing.assert_allclose(ev, [-4e5, -2e4, -96800 / 300, -1, -1], rtol=1e-6)


def test_continuous_adaptive_with_wrong_estimates_differs_from_model_based(params):
    ev_mb = st.continuous_eigenvalues(params, "model-based")
    ev_ad = st.continuous_eigenvalues(params, "adaptive")  # frozen at 0.5 a
    assert _match(ev_ad, ev_mb) > 1e-2
    A = st.continuous_matrix(params, "adaptive")
    est = params.device.a_vector() * params.adaptation.initial_estimate_ratio
    J = st.finite_difference_jacobian(
        lambda x: st.closed_loop_rhs(0.0, x, params, estimates=est), np.zeros(5), FD_SCALES)
    np.testing.assert_allclose(J, A, rtol=1e-6, atol=1e-6 * np.abs(A).max())


def test_sampled_map_tends_to_the_continuous_loop(params):
    rate = 1e8
    eq = st.equivalent_continuous(st.sampled_eigenvalues(params, "model-based", rate), rate)
    ev = st.continuous_eigenvalues(params)
    # Every continuous pole has a sampled counterpart (the 6th state is the delay, ~ -rate).
    assert _match(ev[np.abs(ev) < 1e5], eq) < 1e-3
    assert _match(ev[np.abs(ev) >= 1e5], eq) < 1e-2


def test_table1_gains_are_reported_unstable_at_1khz(params):
    assert st.spectral_radius(params, "model-based", 1000.0) > 1.0
    assert not st.is_stable(params, "adaptive", 1000.0)
    r = simulate(
        RunSpec.of(params, Scenario("constant", "full", 0.5), "model-based",
                   control_rate_hz=1000.0),
        progress=False,
    )
    assert r.metrics["stable"] is False


def test_minimum_rate_of_table1_is_bracketed_and_checked_by_simulation(params):
    sec = minimum_rate_section(params, "model-based")
    lo, hi = sec["unstable_hz"], sec["stable_hz"]
    assert hi / lo <= 1.001 + 1e-12
    assert st.is_stable(params, "model-based", hi) and not st.is_stable(params, "model-based", lo)
    assert 2.0e5 < hi < 2.4e5
    ck = sec["check"]
    assert ck["above_settled"] and not ck["below_stable"] and ck["agrees"]


def test_minimum_rate_of_a_practical_set_is_bracketed_and_checked_by_simulation():
    gs = load_gainset("rate_2khz")
    sec = minimum_rate_section(gs.params, "model-based")
    assert sec["unstable_hz"] < sec["stable_hz"] < gs.control_rate_hz
    assert sec["check"]["agrees"]


def test_force_integral_with_zero_gain_is_the_model_based_law():
    from analysis.gain_design import run

    p = load_gainset("rate_2khz").params
    rate = p.design.control_rate_hz
    sc = Scenario("constant", "partial", 1.0)
    a = run(p, sc, "model-based", rate)
    b = run(p, sc, lambda pp, dt: __import__("controllers.force_integral", fromlist=["x"])
            .ForceIntegralController(pp, dt, 0.0), rate)
    np.testing.assert_array_equal(a["force_N"], b["force_N"])
    np.testing.assert_array_equal(a["torque_Nm"], b["torque_Nm"])
    # With zero gain the sampled map is the paper's own map.
    fi0 = lambda pp, dt: __import__("controllers.force_integral", fromlist=["x"]).ForceIntegralController(pp, dt, 0.0)
    np.testing.assert_array_equal(st.sampled_map(p, fi0, rate), st.sampled_map(p, "model-based", rate))


def test_rate_for_radius_reaches_the_radius(params):
    p = load_gainset("rate_5khz").params
    f = st.rate_for_radius(p, "model-based", 0.98)
    assert st.spectral_radius(p, "model-based", f) <= 0.98
    assert st.spectral_radius(p, "model-based", f / 1.01) > 0.98


def test_default_rate_signature_still_serves_the_loop(params):
    # The rate computed from the Table 1 gains is the rate their [design] states.
    assert st.default_control_rate_hz(params) == params.design.control_rate_hz
    assert st.sampled_map(params, "model-based", params.design.control_rate_hz).shape == (6, 6)


def test_unknown_controller_is_an_error(params):
    from bws_mj.errors import ScenarioError

    with pytest.raises(ScenarioError, match="valid"):
        st.sampled_map(params, "pid", 1e3)


def test_gainset_files_are_plain_parameter_overrides():
    for name in gainset_names():
        gs = load_gainset(name)
        assert load_params(gs.path) == gs.params


def test_cli_stability_json(tmp_path, capsys):
    rc = main(["stability", "--json", "--lyapunov-duration", "0", "--no-plots",
               "--params", str(load_gainset("rate_5khz").path), "--control-rate", "5000",
               "--out", str(tmp_path)])
    assert rc == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["sampled"]["stable"] and rep["sampled"]["spectral_radius"] <= 0.98
    assert rep["minimum_rate"]["check"]["agrees"]
    on_disk = json.loads((tmp_path / "stability.json").read_text())
    assert on_disk["sampled"]["spectral_radius"] == rep["sampled"]["spectral_radius"]
    assert (tmp_path / "stability.md").read_text().startswith("# Stability report")


def test_cli_stability_reports_unstable_rate_and_bad_input(tmp_path, capsys):
    rc = main(["stability", "--lyapunov-duration", "0", "--no-plots", "--control-rate", "1000",
               "--out", str(tmp_path)])
    assert rc == 0
    assert "UNSTABLE" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        main(["stability", "--controller", "pid", "--out", str(tmp_path)])
    assert e.value.code == 2
    assert main(["stability", "--lyapunov-duration", "-1", "--out", str(tmp_path)]) == 2
