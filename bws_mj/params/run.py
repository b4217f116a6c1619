"""The sections of a run: force references, the torso, the fall-arrest supervisor, limits,
the validation's checks and the dm_control environment."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bws_mj.errors import ParameterError
from bws_mj.params.fields import NONNEGATIVE, _f, _validate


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

    ident_mean_force_n: float = _f(
        300.0, "N",
        "identification experiment (--reference chirp / prbs): the mean set force, the "
        "operating point the fit linearises about (Eq. (100)'s 300 N)",
    )
    ident_amplitude_n: float = _f(
        100.0, "N",
        "identification experiment: the set force's excursion about the mean (chirp: its "
        "amplitude; prbs: the two levels mean +- this); chosen so that the band 200-400 N keeps "
        "the rope taut with margin",
    )
    ident_min_force_n: float = _f(
        50.0, "N",
        "identification experiment: the least set force allowed, a margin above a slack rope "
        "(0 N); mean - amplitude must not go under it",
    )
    ident_settle_s: float = _f(
        1.0, "s",
        "identification experiment: the set force holds the mean for this long before the "
        "excitation starts (the start from a slack rope settles; the fit may skip it)",
        NONNEGATIVE,
    )
    chirp_f0_hz: float = _f(
        0.5, "Hz", "chirp: the start frequency of the logarithmic sweep (below the gait's 1 Hz)",
    )
    chirp_f1_hz: float = _f(
        200.0, "Hz",
        "chirp: the end frequency of the sweep, above the trolley-2 mode (99 Hz for Table 1)",
    )
    chirp_period_s: float = _f(
        8.0, "s",
        "chirp: the sweep from chirp_f0_hz to chirp_f1_hz takes this long, then repeats "
        "(a 10 s log with 1 s of settling holds one whole sweep)",
    )
    prbs_clock_hz: float = _f(
        500.0, "Hz",
        "prbs: the bit rate of a maximum-length 10-bit sequence (1023 bits, x^10 + x^7 + 1): a "
        "flat spectrum from clock / 1023 = 0.49 Hz to about clock / 2.3 = 217 Hz",
    )

    def __post_init__(self) -> None:
        _validate(self, "reference")
        if self.sigmoid_t2_s <= self.sigmoid_t1_s:
            raise ParameterError(
                f"reference.sigmoid_t2_s ({self.sigmoid_t2_s}) must be later than "
                f"reference.sigmoid_t1_s ({self.sigmoid_t1_s})"
            )
        low = self.ident_mean_force_n - self.ident_amplitude_n
        if low < self.ident_min_force_n:
            raise ParameterError(
                f"reference.ident_mean_force_n - ident_amplitude_n = {low:g} N is under "
                f"reference.ident_min_force_n = {self.ident_min_force_n:g} N: the identification "
                "experiment would slacken the rope; valid: ident_amplitude_n <= "
                f"{self.ident_mean_force_n - self.ident_min_force_n:g} N"
            )
        if self.chirp_f1_hz <= self.chirp_f0_hz:
            raise ParameterError(
                f"reference.chirp_f1_hz ({self.chirp_f1_hz:g} Hz) must be above "
                f"reference.chirp_f0_hz ({self.chirp_f0_hz:g} Hz)"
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
                f"peaks at 3.5 x the amplitude); valid: 0 <= amplitude_m <= "
                f"{self.max_amplitude_m:g}"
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
        "longer than one stride of the slowest gait of studies/fall_arrest.toml "
        "(1/0.7 Hz = 1.43 s)",
    )
    gait_bin_s: float = _f(
        0.05, "s",
        "numerical choice: the gait's extremes are learnt in bins of this width (the 1.5 s "
        "window holds 30 of them); a bin's extreme stands for every sample in it",
    )
    learn_delay_s: float = _f(
        0.25, "s",
        "the learnt window ends this long before now, so a fall is not learnt as gait before it "
        "trips: longer than the legs take to give way (multibody.fall_duration_s = 0.2 s)",
    )
    prior_downward_speed_m_per_s: float = _f(
        0.32, "m/s",
        "the gait's largest downward speed until a window is learnt: 3 a w of (101) for the "
        "fastest gait of the fall study (1.2 m/s: a = 15.5 mm; 1.1 Hz stride)",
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
        50.0, "N m/rad",
        "assumed: stiffness of the motor hold once locked (>> k_s r^2 = 0.061 N m/rad)"
    )
    lock_kd_nms_per_rad: float = _f(
        0.05, "N m s/rad", "assumed: damping of the motor hold (~0.26 of critical)")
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
    min_control_rate_hz: float = _f(
        1.0, "Hz",
        "assumed: the slowest control rate accepted: one period a second is already far "
        "below any stable rate of the device (bws stability: 218.8 kHz for Table 1, about 1 "
        "kHz for the practical sets); below it the sampled-loop analysis has no meaning "
        "(1e-300 Hz made it singular)",
    )
    max_control_rate_hz: float = _f(
        1.0e8, "Hz",
        "assumed: the fastest control rate accepted, 100 MHz: 200x the Table 1 design rate "
        "(500 kHz); beyond it a run's periods outnumber what any run can simulate (1e12 Hz: "
        "17 h per simulated second) and the sampled map loses its precision",
    )

    def __post_init__(self) -> None:
        _validate(self, "limits")
        if self.min_control_rate_hz >= self.max_control_rate_hz:
            raise ParameterError(
                f"limits.min_control_rate_hz ({self.min_control_rate_hz:g}) must be below "
                f"limits.max_control_rate_hz ({self.max_control_rate_hz:g})"
            )

    def check_control_rate(self, rate_hz: object, what: str = "--control-rate") -> float:
        """Returns the control rate [Hz] as a float; raises ParameterError (exit 2) naming
        ``what`` where it is not a finite number within [min_control_rate_hz,
        max_control_rate_hz]."""
        lo, hi = self.min_control_rate_hz, self.max_control_rate_hz
        ok = isinstance(rate_hz, (int, float)) and not isinstance(rate_hz, bool)
        value = float(rate_hz) if ok else float("nan")  # type: ignore[arg-type]
        if not (np.isfinite(value) and lo <= value <= hi):
            raise ParameterError(
                f"{what} must be a finite number of Hz in {lo:g}..{hi:g} ([limits] "
                f"min_control_rate_hz, max_control_rate_hz), got {rate_hz!r}"
            )
        return value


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
class SuiteParams:
    """Returns the settings of the dm_control environment (``bws_mj.suite``, issue 13); an
    episode ends as diverged at the loop's own bounds (run.diverge_force_n,
    run.diverge_angle_rad)."""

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


#: Why a parameter file may not set the loop's compiled bounds.
_COMPILED = "compiled into the loop's kernel (bws_mj.loop.period)"


@dataclass(frozen=True)
class RunParams:
    """Returns the defaults of a run (the command line's options read them) and the loop's
    fixed numerical choices. A parameter file may not change them: each says what does."""

    duration_s: float = _f(
        20.0, "s", "Section 7: the paper's runs last 20 s (the default of --duration)",
        fixed="--duration sets a run's duration",
    )
    log_rate_hz: float = _f(
        1000.0, "Hz",
        "assumed: one time-series row per millisecond, 10 rows a period of the 99 Hz "
        "trolley-2 mode (the default of --log-rate)",
        fixed="--log-rate sets a run's log rate",
    )
    viz_rate_hz: float = _f(
        60.0, "Hz",
        "assumed: the rate of the 3D scene's body transforms and tendon lines in run.mcap (the "
        "default of --viz-rate): a display's frame rate, smooth playback in Foxglove",
        fixed="--viz-rate sets a run's scene rate",
    )
    chunk_s: float = _f(
        0.25, "s",
        "numerical choice: simulated time of one chunk of the loop; progress and streamed rows "
        "come once per chunk (a row buffer of 250 rows at the default log rate)",
        fixed="a numerical choice of the loop; it changes no result",
    )
    diverge_force_n: float = _f(
        1.0e5, "N",
        "assumed: a run (or dm_control episode, discount 0) whose rope force exceeds this is "
        "taken as diverged: 333x the 300 N set force, beyond any rope's breaking load",
        fixed=_COMPILED,
    )
    diverge_angle_rad: float = _f(
        1.0e6, "rad",
        "assumed: a run (or episode) whose motor angle exceeds this is taken as diverged "
        "(160 000 turns, 3.2 km of screw travel)",
        fixed=_COMPILED,
    )
    min_force_after_s: float = _f(
        0.05, "s",
        "the minimum rope force is taken after this time: the rope starts slack at 0 N and the "
        "set force is taken up within 0.05 s (safety.arm_time_s)",
        NONNEGATIVE, fixed=_COMPILED,
    )

    def __post_init__(self) -> None:
        _validate(self, "run")



@dataclass(frozen=True)
class ReviewParams:
    """Returns the settings of a run's review in Foxglove (the MCAP's 3D scene, events and
    running metrics, ``bws_mj.mcap``)."""

    tension_red_n: float = _f(
        600.0, "N",
        "assumed: a rope (section) tension drawn full red in the 3D scene, the top of its colour "
        "scale (slack grey at or below safety.slack_force_n, yellow to red above): twice the "
        "300 N set force of Eq. (100), where a walking patient's unloading is far exceeded",
    )
    geometry_period_s: float = _f(
        1.0, "s",
        "assumed: the static scene (frame, trolleys, pulleys, patient) is written again every "
        "this much simulated time, so that the latest message before any instant holds it: a "
        "seek, a loop or a clip of the file (mcap filter) keeps the device (1.5 kB compressed "
        "each; once a second costs < 1 % of the file)",
    )
    metrics_period_s: float = _f(
        1.0, "s",
        "assumed: the running metrics (largest and RMS force error so far, largest torque, "
        "slack time) are written every this much simulated time",
    )
    saturation_fraction: float = _f(
        0.999, "-",
        "assumed: the torque counts as saturated at or above this fraction of "
        "multibody.servo_torque_limit_nm (a clipped torque sits at the limit; rounding of the "
        "clip must not hide it)",
    )

    def __post_init__(self) -> None:
        _validate(self, "review")
