"""Returns the open-loop study of ``bws validate``: a torque step, the frequency response
from motor torque to rope force by sine dwell against the lumped transfer function, and the
torso motion (101) with the motor held; its overlay plots and its markdown table.

The open-loop runs are not saved (the sine dwells are logged at up to 100 kHz for the fit).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from analysis.plotting import pyplot
from analysis.report import Figures, table
from analysis.validate.common import (
    Check,
    PlantFactory,
    Pretensioned,
    TorqueProgram,
    lumped_factory,
    rms,
    static_phi,
)
from bws_mj.estimate import STUDY_RUN_WALL_S
from bws_mj.params import ParamSet
from bws_mj.plants.lumped import state_space
from bws_mj.runner import RunStore
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

#: Control rate [Hz] of the torque step and the torso test, and their log rate [Hz].
RATE_HZ = 20e3
LOG_RATE_HZ = 2000.0
#: Sine dwell: control (and log) rate = samples per period x f, within these bounds [Hz].
DWELL_SAMPLES_PER_PERIOD = 500
DWELL_RATE_MIN_HZ, DWELL_RATE_MAX_HZ = 10e3, 100e3
#: The slowest open-loop mode is waited out to exp(-6.9) (0.1 %) before the fit (full mode).
DWELL_WAIT_NEPERS = 6.9


def transfer_torque_to_force(
    params: ParamSet, freqs_hz: Sequence[float] | np.ndarray
) -> np.ndarray:
    """Returns the lumped H(j w) from motor torque [N m] to rope force [N] (torso still)."""
    A, Bu, _ = state_space(params.device)
    C = np.array([0.0, 2.0 * params.device.rope_stiffness_n_per_m, 0.0, 0.0])
    out = np.empty(len(freqs_hz), complex)
    for i, f in enumerate(freqs_hz):
        out[i] = C @ np.linalg.solve(2j * math.pi * f * np.eye(4) - A, Bu)
    return out


#: Points of the continuous lumped H(jw) curve of the Bode plot (log-spaced).
BODE_POINTS = 400


def lumped_bode(params: ParamSet, f0_hz: float, f1_hz: float,
                n: int = BODE_POINTS) -> dict[str, list[float]]:
    """Returns the lumped H(jw) from f0 to f1 [Hz] on a log grid: magnitude [N/(N m)] and
    phase [deg], unwrapped (continuous through the resonance, from the wrapped value at f0)."""
    f = np.logspace(np.log10(f0_hz), np.log10(f1_hz), n)
    h = transfer_torque_to_force(params, f)
    return {"freqs_hz": f.tolist(), "mag_N_per_Nm": np.abs(h).tolist(),
            "phase_deg": np.degrees(np.unwrap(np.angle(h))).tolist()}


def dwell_frequencies_hz(params: ParamSet, *, quick: bool) -> np.ndarray:
    """Returns the sine-dwell frequencies [Hz], through the passive resonance.

    The resonance (:meth:`DeviceParams.passive_frequency_hz`) is dwelt at to 0.1 Hz, as
    the report prints it.
    """
    f_res = round(params.device.passive_frequency_hz(), 1)
    if quick:
        return np.array([0.1, 1.0, 10.0, 60.0, f_res, 140.0, 200.0])
    return np.array(
        [0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 60.0, 80.0, 90.0, f_res, 110.0, 130.0, 160.0, 200.0]
    )


def _fade_in(t: float, t_ramp: float) -> float:
    return 1.0 if t >= t_ramp else 0.5 * (1.0 - math.cos(math.pi * t / t_ramp))


def open_loop(
    params: ParamSet,
    mj_params: ParamSet,
    make_plant: PlantFactory,
    options: dict[str, Any],
    *,
    quick: bool,
) -> tuple[list[Check], dict[str, Any]]:
    """Returns the open-loop checks (torque step, frequency response, torso with motor held)
    and their series (for the plots and report.json), made here one after another."""
    return submit_open_loop(RunStore(None), params, mj_params, make_plant, options,
                            quick=quick).result()


class OpenLoopPending:
    """Returns the open-loop study once its tasks are done (``result()``: the value of
    :func:`open_loop`); made by :func:`submit_open_loop`."""

    def __init__(self, params: ParamSet, freqs: np.ndarray, step: Any, dwells: list[Any],
                 held: Any) -> None:
        self._params, self._freqs, self._step, self._dwells, self._held = (
            params, freqs, step, dwells, held)

    def result(self) -> tuple[list[Check], dict[str, Any]]:
        """Returns (checks, info) in the order of the study: torque step, frequency response
        (magnitude, phase), torso with the motor held."""
        params, freqs = self._params, self._freqs
        vp = params.validation
        step_check, step_info = self._step.result()
        mags, phases = zip(*(h.result() for h in self._dwells))
        h_lumped = transfer_torque_to_force(params, freqs)
        mags_l = np.abs(h_lumped)
        ph_l = np.degrees(np.angle(h_lumped))
        dmag_db = 20 * np.log10(np.array(mags) / mags_l)
        dph = (np.array(phases) - ph_l + 180) % 360 - 180
        fr_checks = [
            Check(
                "frequency response: magnitude",
                "max_abs_magnitude_difference_dB",
                float(np.max(np.abs(dmag_db))),
                vp.frf_magnitude_tolerance_db,
                f"open loop, torque sine dwell {freqs[0]:g}-{freqs[-1]:g} Hz, "
                f"{vp.dwell_pretension_nm} N m pretension",
                "dB",
            ),
            Check(
                "frequency response: phase",
                "max_abs_phase_difference_deg",
                float(np.max(np.abs(dph))),
                vp.frf_phase_tolerance_deg,
                f"open loop, torque sine dwell {freqs[0]:g}-{freqs[-1]:g} Hz",
                "deg",
            ),
        ]
        held_check, held_info = self._held.result()
        curve = lumped_bode(params, freqs[0], freqs[-1])
        # The dwell phases on the curve's branch: each point is the curve's unwrapped phase
        # at its frequency plus its wrapped difference from it.
        ph_l_unwrapped = np.interp(np.log(freqs), np.log(curve["freqs_hz"]), curve["phase_deg"])
        ph_l_unwrapped += (ph_l - ph_l_unwrapped + 180) % 360 - 180
        info: dict[str, Any] = {
            "torque_step": step_info,
            "frequency_response": {
                "freqs_hz": freqs.tolist(),
                "lumped_mag_N_per_Nm": mags_l.tolist(),
                "lumped_phase_deg": ph_l.tolist(),
                "mujoco_mag_N_per_Nm": list(map(float, mags)),
                "mujoco_phase_deg": list(map(float, phases)),
                "mag_difference_dB": dmag_db.tolist(),
                "phase_difference_deg": dph.tolist(),
                "lumped_phase_unwrapped_deg": ph_l_unwrapped.tolist(),
                "mujoco_phase_unwrapped_deg": (ph_l_unwrapped + dph).tolist(),
                "lumped_curve": curve,
            },
            "torso_motor_held": held_info,
        }
        return [step_check, *fr_checks, held_check], info


def submit_open_loop(
    store: RunStore,
    params: ParamSet,
    mj_params: ParamSet,
    make_plant: PlantFactory,
    options: dict[str, Any],
    *,
    quick: bool,
) -> OpenLoopPending:
    """Submits the open-loop study as independent tasks through ``store.call`` (the torque
    step, one task per sine-dwell frequency, the torso with the motor held), so that an
    executor balances them; returns its pending result (:class:`OpenLoopPending`). Each
    task runs the arithmetic the one-task study ran, so the numbers are the same."""
    freqs = dwell_frequencies_hz(params, quick=quick)
    # Each task's weight for the progress line: its runs' periods (both plants, or the
    # MuJoCo one of a dwell), stepped in Python (a torque program has no compiled kernel).
    start, per = STUDY_RUN_WALL_S["python"]
    step = store.call(_torque_step, params, mj_params, make_plant, options, quick=quick,
                      weight=2 * (start + (1.0 if quick else 3.0) * RATE_HZ * per))
    dwells = [store.call(_dwell, params, mj_params, make_plant, options, float(f), quick=quick,
                         weight=start + math.prod(dwell_plan(params, float(f), quick=quick)) * per)
              for f in freqs]
    held = store.call(_torso_motor_held, params, mj_params, make_plant, options, quick=quick,
                      weight=2 * (start + (2.0 if quick else 5.0) * RATE_HZ * per))
    return OpenLoopPending(params, freqs, step, dwells, held)


def _torque_step(params: ParamSet, mj_params: ParamSet, make_plant: PlantFactory,
                 options: dict[str, Any], *, quick: bool) -> tuple[Check, dict[str, Any]]:
    """Returns the torque step's check and series: static rope force M / (2 r), transient
    through the springs."""
    r = params.device.r_m_per_rad
    rate = RATE_HZ
    step_torque = params.validation.torque_step_nm
    def prog(t):
        return step_torque
    still = params.replace({"torso": {"amplitude_m": 0.0}})
    still_mj = mj_params.replace({"torso": {"amplitude_m": 0.0}})
    sc = Scenario("constant", "none", 1.0 if quick else 3.0)
    f_static = step_torque / (2 * r)
    check, series = _force_difference(
        (still, still_mj),
        sc,
        lambda p: TorqueProgram(p, 1 / rate, prog),
        (lumped_factory(still, 1 / rate), make_plant(still_mj, 1 / rate, **options)),
        name="torque step: rope force RMS difference",
        metric="rms_force_difference_over_static_force",
        force_n=f_static,
        scenario=f"open loop, torque step {step_torque} N m, torso still",
    )
    return check, {"torque_Nm": step_torque, "static_force_N": f_static, **series}


def dwell_plan(params: ParamSet, f: float, *, quick: bool) -> tuple[float, float]:
    """Returns the sine dwell's simulated time [s] and control rate [Hz] at f [Hz]."""
    settle_s = 2.0 if quick else 3.0
    A, _, _ = state_space(params.device)
    wait_s = DWELL_WAIT_NEPERS / float(np.min(np.abs(np.linalg.eigvals(A).real)))
    rate_f = float(min(DWELL_RATE_MAX_HZ, max(DWELL_RATE_MIN_HZ, DWELL_SAMPLES_PER_PERIOD * f)))
    periods = 1 if f < 0.5 else (2 if f < 5 else 5)
    # After the fade-in, wait until the slowest open-loop mode (the ~2.9 Hz motor mode,
    # decay rate sigma) has decayed to 0.1 % before fitting (full mode); quick mode skips
    # the frequencies near that mode instead.
    return settle_s + (0.0 if quick else wait_s) + periods / f, rate_f


def _dwell(params: ParamSet, mj_params: ParamSet, make_plant: PlantFactory,
           options: dict[str, Any], f: float, *, quick: bool) -> tuple[float, float]:
    """Returns (|H|, angle H [deg]) of the other plant at f [Hz] by sine dwell: the
    pretension keeps the rope taut (the MuJoCo rope is tension-only); settle, then fit a
    sinusoid over whole periods."""
    vp = params.validation
    still_mj = mj_params.replace({"torso": {"amplitude_m": 0.0}})
    pre_torque = vp.dwell_pretension_nm
    amp = vp.dwell_amplitude_nm
    settle_s = 2.0 if quick else 3.0
    dur, rate_f = dwell_plan(params, f, quick=quick)
    periods = 1 if f < 0.5 else (2 if f < 5 else 5)
    # The sine fades in over the settling time (no start transient to wait out) from the
    # static state under the pretension.
    def prog_f(t):
        return pre_torque + amp * _fade_in(t, settle_s) * math.sin(2 * math.pi * f * t)
    run = RunStore(None).run(
        RunSpec.of(still_mj, Scenario("constant", "none", dur),
                   TorqueProgram(still_mj, 1 / rate_f, prog_f),
                   plant=Pretensioned(make_plant(still_mj, 1 / rate_f, **options), pre_torque,
                                      still_mj),
                   control_rate_hz=rate_f, log_rate_hz=rate_f),
    )
    t, F = run["t_s"], run["force_N"]
    sel = t >= dur - periods / f
    w = 2 * math.pi * f
    X = np.stack([np.sin(w * t[sel]), np.cos(w * t[sel]), np.ones(sel.sum())], axis=1)
    coef, *_ = np.linalg.lstsq(X, F[sel], rcond=None)
    h = (coef[0] + 1j * coef[1]) / amp  # F = Re(H) sin + Im(H) cos for u = sin
    return abs(h), math.degrees(math.atan2(h.imag, h.real))


def _torso_motor_held(params: ParamSet, mj_params: ParamSet, make_plant: PlantFactory,
                      options: dict[str, Any], *, quick: bool) -> tuple[Check, dict[str, Any]]:
    """Returns the check and series of the torso motion (101) with the motor held by a
    stiff servo around the set-force pretension."""
    vp = params.validation
    r = params.device.r_m_per_rad
    rate = RATE_HZ
    hold_sc = Scenario("constant", "none", 2.0 if quick else 5.0)
    f_pre = params.reference.constant_force_n
    t_pre = 2 * r * f_pre
    phi0 = static_phi(params, t_pre)
    kp, kd = vp.motor_hold_kp_nm_per_rad, vp.motor_hold_kd_nms_per_rad
    def mk(p):
        return TorqueProgram(
            p, 1 / rate, lambda t: t_pre, hold_kp=kp, hold_kd=kd, phi_hold=phi0
        )
    return _force_difference(
        (params, mj_params),
        hold_sc,
        mk,
        (
            Pretensioned(lumped_factory(params, 1 / rate), t_pre, params),
            Pretensioned(make_plant(mj_params, 1 / rate, **options), t_pre, mj_params),
        ),
        name="torso motion, motor held: rope force RMS difference",
        metric="rms_force_difference_over_set_force",
        force_n=f_pre,
        scenario=f"open loop, torso (101), motor held (kp {kp} N m/rad) at {f_pre:g} N pretension",
    )


def _force_difference(
    params: tuple[ParamSet, ParamSet],
    sc: Scenario,
    make_program: Callable[[ParamSet], TorqueProgram],
    plants: tuple[Any, Any],
    *,
    name: str,
    metric: str,
    force_n: float,
    scenario: str,
) -> tuple[Check, dict[str, list[float]]]:
    """Returns the check of the RMS rope-force difference of the lumped and the other plant
    over ``force_n`` [N], and both force series over their common time.

    ``params`` and ``plants`` are (lumped, other); each run has its own torque program
    (``make_program(params)``), at RATE_HZ, not saved.
    """
    unsaved = RunStore(None)
    lum, oth = (
        unsaved.run(
            RunSpec.of(p, sc, make_program(p), plant=plant, control_rate_hz=RATE_HZ,
                       log_rate_hz=LOG_RATE_HZ),
        )
        for p, plant in zip(params, plants)
    )
    n = min(len(lum.data), len(oth.data))
    difference = rms(lum["force_N"][:n] - oth["force_N"][:n]) / force_n
    check = Check(name, metric, difference, params[0].validation.force_rms_fraction, scenario)
    series = {
        "t_s": lum["t_s"][:n].tolist(),
        "lumped_force_N": lum["force_N"][:n].tolist(),
        "mujoco_force_N": oth["force_N"][:n].tolist(),
    }
    return check, series


def open_loop_setup(params: ParamSet, fr: dict[str, Any]) -> str:
    """Returns the open-loop sentence of the report's set-up."""
    vp = params.validation
    return (
        f"Open loop: torque step {vp.torque_step_nm:g} N m; torque sine dwell "
        f"{fr['freqs_hz'][0]:g}-{fr['freqs_hz'][-1]:g} Hz around {vp.dwell_pretension_nm:g} N m "
        f"pretension against the lumped H(jw) (magnitude <= {vp.frf_magnitude_tolerance_db} dB, "
        f"phase <= {vp.frf_phase_tolerance_deg} deg); torso motion with the motor held by a stiff "
        f"servo at {params.reference.constant_force_n:g} N."
    )


def frequency_response_markdown(fr: dict[str, Any]) -> str:
    """Returns the table of the frequency response: both plants and their differences."""
    rows = [
        (f"{f:g}", f"{ml:.4g}", f"{mm:.4g}", f"{dm:.3f}", f"{pl:.2f}", f"{pm:.2f}", f"{dp:.2f}")
        for f, ml, mm, dm, pl, pm, dp in zip(
            fr["freqs_hz"],
            fr["lumped_mag_N_per_Nm"],
            fr["mujoco_mag_N_per_Nm"],
            fr["mag_difference_dB"],
            fr["lumped_phase_deg"],
            fr["mujoco_phase_deg"],
            fr["phase_difference_deg"],
        )
    ]
    return "\n".join(
        table(
            (
                "f [Hz]",
                "lumped \\|H\\| [N/(N m)]",
                "MuJoCo \\|H\\|",
                "diff [dB]",
                "lumped phase [deg]",
                "MuJoCo phase",
                "diff [deg]",
            ),
            rows,
        )
    )


def lumped_curve_of(fr: dict[str, Any]) -> dict[str, list[float]]:
    """Returns a stand-in curve through the lumped values at the dwell frequencies (a report
    written without ``lumped_curve``)."""
    return {"freqs_hz": list(fr["freqs_hz"]), "mag_N_per_Nm": list(fr["lumped_mag_N_per_Nm"]),
            "phase_deg": np.degrees(np.unwrap(np.radians(fr["lumped_phase_deg"]))).tolist()}


def plot_open_loop(figures: Figures, info: dict[str, Any]) -> list[Path]:
    """Writes the open-loop overlays (frequency response, torque step, torso with motor held);
    returns their paths."""
    plt = pyplot()
    paths = []
    fr = info.get("frequency_response")
    if fr:
        # Bode plot: the continuous lumped H(jw), the lumped value at each dwell frequency
        # and the MuJoCo dwell; the phase unwrapped (continuous through the resonance).
        fig, ax = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
        f = np.array(fr["freqs_hz"])
        curve = fr.get("lumped_curve") or lumped_curve_of(fr)
        ax[0].loglog(curve["freqs_hz"], curve["mag_N_per_Nm"], "k-", lw=0.9,
                     label="lumped H(jw)")
        ax[0].loglog(f, fr["lumped_mag_N_per_Nm"], "o", mfc="none", color="tab:blue",
                     label="lumped, at the dwell frequencies")
        ax[0].loglog(f, fr["mujoco_mag_N_per_Nm"], "x", color="tab:orange", ms=8,
                     label="MuJoCo, sine dwell")
        ax[1].semilogx(curve["freqs_hz"], curve["phase_deg"], "k-", lw=0.9)
        ax[1].semilogx(f, fr.get("lumped_phase_unwrapped_deg", fr["lumped_phase_deg"]), "o",
                       mfc="none", color="tab:blue")
        ax[1].semilogx(f, fr.get("mujoco_phase_unwrapped_deg", fr["mujoco_phase_deg"]), "x",
                       color="tab:orange", ms=8)
        ax[0].set_ylabel("|F / M_Z| [N/(N m)]")
        ax[1].set_ylabel("phase, unwrapped [deg]")
        ax[1].set_xlabel("frequency [Hz]")
        ax[0].legend(fontsize=8)
        for a in ax:
            a.grid(alpha=0.3, which="both")
        fig.suptitle("Open loop: motor torque to rope force (Bode plot)")
        paths.append(figures.save(fig, "overlay_frequency_response.png"))
    for key, title in (
        ("torque_step", "Open loop: torque step"),
        ("torso_motor_held", "Open loop: torso motion, motor held"),
    ):
        d = info.get(key)
        if not d:
            continue
        fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        t = np.array(d["t_s"])
        ax[0].plot(t, d["lumped_force_N"], lw=1.6, alpha=0.6, label="lumped")
        ax[0].plot(t, d["mujoco_force_N"], "--", lw=0.8, label="MuJoCo")
        ax[1].plot(t, np.array(d["mujoco_force_N"]) - np.array(d["lumped_force_N"]), lw=0.8)
        ax[0].set_ylabel("rope force [N]")
        ax[1].set_ylabel("MuJoCo - lumped [N]")
        ax[1].set_xlabel("t [s]")
        ax[0].legend()
        for a in ax:
            a.grid(alpha=0.3)
        fig.suptitle(title)
        paths.append(figures.save(fig, f"overlay_{key}.png"))
    return paths
