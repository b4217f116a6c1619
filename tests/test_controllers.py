"""Control laws (A1)-(A11): each term against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bws_mj.params import ParamSet
from controllers import AdaptiveController, ModelBasedController, kernel, make_controller

R = 0.005 / (2 * math.pi)


def test_first_step_values_by_hand(params):
    # t = 0 of the paper scenario: F = 0 (set 300 N), phi = 0, z = 0, z' = -0.008*2pi m/s, z'' = 0.
    c = ModelBasedController(params, 2e-6)
    dz = -0.008 * 2 * math.pi
    u = c.step(0.0, np.array([0, 0, 0, 0, 0, dz, 0.0]), np.array([300.0, 0, 0]))
    # (A2) s_p = e_p' + Lambda_p e_p = 0 + 300; (A7): (a4 dz/2 + K_Dp s_p) / (a4 r)
    s_p = 300.0
    dth_ad = (0.5 * 300 * dz + 2.1 * s_p) / (300 * R)
    assert dth_ad == pytest.approx(2607.355, abs=1e-3)
    out = dict(zip(kernel.OUT_LABELS, c.out))
    assert out["s_p_N_per_s"] == pytest.approx(s_p)
    assert out["motor_velocity_ref_rad_per_s"] == pytest.approx(dth_ad, rel=1e-12)
    # theta_ad'' = 0 at the first step, so v_a' = Lambda_a e_a' = dth_ad; s_a = dth_ad.
    assert out["s_a_rad_per_s"] == pytest.approx(dth_ad)
    assert out["torque_pd_Nm"] == pytest.approx(3.6 * dth_ad)  # (A6)
    u_comp = 1.8e-4 * dth_ad + 300 * R * (-0.5 * dz)  # (A8): a1 v_a' + a4 r (r phi' - z'/2)
    assert out["torque_comp_Nm"] == pytest.approx(u_comp, rel=1e-12)
    assert u == pytest.approx(3.6 * dth_ad + u_comp)
    # theta_ad integrates by forward Euler.
    assert c.state["theta_ad"][0] == pytest.approx(2e-6 * dth_ad)


def test_every_term_of_A7_A8_by_hand():
    p = ParamSet()
    dt = 1e-5
    c = make_controller("model-based", p, dt)
    meas = np.array([2.0, 3.0, 250.0, 40.0, 0.01, 0.02, 0.3])
    ref = np.array([300.0, 5.0, 0.7])
    c.state["theta_ad"][0] = 2.5
    c.state["theta_ad_dot_prev"][0] = 10.0
    c.state["initialised"][0] = 1.0
    u = c.step(0.0, meas, ref)
    a1, a2, a3, a4, a5, a6, a7, a8 = p.device.a_vector()
    th_a, dth_a, th_p, dth_p, z, dz, ddz = meas
    e_p, de_p = 50.0, -35.0
    s_p = de_p + 1.0 * e_p  # 15
    dv_p = 0.7 + 1.0 * de_p  # -34.3
    dth_ad = (0.5 * a2 * dv_p + 0.5 * a5 * dth_p - a6 * R * th_a + (0.5 * a7 + 2) * th_p
              + 0.5 * a8 * ddz + 0.5 * a4 * dz + 0.5 * a6 * z + 2.1 * s_p) / (a4 * R)
    ddth_ad = (dth_ad - 10.0) / dt
    e_a, de_a = 2.5 - th_a, dth_ad - dth_a
    s_a = de_a + e_a
    dv_a = ddth_ad + de_a
    u_comp = (a1 * dv_a + a3 * dth_a + a4 * R * (R * dth_a - 0.5 * dz) - 0.5 * a5 * R * dth_p
              + a6 * R * (R * th_a - 0.5 * z) - 0.5 * a7 * R * th_p)
    out = dict(zip(kernel.OUT_LABELS, c.out))
    assert out["motor_velocity_ref_rad_per_s"] == pytest.approx(dth_ad, rel=1e-12)
    assert out["motor_accel_ref_rad_per_s2"] == pytest.approx(ddth_ad, rel=1e-9)
    assert out["s_a_rad_per_s"] == pytest.approx(s_a, rel=1e-12)
    assert out["torque_pd_Nm"] == pytest.approx(3.6 * s_a, rel=1e-12)
    assert out["torque_comp_Nm"] == pytest.approx(u_comp, rel=1e-9)
    assert u == pytest.approx(3.6 * s_a + u_comp, rel=1e-9)


def test_adaptation_law_A11_one_step_by_hand():
    p = ParamSet()
    dt = 1e-5
    c = make_controller("adaptive", p, dt)
    a0 = c.estimates
    np.testing.assert_allclose(a0, 0.5 * p.device.a_vector())
    meas = np.array([1.0, 2.0, 280.0, 30.0, 0.005, -0.03, 0.2])
    ref = np.array([300.0, 0.0, 0.0])
    c.state["initialised"][0] = 1.0
    c.state["theta_ad_dot_prev"][0] = 0.0
    c.step(0.0, meas, ref)
    out = dict(zip(kernel.OUT_LABELS, c.out))
    s_a, s_p = out["s_a_rad_per_s"], out["s_p_N_per_s"]
    dv_a = out["motor_accel_ref_rad_per_s2"] + (out["motor_velocity_ref_rad_per_s"] - 2.0)
    dv_p = 0.0 + (0.0 - 30.0)
    g = p.adaptation.gamma()
    w = R * s_a - s_p
    rates = np.array([
        g[0] * dv_a * s_a,
        g[1] * 0.5 * dv_p * s_p,
        g[2] * 2.0 * s_a,
        g[3] * w * (R * 2.0 + 0.5 * 0.03),
        g[4] * (-w) * 0.5 * 30.0,
        g[5] * w * (R * 1.0 - 0.5 * 0.005),
        g[6] * (-w) * 0.5 * 280.0,
        g[7] * 0.5 * 0.2 * s_p,
    ])
    np.testing.assert_allclose(c.estimates, a0 + dt * rates, rtol=1e-10)


def test_adaptive_with_true_estimates_and_no_adaptation_equals_model_based():
    p = ParamSet().replace({"adaptation": {"initial_estimate_ratio": 1.0}})
    mb, ad = ModelBasedController(p, 1e-5), AdaptiveController(p, 1e-5)
    ad.cfg["gamma"][0] = 0.0  # no adaptation (a gamma of 0 is refused in files)
    rng = np.random.default_rng(1)
    for _ in range(5):
        meas, ref = rng.normal(size=7), np.array([300.0, 1.0, 0.1])
        assert ad.step(0.0, meas, ref) == pytest.approx(mb.step(0.0, meas, ref), rel=1e-12)


def test_projection_keeps_a4_above_floor():
    p = ParamSet().replace({"adaptation": {"projection": True, "a4_min_ns_per_m": 149.9, "gamma_4": 1e6}})
    c = AdaptiveController(p, 1e-5)
    c.state["initialised"][0] = 1.0
    for _ in range(10):
        # w (r s_a - s_p) < 0 and r phi' - z'/2 > 0 drive a_hat_4 down.
        c.step(0.0, np.array([0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0]), np.array([300.0, 0.0, 0.0]))
    assert c.estimates[3] >= 149.9
    q = ParamSet().replace({"adaptation": {"gamma_4": 1e6}})
    c2 = AdaptiveController(q, 1e-5)
    c2.state["initialised"][0] = 1.0
    for _ in range(10):
        c2.step(0.0, np.array([0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0]), np.array([300.0, 0.0, 0.0]))
    assert c2.estimates[3] < 149.9  # without projection it falls: the test above can fail


def test_reset_restores_initial_state(params):
    c = AdaptiveController(params, 1e-5)
    s0 = c.state.copy()
    c.step(0.0, np.ones(7), np.array([300.0, 0, 0]))
    assert not np.array_equal(c.state, s0)
    c.reset()
    np.testing.assert_array_equal(c.state, s0)
