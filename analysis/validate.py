"""Returns the validation of the paper's lumped model against the MuJoCo multibody model.

Every check is computed from runs made here, on both plants, with the same controller
objects and the same loop (:func:`bws_mj.loop.simulate`):

1. open loop: a torque step; a torque sine dwell giving the frequency response from motor
   torque to rope force (magnitude and phase) against the lumped transfer function, from
   0.1 Hz to 200 Hz through the passive resonance; the torso motion with the motor held;
2. closed loop: both controllers x three compensation variants x both references;
3. agreement where the lumped assumptions hold (MuJoCo with kinematic torso, no friction,
   taut rope, massless rope): RMS difference of rope force <= 1 % of the set force and of
   motor angle <= 1 % of its range, in every scenario;
4. where the lumped model breaks: each richer effect of the MuJoCo plant switched on alone,
   with the lumped assumption it breaks and how much it changes each controller's force
   error;
5. the validity envelope over torso amplitude and stride frequency.

A plant is made by a factory ``make_plant(params, period_s, **options)``, so a test can
hand in a deliberately broken model and see the checks fail.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from analysis.plotting import save_figure
from bws_mj.loop import RunResult, simulate
from bws_mj.lumped import LumpedPlant, state_space
from bws_mj.params import ParamSet
from bws_mj.results import prepare_out_dir, write_json
from bws_mj.scenarios import COMPENSATIONS, REFERENCES, Scenario
from controllers.base import CONTROLLERS, Controller

PlantFactory = Callable[..., Any]

#: Agreement tolerances where the lumped assumptions hold (issue: 1 % of set force / range).
FORCE_RMS_FRACTION = 0.01
ANGLE_RMS_FRACTION = 0.01
#: Frequency response agreement with the lumped transfer function.
FRF_MAG_TOL_DB = 0.5
FRF_PHASE_TOL_DEG = 5.0
#: Validity envelope: lumped max force error within this fraction of the MuJoCo one.
ENVELOPE_FRACTION = 0.05


@dataclass
class Check:
    """Returns one check of the report: value <= tolerance passes."""

    name: str
    metric: str
    value: float | None
    tolerance: float
    scenario: str
    unit: str = ""
    passed: bool = field(init=False)

    def __post_init__(self) -> None:
        v = self.value
        self.passed = bool(v is not None and math.isfinite(v) and v <= self.tolerance)


class TorqueProgram(Controller):
    """Returns an open-loop 'controller': torque = program(t) [N m], plus optional motor hold.

    ``hold_kp``/``hold_kd`` add u -= kp (phi - phi_hold) + kd phi' (the motor held by a
    stiff servo). Python-only (compiled = False), so every plant runs it the same way.
    """

    name = "open-loop"
    compiled = False

    def __init__(self, params: ParamSet, period_s: float, program: Callable[[float], float], *,
                 hold_kp: float = 0.0, hold_kd: float = 0.0, phi_hold: float = 0.0):
        self.program = program
        self.hold_kp, self.hold_kd, self.phi_hold = hold_kp, hold_kd, phi_hold
        self.k = 0
        super().__init__(params, period_s)

    def reset(self) -> None:
        super().reset()
        self.k = 0

    def step(self, meas: np.ndarray, ref: np.ndarray) -> float:
        t = self.k * self.period_s
        self.k += 1
        u = self.program(t) - self.hold_kp * (meas[0] - self.phi_hold) - self.hold_kd * meas[1]
        self.out[:] = 0.0
        self.out[0] = u
        self.out[1] = u
        return u


def lumped_factory(params: ParamSet, period_s: float, **_: Any) -> LumpedPlant:
    """Returns the lumped plant behind the Plant interface (options ignored)."""
    return LumpedPlant(params.device, period_s)


class EulerLumpedPlant(LumpedPlant):
    """Returns the lumped plant (Eq. 1) stepped by semi-implicit Euler, as MuJoCo steps by default.

    Velocities first, then positions with the new velocities; one step per control period.
    Used to tell a difference of integration scheme from a difference of physics.
    """

    name = "lumped-euler"

    def __init__(self, dev, period_s: float):
        super().__init__(dev, period_s)
        self._A, self._Bu, self._Bz = state_space(dev)
        self._dt = period_s

    def advance(self, u: float, z0: float, z1: float) -> None:
        x = self.x
        acc = self._A[2:4] @ x + self._Bu[2:4] * u + self._Bz[2:4] * z0
        x[2:4] += self._dt * acc
        x[0:2] += self._dt * x[2:4]


def mujoco_factory(params: ParamSet, period_s: float, **options: Any):
    """Returns the MuJoCo plant with the given effect options."""
    from bws_mj.mujoco_plant import MujocoPlant

    return MujocoPlant(params, period_s, **options)


def transfer_torque_to_force(params: ParamSet, freqs_hz: np.ndarray) -> np.ndarray:
    """Returns the lumped H(j w) from motor torque [N m] to rope force [N] (torso still)."""
    A, Bu, _ = state_space(params.device)
    C = np.array([0.0, 2.0 * params.device.rope_stiffness_n_per_m, 0.0, 0.0])
    out = np.empty(len(freqs_hz), complex)
    for i, f in enumerate(freqs_hz):
        out[i] = C @ np.linalg.solve(2j * math.pi * f * np.eye(4) - A, Bu)
    return out


#: Where each run of a study is saved (metrics.json, timeseries.csv, run.mcap); None: not saved.
#: Set by :func:`run_validation` for the duration of a report.
_SAVE: dict[str, Any] = {"dir": None, "mcap": True, "n": 0}


def _run(params, scenario, ctrl, plant, rate_hz, log_rate_hz, name: str | None = None) -> RunResult:
    """Returns one run; saved under runs/NAME/ when the report saves runs and NAME is given."""
    if _SAVE["dir"] is None or name is None:
        return simulate(params, scenario, ctrl, plant=plant, control_rate_hz=rate_hz,
                        log_rate_hz=log_rate_hz, progress=False)
    from bws_mj.runner import run_and_save

    _SAVE["n"] += 1
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)
    return run_and_save(params, scenario, ctrl, plant=plant, control_rate_hz=rate_hz, log_rate_hz=log_rate_hz,
                        out=Path(_SAVE["dir"]) / f"{_SAVE['n']:03d}_{safe}", mcap=_SAVE["mcap"], progress=False)


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a**2))) if a.size else math.nan


def _pair(params, mj_params, scenario, ctrl_maker, make_plant, options, rate_hz, log_rate_hz, name=None):
    """Returns (lumped run, other run) of one scenario."""
    dt = 1.0 / rate_hz
    lum = _run(params, scenario, ctrl_maker(params, dt), lumped_factory(params, dt), rate_hz, log_rate_hz,
               None if name is None else f"{name}_lumped")
    # The same controller (designed on ``params``) drives both plants.
    oth = _run(params, scenario, ctrl_maker(params, dt), make_plant(mj_params, dt, **options),
               rate_hz, log_rate_hz, None if name is None else f"{name}_mujoco")
    return lum, oth


def _agreement(lum: RunResult, oth: RunResult, f_set: float, label: str) -> tuple[list[Check], dict]:
    n = min(len(lum.data), len(oth.data))
    df = lum["force_N"][:n] - oth["force_N"][:n]
    da = lum["motor_angle_rad"][:n] - oth["motor_angle_rad"][:n]
    ang = lum["motor_angle_rad"][:n]
    rng = float(np.ptp(ang)) if n else math.nan
    checks = [
        Check(f"{label}: rope force RMS difference", "rms_force_difference_over_set_force",
              _rms(df) / f_set, FORCE_RMS_FRACTION, label),
        Check(f"{label}: motor angle RMS difference", "rms_angle_difference_over_range",
              _rms(da) / rng if rng > 0 else math.nan, ANGLE_RMS_FRACTION, label),
    ]
    stable_both = lum.metrics["stable"] and oth.metrics["stable"]
    checks.append(Check(f"{label}: both runs stable", "unstable_runs",
                        0.0 if stable_both else 1.0, 0.0, label))
    info = {
        "scenario": label,
        "rms_force_difference_N": _rms(df),
        "rms_angle_difference_rad": _rms(da),
        "motor_angle_range_rad": rng,
        "lumped": {k: lum.metrics[k] for k in ("stable", "ended", "simulated_s", "max_force_error_N",
                                               "rms_force_error_N")},
        "mujoco": {k: oth.metrics[k] for k in ("stable", "ended", "simulated_s", "max_force_error_N",
                                               "rms_force_error_N")},
    }
    return checks, info


def open_loop(params, mj_params, make_plant, options, *, quick: bool) -> tuple[list[Check], dict]:
    """Returns the open-loop checks: torque step, frequency response, torso with motor held."""
    checks: list[Check] = []
    info: dict[str, Any] = {}
    dev = params.device
    r = dev.r_m_per_rad
    hold_sc = Scenario("constant", "none", 2.0 if quick else 5.0)

    # Torque step 0.3 N m: static rope force M / (2 r) (= 188.5 N), transient through the springs.
    rate = 20e3
    step_torque = 0.3
    prog = lambda t: step_torque  # noqa: E731
    still = params.replace({"torso": {"amplitude_m": 0.0}})
    still_mj = mj_params.replace({"torso": {"amplitude_m": 0.0}})
    sc = Scenario("constant", "none", 1.0 if quick else 3.0)
    lum = _run(still, sc, TorqueProgram(still, 1 / rate, prog), lumped_factory(still, 1 / rate), rate, 2000)
    oth = _run(still_mj, sc, TorqueProgram(still_mj, 1 / rate, prog),
               make_plant(still_mj, 1 / rate, **options), rate, 2000)
    f_static = step_torque / (2 * r)
    n = min(len(lum.data), len(oth.data))
    checks.append(Check("torque step: rope force RMS difference", "rms_force_difference_over_static_force",
                        _rms(lum["force_N"][:n] - oth["force_N"][:n]) / f_static, FORCE_RMS_FRACTION,
                        f"open loop, torque step {step_torque} N m, torso still"))
    info["torque_step"] = {"torque_Nm": step_torque, "static_force_N": f_static,
                           "t_s": lum["t_s"][:n].tolist(), "lumped_force_N": lum["force_N"][:n].tolist(),
                           "mujoco_force_N": oth["force_N"][:n].tolist()}

    # Frequency response by sine dwell (pretension keeps the rope taut; the MuJoCo rope is
    # tension-only). Each frequency: settle, then fit a sinusoid over whole periods.
    freqs = np.array([0.1, 1.0, 10.0, 60.0, 99.4, 140.0, 200.0]) if quick else np.array(
        [0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 60.0, 80.0, 90.0, 99.4, 110.0, 130.0, 160.0, 200.0])
    pre_torque = 0.4  # N m -> 251 N mean rope force
    amp = 0.05  # N m
    settle_s = 2.0 if quick else 3.0
    h_lumped = transfer_torque_to_force(params, freqs)
    A, _, _ = state_space(params.device)
    wait_s = 6.9 / float(np.min(np.abs(np.linalg.eigvals(A).real)))
    mags, phases = [], []
    for f in freqs:
        rate_f = float(min(100e3, max(10e3, 500 * f)))
        periods = 1 if f < 0.5 else (2 if f < 5 else 5)
        # After the fade-in, wait until the slowest open-loop mode (the ~2.9 Hz motor mode,
        # decay rate sigma) has decayed to 0.1 % before fitting (full mode); quick mode skips
        # the frequencies near that mode instead.
        dur = settle_s + (0.0 if quick else wait_s) + periods / f
        # The sine fades in over the settling time (no start transient to wait out) from the
        # static state under the pretension.
        prog_f = lambda t, f=f: pre_torque + amp * _fade_in(t, settle_s) * math.sin(2 * math.pi * f * t)  # noqa: E731
        run = _run(still_mj, Scenario("constant", "none", dur), TorqueProgram(still_mj, 1 / rate_f, prog_f),
                   _pretensioned(make_plant(still_mj, 1 / rate_f, **options), pre_torque, still_mj),
                   rate_f, rate_f)
        t, F = run["t_s"], run["force_N"]
        sel = t >= dur - periods / f
        w = 2 * math.pi * f
        X = np.stack([np.sin(w * t[sel]), np.cos(w * t[sel]), np.ones(sel.sum())], axis=1)
        coef, *_ = np.linalg.lstsq(X, F[sel], rcond=None)
        h = (coef[0] + 1j * coef[1]) / amp  # F = Re(H) sin + Im(H) cos for u = sin
        mags.append(abs(h))
        phases.append(math.degrees(math.atan2(h.imag, h.real)))
    mags_l = np.abs(h_lumped)
    ph_l = np.degrees(np.angle(h_lumped))
    dmag_db = 20 * np.log10(np.array(mags) / mags_l)
    dph = (np.array(phases) - ph_l + 180) % 360 - 180
    checks.append(Check("frequency response: magnitude", "max_abs_magnitude_difference_dB",
                        float(np.max(np.abs(dmag_db))), FRF_MAG_TOL_DB,
                        f"open loop, torque sine dwell {freqs[0]:g}-{freqs[-1]:g} Hz, {pre_torque} N m pretension",
                        "dB"))
    checks.append(Check("frequency response: phase", "max_abs_phase_difference_deg",
                        float(np.max(np.abs(dph))), FRF_PHASE_TOL_DEG,
                        f"open loop, torque sine dwell {freqs[0]:g}-{freqs[-1]:g} Hz", "deg"))
    info["frequency_response"] = {
        "freqs_hz": freqs.tolist(), "lumped_mag_N_per_Nm": mags_l.tolist(), "lumped_phase_deg": ph_l.tolist(),
        "mujoco_mag_N_per_Nm": list(map(float, mags)), "mujoco_phase_deg": list(map(float, phases)),
        "mag_difference_dB": dmag_db.tolist(), "phase_difference_deg": dph.tolist(),
    }

    # Torso motion (101) with the motor held by a stiff servo around a 300 N pretension.
    rate = 20e3
    f_pre = params.reference.constant_force_n
    t_pre = 2 * r * f_pre
    phi0 = _static_phi(params, t_pre)
    kp, kd = 50.0, 0.05  # N m/rad, N m s/rad: stiff against the springs (ks r^2 = 0.061 N m/rad)
    mk = lambda p: TorqueProgram(p, 1 / rate, lambda t: t_pre, hold_kp=kp, hold_kd=kd, phi_hold=phi0)  # noqa: E731
    lum = _run(params, hold_sc, mk(params), _pretensioned(lumped_factory(params, 1 / rate), t_pre, params),
               rate, 2000)
    oth = _run(mj_params, hold_sc, mk(mj_params),
               _pretensioned(make_plant(mj_params, 1 / rate, **options), t_pre, mj_params), rate, 2000)
    n = min(len(lum.data), len(oth.data))
    checks.append(Check("torso motion, motor held: rope force RMS difference", "rms_force_difference_over_set_force",
                        _rms(lum["force_N"][:n] - oth["force_N"][:n]) / f_pre, FORCE_RMS_FRACTION,
                        f"open loop, torso (101), motor held (kp {kp} N m/rad) at {f_pre:g} N pretension"))
    info["torso_motor_held"] = {"t_s": lum["t_s"][:n].tolist(), "lumped_force_N": lum["force_N"][:n].tolist(),
                                "mujoco_force_N": oth["force_N"][:n].tolist()}
    return checks, info


def _fade_in(t: float, t_ramp: float) -> float:
    return 1.0 if t >= t_ramp else 0.5 * (1.0 - math.cos(math.pi * t / t_ramp))


def _static_phi(params: ParamSet, torque: float) -> float:
    from bws_mj.lumped import static_equilibrium

    return float(static_equilibrium(params.device, torque)[0])


class _pretensioned:
    """Returns a plant wrapper whose reset starts at rest in the static state under a torque.

    Both plants then start without a transient, so the rope stays taut from t = 0. A plant
    other than the lumped one must offer ``set_generalized_state(phi, x_w, phi', x_w')``.
    """

    def __init__(self, plant, torque_nm: float, params: ParamSet):
        self._p = plant
        self.name = plant.name
        self._torque = torque_nm
        self._params = params

    def reset(self, zp0):
        from bws_mj.lumped import static_equilibrium

        self._p.reset(zp0)
        q = static_equilibrium(self._params.device, self._torque, zp0[0])
        state = (q[0], q[1], 0.0, zp0[1] / 2.0)
        if isinstance(self._p, LumpedPlant):
            self._p.x = np.array(state)
        else:
            self._p.set_generalized_state(*state)

    def __getattr__(self, name):
        return getattr(self._p, name)


def closed_loop(params, mj_params, make_plant, options, *, quick: bool, rate_hz: float | None,
                log_rate_hz: float = 1000.0, only: list[tuple[str, str, str]] | None = None,
                ) -> tuple[list[Check], list[dict], dict]:
    """Returns the agreement checks of both controllers x variants x references.

    ``only`` restricts the (reference, controller, compensation) triples run.
    """
    from bws_mj.stability import default_control_rate_hz

    rate = rate_hz or default_control_rate_hz(params)
    dur = 0.3 if quick else 20.0
    checks, infos, runs = [], [], {}
    f_set = params.reference.constant_force_n
    for ref in REFERENCES:
        for ctrl in CONTROLLERS:
            for comp in COMPENSATIONS:
                if only is not None and (ref, ctrl, comp) not in only:
                    continue
                sc = Scenario(ref, comp, dur)
                label = f"closed loop, {ctrl}, {comp} compensation, {ref} reference, {dur:g} s, {rate:g} Hz"
                from controllers.base import make_controller

                lum, oth = _pair(params, mj_params, sc, lambda p, dt, c=ctrl: make_controller(c, p, dt),
                                 make_plant, options, rate, log_rate_hz, name=f"closed_{ref}_{ctrl}_{comp}")
                c, info = _agreement(lum, oth, f_set, label)
                checks += c
                infos.append(info)
                runs[(ref, ctrl, comp)] = (lum, oth)
    return checks, infos, runs


def integrator_check(params: ParamSet, infos: list[dict[str, Any]], runs: dict, rate_hz: float
                     ) -> list[dict[str, Any]]:
    """Returns, for each closed-loop scenario where only the MuJoCo run diverged, when the lumped
    plant diverges if stepped like MuJoCo (semi-implicit Euler at the same step).

    The same time as MuJoCo's points at the integration scheme, not the physics.
    """
    from controllers.base import make_controller

    rows = []
    for (ref, ctrl, comp), (lum, oth) in runs.items():
        if not (lum.metrics["stable"] and not oth.metrics["stable"]):
            continue
        t_div = oth.metrics["simulated_s"]
        sc = Scenario(ref, comp, min(lum.scenario.duration_s, t_div + 1.0))
        dt = 1.0 / rate_hz
        eul = simulate(params, sc, make_controller(ctrl, params, dt), plant=EulerLumpedPlant(params.device, dt),
                       control_rate_hz=rate_hz, progress=False)
        rows.append({"scenario": f"{ctrl}, {comp} compensation, {ref} reference",
                     "mujoco_diverged_at_s": t_div, "lumped_exact_ended": lum.metrics["ended"],
                     "lumped_euler_ended": eul.metrics["ended"],
                     "lumped_euler_diverged_at_s": None if eul.metrics["stable"] else eul.metrics["simulated_s"]})
    return rows


def write_report(out: Path, checks: list[Check], sections: dict[str, Any]) -> dict[str, Any]:
    """Writes report.json and report.md; returns the report."""
    report = {
        "passed": all(c.passed for c in checks),
        "n_checks": len(checks),
        "n_failed": sum(not c.passed for c in checks),
        "checks": [asdict(c) for c in checks],
        **sections,
    }
    write_json(out / "report.json", report)
    lines = ["# Lumped model against the MuJoCo multibody model", "",
             f"{len(checks) - report['n_failed']} of {len(checks)} checks pass.", "",
             "| check | metric | value | tolerance | passed | scenario |", "|---|---|---|---|---|---|"]
    for c in checks:
        v = "n/a" if c.value is None or not math.isfinite(c.value) else f"{c.value:.4g}"
        lines.append(f"| {c.name} | {c.metric} | {v} {c.unit} | {c.tolerance:g} {c.unit} | "
                     f"{'yes' if c.passed else '**NO**'} | {c.scenario} |")
    for title, body in sections.get("markdown", {}).items():
        lines += ["", f"## {title}", "", body]
    (out / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return report


def plot_overlays(out: Path, runs: dict, open_info: dict) -> list[Path]:
    """Writes overlay PNGs (lumped and MuJoCo on the same axes); returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []

    def save(fig, name):
        paths.append(save_figure(fig, out / name))

    cols = (("force_N", "rope force [N]"), ("motor_angle_rad", "motor angle [rad]"),
            ("torque_Nm", "torque [N m]"), ("force_error_N", "force error [N]"))
    for ref in REFERENCES:
        fig, axes = plt.subplots(len(cols), len(CONTROLLERS), figsize=(12, 10), sharex=True, squeeze=False)
        for j, ctrl in enumerate(CONTROLLERS):
            for comp, color in zip(COMPENSATIONS, ("tab:blue", "tab:orange", "tab:green")):
                if (ref, ctrl, comp) not in runs:
                    continue
                lum, oth = runs[(ref, ctrl, comp)]
                for i, (col, lab) in enumerate(cols):
                    ax = axes[i, j]
                    ax.plot(lum["t_s"], lum[col], color=color, lw=1.6, alpha=0.5, label=f"lumped, {comp}")
                    ax.plot(oth["t_s"], oth[col], color=color, lw=0.8, ls="--", label=f"MuJoCo, {comp}")
                    ax.set_ylabel(lab)
                    ax.grid(alpha=0.3)
                    if col == "torque_Nm":
                        ax.set_ylim(-2, 2)
            axes[0, j].set_title(f"{ctrl}, {ref} reference")
            axes[-1, j].set_xlabel("t [s]")
        axes[0, 0].legend(fontsize=7, ncol=2)
        fig.suptitle("Closed loop: lumped (solid, wide) and MuJoCo (dashed) on the same axes; torque clipped to ±2 N m")
        save(fig, f"overlay_closed_loop_{ref}.png")

    fr = open_info.get("frequency_response")
    if fr:
        fig, ax = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
        f = np.array(fr["freqs_hz"])
        fl = np.logspace(np.log10(f[0]), np.log10(f[-1]), 400)
        ax[0].loglog(f, fr["lumped_mag_N_per_Nm"], "o", mfc="none", label="lumped H(jw) at the dwell frequencies")
        ax[0].loglog(f, fr["mujoco_mag_N_per_Nm"], "x", label="MuJoCo, sine dwell")
        ax[1].semilogx(f, fr["lumped_phase_deg"], "o", mfc="none")
        ax[1].semilogx(f, fr["mujoco_phase_deg"], "x")
        if "lumped_curve" in fr:
            ax[0].loglog(fl, fr["lumped_curve"]["mag"], "k-", lw=0.6, label="lumped H(jw)")
            ax[1].semilogx(fl, fr["lumped_curve"]["phase"], "k-", lw=0.6)
        ax[0].set_ylabel("|F / M_Z| [N/(N m)]")
        ax[1].set_ylabel("phase [deg]")
        ax[1].set_xlabel("frequency [Hz]")
        ax[0].legend(fontsize=8)
        for a in ax:
            a.grid(alpha=0.3, which="both")
        fig.suptitle("Open loop: motor torque to rope force")
        save(fig, "overlay_frequency_response.png")
    for key, title in (("torque_step", "Open loop: torque step"), ("torso_motor_held", "Open loop: torso motion, motor held")):
        d = open_info.get(key)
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
        save(fig, f"overlay_{key}.png")
    return paths


#: Each richer effect of the MuJoCo plant: its options and the lumped assumption it breaks.
EFFECTS_STUDY: dict[str, tuple[dict[str, Any], str]] = {
    "trolley-1 mass": ({"trolley1_mass": True},
                       "the reduced inertia I_Z already holds trolley 1 (here m_1 r^2 is added on top)"),
    "screw and rail friction": ({"friction": True}, "only viscous losses b_Z, b_s (no Coulomb friction)"),
    "rope slack (tension only)": ({"rope_slack": True}, "the rope is a linear two-sided spring (pushes when slack)"),
    "rope damping": ({"rope_damping": True}, "the rope is purely elastic"),
    "servo torque limit": ({"torque_limit": True}, "the servo delivers any torque"),
    "force-sensor noise": ({"force_noise": True}, "the rope force is measured exactly"),
    "force-sensor quantization": ({"force_quantization": True}, "the rope force is measured with infinite resolution"),
    "one-sample measurement delay": ({"measurement_delay": True}, "measurements are instantaneous"),
    "compliant patient": ({"compliant": True}, "the torso follows z_p(t) whatever the rope force (kinematic)"),
}
#: The MuJoCo plant with every lumped assumption holding (two-sided rope: never slack).
LUMPED_ASSUMPTIONS: dict[str, Any] = {"rope_slack": False}
#: The two MuJoCo configurations of the validity envelope: the mechanical effects with the
#: paper's kinematic torso, and the same with the compliant patient. Sensor and actuator
#: artefacts and the assumed friction magnitudes are left out: they do not follow the gait.
ENVELOPES: dict[str, dict[str, Any]] = {
    "kinematic torso": {"trolley1_mass": True, "rope_slack": True, "rope_damping": True},
    "compliant patient": {"trolley1_mass": True, "rope_slack": True, "rope_damping": True, "compliant": True},
}


def effects_study(params: ParamSet, make_plant, *, quick: bool, rate_hz: float, label: str,
                  controllers: tuple[str, ...] = CONTROLLERS, seed: int = 0) -> list[dict[str, Any]]:
    """Returns, per effect and controller, the force error with the effect on vs off.

    Scenario: constant set force, partial compensation (the paper's experimental variant).
    """
    from controllers.base import make_controller

    # Table 1 gains need ~500 kHz: 8 s (3 strides after the 5 s start) keeps the full report
    # to minutes; practical rates run the paper's 20 s.
    dur, w0 = (2.0, 1.0) if quick else ((8.0, 5.0) if rate_hz > 1e4 else (20.0, 5.0))
    sc = Scenario("constant", "partial", dur, window_start_s=w0)
    dt = 1.0 / rate_hz
    rows = []
    base: dict[str, RunResult] = {}
    for ctrl in controllers:
        tag = f"effects_{rate_hz:g}Hz_{ctrl}"
        lum = _run(params, sc, make_controller(ctrl, params, dt), lumped_factory(params, dt), rate_hz, 1000,
                   f"{tag}_lumped")
        base[ctrl] = _run(params, sc, make_controller(ctrl, params, dt),
                          make_plant(params, dt, seed=seed, **LUMPED_ASSUMPTIONS), rate_hz, 1000,
                          f"{tag}_mujoco_baseline")
        rows.append({"effect": "none (lumped assumptions hold)", "breaks": "-", "controller": ctrl,
                     "lumped": _err(lum), "mujoco": _err(base[ctrl]), "change_max_force_error_N": 0.0,
                     "scenario": _label(sc, params, rate_hz, label)})
    for name, (opts, breaks) in EFFECTS_STUDY.items():
        for ctrl in controllers:
            run = _run(params, sc, make_controller(ctrl, params, dt),
                       make_plant(params, dt, seed=seed, **{**LUMPED_ASSUMPTIONS, **opts}), rate_hz, 1000,
                       f"effects_{rate_hz:g}Hz_{ctrl}_{name}")
            e, b = _err(run), _err(base[ctrl])
            change = (None if e["max_force_error_N"] is None or b["max_force_error_N"] is None
                      else e["max_force_error_N"] - b["max_force_error_N"])
            rows.append({"effect": name, "breaks": breaks, "controller": ctrl, "mujoco": e,
                         "baseline_mujoco": b, "change_max_force_error_N": change,
                         "scenario": _label(sc, params, rate_hz, label)})
    return rows


def _label(sc: Scenario, params: ParamSet, rate_hz: float, label: str) -> str:
    w0, w1 = sc.evaluation_window(params)
    return (f"{label}, {sc.reference} 300 N, {sc.compensation} compensation, {sc.duration_s:g} s at "
            f"{rate_hz:g} Hz, errors over t = {w0:g}-{w1:g} s")


def _err(r: RunResult) -> dict[str, Any]:
    m = r.metrics
    return {k: m[k] for k in ("stable", "max_force_error_N", "rms_force_error_N", "min_rope_force_N",
                              "max_abs_torque_window_Nm")}


def envelope(params: ParamSet, make_plant, *, quick: bool, rate_hz: float, effects: dict[str, Any],
             name: str, controller: str = "model-based", seed: int = 0) -> dict[str, Any]:
    """Returns the grid of lumped vs MuJoCo maximum force error over torso amplitude and stride rate."""
    from controllers.base import make_controller

    p2p = np.array([0.01, 0.035, 0.06]) if quick else np.linspace(0.01, 0.06, 6)
    freqs = np.array([0.5, 1.5]) if quick else np.linspace(0.5, 1.5, 5)
    ratio = params.torso.peak_to_peak_m() / params.torso.amplitude_m
    dur, w0 = (4.0, 2.0) if quick else (9.0, 5.0)
    dt = 1.0 / rate_hz
    cells = []
    for a in p2p:
        for f in freqs:
            p = params.replace({"torso": {"amplitude_m": float(a / ratio), "stride_frequency_hz": float(f)}})
            sc = Scenario("constant", "partial", dur, window_start_s=w0)
            tag = f"envelope_{name}_{100 * a:.1f}cm_{f:g}Hz"
            lum = _run(p, sc, make_controller(controller, p, dt), lumped_factory(p, dt), rate_hz, 500,
                       f"{tag}_lumped")
            mj = _run(p, sc, make_controller(controller, p, dt), make_plant(p, dt, seed=seed, **effects),
                      rate_hz, 500, f"{tag}_mujoco")
            el, em = lum.metrics["max_force_error_N"], mj.metrics["max_force_error_N"]
            rel = abs(el - em) / em if (el is not None and em not in (None, 0.0) and mj.metrics["stable"]) else None
            cells.append({"peak_to_peak_m": float(a), "stride_frequency_hz": float(f),
                          "lumped_max_force_error_N": el, "mujoco_max_force_error_N": em,
                          "mujoco_stable": mj.metrics["stable"], "mujoco_min_rope_force_N": mj.metrics["min_rope_force_N"],
                          "relative_difference": rel,
                          "within": bool(rel is not None and rel <= ENVELOPE_FRACTION)})
    return {"name": name, "controller": controller, "compensation": "partial", "rate_hz": rate_hz,
            "mujoco_effects": effects, "fraction": ENVELOPE_FRACTION,
            "window_s": [w0, dur], "cells": cells,
            "peak_to_peak_m": p2p.tolist(), "stride_frequency_hz": freqs.tolist()}


def plot_envelope(out: Path, env: dict[str, Any]) -> Path:
    """Writes the validity-envelope map; returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = np.array(env["peak_to_peak_m"]) * 100
    f = np.array(env["stride_frequency_hz"])
    grid = np.full((len(a), len(f)), np.nan)
    for c in env["cells"]:
        i = int(np.argmin(abs(a - c["peak_to_peak_m"] * 100)))
        j = int(np.argmin(abs(f - c["stride_frequency_hz"])))
        grid[i, j] = np.nan if c["relative_difference"] is None else 100 * c["relative_difference"]
    fig, ax = plt.subplots(figsize=(7, 5))
    im = ax.pcolormesh(f, a, grid, shading="nearest", cmap="RdYlGn_r", vmin=0, vmax=4 * 100 * env["fraction"])
    for c in env["cells"]:
        txt = "diverged" if not c["mujoco_stable"] else (
            "n/a" if c["relative_difference"] is None else f"{100 * c['relative_difference']:.1f}%")
        ax.text(c["stride_frequency_hz"], c["peak_to_peak_m"] * 100, txt + (" ✓" if c["within"] else ""),
                ha="center", va="center", fontsize=8)
    fig.colorbar(im, label="|lumped - MuJoCo| / MuJoCo max force error [%]")
    ax.set_xlabel("stride frequency [Hz]")
    ax.set_ylabel("torso excursion, peak to peak [cm]")
    ax.set_title(f"Validity envelope, {env['name']} (✓: within {100 * env['fraction']:g} %)\n"
                 f"{env['controller']}, partial, {env['rate_hz']:g} Hz", fontsize=10)
    return save_figure(fig, out / f"envelope_{env['name'].replace(' ', '_')}.png")


def practical_params() -> ParamSet:
    """Returns Table 1 with the shipped 2 kHz gain set (bws_mj/gainsets/rate_2khz.toml)."""
    from importlib import resources

    from bws_mj.params import load_params

    return load_params(Path(str(resources.files("bws_mj") / "gainsets" / "rate_2khz.toml")))


PRACTICAL_RATE_HZ = 2000.0


def _closed_loop_note(infos: list[dict[str, Any]]) -> str:
    stopped = [i for i in infos if i["lumped"]["ended"] != "completed" or i["mujoco"]["ended"] != "completed"]
    text = "Both plants with the same controller; a run that did not complete says when it stopped."
    if not stopped:
        return text + " Every run completed."
    text += " Runs that stopped early: " + "; ".join(i["scenario"] for i in stopped) + "."
    if all("adaptive, none compensation" in i["scenario"] for i in stopped):
        text += (" Without torso compensation the paper's adaptive law runs close to the sampled "
                 "stability limit at this rate: a_hat_4 drifts down (`bws reproduce`, claim 4) and a_hat_6 "
                 "swings widely each stride (large gamma_6); with Table 1 gains even the lumped run diverges "
                 "just after 20 s. Where one plant diverges much earlier than the other, the two runs agree "
                 "until a peak of a_hat_6 and part there; in such a marginal loop the integration "
                 "scheme decides: the table below steps the lumped plant like MuJoCo (semi-implicit "
                 "Euler) to tell that apart from a difference of physics.")
    return text


def _integrator_markdown(rows: list[dict[str, Any]]) -> str:
    if not rows:
        return ""
    lines = ["", "", "Integration scheme or physics? The lumped plant of the same scenario, stepped by "
             "semi-implicit Euler at the control period as MuJoCo steps (EulerLumpedPlant):", "",
             "| scenario | MuJoCo diverged at [s] | lumped, exact ZOH | lumped, semi-implicit Euler |",
             "|---|---|---|---|"]
    for r in rows:
        e = ("diverged at %.4f s" % r["lumped_euler_diverged_at_s"]) if r["lumped_euler_diverged_at_s"] else r["lumped_euler_ended"]
        lines.append(f"| {r['scenario']} | {r['mujoco_diverged_at_s']:.4f} | {r['lumped_exact_ended']} | {e} |")
    return "\n".join(lines)


def _closed_loop_markdown(infos: list[dict[str, Any]]) -> str:
    fmt = lambda v: "n/a" if v is None else f"{v:.3g}"  # noqa: E731

    def run(r):
        end = "" if r["ended"] == "completed" else f" **{r['ended']} at {r['simulated_s']:.3f} s**"
        return f"{fmt(r['max_force_error_N'])} / {fmt(r['rms_force_error_N'])}{end}"

    lines = ["| scenario | RMS force difference [N] | RMS angle difference / range | lumped max / RMS F error [N] | MuJoCo max / RMS F error [N] |",
             "|---|---|---|---|---|"]
    for i in infos:
        ratio = (i["rms_angle_difference_rad"] / i["motor_angle_range_rad"]
                 if i["motor_angle_range_rad"] else None)
        lines.append(f"| {i['scenario']} | {fmt(i['rms_force_difference_N'])} | {fmt(ratio)} | "
                     f"{run(i['lumped'])} | {run(i['mujoco'])} |")
    return "\n".join(lines)


def _effects_markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| effect | lumped assumption it breaks | controller | stable | max \\|F error\\| [N] | change vs MuJoCo baseline [N] | RMS F error [N] | min F [N] |",
             "|---|---|---|---|---|---|---|---|"]
    fmt = lambda v: "n/a" if v is None else f"{v:.3g}"  # noqa: E731
    for r in rows:
        e = r["mujoco"]
        lines.append(f"| {r['effect']} | {r['breaks']} | {r['controller']} | {'yes' if e['stable'] else '**no**'} | "
                     f"{fmt(e['max_force_error_N'])} | {fmt(r['change_max_force_error_N'])} | "
                     f"{fmt(e['rms_force_error_N'])} | {fmt(e['min_rope_force_N'])} |")
    return "\n".join(lines)


def _envelope_markdown(env: dict[str, Any]) -> str:
    f = env["stride_frequency_hz"]
    head = "| peak to peak [cm] \\\\ stride [Hz] | " + " | ".join(f"{x:g}" for x in f) + " |"
    lines = [f"**{env['name']}.** Lumped prediction of the maximum force error against the MuJoCo plant with "
             f"{', '.join(k for k, v in env['mujoco_effects'].items() if v)}; {env['controller']}, "
             f"partial compensation, {env['rate_hz']:g} Hz, window t = {env['window_s'][0]:g}-{env['window_s'][1]:g} s. "
             f"Each cell: lumped / MuJoCo max |F error| [N], relative difference, ✓ within {100 * env['fraction']:g} %.",
             "", head, "|" + "---|" * (len(f) + 1)]
    for a in env["peak_to_peak_m"]:
        cells = [c for c in env["cells"] if c["peak_to_peak_m"] == a]
        row = []
        for c in cells:
            if c["relative_difference"] is None:
                row.append("MuJoCo diverged" if not c["mujoco_stable"] else "n/a")
            else:
                row.append(f"{c['lumped_max_force_error_N']:.3g} / {c['mujoco_max_force_error_N']:.3g}, "
                           f"{100 * c['relative_difference']:.1f} %{' ✓' if c['within'] else ''}")
        lines.append(f"| {100 * a:.1f} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def run_validation(out: Path, *, quick: bool = False, params: ParamSet | None = None,
                   mujoco_params: ParamSet | None = None, make_plant: PlantFactory = mujoco_factory,
                   progress: Callable[[str], None] | None = None, seed: int = 0,
                   mcap: bool = True) -> dict[str, Any]:
    """Runs every study, writes report.md, report.json and the plots; returns the report.

    ``params`` drives the lumped plant and the controllers (Table 1 by default);
    ``mujoco_params`` the MuJoCo plant (the same by default; a test breaks it on purpose).
    The closed-loop, effect and envelope runs are saved under DIR/runs/ (metrics.json,
    timeseries.csv and, unless ``mcap`` is False, run.mcap); the open-loop sine dwells, logged
    at up to 100 kHz for the fit, are not.
    """
    out = prepare_out_dir(out)
    _SAVE.update(dir=out / "runs", mcap=mcap, n=0)
    try:
        return _run_validation(out, quick=quick, params=params, mujoco_params=mujoco_params,
                               make_plant=make_plant, progress=progress, seed=seed)
    finally:
        _SAVE.update(dir=None, n=0)


def _run_validation(out, *, quick, params, mujoco_params, make_plant, progress, seed) -> dict[str, Any]:
    params = params or ParamSet()
    mj_params = mujoco_params or params
    say = progress or (lambda s: None)
    from bws_mj.stability import default_control_rate_hz

    rate = default_control_rate_hz(params)
    say("open loop: torque step, frequency response, torso with the motor held")
    ol_checks, ol_info = open_loop(params, mj_params, make_plant, LUMPED_ASSUMPTIONS, quick=quick)
    say("closed loop: 2 controllers x 3 variants x 2 references on both plants")
    cl_checks, cl_infos, runs = closed_loop(params, mj_params, make_plant, LUMPED_ASSUMPTIONS, quick=quick,
                                            rate_hz=rate)
    integ = integrator_check(params, cl_infos, runs, rate)
    prac = practical_params().replace({"device": asdict(mj_params.device)}) if mujoco_params else practical_params()
    say("effects of the richer MuJoCo model")
    eff_rows = effects_study(prac, make_plant, quick=quick, rate_hz=PRACTICAL_RATE_HZ,
                             label="2 kHz gain set (rate_2khz.toml)", controllers=("model-based",), seed=seed)
    if not quick:
        eff_rows += effects_study(params, make_plant, quick=quick, rate_hz=rate,
                                  label="Table 1 gains", seed=seed)
    say("validity envelopes over torso amplitude and stride frequency")
    envs = [envelope(prac, make_plant, quick=quick, rate_hz=PRACTICAL_RATE_HZ, effects=e, name=n, seed=seed)
            for n, e in ENVELOPES.items()]
    figures = plot_overlays(out, runs, ol_info) + [plot_envelope(out, e) for e in envs]
    fr = ol_info["frequency_response"]
    checks = ol_checks + cl_checks
    md = {
        "Set-up": (
            f"Both plants run the same controller objects in the same loop. Closed-loop agreement: Table 1 "
            f"gains at {rate:g} Hz, {'0.3' if quick else '20'} s per scenario, MuJoCo plant with the lumped "
            f"assumptions holding ({LUMPED_ASSUMPTIONS}: kinematic torso, no friction, two-sided massless rope, "
            "no trolley-1 mass beyond I_Z). Tolerances: RMS difference of rope force <= 1 % of the set force and "
            "of motor angle <= 1 % of its range. Open loop: torque step 0.3 N m; torque sine dwell "
            f"{fr['freqs_hz'][0]:g}-{fr['freqs_hz'][-1]:g} Hz around 0.4 N m pretension against the lumped H(jw) "
            f"(magnitude <= {FRF_MAG_TOL_DB} dB, phase <= {FRF_PHASE_TOL_DEG} deg); torso motion with the motor "
            "held by a stiff servo at 300 N." + (" **Quick mode: short horizons.**" if quick else "")),
        "Closed-loop agreement": (_closed_loop_note(cl_infos) + "\n\n" + _closed_loop_markdown(cl_infos)
                                  + _integrator_markdown(integ)),
        "Frequency response (motor torque to rope force)": "\n".join(
            ["| f [Hz] | lumped \\|H\\| [N/(N m)] | MuJoCo \\|H\\| | diff [dB] | lumped phase [deg] | MuJoCo phase | diff [deg] |",
             "|---|---|---|---|---|---|---|"]
            + [f"| {f:g} | {ml:.4g} | {mm:.4g} | {dm:.3f} | {pl:.2f} | {pm:.2f} | {dp:.2f} |"
               for f, ml, mm, dm, pl, pm, dp in zip(fr["freqs_hz"], fr["lumped_mag_N_per_Nm"], fr["mujoco_mag_N_per_Nm"],
                                                     fr["mag_difference_dB"], fr["lumped_phase_deg"], fr["mujoco_phase_deg"],
                                                     fr["phase_difference_deg"])]),
        "Where the lumped model breaks": (
            "Each effect of the MuJoCo plant switched on alone against the MuJoCo baseline with the lumped "
            "assumptions holding; the first rows give the lumped plant itself. Scenario: constant 300 N, partial "
            "compensation (the paper's experimental variant). " + ("" if not quick else "Quick mode: 2 kHz gain set only.")
            + "\n\n" + _effects_markdown(eff_rows)),
        "Validity envelope": "\n\n".join(_envelope_markdown(e) for e in envs),
        "Figures": "\n".join(f"![{p.stem}]({p.name})" for p in figures),
    }
    report = write_report(out, checks, {
        "quick": quick, "control_rate_hz": rate, "closed_loop": cl_infos,
        "frequency_response": fr, "effects": eff_rows, "envelopes": envs, "integrator_check": integ,
        "figures": [p.name for p in figures], "markdown": md,
    })
    return report
