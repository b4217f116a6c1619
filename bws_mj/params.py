"""Returns the one validated source of every number the models and controllers use.

Each field carries its SI unit and its source: a table or equation of Gembalczyk et al.
(Sensors 2021), or "assumed" with the reason. Users override any field from a TOML file
(``--params FILE``) whose tables are the section names below::

    [device]
    spring_stiffness_n_per_m = 90000.0

    [gains]
    k_da = 0.05

The parameter objects are frozen dataclasses; :func:`load_params` and
:meth:`ParamSet.replace` validate every value and raise :class:`ParameterError` with the
field name and what is valid.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from bws_mj.errors import ParameterError

POSITIVE = "positive"
NONNEGATIVE = "nonnegative"
FINITE = "finite"


def _f(default: float, unit: str, source: str, check: str = POSITIVE) -> Any:
    return field(default=default, metadata={"unit": unit, "source": source, "check": check})


def _names(name: str, value: Any) -> tuple[str, ...]:
    """Returns ``value`` (one name, or a list or tuple of names) as a tuple of distinct names."""
    if isinstance(value, str):
        value = (value,)
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v for v in value):
        raise ParameterError(f"{name} must be a list of names (strings), got {value!r}")
    if len(set(value)) != len(value):
        raise ParameterError(f"{name} names one entry twice: {list(value)!r}")
    return tuple(value)


def _per_parameter(name: str, value: Any, unit: str) -> tuple[float, ...]:
    """Returns ``value`` (one number, or a list of 8: a1..a8 of Eq. (33)) as 8 floats > 0."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * 8
    if not (isinstance(value, (list, tuple)) and len(value) == 8 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise ParameterError(
            f"{name} must be a number or a list of 8 numbers (a1..a8) [{unit}], got {value!r}"
        )
    out = tuple(float(v) for v in value)
    if not all(math.isfinite(v) and v > 0.0 for v in out):
        raise ParameterError(f"{name} must be finite numbers > 0 [{unit}], got {list(value)!r}")
    return out


def _validate(obj: Any, section: str) -> None:
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        name = f"{section}.{f.name}"
        kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        if kind == "bool":
            if not isinstance(value, bool):
                raise ParameterError(f"{name} must be true or false, got {value!r}")
            continue
        if f.metadata.get("per_parameter"):  # one number > 0 for each of a1..a8 (or one for all)
            object.__setattr__(obj, f.name, _per_parameter(name, value, f.metadata.get("unit", "")))
            continue
        if kind == "str":  # one of a fixed set of names
            choices = f.metadata.get("choices", ())
            if not isinstance(value, str) or (choices and value not in choices):
                raise ParameterError(
                    f"{name} must be one of {', '.join(choices)}, got {value!r}"
                )
            continue
        if kind.startswith("tuple"):  # a tuple of names; TOML and JSON give lists
            object.__setattr__(obj, f.name, _names(name, value))
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(
                f"{name} must be a number ({f.metadata.get('unit', '')}), "
                f"got {type(value).__name__} {value!r}"
            )
        value = float(value)
        object.__setattr__(obj, f.name, value)
        if not math.isfinite(value):
            raise ParameterError(f"{name} must be a finite number, got {value!r}")
        check = f.metadata.get("check", POSITIVE)
        unit = f.metadata.get("unit", "")
        if check == POSITIVE and value <= 0.0:
            raise ParameterError(f"{name} must be > 0 [{unit}], got {value!r}")
        if check == NONNEGATIVE and value < 0.0:
            raise ParameterError(f"{name} must be >= 0 [{unit}], got {value!r}")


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

    def __post_init__(self) -> None:
        _validate(self, "design")

    @classmethod
    def not_stated(cls) -> DesignParams:
        """Returns the design of gains that state none: any controller, computed rate."""
        return cls(controllers=(), control_rate_hz=0.0)

    def allows(self, controller: str) -> bool:
        """Returns whether the gains were designed for ``controller`` (True when not stated)."""
        return not self.controllers or controller in self.controllers


@dataclass(frozen=True)
class ReferenceParams:
    """Returns the constants of the force references (100) and (102)."""

    constant_force_n: float = _f(300.0, "N", "Eq. (100)")
    sigmoid_f0_n: float = _f(
        20.0, "N", "assumed: Eq. (102) F0, a small pretension that keeps the rope taut"
    )
    sigmoid_fd_n: float = _f(280.0, "N", "assumed: Eq. (102) Fd, so that F0 + Fd = 300 N")
    sigmoid_c_per_s: float = _f(
        2.0, "1/s", "assumed: Eq. (102) c; 10-90 % rise in 2.2 s, gentle for the patient"
    )
    sigmoid_t1_s: float = _f(4.0, "s", "assumed: Eq. (102) t1, tightening centre")
    sigmoid_t2_s: float = _f(
        16.0, "s", "assumed: Eq. (102) t2, release centre (for a 20 s run)"
    )
    constant_window_start_s: float = _f(
        5.0, "s",
        "assumed: force errors of the constant reference (100) are scored from this time on, "
        "after the start from a slack rope (0 N against 300 N) has settled; the paper's Figs. 6-8 "
        "show it settled within a few seconds",
        NONNEGATIVE,
    )

    def __post_init__(self) -> None:
        _validate(self, "reference")
        if self.sigmoid_t2_s <= self.sigmoid_t1_s:
            raise ParameterError(
                f"reference.sigmoid_t2_s ({self.sigmoid_t2_s}) must be later than "
                f"reference.sigmoid_t1_s ({self.sigmoid_t1_s})"
            )


@dataclass(frozen=True)
class TorsoParams:
    """Returns the torso motion z_p = A (sin(2 pi f t) - sin(4 pi f t)) of Eq. (101)."""

    amplitude_m: float = _f(0.008, "m", "Eq. (101): 0.008 m", NONNEGATIVE)
    stride_frequency_hz: float = _f(1.0, "Hz", "Eq. (101): 2 pi t, one stride per second")
    max_amplitude_m: float = _f(
        0.05, "m",
        "assumed: the largest amplitude accepted, 17.6 cm peak to peak: 3x the vertical trunk "
        "excursion of fast walking (5.5 cm at 1.2 m/s, docs/paper_notes.md); beyond it the "
        "device, not the controller, is the question",
    )

    def __post_init__(self) -> None:
        _validate(self, "torso")
        if self.amplitude_m > self.max_amplitude_m:
            raise ParameterError(
                f"torso.amplitude_m = {self.amplitude_m:g} m is over torso.max_amplitude_m = "
                f"{self.max_amplitude_m:g} m (a walking trunk moves 2-6 cm peak to peak; (101) "
                f"peaks at 3.5 x the amplitude); valid: 0 <= amplitude_m <= {self.max_amplitude_m:g}"
            )

    def peak_to_peak_m(self) -> float:
        """Returns the peak-to-peak excursion of (101) [m] (2.8 cm for the paper's values)."""
        t = np.linspace(0.0, 1.0, 20001)
        z = np.sin(2 * np.pi * t) - np.sin(4 * np.pi * t)
        return float(self.amplitude_m * (z.max() - z.min()))


@dataclass(frozen=True)
class SafetyParams:
    """Returns the settings of the fall-arrest supervisor (beyond the paper, Section 9)."""

    fall_threshold_m: float = _f(
        0.07, "m",
        "Andago's default downward travel before the rope locks (docs/paper_notes.md, fall "
        "limits): here the largest drop below the gait path a fall may reach, the budget the "
        "detector and the lock are designed against (controllers/fall_arrest.py)",
    )
    arm_time_s: float = _f(
        0.1, "s",
        "the detector starts this long after the run: the set force is taken up from 0 N within "
        "0.05 s at t = 0 (measured on the fall study: 304-339 N over 10-50 ms, then within 4 N)",
    )
    speed_window_s: float = _f(
        0.005, "s",
        "numerical choice: the harness speed is the z_est difference over this window (10 periods "
        "at 2 kHz; its 2.5 ms lag is small against the 0.35 s patient-on-rope period)",
    )
    trip_persistence_s: float = _f(
        0.003, "s",
        "assumed: the speed criterion must hold this long (rejects a single noisy sample; at the "
        "5.8 m/s^2 of a fall with no leg force it adds under 0.03 mm of drop)",
    )
    gait_window_s: float = _f(
        1.5, "s",
        "the gait's largest downward speed and lowest harness height are learnt over this window: "
        "longer than one stride of the slowest gait of studies/fall_arrest.toml (1/0.7 Hz = 1.43 s)",
    )
    learn_delay_s: float = _f(
        0.25, "s",
        "the learnt window ends this long before now, so a fall is not learnt as gait before it "
        "trips: longer than the legs take to give way (multibody.fall_duration_s = 0.2 s)",
    )
    prior_downward_speed_m_per_s: float = _f(
        0.32, "m/s",
        "the gait's largest downward speed until a window is learnt: 3 a w of (101) for the fastest "
        "gait of the fall study (1.2 m/s: a = 15.5 mm; 1.1 Hz stride)",
    )
    speed_margin: float = _f(
        0.25, "-",
        "assumed: relative margin on the learnt downward speed for stride-to-stride variation "
        "(about 3 standard deviations of an assumed 8 % variation of the trunk's peak speed)",
        NONNEGATIVE,
    )
    speed_noise_m_per_s: float = _f(
        0.05, "m/s",
        "assumed: absolute margin on the speed: 8 standard deviations of the speed estimate with "
        "the force-noise effect (0.5 N x 4.2e-5 m/N x sqrt 2 / 5 ms = 6 mm/s)",
        NONNEGATIVE,
    )
    sink_margin_m: float = _f(
        0.01, "m",
        "assumed: a sink trips once z_est is this far below the lowest harness height of the "
        "learnt window (the gait's trough, which repeats every stride); 500x the z_est noise",
    )
    sink_rate_m_per_s: float = _f(
        0.005, "m/s",
        "assumed: the learnt trough may follow a sink no faster than this (walking on the level "
        "keeps it still); a 7 cm sink slower than this takes over 14 s",
        NONNEGATIVE,
    )
    patient_mass_kg: float = _f(
        75.0, "kg",
        "the patient's body mass as entered at the device (the compliant patient's "
        "multibody.torso_mass_kg): the lock reels in the stretch (m g - F) (4/k_s + 1/k_l) its "
        "weight will add",
    )
    lock_kp_nm_per_rad: float = _f(
        50.0, "N m/rad", "assumed: stiffness of the motor hold once locked (>> k_s r^2 = 0.061 N m/rad)"
    )
    lock_kd_nms_per_rad: float = _f(0.05, "N m s/rad", "assumed: damping of the motor hold (~0.26 of critical)")
    slack_force_n: float = _f(
        1.0, "N",
        "assumed: a rope force at or below this counts as slack (flagged in renders and the fall "
        "study); 0.3 % of the 300 N set force, above the force-sensor noise of multibody",
    )

    def __post_init__(self) -> None:
        _validate(self, "safety")


@dataclass(frozen=True)
class LimitParams:
    """Returns the limits a run is checked against before it starts."""

    max_log_bytes: float = _f(
        2.0e9, "B",
        "assumed: the most of a run's time series held in memory, by a library call or study "
        "that keeps its rows (bws simulate streams them to disk and holds none); 2 GB is a "
        "quarter of an 8 GB laptop's memory (at 27 columns and the default 1 kHz log: 2.6 h "
        "simulated)",
    )
    max_output_bytes: float = _f(
        50.0e9, "B",
        "assumed: the most a run may write into --out (timeseries.csv + run.mcap, estimated "
        "before it starts; the free disk of --out bounds it too); 50 GB is about 26 h "
        "simulated at the default 1 kHz log with the MCAP",
    )
    max_wall_s: float = _f(
        7 * 86400.0, "s",
        "assumed: the longest wall time a run may be estimated to take before it starts (a "
        "week: a --duration typo such as 1e9 s is refused, not run for years)",
    )

    def __post_init__(self) -> None:
        _validate(self, "limits")


@dataclass(frozen=True)
class ValidationParams:
    """Returns the settings of ``bws validate`` (the lumped model against the multibody one)."""

    motor_hold_kp_nm_per_rad: float = _f(
        50.0, "N m/rad",
        "assumed: stiffness of the motor hold of the torso-motion test, stiff against the "
        "springs (k_s r^2 = 0.061 N m/rad)",
    )
    motor_hold_kd_nms_per_rad: float = _f(
        0.05, "N m s/rad", "assumed: damping of the motor hold of the torso-motion test"
    )
    force_rms_fraction: float = _f(
        0.01, "-",
        "bws validate's agreement criterion (README): RMS rope-force difference <= 1 % of the "
        "set force (of the static force for the torque step) where the lumped assumptions hold",
    )
    angle_rms_fraction: float = _f(
        0.01, "-",
        "bws validate's agreement criterion (README): RMS motor-angle difference <= 1 % of the "
        "motor angle's range where the lumped assumptions hold",
    )
    frf_magnitude_tolerance_db: float = _f(
        0.5, "dB",
        "assumed: largest magnitude difference of the sine-dwell frequency response from the "
        "lumped H(jw) that counts as agreement (0.5 dB = 6 %)",
    )
    frf_phase_tolerance_deg: float = _f(
        5.0, "deg",
        "assumed: largest phase difference of the sine-dwell frequency response from the lumped "
        "H(jw) that counts as agreement",
    )
    envelope_fraction: float = _f(
        0.05, "-",
        "assumed: the lumped model is valid where its maximum force error is within 5 % of the "
        "MuJoCo plant's (validity envelope)",
    )
    torque_step_nm: float = _f(
        0.3, "N m", "assumed: open-loop torque step (static rope force M / (2 r) = 188.5 N)"
    )
    dwell_pretension_nm: float = _f(
        0.4, "N m",
        "assumed: mean torque of the sine dwell (251 N mean rope force keeps the tension-only "
        "MuJoCo rope taut)",
    )
    dwell_amplitude_nm: float = _f(
        0.05, "N m",
        "assumed: torque amplitude of the sine dwell (1/8 of the pretension: the rope stays taut)",
    )

    def __post_init__(self) -> None:
        _validate(self, "validation")


@dataclass(frozen=True)
class MultibodyParams:
    """Returns the parameters only the MuJoCo model has (each assumed, with its reason)."""

    trolley1_mass_kg: float = _f(
        2.0,
        "kg",
        "assumed: a ball-screw nut carriage; J_rotor = I_Z - m_1 r^2 keeps the reduced inertia I_Z",
    )
    timestep_s: float = _f(
        0.0,
        "s",
        "physics step of the MuJoCo plant, a whole fraction of the control period; 0 means "
        "automatic: the fewest whole substeps per period with a step <= max_timestep_s "
        "(one step per period at the Table 1 rate of 500 kHz)",
        NONNEGATIVE,
    )
    max_timestep_s: float = _f(
        5.0e-5,
        "s",
        "numerical choice (issue 3): MuJoCo's semi-implicit Euler matches the exact lumped ZOH "
        "within 0.12 N RMS of rope force for the 1, 2 and 5 kHz gain sets at h <= 50 us; at "
        "h = 100 us the 1 kHz set diverges from it (rope goes slack), at 250-500 us the 2 kHz set",
    )
    screw_friction_nm: float = _f(
        0.02,
        "N m",
        "assumed: drag torque of a preloaded ball screw of this size (catalogue order 0.01-0.05 N m); "
        "Coulomb friction on the rotor, only with the friction effect",
        NONNEGATIVE,
    )
    rail_friction_n: float = _f(
        2.0,
        "N",
        "assumed: Coulomb friction of a linear-guide carriage (mu ~ 0.005 plus seal drag), per "
        "trolley, only with the friction effect",
        NONNEGATIVE,
    )
    rope_damping_ns_per_m: float = _f(
        100.0,
        "N s/m",
        "assumed: polyester rope, about 3 % damping of the 99 Hz trolley-2 mode (4 b_l / (2 m_w w)); "
        "acts only while the rope is taut, only with the rope-damping effect",
        NONNEGATIVE,
    )
    servo_torque_limit_nm: float = _f(
        3.8,
        "N m",
        "assumed: peak torque of a 400 W AC servo (1.27 N m rated, 3x peak); the paper gives none; "
        "only with the torque-limit effect",
    )
    force_noise_std_n: float = _f(
        0.5,
        "N",
        "assumed: load-cell noise, 0.1 % of a 500 N range; Gaussian, seeded; only with the "
        "force-noise effect",
        NONNEGATIVE,
    )
    force_quantum_n: float = _f(
        0.12,
        "N",
        "assumed: one count of a 12-bit converter over 500 N; only with the force-quantization effect",
    )
    torso_mass_kg: float = _f(
        75.0,
        "kg",
        "assumed: adult patient body mass (300 N then unloads 41 %); compliant patient only",
    )
    leg_stiffness_n_per_m: float = _f(
        20000.0,
        "N/m",
        "assumed: vertical leg stiffness in walking, order 10-30 kN/m; compliant patient only",
    )
    leg_damping_ns_per_m: float = _f(
        600.0,
        "N s/m",
        "assumed: about 0.25 of critical damping of torso mass on the legs; compliant patient only",
        NONNEGATIVE,
    )
    fall_at_s: float = _f(
        3.0, "s", "assumed: when the legs give way in the fall scenario (--fall, bws safety)", NONNEGATIVE
    )
    fall_duration_s: float = _f(0.2, "s", "assumed: how long the legs take to give way (a knee buckling)")
    fall_leg_force_fraction: float = _f(
        0.0, "-", "assumed: share of the gait's leg force left after the fall (0: the legs carry nothing)",
        NONNEGATIVE,
    )

    def __post_init__(self) -> None:
        _validate(self, "multibody")
        if self.fall_leg_force_fraction > 1.0:
            raise ParameterError(
                f"multibody.fall_leg_force_fraction must be in [0, 1], got {self.fall_leg_force_fraction!r}"
            )


@dataclass(frozen=True)
class RopeParams:
    """Returns the parameters of the MuJoCo plant's sectioned rope (``--rope sectioned``,
    issue 16): pulley material, bearing friction and the fibre-rope law.

    The rope's axial stiffness EA is not a field: it is k_l L0 (``device.rope_stiffness_n_per_m``
    times the compiled rope length), so that with every rope effect off the sectioned rope
    is the Table 1 rope. Pulley sizes come from the layout (``mjcf/bws.xml``).
    """

    pulley_density_kg_m3: float = _f(
        2700.0, "kg/m^3",
        "aluminium alloy (handbook density of 6061/6082, 2.70 g/cm^3); each pulley a solid disc "
        "of the layout's radius and width: I = m r^2 / 2 (40 mm x 24 mm: 0.326 kg, 2.6e-4 kg m^2)",
    )
    bearing_friction_nm: float = _f(
        0.005, "N m",
        "assumed: Coulomb torque of a pulley's ball bearings, SKF's simplified model M = 0.5 mu P d "
        "with mu = 0.0015 (deep-groove ball bearing), P ~ 600 N (twice the set force), bore "
        "d = 10 mm: 4.5e-3 N m; only with the bearing-friction effect",
    )
    bearing_viscous_nms: float = _f(
        1.0e-5, "N m s/rad",
        "assumed: viscous drag of a greased, sealed pulley bearing (2.5e-5 N m at the 2.5 rad/s "
        "a 40 mm pulley turns at 0.1 m/s of rope); only with the bearing-friction effect",
    )
    capstan_mu: float = _f(
        0.15, "-",
        "assumed: friction coefficient of a polyester rope in an aluminium pulley groove (dry "
        "textile on metal, order 0.1-0.2); slip when T_high / T_low > exp(mu theta), theta the "
        "wrap angle (pi on the moving pulley, pi/2 on the fixed one); only with capstan slip",
        NONNEGATIVE,
    )
    fibre_alpha: float = _f(
        11.6, "-",
        "Syrope / DNV form of a polyester rope's dynamic stiffness K_rd = EA_dyn / MBS = "
        "alpha + beta T_mean[% MBS]: intercept from NREL MoorPy's line-property library "
        "(moorpy/library/MoorProps_default.yaml, lineProps.polyester.EAd_MBL = 11.6, a public "
        "dataset for polyester mooring ropes; the primary Syrope / DNV-RP-E305 test data were "
        "not reachable here); dimensionless, so it is taken over to the BWS rope unchanged",
    )
    fibre_beta_per_pct: float = _f(
        0.40, "1/%MBS",
        "slope beta of the same law (A = alpha MBS [N], B = 100 beta [-] in K_dyn = A + B T_mean): "
        "MoorPy's lineProps.polyester.EAd_MBL_Lm = 40.0 per fraction of MBS (0.40 per %MBS), "
        "same file; may be negative while K stays > 0 up to MBS",
        FINITE,
    )
    mbs_n: float = _f(
        2.1263e5, "N",
        "scaled, not a catalogue value: the minimum breaking strength that makes the fibre law's "
        "EA_dyn at the 300 N set force (reference.constant_force_n) equal the Table 1 rope, "
        "k_l L0 = 2.4785e6 N (alpha MBS + 100 beta 300 N); a real 6 mm polyester rope (MoorPy "
        "MBL_d2 = 308e6 N/m^2: 11.1 kN) would have EA_dyn = 1.41e5 N, k = 5.7e4 N/m, 17x softer "
        "than Table 1's k_l",
    )
    mean_tension_time_s: float = _f(
        5.0, "s",
        "assumed: time constant of the running mean tension T_mean of the fibre law (five "
        "gait cycles of 1 s), a first-order low-pass of each section's tension",
    )
    permanent_strain_at_mbs: float = _f(
        0.08, "-",
        "assumed: permanent (construction + polymer) strain eps_p = this x T_max_mean / MBS, "
        "T_max_mean the highest mean tension seen; the order of the working strain a bedded-in "
        "polyester rope shows (Flory and Ahjem's change-in-length properties: a few % at 20-30 % "
        "MBS); only with the permanent-elongation effect",
        NONNEGATIVE,
    )

    diameter_m: float = _f(
        0.006, "m",
        "assumed: a 6 mm braided polyester rope, the size a BWS of this force needs (MBS of "
        "6 mm polyester ~7 kN, 20 x the 300 N set force); with rope mass only: linear density "
        "rho_fibre pi d^2 / 4 x fill_factor",
    )
    fibre_density_kg_m3: float = _f(
        1380.0, "kg/m^3",
        "polyester (PET) fibre density, specific gravity 1.38 (MoorPy's "
        "lineProps.polyester.density, moorpy/library/MoorProps_default.yaml); with rope mass only",
    )
    fill_factor: float = _f(
        0.6265, "-",
        "fraction of the rope's circular cross-section that is fibre: MoorPy's polyester "
        "mass_d2 = 679 kg/m/m^2 over 1380 kg/m^3 x pi / 4 (same file): 0.0244 kg/m at 6 mm; "
        "with rope mass only",
    )
    mass_segments: float = _f(
        4.0, "-",
        "numerical choice: segments of each rope section with rope mass (N - 1 lumped masses "
        "between them, a whole number 2..16); halving the segments (4 -> 8) changes the "
        "closed-loop maximum force error by < 1 % (0.003-0.04 %; tests/test_rope_mass.py)",
    )

    def linear_density_kg_m(self) -> float:
        """Returns the rope's mass per length [kg/m]: rho_fibre pi d^2 / 4 x fill factor."""
        return self.fibre_density_kg_m3 * math.pi * self.diameter_m ** 2 / 4.0 * self.fill_factor

    def __post_init__(self) -> None:
        _validate(self, "rope")
        n = self.mass_segments
        if n != int(n) or not 2 <= n <= 16:
            raise ParameterError(f"rope.mass_segments must be a whole number in [2, 16], got {n!r}")
        if self.fill_factor > 1.0:
            raise ParameterError(f"rope.fill_factor must be in (0, 1], got {self.fill_factor!r}")
        if self.capstan_mu > 2.0:
            raise ParameterError(f"rope.capstan_mu must be in [0, 2], got {self.capstan_mu!r}")
        low = self.fibre_alpha + 100.0 * self.fibre_beta_per_pct  # K_rd at T_mean = MBS
        if self.fibre_alpha <= 0.0 or low <= 0.0:
            raise ParameterError(
                f"rope.fibre_alpha = {self.fibre_alpha!r} and rope.fibre_beta_per_pct = "
                f"{self.fibre_beta_per_pct!r} give a fibre-law stiffness K_rd = alpha + beta T[%MBS] "
                f"of {min(self.fibre_alpha, low):.4g} <= 0 over the operating tensions 0..MBS; "
                "valid: alpha > 0 and alpha + 100 beta > 0"
            )

    def fibre_ab(self) -> tuple[float, float]:
        """Returns (A [N], B [-]) of K_dyn = EA_dyn = A + B T_mean."""
        return self.fibre_alpha * self.mbs_n, 100.0 * self.fibre_beta_per_pct


@dataclass(frozen=True)
class SuiteParams:
    """Returns the settings of the dm_control environment (``bws_mj.suite``, issue 13)."""

    force_bound_fraction: float = _f(
        0.01, "-",
        "issue 13: the force reward is 1 while |F - F_ref| <= this fraction of the set force",
    )
    force_margin_fraction: float = _f(
        0.10, "-",
        "issue 13: margin of the force reward (dm_control rewards.tolerance), as a fraction of "
        "the set force beyond the bound",
    )
    value_at_margin: float = _f(
        0.1, "-",
        "dm_control rewards.tolerance default: the reward at the margin (Gaussian sigmoid)",
    )
    slack_reward_scale: float = _f(
        0.0, "-",
        "assumed: the reward is multiplied by this while the rope is slack (true force <= "
        "safety.slack_force_n): a slack rope earns nothing",
        NONNEGATIVE,
    )
    drop_free_m: float = _f(
        0.01, "m",
        "assumed: a torso up to this far below its gait path costs no reward in legs_give_way "
        "(the compliant patient tracks the gait within 0.3 mm while walking at 2 kHz)",
        NONNEGATIVE,
    )
    drop_margin_m: float = _f(
        0.07, "m",
        "margin of the drop reward in legs_give_way: Andago's 7 cm lock travel "
        "(safety.fall_threshold_m)",
    )
    diverge_force_n: float = _f(
        1.0e5, "N",
        "an episode whose rope force exceeds this ends as diverged (discount 0): the loop's "
        "bws_mj.loop.period.DIVERGE_FORCE_N (a test keeps them equal)",
    )
    diverge_angle_rad: float = _f(
        1.0e6, "rad",
        "an episode whose motor angle exceeds this ends as diverged: the loop's "
        "bws_mj.loop.period.DIVERGE_ANGLE_RAD (a test keeps them equal)",
    )
    hold_force_time_limit_s: float = _f(
        20.0, "s", "Section 7: the paper's runs last 20 s (bws reproduce)"
    )
    sigmoid_profile_time_limit_s: float = _f(
        20.0, "s", "reference.sigmoid_t2_s is placed for a 20 s run (tighten, support, release)"
    )
    legs_give_way_time_limit_s: float = _f(
        8.0, "s", "bws safety's default duration (the fall at multibody.fall_at_s = 3 s)"
    )

    def __post_init__(self) -> None:
        _validate(self, "suite")


_SECTIONS: dict[str, type] = {
    "device": DeviceParams,
    "gains": ControllerGains,
    "adaptation": AdaptationGains,
    "design": DesignParams,
    "reference": ReferenceParams,
    "torso": TorsoParams,
    "multibody": MultibodyParams,
    "rope": RopeParams,
    "safety": SafetyParams,
    "validation": ValidationParams,
    "limits": LimitParams,
}


@dataclass(frozen=True)
class ParamSet:
    """Returns every parameter section of a run, validated."""

    device: DeviceParams = field(default_factory=DeviceParams)
    gains: ControllerGains = field(default_factory=ControllerGains)
    adaptation: AdaptationGains = field(default_factory=AdaptationGains)
    design: DesignParams = field(default_factory=DesignParams)
    reference: ReferenceParams = field(default_factory=ReferenceParams)
    torso: TorsoParams = field(default_factory=TorsoParams)
    multibody: MultibodyParams = field(default_factory=MultibodyParams)
    rope: RopeParams = field(default_factory=RopeParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    validation: ValidationParams = field(default_factory=ValidationParams)
    suite: SuiteParams = field(default_factory=SuiteParams)
    limits: LimitParams = field(default_factory=LimitParams)

    def __post_init__(self) -> None:
        dz, f = self.adaptation.dead_zone_n, self.reference.constant_force_n
        if self.adaptation.law == "dead-zone" and dz >= f:
            raise ParameterError(
                f"adaptation.dead_zone_n = {dz:g} N must be smaller than the set force "
                f"reference.constant_force_n = {f:g} N (valid: 0 < dead_zone_n < {f:g})"
            )

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Returns {section: {field: value}} (JSON- and TOML-ready: tuples become lists)."""
        return {
            name: {k: list(v) if isinstance(v, tuple) else v
                   for k, v in dataclasses.asdict(getattr(self, name)).items()}
            for name in _SECTIONS
        }

    def to_toml(self) -> str:
        """Returns the values as a TOML parameter file (each with its unit and source).

        ``load_params`` reads it back to the same values (`bws params --toml` prints it; the
        MCAP of a run carries it as an attachment).
        """
        meta = {(r["section"], r["name"]): r for r in self.describe()}
        lines = []
        for section, fields in self.to_dict().items():
            lines.append(f"[{section}]")
            for name, v in fields.items():
                r = meta[(section, name)]
                lines.append(f"{name} = {_toml_value(v)}  # [{r['unit']}] {r['source']}")
            lines.append("")
        return "\n".join(lines) + "\n"

    def replace(self, overrides: Mapping[str, Mapping[str, Any]]) -> "ParamSet":
        """Returns a copy with the {section: {field: value}} overrides applied and validated.

        Like a parameter file (:func:`load_params`): overrides of any of DESIGN_DEPENDS_ON
        without a ``design`` section make the design not stated (the rate is then computed
        from the gains), because the design no longer applies to other gains or device.
        """
        base = self
        if isinstance(overrides, Mapping) and "design" not in overrides and any(
            overrides.get(s) for s in DESIGN_DEPENDS_ON
        ):
            base = dataclasses.replace(self, design=DesignParams.not_stated())
        return _apply(base, overrides, origin="overrides")

    @staticmethod
    def describe() -> list[dict[str, str]]:
        """Returns one row per field: section, name, default, unit, source."""
        rows = []
        for sname, cls in _SECTIONS.items():
            for f in dataclasses.fields(cls):
                rows.append(
                    {
                        "section": sname,
                        "name": f.name,
                        "default": repr(f.default),
                        "unit": f.metadata.get("unit", ""),
                        "source": f.metadata.get("source", ""),
                    }
                )
        return rows


#: Sections the design of the gains depends on: a parameter file that overrides any of them
#: and has no [design] table gets DesignParams.not_stated() (the Table 1 design no longer
#: applies to its gains).
DESIGN_DEPENDS_ON = ("device", "gains", "adaptation")
#: The issue's spelling of design.controllers in TOML: ``controller = ["model-based"]``.
DESIGN_CONTROLLER_KEY = "controller"


def _controller_alias(values: Mapping[str, Any], origin: str) -> dict[str, Any]:
    out = dict(values)
    if "controllers" in out:
        raise ParameterError(
            f"{origin}: [design] gives both controller and controllers; give one of them"
        )
    out["controllers"] = out.pop(DESIGN_CONTROLLER_KEY)
    return out


def _apply(base: ParamSet, overrides: Mapping[str, Any], *, origin: str) -> ParamSet:
    if not isinstance(overrides, Mapping):
        raise ParameterError(f"{origin}: expected tables of sections, got {type(overrides).__name__}")
    new = {}
    for sname, values in overrides.items():
        if sname not in _SECTIONS:
            raise ParameterError(
                f"{origin}: unknown section [{sname}]; valid sections: {', '.join(_SECTIONS)}"
            )
        if not isinstance(values, Mapping):
            raise ParameterError(f"{origin}: [{sname}] must be a table of field = value")
        cls = _SECTIONS[sname]
        if sname == "design" and DESIGN_CONTROLLER_KEY in values:
            values = _controller_alias(values, origin)
        valid = [f.name for f in dataclasses.fields(cls)]
        for key in values:
            if key not in valid:
                raise ParameterError(
                    f"{origin}: unknown key {sname}.{key}; valid keys of [{sname}]: {', '.join(valid)}"
                )
        current = dataclasses.asdict(getattr(base, sname))
        current.update(values)
        new[sname] = cls(**current)
    return dataclasses.replace(base, **new)


def shipped_gainsets() -> dict[str, Path]:
    """Returns the gain sets shipped in bws_mj/gainsets by name (e.g. "rate_2khz")."""
    from importlib import resources

    folder = resources.files("bws_mj") / "gainsets"
    return {Path(str(f)).stem: Path(str(f)) for f in folder.iterdir() if str(f).endswith(".toml")}


def load_params(path: str | Path | None) -> ParamSet:
    """Returns the Table 1 defaults overridden by the TOML file at ``path`` (None: defaults).

    ``path`` may also name a shipped gain set ("rate_2khz"; see :func:`shipped_gainsets`).
    A file that overrides any of DESIGN_DEPENDS_ON starts from DesignParams.not_stated(),
    so that its design is what its own [design] table says (nothing, if it has none).
    """
    base = ParamSet()
    if path is None:
        return base
    p = Path(path)
    if not p.is_file():
        shipped = shipped_gainsets()
        if str(path) in shipped:
            p = shipped[str(path)]
        elif p.exists():
            kind = "a directory" if p.is_dir() else "not a regular file (a device, FIFO or socket)"
            raise ParameterError(
                f"parameter file {str(p)!r} is {kind}; expected a TOML file or a shipped gain "
                f"set: {', '.join(sorted(shipped))}"
            )
        else:
            raise ParameterError(
                f"parameter file {str(p)!r} does not exist (expected a TOML file or a shipped "
                f"gain set: {', '.join(sorted(shipped))})"
            )
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ParameterError(f"parameter file {str(p)!r} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise ParameterError(f"parameter file {str(p)!r} cannot be read: {exc.strerror}") from None
    if any(data.get(s) for s in DESIGN_DEPENDS_ON):
        base = dataclasses.replace(base, design=DesignParams.not_stated())
    return _apply(base, data, origin=str(p))


def _toml_value(v: Any) -> str:
    """Returns v as a TOML value: true/false, a name, a list of names or numbers, or a float."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)  # a basic string is the same in JSON and TOML
    if isinstance(v, (list, tuple)):
        return json.dumps(list(v))  # a list of strings or numbers is the same in JSON and TOML
    return repr(float(v))
