"""The lqg controller: its gains against python-control, its regulator equations, its
kernel on the loops (lumped compiled, dm_control policy), its anti-windup, and the linear
prediction of its force error against a nonlinear run."""

from __future__ import annotations

import numpy as np
import pytest

from analysis import loop_margins as lm
from analysis.drive_sim import simulate_drive
from bws_mj.errors import ParameterError
from bws_mj.params import ParamSet
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from controllers import make_controller
from controllers.lqg import LqgController, design

RATE = 1000.0


def test_gains_equal_python_controls_dlqr_and_dlqe():
    control = pytest.importorskip("control")
    d = design(ParamSet(), 1 / RATE)
    A, B, Q, R = d.lqr
    K, _, _ = control.dlqr(A, B, Q, R)
    np.testing.assert_allclose(K[0], np.concatenate([d.Kx, [d.Kq]]), rtol=1e-6)
    Phi, Cm, Qn, Rn = d.kalman
    _, P, _ = control.dlqe(Phi, np.eye(4), Cm, Qn, Rn)
    Lx = P @ Cm.T @ np.linalg.inv(Cm @ P @ Cm.T + Rn)  # the current-form gain from its P
    np.testing.assert_allclose(Lx, d.Lx, rtol=1e-5, atol=1e-12 * np.abs(d.Lx).max())


def test_regulator_equations_hold():
    d = design(ParamSet(), 1 / RATE)
    A, B = d.lqr[0][:-1, :-1], d.lqr[1][:-1]
    S3 = d.Sd
    Sv = np.block([[S3, np.zeros((3, 3))], [np.zeros((3, 3)), S3]])
    Ev = np.zeros_like(d.Pi)
    Ev[:4, :3] = d.Pw
    res = d.Pi @ Sv - A @ d.Pi - B @ d.Gamma[None, :] - Ev
    assert np.abs(res).max() < 1e-9 * max(1.0, np.abs(d.Pi).max())
    kl = ParamSet().device.rope_stiffness_n_per_m
    # zero force error along the exosystem: 2 k_l x_w = k_l z + F_ref
    np.testing.assert_allclose(2 * kl * d.Pi[1], [kl, 0, 0, 1, 0, 0], atol=1e-9)


def test_prediction_agrees_with_a_nonlinear_run():
    """The linear loop's torso bound against the kernel run through the delay, the clip and
    the 300 N start (within 5 %: the bound adds the two harmonics' amplitudes)."""
    p = ParamSet()
    c = make_controller("lqg", p, 1 / RATE, torque_limit_nm=3.8)
    lin = lm.linearise(c, c.dynamic_slots())
    pred = lm.predicted_torso_error_n(p, lin, RATE, 1)
    run = simulate_drive(p, c, RATE, delay_periods=1, duration_s=8.0, torque_limit_nm=3.8)
    assert not run["diverged"]
    assert 0.95 * pred <= run["max_force_error_n"] <= 1.0 * pred + 1e-9
    assert run["peak_torque_nm"] <= 3.8


def test_torso_feedforward_is_what_holds_the_force():
    p = ParamSet().replace({"lqg": {"torso_feedforward": False}})
    c = make_controller("lqg", p, 1 / RATE)
    lin = lm.linearise(c, c.dynamic_slots())
    with_ff = make_controller("lqg", ParamSet(), 1 / RATE)
    lin_ff = lm.linearise(with_ff, with_ff.dynamic_slots())
    assert lm.predicted_torso_error_n(p, lin, RATE, 1) > 20 * lm.predicted_torso_error_n(
        ParamSet(), lin_ff, RATE, 1)


def test_anti_windup_holds_the_integral_while_clipped():
    c = LqgController(ParamSet(), 1 / RATE, torque_limit_nm=1.0)
    meas, ref = np.zeros(7), np.array([300.0, 0.0, 0.0])
    u = c.step(0.0, meas, ref)
    assert u == 1.0  # a 300 N error asks for more than 1 N m
    q0 = c.state["q"][0]
    for k in range(1, 50):
        assert c.step(k / RATE, meas, ref) == 1.0
    assert c.state["q"][0] == q0  # no wind-up while the clip holds
    assert c.state["delay"][0, 0] == 1.0  # the observer's delay line holds the torque applied


def test_the_compiled_lumped_loop_runs_the_same_kernel():
    """bws_mj.loop's compiled lumped loop (no delay) and analysis.drive_sim (delay 0): the
    same controller kernel, two loops, the same force."""
    from bws_mj.loop import simulate

    p = ParamSet().replace({"lqg": {"delay_periods": 0.0}, "design": {
        "controllers": ["lqg"], "control_rate_hz": RATE}})
    run = simulate(
        RunSpec.of(p, Scenario("constant", "partial", 0.5), "lqg", control_rate_hz=RATE,
                   log_rate_hz=RATE),
        progress=False,
    )
    c = make_controller("lqg", p, 1 / RATE)
    ours = simulate_drive(p, c, RATE, delay_periods=0, duration_s=0.5, keep=True,
                          window_start_s=0.0)
    err = run["force_ref_N"] - run["force_N"]
    np.testing.assert_allclose(err, ours["force_error"], rtol=0, atol=1e-6)


def test_dm_control_policy_holds_the_force_on_the_mujoco_plant():
    from bws_mj import suite

    p = ParamSet().replace({"design": {"controllers": ["lqg"], "control_rate_hz": RATE}})
    env = suite.load("hold_force", params=p, control_rate_hz=RATE, time_limit=0.4)
    policy = suite.controller_policy(env, "lqg")
    ts = env.reset()
    while not ts.last():
        ts = env.step(policy(ts))
    assert abs(env.physics.rope_force() - 300.0) < 5.0


def test_bad_weights_and_delays_are_refused():
    with pytest.raises(ParameterError, match="lqg.delay_periods"):
        ParamSet().replace({"lqg": {"delay_periods": 1.5}})
    with pytest.raises(ParameterError, match="lqg.r_torque_per_nm2"):
        ParamSet().replace({"lqg": {"r_torque_per_nm2": 0.0}})
    with pytest.raises(ParameterError, match="torque_limit"):
        LqgController(ParamSet(), 1e-3, torque_limit_nm=-1.0)


def test_predicted_noise_rms_agrees_with_a_noisy_run():
    """The discrete Lyapunov RMS of the force error from 1 N RMS force noise against a run
    with that noise and no torso motion (15 s window: the sample RMS is within a few %)."""
    p = ParamSet().replace({"torso": {"amplitude_m": 0.0}})
    c = make_controller("lqg", p, 1 / RATE)
    lin = lm.linearise(c, c.dynamic_slots())
    pred = lm.noise_error_rms(p, lin, RATE, 1, 2, 1.0)
    run = simulate_drive(p, c, RATE, delay_periods=1, force_noise_n=1.0, duration_s=20.0)
    assert run["rms_force_error_n"] == pytest.approx(pred, rel=0.1)
