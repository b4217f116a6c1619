"""The sections of the paper's model and controllers: the device of Table 1, both
controllers' gains, the adaptation and what the gains were designed for."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bws_mj.errors import ParameterError
from bws_mj.params.fields import NONNEGATIVE, _f, _validate


@dataclass(frozen=True)
class DeviceParams:
    """Returns the lumped device parameters of Table 1 (Eq. (1))."""

    rotor_inertia_kgm2: float = _f(
        1.8e-4, "kg m^2", "Table 1, I_Z: reduced inertia of the active part (rotor, screw, trolley 1)"
    )
    trolley2_mass_kg: float = _f(
        10.5, "kg", "Table 1 (printed m_Z; it is m_w of Eq. (1), see docs/paper_notes.md)"
    )
    motor_damping_nms: float = _f(5e-4, "N m s/rad", "Table 1, b_Z")
    spring_damping_ns_per_m: float = _f(300.0, "N s/m", "Table 1, b_s (both dampers together)")
    spring_stiffness_n_per_m: float = _f(96800.0, "N/m", "Table 1, k_s (both springs together)")
    rope_stiffness_n_per_m: float = _f(1.0e6, "N/m", "Table 1, k_l")
    screw_pitch_m: float = _f(0.005, "m", "Table 1, h; Section 2")

    def __post_init__(self) -> None:
        _validate(self, "device")

    @property
    def r_m_per_rad(self) -> float:
        """Returns the screw lead per radian r = h / (2 pi) [m/rad]."""
        return self.screw_pitch_m / (2.0 * math.pi)

    def a_vector(self) -> np.ndarray:
        """Returns the true parameter vector a of Eq. (33), shape (8,)."""
        k_l = self.rope_stiffness_n_per_m
        return np.array(
            [
                self.rotor_inertia_kgm2,
                self.trolley2_mass_kg / k_l,
                self.motor_damping_nms,
                self.spring_damping_ns_per_m,
                self.spring_damping_ns_per_m / k_l,
                self.spring_stiffness_n_per_m,
                self.spring_stiffness_n_per_m / k_l,
                self.trolley2_mass_kg,
            ]
        )

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Returns M, B, K (2x2) and xi (2,) of Eqs. (3)-(5), (8): the one source of the
        device's equations (the lumped plant, the controllers' models, the cascade's modes)."""
        r = self.r_m_per_rad
        bs, ks = self.spring_damping_ns_per_m, self.spring_stiffness_n_per_m
        kl = self.rope_stiffness_n_per_m
        M = np.diag([self.rotor_inertia_kgm2, self.trolley2_mass_kg])
        B = np.array([[self.motor_damping_nms + bs * r * r, -bs * r], [-bs * r, bs]])
        K = np.array([[ks * r * r, -ks * r], [-ks * r, ks + 4.0 * kl]])
        xi = np.array([0.0, -2.0 * kl])
        return M, B, K, xi

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Returns (A, B_u, B_z) of x' = A x + B_u M_Z + B_z z_p of Eq. (1) for x = [phi, x_w,
        phi', x_w'], shapes (4,4), (4,), (4,)."""
        M, B, K, xi = self.matrices()
        Minv = np.linalg.inv(M)
        A = np.zeros((4, 4))
        A[0:2, 2:4] = np.eye(2)
        A[2:4, 0:2] = -Minv @ K
        A[2:4, 2:4] = -Minv @ B
        Bu = np.zeros(4)
        Bu[2:4] = Minv @ np.array([1.0, 0.0])
        Bz = np.zeros(4)
        Bz[2:4] = -Minv @ xi
        return A, Bu, Bz

    def passive_frequency_hz(self) -> float:
        """Returns sqrt((k_s + 4 k_l) / m_w) / (2 pi) [Hz], the trolley-2 mode with phi held."""
        k = self.spring_stiffness_n_per_m + 4.0 * self.rope_stiffness_n_per_m
        return math.sqrt(k / self.trolley2_mass_kg) / (2.0 * math.pi)


@dataclass(frozen=True)
class ControllerGains:
    """Returns the gains of both controllers (Table 1, Eqs. (A1)-(A10))."""

    lambda_a: float = _f(1.0, "1/s", "Table 1, Lambda_a")
    lambda_p: float = _f(1.0, "1/s", "Table 1, Lambda_p")
    k_da: float = _f(3.6, "N m s/rad", "Table 1, K_Da")
    k_dp: float = _f(2.1, "s (printed 1/s; row 2 of Eq. (26) is in N)", "Table 1, K_Dp")
    lambda_i_per_s2: float = _f(
        0.0, "1/s^2",
        "beyond the paper: force-error integral gain of the force-integral controller (issue 7)",
        NONNEGATIVE,
    )
    torque_limit_nm: float = _f(
        0.0, "N m",
        "beyond the paper: torque bound of the force-integral controller with anti-windup; 0: none",
        NONNEGATIVE,
    )

    def __post_init__(self) -> None:
        _validate(self, "gains")


#: The adaptation laws (:attr:`AdaptationGains.law`); the kernel's codes are their indices.
ADAPTATION_LAWS = ("paper", "projection", "sigma", "e-mod", "dead-zone")


@dataclass(frozen=True)
class AdaptationGains:
    """Returns the adaptation gains gamma_1..gamma_8 of Table 1 (Eq. (A11))."""

    gamma_1: float = _f(2.1e-15, "-", "Table 1")
    gamma_2: float = _f(1.8e-18, "-", "Table 1")
    gamma_3: float = _f(2.8e-14, "-", "Table 1")
    gamma_4: float = _f(7.8, "-", "Table 1")
    gamma_5: float = _f(7.8e-15, "-", "Table 1")
    gamma_6: float = _f(1.5e7, "-", "Table 1")
    gamma_7: float = _f(1.5e-8, "-", "Table 1")
    gamma_8: float = _f(0.0018, "-", "Table 1")
    initial_estimate_ratio: float = _f(
        0.5,
        "-",
        "assumed: the paper starts from values that 'deviate significantly' (Section 7); "
        "a_hat(0) = ratio * a",
    )
    projection: bool = field(
        default=False,
        metadata={"unit": "-", "source": "beyond the paper: keep a_hat_4 >= a4_min (issue 7)"},
    )
    a4_min_ns_per_m: float = _f(
        1.0, "N s/m", "assumed floor of a_hat_4 when projection is on (A9 divides by it)"
    )
    law: str = field(
        default="paper",
        metadata={
            "unit": "-",
            "choices": ADAPTATION_LAWS,
            "source": "paper: (A11) exactly; projection, sigma, e-mod, dead-zone: robust "
            "modifications beyond the paper (docs/robust_adaptation.md)",
        },
    )
    box_low_ratio: tuple[float, ...] = field(
        default=(0.25,) * 8,
        metadata={"unit": "-", "per_parameter": True,
                  "source": "projection: a_hat_i >= box_low_ratio_i * a_i (one number, or 8: "
                  "a1..a8); the box must hold a_hat(0)"},
    )
    box_high_ratio: tuple[float, ...] = field(
        default=(4.0,) * 8,
        metadata={"unit": "-", "per_parameter": True,
                  "source": "projection: a_hat_i <= box_high_ratio_i * a_i (one number, or 8)"},
    )
    sigma_per_s: float = _f(
        0.0, "1/s", "sigma: leakage rate of a_hat towards a_hat(0); > 0 with law = sigma",
        NONNEGATIVE,
    )
    e_mod_s_per_n: float = _f(
        0.0, "s/N", "e-mod: leakage rate nu |s_p| towards a_hat(0); > 0 with law = e-mod",
        NONNEGATIVE,
    )
    dead_zone_n: float = _f(
        0.0, "N", "dead-zone: no adaptation while |e_p| < dead_zone_n (size it from the "
        "sensor noise); > 0 with law = dead-zone", NONNEGATIVE,
    )

    def __post_init__(self) -> None:
        _validate(self, "adaptation")
        r = self.initial_estimate_ratio
        for i, (lo, hi) in enumerate(zip(self.box_low_ratio, self.box_high_ratio), start=1):
            if not lo <= r <= hi:
                raise ParameterError(
                    f"adaptation.box_low_ratio .. box_high_ratio of a{i} = {lo:g} .. {hi:g} must "
                    f"hold initial_estimate_ratio = {r:g} (the projection box must contain the "
                    "initial estimates)"
                )
        needs = {"sigma": ("sigma_per_s", "1/s"), "e-mod": ("e_mod_s_per_n", "s/N"),
                 "dead-zone": ("dead_zone_n", "N")}
        if self.law in needs:
            key, unit = needs[self.law]
            if getattr(self, key) <= 0.0:
                raise ParameterError(
                    f"adaptation.{key} must be > 0 [{unit}] with adaptation.law = {self.law!r}, "
                    f"got {getattr(self, key)!r}"
                )

    def box(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Returns the projection box (low, high), shape (8,) each, around the nominal a."""
        lo, hi = np.array(self.box_low_ratio) * a, np.array(self.box_high_ratio) * a
        return np.minimum(lo, hi), np.maximum(lo, hi)

    def gamma(self) -> np.ndarray:
        """Returns diag(Gamma) of Eq. (98), shape (8,)."""
        return np.array([getattr(self, f"gamma_{i}") for i in range(1, 9)])


@dataclass(frozen=True)
class DesignParams:
    """Returns what the gains were designed for: the controllers and the control rate.

    The defaults are the design of Table 1. A shipped gain set states its own ``[design]``
    table; a parameter file that overrides any of DESIGN_DEPENDS_ON without one gets
    :meth:`not_stated` (see :func:`load_params`). ``control_rate_hz`` is the default rate of
    every run of these gains; 0 means not stated, and the rate is then computed from the
    gains (``bws_mj.stability.default_control_rate_hz``). No controllers: not stated (any).
    The names are checked against the controller registry by the commands (this module
    sits below the controllers and does not import them).
    """

    controllers: tuple[str, ...] = field(
        default=("model-based", "adaptive"),
        metadata={
            "unit": "-",
            "source": "Table 1: the gains of both of the paper's controllers (Section 7); "
            "TOML key controller = [...] or controllers = [...]; empty: not stated (any controller)",
        },
    )
    control_rate_hz: float = _f(
        500000.0,
        "Hz",
        "bws stability: sampled loop stable above 218.8 kHz (model-based) / 235.5 kHz "
        "(adaptive at a_hat(0)); round rate >= 2x; 0: not stated (computed from the gains)",
        NONNEGATIVE,
    )
    robust_to_delay: bool = field(
        default=False,
        metadata={
            "unit": "-",
            "source": "design procedure (analysis/gain_design.py, search(robust_to_delay=True)): "
            "the radius target also holds with a one-period measurement delay; Table 1: not "
            "designed for it",
        },
    )

    delay_periods: float = _f(
        0.0, "periods",
        "bws design: control periods between the measurement and the torque it produces that "
        "the gains were designed for (a fieldbus drive: 1); a whole number >= 0",
        NONNEGATIVE,
    )
    min_gain_margin_db: float = _f(
        6.0, "dB", "acceptance of bws design: gain margin up and down, the loop broken at the "
        "torque input, over the rope range (classical robust-design rule)", NONNEGATIVE,
    )
    min_phase_margin_deg: float = _f(
        30.0, "deg", "acceptance of bws design: phase margin over the rope range", NONNEGATIVE,
    )
    min_delay_margin_periods: float = _f(
        1.0, "periods", "acceptance of bws design: extra pure delay the loop tolerates over the "
        "rope range (one more fieldbus cycle)", NONNEGATIVE,
    )
    min_modulus_margin: float = _f(
        0.4, "-", "acceptance of bws design: min |1 + L| (peak |S| <= 2.5) over the rope range",
        NONNEGATIVE,
    )
    rope_scale_low: float = _f(
        0.5, "-", "acceptance of bws design: the stiffest-to-softest rope range checked, "
        "lower end (rope stiffness / the controller's k_l)",
    )
    rope_scale_high: float = _f(
        2.0, "-", "acceptance of bws design: the rope range checked, upper end",
    )
    error_goal_n: float = _f(
        1.0, "N", "bws design: among the candidates that meet the margins, the most robust one "
        "whose predicted max force error is within this is taken (none within: the smallest "
        "error); a quarter of the issue's 1 kHz lumped target of 3 N, rounded",
    )
    margins_met: bool = field(
        default=False,
        metadata={"unit": "-", "source": "bws design: every margin above met at every rope "
                  "scale checked (false: not designed by margins, or not met)"},
    )
    gain_margin_db: float = _f(
        0.0, "dB", "bws design: least gain margin (up or down) reached over the rope range; "
        "0: not stated; 1000: no crossing", NONNEGATIVE,
    )
    phase_margin_deg: float = _f(
        0.0, "deg", "bws design: least phase margin reached over the rope range; 0: not stated",
        NONNEGATIVE,
    )
    delay_margin_periods: float = _f(
        0.0, "periods", "bws design: least delay margin reached over the rope range; 0: not "
        "stated", NONNEGATIVE,
    )
    modulus_margin: float = _f(
        0.0, "-", "bws design: least min |1 + L| reached over the rope range; 0: not stated",
        NONNEGATIVE,
    )
    radius: float = _f(
        0.0, "-", "bws design: largest closed-loop spectral radius over the rope range; 0: not "
        "stated", NONNEGATIVE,
    )

    def __post_init__(self) -> None:
        _validate(self, "design")
        n = self.delay_periods
        if n != int(n) or n > 100:
            raise ParameterError(
                f"design.delay_periods must be a whole number of control periods 0..100, got {n!r}"
            )
        if self.rope_scale_low > self.rope_scale_high:
            raise ParameterError(
                f"design.rope_scale_low ({self.rope_scale_low:g}) must be <= "
                f"design.rope_scale_high ({self.rope_scale_high:g})"
            )

    @classmethod
    def not_stated(cls) -> DesignParams:
        """Returns the design of gains that state none: any controller, computed rate."""
        return cls(controllers=(), control_rate_hz=0.0)

    def allows(self, controller: str) -> bool:
        """Returns whether the gains were designed for ``controller`` (True when not stated)."""
        return not self.controllers or controller in self.controllers



@dataclass(frozen=True)
class LqgParams:
    """Returns the design weights of the ``lqg`` controller (beyond the paper).

    The controller recomputes its gains from these weights, the device and its control
    period when it is built (``controllers/lqg.py``): deterministic, and right for the
    rate a run uses. ``bws design --controller lqg`` chooses them and checks the margins.
    """

    delay_periods: float = _f(
        1.0, "periods", "the drive: control periods between a measurement and the torque it "
        "produces, held as states of the design model (a fieldbus drive: 1); whole, 0..8",
        NONNEGATIVE,
    )
    q_force_per_n2: float = _f(1.0, "1/N^2", "LQR weight of the force error (the reference)")
    q_integral_per_n2s2: float = _f(
        1.0e4, "1/(N s)^2", "LQR weight of the force-error integral (bws design)", NONNEGATIVE,
    )
    q_velocity_s2_per_rad2: float = _f(
        0.0, "s^2/rad^2", "LQR weight of the motor velocity (damping of the motor)", NONNEGATIVE,
    )
    r_torque_per_nm2: float = _f(
        1.0e3, "1/(N m)^2", "LQR weight of the torque: larger, a slower and more robust loop "
        "(bws design)",
    )
    torque_noise_nm: float = _f(
        0.05, "N m", "Kalman filter: torque disturbance std (friction, ripple) per period",
    )
    trolley_force_noise_n: float = _f(
        20.0, "N", "Kalman filter: force disturbance std on trolley 2 per period (the torso "
        "not measured, model error)",
    )
    angle_noise_rad: float = _f(
        1.0e-4, "rad", "Kalman filter: motor-angle sensor noise std (encoder resolution)",
    )
    velocity_noise_rad_per_s: float = _f(
        0.05, "rad/s", "Kalman filter: motor-velocity noise std (differenced encoder)",
    )
    force_noise_n: float = _f(
        0.5, "N", "Kalman filter: force-sensor noise std (bws design --force-noise; a floor "
        "keeps the filter well posed without noise)",
    )
    torso_jerk_psd_m2_per_s5: float = _f(
        10.0, "m^2/s^5", "torso filter: white-jerk spectral density of the 3-state model "
        "z''' = w (bws design)",
    )
    torso_noise_m: float = _f(
        1.0e-5, "m", "torso filter: z-sensor noise std (bws design --torso-noise; a floor of "
        "10 um keeps the filter's bandwidth finite)",
    )
    torso_feedforward: bool = field(
        default=True,
        metadata={"unit": "-", "source": "feed the torso z, z', z'' estimated from the z "
                  "samples forward (regulator equations on the delayed plant)"},
    )
    torque_limit_nm: float = _f(
        0.0, "N m", "torque bound with anti-windup (clipped torque into the observer, "
        "conditional integration); 0: none", NONNEGATIVE,
    )

    def __post_init__(self) -> None:
        _validate(self, "lqg")
        n = self.delay_periods
        if n != int(n) or n > 8:
            raise ParameterError(
                f"lqg.delay_periods must be a whole number of control periods 0..8, got {n!r}"
            )
