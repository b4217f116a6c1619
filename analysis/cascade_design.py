"""Returns the cascade controller's gains from the device's physics, its linear model, and
the figures that judge it (beyond the paper).

**Design** (:func:`design_cascade`), loop shaping on the plant's physics:

1. The loop's pure delay is tau_d = (delay_periods + 1/2) T (the delay and the hold).
2. Velocity loop: above the 2.9 Hz spring mode and below the 99.4 Hz rope mode the motor
   is an inertia I_Z, so theta_a' / u = 1 / (I_Z s) and K_v = I_Z w_v puts the crossover at
   w_v = min(velocity_phase_rad / tau_d, velocity_resonance_ratio w_res): no more phase
   than velocity_phase_rad lost to the delay there, and well below the resonance w_res
   (a faster loop loses its margins on the mode of a stiffer rope, outside the notch).
3. Force loop: with trolley 2 in its quasi-static balance, F = k_F theta_a (k_F = 2 r k_s
   k_l / (k_s + 4 k_l), 37.6 N/rad for Table 1), so F / w_ref = k_F / s below w_v and
   K_p = w_f / k_F crosses over at w_f = force_crossover_ratio w_v; the PI zero sits at
   pi_zero_ratio w_f (K_i = K_p pi_zero_ratio w_f).
4. Notch: at the device's fastest mode (computed from [device], 99.4 Hz for Table 1) on
   the feedback torque, with the depth and width of [cascade_design].
5. Feedforward (partial compensation, only z is measured): the motor-angle speed that
   moves trolley 1 by z/2, z'_hat / (2 r), with z'_hat the difference of the z samples
   through a first-order filter (torso_filter_s); plus F_d' / k_F and the static torque
   2 r F_d of the reference.

**Linear model** (:func:`cascade_linear`): the kernel as (Ac, Bc, Cc, Dc) at the control
period, input the 7-entry measurement, output the torque, reference paths excluded (the
z columns hold the torso feedforward, exogenous to the loop), no delay (the plant model
holds it).

**Judging it**: the margins are the project's (:mod:`analysis.loop_margins`, the loop broken
at the torque input over the rope 0.5-2x, as ``bws design`` judges every controller);
:func:`lumped_error` is the project's closed loop on the lumped plant with a torque delay
and force-sensor noise wrapped around the controller.

Run ``python -m analysis.cascade_design`` for the figures of the shipped set
(``bws design --controller cascade`` designs, judges and writes a set).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any

import numpy as np

from bws_mj.errors import ParameterError
from bws_mj.loop import simulate
from bws_mj.params import DEFAULTS, ParamSet, load_params
from bws_mj.params.cascade import (
    check_notch_below_nyquist,
    device_resonance_rad_per_s,
    force_per_motor_angle,
)
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from controllers import kernel_cascade as kc
from controllers.base import Controller
from controllers.cascade import CascadeController

#: The keys of :func:`design_cascade`'s gains: the fields of ``[cascade]``.
GAIN_KEYS = tuple(f.name for f in dataclasses.fields(ParamSet().cascade))


def _check_rate(control_rate_hz: Any, delay_periods: Any) -> tuple[float, int]:
    f = control_rate_hz
    if isinstance(f, bool) or not isinstance(f, (int, float)) or not (math.isfinite(f) and
                                                                      0.0 < f <= 1e6):
        raise ParameterError(f"control_rate_hz must be a finite number in (0, 1e6] Hz, got {f!r}")
    n = delay_periods
    if isinstance(n, bool) or not isinstance(n, (int, float)) or not (
            math.isfinite(n) and n >= 0 and float(n).is_integer()):
        raise ParameterError(
            f"delay_periods must be a whole number of control periods >= 0, got {n!r}")
    return float(f), int(n)


def design_cascade(params: ParamSet, *, control_rate_hz: float, delay_periods: int,
                   torque_limit_nm: float | None = None) -> dict[str, float]:
    """Returns the cascade gains (the fields of ``[cascade]``) for ``params.device`` at
    ``control_rate_hz`` [Hz] with ``delay_periods`` periods of delay, from the loop-shaping
    choices of ``params.cascade_design`` (see the module docstring).

    ``torque_limit_nm`` [N m]: the bound with anti-windup; None: the servo's peak
    ``params.multibody.servo_torque_limit_nm``; 0: none.
    """
    rate, n = _check_rate(control_rate_hz, delay_periods)
    period = 1.0 / rate
    dev, d = params.device, params.cascade_design
    check_notch_below_nyquist(device_resonance_rad_per_s(dev), period)
    umax = params.multibody.servo_torque_limit_nm if torque_limit_nm is None else torque_limit_nm
    if isinstance(umax, bool) or not isinstance(umax, (int, float)) or not (
            math.isfinite(umax) and umax >= 0.0):
        raise ParameterError(f"torque_limit_nm must be a finite number >= 0 [N m] (0: none), "
                             f"got {umax!r}")
    tau_d = (n + 0.5) * period
    w_v = min(d.velocity_phase_rad / tau_d,
              d.velocity_resonance_ratio * device_resonance_rad_per_s(dev))
    w_f = d.force_crossover_ratio * w_v
    kp = w_f / force_per_motor_angle(dev)
    return {
        "velocity_gain_nms_per_rad": dev.rotor_inertia_kgm2 * w_v,
        "force_gain_rad_per_ns": kp,
        "force_integral_gain_rad_per_ns2": kp * d.pi_zero_ratio * w_f,
        "notch_depth": d.notch_depth,
        "notch_width": d.notch_width,
        "torso_filter_s": d.torso_filter_s,
        "accel_filter_s": d.accel_filter_s,
        "torque_limit_nm": float(umax),
    }


def with_gains(params: ParamSet, gains: dict[str, float]) -> ParamSet:
    """Returns ``params`` with ``[cascade]`` replaced by ``gains``."""
    return dataclasses.replace(params, cascade=dataclasses.replace(params.cascade, **gains))


def cascade_linear(params: ParamSet, gains: dict[str, float] | None,
                   control_rate_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                    np.ndarray]:
    """Returns (Ac, Bc, Cc, Dc), shapes (6, 6), (6, 7), (6,), (7,): the cascade as the linear
    discrete-time system u[k] = Cc xc[k] + Dc y[k], xc[k+1] = Ac xc[k] + Bc y[k] at the
    control period, y the measurement (bws_mj.signals.MEASUREMENT), u the torque [N m].
    ``gains``: the fields of ``[cascade]`` to use; None: those of ``params``.

    Deviation form: the reference paths (F_d' / k_F, 2 r F_d) are left out and the torque
    bound is off; no delay (the plant model holds it). State xc = [I (force-error
    integral, N s), z[k-1] (m), z'_hat[k-1] (m/s), the notch's two states (N), z''_hat[k-1]
    (m/s^2)]; the kernel's notch starts at rest at the first force sample, so the linear
    model's notch state starts at ((1 - b0) F[0], (b2 - a2) F[0]) for the same run.
    """
    rate, _ = _check_rate(control_rate_hz, 0)
    T = 1.0 / rate
    g = (params if gains is None else with_gains(params, gains)).cascade
    dev = params.device
    kv, kp = g.velocity_gain_nms_per_rad, g.force_gain_rad_per_ns
    ki = g.force_integral_gain_rad_per_ns2
    a = math.exp(-T / g.torso_filter_s)
    bb = math.exp(-T / g.accel_filter_s)
    cz = 1.0 / (2.0 * dev.r_m_per_rad)
    inertia = dev.rotor_inertia_kgm2
    omega = device_resonance_rad_per_s(dev)
    check_notch_below_nyquist(omega, T)
    b0, b1, b2, a1, a2 = kc.notch_coefficients(omega, g.notch_depth, g.notch_width, T)
    n = 6  # [I, z[k-1], z'_hat[k-1], notch n1, notch n2, z''_hat[k-1]]
    # Rows over the state (x) and the measurement (y) of: the force error e = -N(q) F,
    # the filtered torso speed z'_hat[k] and the filtered acceleration z''_hat[k].
    Ex, Ey = np.zeros(n), np.zeros(7)
    Ex[3], Ey[2] = -1.0, -b0
    Vx, Vy = np.zeros(n), np.zeros(7)
    Vx[1], Vx[2], Vy[4] = -(1.0 - a) / T, a, (1.0 - a) / T
    Qx, Qy = (1.0 - bb) / T * Vx, (1.0 - bb) / T * Vy
    Qx[2] -= (1.0 - bb) / T
    Qx[5] += bb
    # u = K_v (K_p e + K_i I + c_z z'_hat - theta_a') + I_Z c_z z''_hat
    Cc = kv * kp * Ex + kv * cz * Vx + inertia * cz * Qx
    Cc[0] += kv * ki
    Dc = kv * kp * Ey + kv * cz * Vy + inertia * cz * Qy
    Dc[1] -= kv
    Ac = np.zeros((n, n))
    Bc = np.zeros((n, 7))
    Ac[0], Bc[0] = T * Ex, T * Ey  # I[k+1] = I[k] + T e
    Ac[0, 0] += 1.0
    Bc[1, 4] = 1.0  # z[k]
    Ac[2], Bc[2] = Vx, Vy  # z'_hat[k]
    Ac[3, 3], Ac[3, 4], Bc[3, 2] = -a1, 1.0, b1 - a1 * b0  # notch (transposed direct form II)
    Ac[4, 3], Bc[4, 2] = -a2, b2 - a2 * b0
    Ac[5], Bc[5] = Qx, Qy  # z''_hat[k]
    return Ac, Bc, Cc, Dc


# --------------------------------------------------------------------------- closed-loop runs


class DelayedController(Controller):
    """Returns another controller's torque ``delay_periods`` periods late, fed a force with
    Gaussian noise of ``force_noise_n`` RMS [N] and a torso height with ``torso_noise_m`` RMS
    [m] (seeded; the torso noise only where z is measured): the fieldbus drive on the lumped
    plant (the torque computed from y[k] acts over [k + n, k + n + 1); zero before)."""

    name = "delayed"

    def __init__(self, inner: Controller, delay_periods: int, force_noise_n: float = 0.0,
                 seed: int = 0, torso_noise_m: float = 0.0):
        super().__init__(inner.params, inner.period_s)
        self.inner, self.n, self.seed = inner, int(delay_periods), seed
        self.noise, self.torso_noise = float(force_noise_n), float(torso_noise_m)
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.inner.reset()
        self.queue = [0.0] * self.n
        self.rng = np.random.default_rng(self.seed)
        self.meas = np.zeros(7)

    def step(self, t: float, meas: np.ndarray, ref: np.ndarray) -> float:
        self.meas[:] = meas
        if self.noise > 0.0:
            self.meas[2] += self.noise * self.rng.standard_normal()
        if self.torso_noise > 0.0 and meas[4] != 0.0:
            self.meas[4] += self.torso_noise * self.rng.standard_normal()
        u = self.inner.step(t, self.meas, ref)
        if self.n:
            self.queue.append(u)
            u = self.queue.pop(0)
        self.out[:] = self.inner.out
        self.out[0] = u
        return u

    def estimate_view(self) -> np.ndarray:
        return self.inner.estimate_view()


def lumped_error(params: ParamSet, control_rate_hz: float, *, delay_periods: int = 1,
                 force_noise_n: float = 0.0, reference: str = "constant",
                 compensation: str = "partial", duration_s: float = DEFAULTS.run.duration_s,
                 window_start_s: float = 5.0, seed: int = 0,
                 torso_noise_m: float = 0.0) -> dict[str, Any]:
    """Returns the metrics of the cascade (gains of ``params.cascade``) on the lumped plant
    with a torque delay, force noise and torso-sensor noise: max and RMS |force error| [N]
    over window_start_s to duration_s, the peak torque [N m] (whole run and window)."""
    rate, n = _check_rate(control_rate_hz, delay_periods)
    ctl = DelayedController(CascadeController(params, 1.0 / rate), n, force_noise_n, seed,
                            torso_noise_m)
    run = simulate(
        RunSpec.of(params, Scenario(reference, compensation, duration_s, window_start_s), ctl,
                   control_rate_hz=rate),
        progress=False, keep_data=False,
    )
    m = run.metrics
    return {"stable": bool(m["stable"]), "ended": m["ended"],
            "max_force_error_N": m["max_force_error_N"],
            "rms_force_error_N": m["rms_force_error_N"],
            "max_abs_torque_Nm": m["max_abs_torque_Nm"],
            "max_abs_torque_window_Nm": m["max_abs_torque_window_Nm"]}


def _main(argv: list[str]) -> int:
    name = argv[0] if argv else "cascade_1khz"
    p = load_params(name)
    rate = p.design.control_rate_hz
    gains = {k: getattr(p.cascade, k) for k in GAIN_KEYS}
    print(f"{name}: {rate:g} Hz, gains {gains}")
    # Here, not at the top: it loads scipy, which importing this module does not.
    from analysis import loop_margins as lm

    lin = lm.LinearController(*cascade_linear(p, None, rate), 1.0 / rate)
    for m in lm.margins_over_rope(p, lin, rate, 1, lm.MarginTargets.of(p)):
        print("  margins", {k: round(v, 4) for k, v in m.as_dict().items()
                            if isinstance(v, float)})
    cases: list[tuple[str, float, dict[str, Any]]] = [
        ("1 kHz, 1 period", 1000.0, {}),
        ("1 kHz, 1 period, 1 N RMS noise", 1000.0, {"force_noise_n": 1.0}),
        ("1 kHz, 1 period, 1 N RMS force and 0.1 mm RMS torso noise", 1000.0,
         {"force_noise_n": 1.0, "torso_noise_m": 1e-4}),
        ("sigmoid, 1 kHz, 1 period", 1000.0, {"reference": "sigmoid"})]
    for label, f, kw in cases:
        print(f"  lumped {label}:", lumped_error(p, f, **kw))
    p500 = with_gains(p, design_cascade(p, control_rate_hz=500.0, delay_periods=1))
    print("  lumped 500 Hz, 1 period (designed for 500 Hz):", lumped_error(p500, 500.0))
    print("  the same with 1 N RMS force noise:", lumped_error(p500, 500.0, force_noise_n=1.0))
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
