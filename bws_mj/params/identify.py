"""The section of ``bws identify``: the identification model's terms beyond the paper's lumped
plant (friction, rope damping), the residual's weights and what counts as identified."""

from __future__ import annotations

from dataclasses import dataclass

from bws_mj.errors import ParameterError
from bws_mj.params.fields import NONNEGATIVE, _f, _validate


@dataclass(frozen=True)
class IdentifyParams:
    """Returns the settings of ``bws identify`` and the terms its model adds to Eq. (1)."""

    motor_coulomb_nm: float = _f(
        0.0, "N m",
        "identification model: Coulomb friction torque on the rotor, tau_c tanh(phi' / "
        "friction_speed_rad_per_s); 0: the paper's lumped model has none (the MuJoCo plant's "
        "is multibody.screw_friction_nm); --fit tau_c",
        NONNEGATIVE,
    )
    trolley_coulomb_n: float = _f(
        0.0, "N",
        "identification model: Coulomb friction on trolley 2, F_c tanh(x_w' / "
        "friction_speed_m_per_s); 0: none in the lumped model (multibody.rail_friction_n in the "
        "MuJoCo plant); --fit F_c",
        NONNEGATIVE,
    )
    trolley_viscous_ns_per_m: float = _f(
        0.0, "N s/m",
        "identification model: viscous friction on trolley 2 (guide seals, grease); 0: none in "
        "the lumped model; --fit b_w",
        NONNEGATIVE,
    )
    rope_damping_ns_per_m: float = _f(
        0.0, "N s/m",
        "identification model: the rope's damping b_l, F_l = k_l (2 x_w - z) + b_l (2 x_w' - z'); "
        "0: the lumped model's rope is a spring (multibody.rope_damping_ns_per_m in the MuJoCo "
        "plant); --fit b_l",
        NONNEGATIVE,
    )
    measurement_delay_s: float = _f(
        0.0, "s",
        "identification model: every logged measurement (force, motor angle and speed) is the "
        "model's of this long before (linear between rows); 0: none (the MuJoCo plant's "
        "--measurement-delay is one control period); --fit delay",
        NONNEGATIVE,
    )
    friction_speed_rad_per_s: float = _f(
        0.01, "rad/s",
        "numerical choice: the rotor speed over which the Coulomb torque's tanh rises to 76 %: "
        "smooth enough for finite-difference Jacobians, 0.1 % of the chirp's rotor speeds",
    )
    friction_speed_m_per_s: float = _f(
        1.0e-5, "m/s", "numerical choice: the same for trolley 2 (0.1 % of its chirp speeds)",
    )
    force_sigma_n: float = _f(
        0.5, "N",
        "the least standard deviation the residual's force channel is weighted by (the "
        "load cell's noise, multibody.force_noise_std_n); each channel's weight is 1 / max(its "
        "residual's RMS after a first fit, this floor)",
    )
    angle_sigma_rad: float = _f(
        1.0e-4, "rad",
        "the same floor for the motor angle: about one count of a 16-bit encoder (2 pi / 65536)",
    )
    speed_sigma_rad_per_s: float = _f(
        0.05, "rad/s",
        "the same floor for the motor speed: one encoder count per 2 ms differentiation window",
    )
    bound_ratio: float = _f(
        10.0, "-",
        "default box of a fitted parameter with a start value p0 > 0: [p0 / ratio, p0 ratio]; "
        "friction and damping terms (start 0 allowed): [0, ratio x their typical size]",
    )
    max_relative_interval: float = _f(
        0.2, "-",
        "a fitted parameter whose 95 % half-interval is over this share of its value (or that "
        "correlates with another by over max_correlation) is named as not excited enough by "
        "the log to identify it",
    )
    max_correlation: float = _f(
        0.995, "-", "see max_relative_interval: |correlation| above it names both parameters",
    )
    max_evaluations: float = _f(
        200.0, "-",
        "the fit's budget of model evaluations per parameter (scipy least_squares max_nfev = "
        "this x (n + 1), n the parameters and the initial state's offsets fitted); a fit that "
        "spends it is not converged (exit 3)",
    )

    def __post_init__(self) -> None:
        _validate(self, "identify")
        if self.bound_ratio <= 1.0:
            raise ParameterError(f"identify.bound_ratio must be > 1, got {self.bound_ratio!r}")
        if not 0.0 < self.max_correlation < 1.0:
            raise ParameterError(
                f"identify.max_correlation must be in (0, 1), got {self.max_correlation!r}"
            )
        if self.max_evaluations != int(self.max_evaluations):
            raise ParameterError(
                "identify.max_evaluations must be a whole number >= 1, got "
                f"{self.max_evaluations!r}"
            )
