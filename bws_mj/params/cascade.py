"""The sections of the cascade controller (beyond the paper): its gains (``[cascade]``) and
the loop-shaping choices its design starts from (``[cascade_design]``), and the device's
own resonance that its notch is placed at (computed from ``[device]``, never typed in).

The cascade is a PI force loop around a proportional motor-velocity loop, a notch at the
resonance on the feedback torque, and a feedforward of z' from a filtered difference of
the z samples (see :mod:`controllers.cascade` and ``analysis.cascade_design``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bws_mj.errors import ParameterError
from bws_mj.params.fields import NONNEGATIVE, _f, _validate
from bws_mj.params.paper import DeviceParams


@dataclass(frozen=True)
class CascadeGains:
    """Returns the gains of the cascade controller: u = N(z) K_v (w_ref - theta_a') + 2 r F_d,
    w_ref = K_p e_F + K_i int(e_F) dt + F_d' / k_F + z'_hat / (2 r).

    The defaults are ``analysis.cascade_design.design_cascade`` at 1 kHz with one period
    of delay for Table 1's device with the servo's torque bound (the shipped set
    cascade_1khz holds the same numbers; tests/test_cascade.py checks both).
    """

    velocity_gain_nms_per_rad: float = _f(
        0.02642143871763825, "N m s/rad",
        "beyond the paper: K_v of the motor-velocity loop, I_Z x its crossover "
        "(analysis.cascade_design)",
    )
    force_gain_rad_per_ns: float = _f(
        1.366159088133416, "rad/(s N)",
        "beyond the paper: K_p of the force loop, its crossover / k_F (k_F: force per motor "
        "angle with trolley 2 on the rope)",
    )
    force_integral_gain_rad_per_ns2: float = _f(
        56.149160084362485, "rad/(s^2 N)",
        "beyond the paper: K_i of the force loop, K_p x the PI zero [rad/s]", NONNEGATIVE,
    )
    notch_depth: float = _f(
        0.1, "-",
        "beyond the paper: damping ratio of the notch's zeros (0: infinitely deep); the notch "
        "sits at the device's resonance (cascade.device_resonance_rad_per_s)", NONNEGATIVE,
    )
    notch_width: float = _f(
        2.0, "-",
        "beyond the paper: damping ratio of the notch's poles (> notch_depth: a notch; equal: "
        "no notch)",
    )
    torso_filter_s: float = _f(
        0.006, "s",
        "beyond the paper: time constant of the first-order filter on the difference of the z "
        "samples that gives z'_hat for the feedforward (docs/guide/cascade.md)",
    )
    accel_filter_s: float = _f(
        0.02, "s",
        "beyond the paper: time constant of the second filter, on the difference of z'_hat, "
        "that gives z''_hat for the rotor's torque feedforward I_Z z''_hat / (2 r)",
    )
    torque_limit_nm: float = _f(
        3.8, "N m",
        "beyond the paper: torque bound of the cascade with conditional-integration "
        "anti-windup; 0: none", NONNEGATIVE,
    )

    def __post_init__(self) -> None:
        _validate(self, "cascade")
        if self.notch_width < self.notch_depth:
            raise ParameterError(
                f"cascade.notch_width ({self.notch_width:g}) must be >= cascade.notch_depth "
                f"({self.notch_depth:g}): a notch's poles are damped more than its zeros"
            )


@dataclass(frozen=True)
class CascadeDesignParams:
    """Returns the loop-shaping choices of ``analysis.cascade_design.design_cascade``.

    The velocity loop's crossover is the lower of what the loop's pure delay allows (the
    delay periods plus half a period of the hold) and a fraction of the device's resonance;
    the force loop's is a fraction of it, the PI zero by a
    fraction of that; the notch and the torso filter are copied into the gains.
    """

    velocity_phase_rad: float = _f(
        0.45, "rad",
        "assumed (design choice): the most phase the loop's pure delay (delay + T/2) may cost "
        "at the velocity crossover, w_v <= velocity_phase_rad / ((delay_periods + 0.5) T); "
        "checked by the margins over the rope 0.5-2x (tests/test_cascade.py)",
    )
    velocity_resonance_ratio: float = _f(
        0.235, "-",
        "assumed (design choice): the velocity crossover at most this fraction of the "
        "device's resonance, w_v <= ratio x w_res: a faster velocity loop loses its margins "
        "on the mode of a rope 2x as stiff (140 Hz), outside the notch, and at I_Z 0.8x",
    )
    force_crossover_ratio: float = _f(
        0.35, "-", "assumed (design choice): force-loop crossover / velocity crossover",
    )
    pi_zero_ratio: float = _f(
        0.8, "-", "assumed (design choice): PI zero / force-loop crossover",
    )
    notch_depth: float = _f(
        0.1, "-", "assumed (design choice): damping ratio of the notch's zeros", NONNEGATIVE,
    )
    notch_width: float = _f(
        2.0, "-", "assumed (design choice): damping ratio of the notch's poles (a wide "
        "notch: it must still cut the mode of a rope 0.5-2x as stiff, 70-140 Hz)",
    )
    torso_filter_s: float = _f(
        0.006, "s", "assumed (design choice): time constant of the filter on the difference of "
        "z; a longer one lags the torso's 2 Hz harmonic more, a shorter one passes more of the "
        "torso sensor's noise (docs/guide/cascade.md)",
    )
    accel_filter_s: float = _f(
        0.02, "s",
        "assumed (design choice): time constant of the filter on the difference of z'_hat "
        "(z''_hat for the torque feedforward); shorter ones let 0.1 mm RMS of torso-sensor "
        "noise through as torque noise (docs/guide/cascade.md)",
    )

    def __post_init__(self) -> None:
        _validate(self, "cascade_design")


def device_modes(dev: DeviceParams) -> np.ndarray:
    """Returns the continuous poles [1/s] of Eq. (1) with the torque held at zero, shape (4,):
    the eigenvalues of [[0, 1], [-M^-1 K, -M^-1 B]] for M, B, K of Eqs. (3)-(5)."""
    return np.linalg.eigvals(dev.state_space()[0])


def device_resonance_rad_per_s(dev: DeviceParams) -> float:
    """Returns the natural frequency |s| [rad/s] of the device's fastest mode (Table 1: the
    trolley-2 mode on the rope, 99.4 Hz, damping ratio 0.023): the notch's centre."""
    return float(np.max(np.abs(device_modes(dev))))


def force_per_motor_angle(dev: DeviceParams) -> float:
    """Returns k_F = 2 r k_s k_l / (k_s + 4 k_l) [N/rad]: the rope force per motor angle with
    trolley 2 in its quasi-static balance on the springs and the rope (37.6 N/rad, Table 1)."""
    ks, kl = dev.spring_stiffness_n_per_m, dev.rope_stiffness_n_per_m
    return 2.0 * dev.r_m_per_rad * ks * kl / (ks + 4.0 * kl)


def check_notch_below_nyquist(omega_rad_per_s: float, period_s: float) -> None:
    """Raises a ParameterError when the notch frequency is not below the Nyquist frequency."""
    if not omega_rad_per_s * period_s < math.pi:
        raise ParameterError(
            f"the device's resonance {omega_rad_per_s / (2 * math.pi):.1f} Hz is not below the "
            f"Nyquist frequency {0.5 / period_s:.1f} Hz of the control rate; the cascade's notch "
            "needs a control rate above twice the resonance"
        )
