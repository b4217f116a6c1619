"""Returns the fall study: a patient whose legs give way, with and without fall arrest.

Beyond the paper (its Section 9 names the need): on the MuJoCo plant with the compliant
patient, the legs give way at ``multibody.fall_at_s``. The paper's controller holds the set
force and nothing else; :class:`controllers.fall_arrest.FallArrestController` locks the
rope once the harness has dropped ``safety.fall_threshold_m`` below its walking baseline.
Both runs are scored on the torso's drop below its gait path after the fall starts, the
rope force (peak, and slack time), and the torque.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from analysis.plotting import pyplot, save_figure
from analysis.report import markdown, na, table, verdict_cell, write_report
from bws_mj.loop import RunResult, default_rate_hz
from bws_mj.params import DEFAULTS, ParamSet
from bws_mj.results import prepare_out_dir
from bws_mj.runner import run_and_save
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from controllers import make_controller
from controllers.fall_arrest import FallArrestController


def score(run: RunResult, fall_at_s: float) -> dict[str, Any]:
    """Returns the fall metrics of one run (after the fall starts).

    The slack time counts the log rows whose rope force is below
    ``run.params.safety.slack_force_n``.
    """
    t = run["t_s"]
    sel = t >= fall_at_s
    drop = run["torso_z_ref_m"][sel] - run["torso_z_m"][sel]
    f = run["force_N"][sel]
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    last = t >= t[-1] - 1.0
    return {
        "ended": run.metrics["ended"],
        "verdict": run.metrics["verdict"],
        "reasons": run.metrics["reasons"],
        "max_drop_below_gait_m": float(np.max(drop)) if drop.size else None,
        "drop_last_second_mean_m": float(np.mean((run["torso_z_ref_m"] - run["torso_z_m"])[last])),
        "drop_last_second_range_m": float(np.ptp(run["torso_z_m"][last])),
        "max_rope_force_N": float(np.max(f)) if f.size else None,
        "slack_time_s": float(np.sum(f < run.params.safety.slack_force_n) * dt),
        "max_abs_torque_after_fall_Nm": float(np.max(np.abs(run["torque_Nm"][sel]))) if f.size else None,
    }


def run_study(params: ParamSet, out: Path, *, controller: str = "model-based",
              rate_hz: float | None = None, duration_s: float = 8.0, mcap: bool = True,
              viz_rate_hz: float | None = None) -> dict[str, Any]:
    """Runs the fall with and without the supervisor; writes safety.json, safety.md, safety.png.

    ``rate_hz`` None: the default rate of the gains (their design rate, see
    :func:`bws_mj.loop.default_rate_hz`). ``viz_rate_hz``: rate of the 3D scene in each
    run.mcap (None: ``bws_mj.mcap.VIZ_RATE_HZ``).
    """
    if rate_hz is None:
        rate_hz = default_rate_hz(params, controller)
    out = prepare_out_dir(out)
    fall_at = params.multibody.fall_at_s
    sc = Scenario("constant", "partial", duration_s)
    dt = 1.0 / rate_hz
    runs: dict[str, RunResult] = {}
    tripped = tripped_by = None
    for label in ("paper controller", "with fall arrest"):
        ctrl = (make_controller(controller, params, dt) if label == "paper controller"
                else FallArrestController(params, dt, controller))
        runs[label] = run_and_save(
            RunSpec.of(params, sc, ctrl, plant="mujoco", control_rate_hz=rate_hz, mcap=mcap,
                       plant_options={"fall": True}, log_rate_hz=DEFAULTS.run.log_rate_hz, viz_rate_hz=viz_rate_hz),
            out=out / label.replace(" ", "_"),
        )
        if isinstance(ctrl, FallArrestController):
            tripped, tripped_by = ctrl.tripped_at_s, ctrl.tripped_by
    scores = {k: score(r, fall_at) for k, r in runs.items()}
    scores["with fall arrest"]["locked_at_s"] = tripped
    scores["with fall arrest"]["tripped_by"] = tripped_by
    mb, sp = params.multibody, params.safety
    summary: dict[str, Any] = {
        "scenario": (f"MuJoCo plant, compliant patient of {mb.torso_mass_kg:g} kg, legs give way at "
                     f"{fall_at:g} s over {mb.fall_duration_s:g} s (leg force x {mb.fall_leg_force_fraction:g}); "
                     f"{controller}, partial compensation, constant {params.reference.constant_force_n:g} N, "
                     f"{rate_hz:g} Hz, {duration_s:g} s"),
        "threshold_m": sp.fall_threshold_m,
        "runs": scores,
    }
    _plot(out / "safety.png", runs, fall_at, tripped)
    lines = ["# Fall study", "", summary["scenario"] + ".", ""]
    lines += table(
        ("run", "ended", "verdict", "max drop below gait path", "mean drop, last 1 s",
         "torso range, last 1 s",
         "max rope force", "slack time", "max \\|torque\\| after fall", "locked at"),
        [(k, s["ended"], verdict_cell(s), na(s["max_drop_below_gait_m"] * 100, unit=" cm"),
          na(s["drop_last_second_mean_m"] * 100, unit=" cm"), na(s["drop_last_second_range_m"] * 100, unit=" cm"),
          na(s["max_rope_force_N"], unit=" N"), na(s["slack_time_s"], unit=" s"),
          na(s["max_abs_torque_after_fall_Nm"], unit=" N m"), na(s.get("locked_at_s"), unit=" s"))
         for k, s in scores.items()],
    )
    lines += ["", ("The supervisor locks the motor once the harness height estimated from the motor angle and "
              "rope force falls faster than the gait's largest downward speed (learnt over the last "
              "stride) or sinks below the gait's trough, and reels in the stretch the patient's weight "
              f"adds; the drop below the gait path must stay within {100 * sp.fall_threshold_m:g} cm "
              f"(Andago's default); tripped by: {tripped_by}. See controllers/fall_arrest.py."), "",
              "![fall study](safety.png)"]
    write_report(out, "safety", summary, markdown(lines))
    return summary


def _plot(path: Path, runs: dict[str, RunResult], fall_at: float, tripped: float | None) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for (label, r), color in zip(runs.items(), ("tab:red", "tab:blue")):
        ax[0].plot(r["t_s"], 100 * r["torso_z_m"], color=color, lw=0.9, label=label)
        ax[1].plot(r["t_s"], r["force_N"], color=color, lw=0.9)
        ax[2].plot(r["t_s"], r["torque_Nm"], color=color, lw=0.9)
    r0 = next(iter(runs.values()))
    ax[0].plot(r0["t_s"], 100 * r0["torso_z_ref_m"], "k--", lw=0.7, label="gait path z_p (101)")
    for a in ax:
        a.axvline(fall_at, color="grey", ls=":", lw=1)
        if tripped is not None:
            a.axvline(tripped, color="tab:blue", ls=":", lw=1)
        a.grid(alpha=0.3)
    ax[0].set_ylabel("torso height [cm]")
    ax[1].set_ylabel("rope force [N]")
    ax[2].set_ylabel("torque [N m]")
    ax[2].set_xlabel("t [s]")
    ax[0].legend(fontsize=8)
    fig.suptitle("Legs give way (grey line); fall arrest locks the rope (blue line)")
    save_figure(fig, path)
