"""Tests of the adaptation laws (issue 15): each law's step against its formula written out
here from (A11), the projection box over a drifting run, the published law's divergence and
a robust law past it, and bad [adaptation] input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bws_mj.errors import ParameterError
from bws_mj.params import ParamSet, load_params
from bws_mj.runspec import RunSpec
from controllers import AdaptiveController, make_controller
from tests.conftest import run_bws

DESIGN = ParamSet().to_dict()["design"]


def _params(**adaptation) -> ParamSet:
    return ParamSet().replace({"adaptation": adaptation, "design": DESIGN})


def _rho(p: ParamSet, c, meas, ref) -> np.ndarray:
    """Returns the rates of (A11) before the gains, from the paper's equations and the
    controller's reported composite errors (out: s_a, s_p, theta_ad', theta_ad'')."""
    r = p.device.r_m_per_rad
    la, lp = p.gains.lambda_a, p.gains.lambda_p
    th_a, dth_a, th_p, dth_p, z, dz, ddz = meas
    s_a, s_p, dth_ad, ddth_ad = c.out[3], c.out[4], c.out[8], c.out[9]
    dv_a = ddth_ad + la * (dth_ad - dth_a)  # v_a' with v_a = theta_ad' + Lambda_a e_a
    dv_p = ref[2] + lp * (ref[1] - dth_p)  # v_p' with v_p = theta_pd' + Lambda_p e_p
    w = r * s_a - s_p
    return np.array([
        dv_a * s_a, 0.5 * dv_p * s_p, dth_a * s_a, w * (r * dth_a - 0.5 * dz),
        -w * 0.5 * dth_p, w * (r * th_a - 0.5 * z), -w * 0.5 * th_p, 0.5 * ddz * s_p,
    ])


MEAS = np.array([0.01, 0.2, 280.0, 30.0, 0.002, 0.05, 0.4])
REF = np.array([300.0, 1.0, 0.1])


@pytest.mark.parametrize("law,extra", [
    ("paper", {}), ("sigma", {"sigma_per_s": 50.0}), ("e-mod", {"e_mod_s_per_n": 0.02}),
    ("dead-zone", {"dead_zone_n": 5.0}), ("projection", {}),
])
def test_each_law_steps_as_its_formula(law, extra):
    p = _params(law=law, **extra)
    dt = 1e-4
    c = AdaptiveController(p, dt)
    a0 = c.estimates
    c.state["a_hat"] *= 1.3  # away from a_hat(0), so that the leakage has something to pull
    before = c.estimates
    c.step(0.0, MEAS, REF)
    g = p.adaptation.gamma()
    rho = _rho(p, c, MEAS, REF)
    expect = before + dt * g * rho
    if law == "sigma":
        expect -= dt * 50.0 * (before - a0)
    elif law == "e-mod":
        expect -= dt * 0.02 * abs(c.out[4]) * (before - a0)
    elif law == "projection":
        lo, hi = p.adaptation.box(p.device.a_vector())
        expect = np.clip(expect, lo, hi)
    # dead zone: |e_p| = 20 N >= 5 N, so it adapts as the paper's law
    np.testing.assert_allclose(c.estimates, expect, rtol=1e-12, atol=0.0)
    assert not np.array_equal(c.estimates, before)


def test_the_dead_zone_stops_adapting_inside_it():
    p = _params(law="dead-zone", dead_zone_n=25.0)  # |e_p| = 20 N < 25 N
    c = AdaptiveController(p, 1e-4)
    before = c.estimates
    c.step(0.0, MEAS, REF)
    np.testing.assert_array_equal(c.estimates, before)


def test_projection_clips_into_the_box_and_nothing_else_does():
    p = _params(law="projection", box_low_ratio=0.45, box_high_ratio=0.55, gamma_6=1e12)
    lo, hi = p.adaptation.box(p.device.a_vector())
    c = AdaptiveController(p, 1e-4)
    for _ in range(50):
        c.step(0.0, MEAS, REF)
    assert np.all(c.estimates >= lo) and np.all(c.estimates <= hi)
    assert np.any(np.isclose(c.estimates, lo) | np.isclose(c.estimates, hi))  # it was needed
    free = AdaptiveController(_params(gamma_6=1e12), 1e-4)
    for _ in range(50):
        free.step(0.0, MEAS, REF)
    assert not (np.all(free.estimates >= lo) and np.all(free.estimates <= hi))


@pytest.mark.slow
def test_table1_paper_law_diverges_near_20_5_s_and_projection_holds_past_it():
    from bws_mj.loop import simulate
    from bws_mj.scenarios import Scenario

    sc = Scenario("constant", "none", 22.0)
    paper = simulate(RunSpec.of(ParamSet(), sc, "adaptive"), progress=False).metrics
    assert paper["ended"] == "diverged" and 20.0 < paper["simulated_s"] < 21.0
    p = _params(law="projection")
    r = simulate(RunSpec.of(p, sc, "adaptive"), progress=False)
    assert r.metrics["ended"] == "completed"
    lo, hi = p.adaptation.box(p.device.a_vector())
    est = np.column_stack([r.column(f"a_hat_{i}") for i in range(1, 9)])
    assert np.all(est >= lo) and np.all(est <= hi)
    assert est[:, 3].min() == pytest.approx(lo[3])  # a_hat_4 rests on its floor


def test_the_adaptive_force_integral_holds_its_estimates_while_the_torque_is_clipped():
    p = load_params("adaptive_2khz")
    c = make_controller("adaptive-force-integral", p, 1.0 / 2000)
    before = c.estimates
    c.step(0.0, np.zeros(7), np.array([300.0, 0.0, 0.0]))  # 300 N error: far beyond 3.8 N m
    assert abs(c.out[0]) == pytest.approx(3.8)
    np.testing.assert_array_equal(c.estimates, before)


@pytest.mark.parametrize("adaptation,needle", [
    ({"gamma_3": 0.0}, "adaptation.gamma_3 must be > 0"),
    ({"gamma_5": -1.0}, "adaptation.gamma_5 must be > 0"),
    ({"gamma_1": math.inf}, "adaptation.gamma_1 must be a finite number"),
    ({"law": "leaky"}, "adaptation.law must be one of paper, projection, sigma, e-mod, dead-zone"),
    ({"law": "sigma"}, "adaptation.sigma_per_s must be > 0 [1/s] with adaptation.law = 'sigma'"),
    ({"law": "e-mod"}, "adaptation.e_mod_s_per_n must be > 0"),
    ({"law": "dead-zone"}, "adaptation.dead_zone_n must be > 0"),
    ({"law": "dead-zone", "dead_zone_n": 300.0}, "must be smaller than the set force"),
    ({"box_low_ratio": 0.6}, "must hold initial_estimate_ratio = 0.5"),
    ({"box_high_ratio": [2.0] * 7}, "a list of 8 numbers (a1..a8)"),
    ({"box_low_ratio": [0.1] * 7 + [-0.1]}, "adaptation.box_low_ratio must be finite numbers > 0"),
])
def test_bad_adaptation_is_refused_naming_the_field(adaptation, needle):
    with pytest.raises(ParameterError, match=None) as e:
        ParamSet().replace({"adaptation": adaptation})
    assert needle in str(e.value)


def test_bad_adaptation_in_a_file_exits_2_without_traceback(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('[adaptation]\nlaw = "sigma"\n')
    r = run_bws("simulate", "--params", str(f), "--controller", "adaptive", "--duration", "0.01",
                "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "adaptation.sigma_per_s must be > 0" in r.stderr
    r = run_bws("simulate", "--adaptation", "dead-zone", "--controller", "adaptive",
                "--duration", "0.01", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "adaptation.dead_zone_n must be > 0" in r.stderr
    assert not (tmp_path / "o").exists()
