"""Returns the closed-loop study of ``bws validate``: both controllers x three compensation
variants x both references on both plants, where the lumped assumptions hold; the
agreement checks, the integration-scheme check of runs only MuJoCo lost, the overlays and
the markdown.
"""

from __future__ import annotations

import math
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from analysis.plotting import limit_y, pyplot
from analysis.report import Figures, na, table, verdict_cell
from analysis.validate.common import Check, EulerLumpedPlant, PlantFactory, rms, submit_pair
from bws_mj.loop import RunResult
from bws_mj.params import DEFAULTS, ParamSet
from bws_mj.runner import RunStore
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import COMPENSATIONS, REFERENCES, Scenario, compensation_text
from bws_mj.stability import default_control_rate_hz
from controllers import CONTROLLERS, make_controller

#: The closed-loop runs of a scenario, by (reference, controller, compensation).
Runs = dict[tuple[str, str, str], tuple[RunResult, RunResult]]
#: Metrics of each run quoted in report.json.
RUN_METRICS = ("stable", "verdict", "reasons", "ended", "simulated_s", "max_force_error_N",
               "rms_force_error_N")


def duration_s(*, quick: bool) -> float:
    """Returns the simulated time [s] of each closed-loop scenario."""
    return 0.3 if quick else DEFAULTS.run.duration_s


def window_start_s(*, quick: bool) -> float | None:
    """Returns the start [s] of the window each plant's force errors are scored over: in
    quick mode from 0.1 s to the end (the start of the rise, the only part 0.3 s holds:
    the scenarios' own windows start at 5 s and later), else None (the scenario's own)."""
    return 0.1 if quick else None


def agreement(
    lum: RunResult, oth: RunResult, params: ParamSet, label: str
) -> tuple[list[Check], dict[str, Any]]:
    """Returns the agreement checks of one scenario's pair of runs and its numbers."""
    vp = params.validation
    f_set = params.reference.constant_force_n
    n = min(len(lum.data), len(oth.data))
    df = lum["force_N"][:n] - oth["force_N"][:n]
    da = lum["motor_angle_rad"][:n] - oth["motor_angle_rad"][:n]
    ang = lum["motor_angle_rad"][:n]
    rng = float(np.ptp(ang)) if n else math.nan
    checks = [
        Check(
            f"{label}: rope force RMS difference",
            "rms_force_difference_over_set_force",
            rms(df) / f_set,
            vp.force_rms_fraction,
            label,
        ),
        Check(
            f"{label}: motor angle RMS difference",
            "rms_angle_difference_over_range",
            rms(da) / rng if rng > 0 else math.nan,
            vp.angle_rms_fraction,
            label,
        ),
    ]
    stable_both = lum.metrics["stable"] and oth.metrics["stable"]
    checks.append(
        Check(
            f"{label}: both runs stable", "unstable_runs", 0.0 if stable_both else 1.0, 0.0, label
        )
    )
    info = {
        "scenario": label,
        "rms_force_difference_N": rms(df),
        "rms_angle_difference_rad": rms(da),
        "motor_angle_range_rad": rng,
        "lumped": {k: lum.metrics[k] for k in RUN_METRICS},
        "mujoco": {k: oth.metrics[k] for k in RUN_METRICS},
    }
    return checks, info


def closed_loop(
    params: ParamSet,
    mj_params: ParamSet,
    make_plant: PlantFactory,
    options: dict[str, Any],
    *,
    quick: bool,
    rate_hz: float | None,
    store: RunStore,
    log_rate_hz: float = DEFAULTS.run.log_rate_hz,
    only: list[tuple[str, str, str]] | None = None,
) -> tuple[list[Check], list[dict[str, Any]], Runs]:
    """Returns the agreement checks of both controllers x variants x references, their
    numbers and the runs; each pair saved in ``store`` as closed_REF_CTRL_COMP.

    ``rate_hz`` None: the gains' default rate. ``only`` restricts the (reference,
    controller, compensation) triples run.
    """
    pending = submit_closed_loop(params, mj_params, make_plant, options, quick=quick,
                                 rate_hz=rate_hz, store=store, log_rate_hz=log_rate_hz, only=only)
    return closed_loop_results(params, pending)


#: The submitted closed-loop runs: (triple, label, lumped handle, other handle) each.
Pending = list[tuple[tuple[str, str, str], str, Any, Any]]


def submit_closed_loop(
    params: ParamSet,
    mj_params: ParamSet,
    make_plant: PlantFactory,
    options: dict[str, Any],
    *,
    quick: bool,
    rate_hz: float | None,
    store: RunStore,
    log_rate_hz: float = DEFAULTS.run.log_rate_hz,
    only: list[tuple[str, str, str]] | None = None,
) -> Pending:
    """Returns the handles of :func:`closed_loop`'s runs, submitted to ``store`` in its order."""
    rate = rate_hz or default_control_rate_hz(params)
    dur = duration_s(quick=quick)
    pending: Pending = []
    for ref in REFERENCES:
        for ctrl in CONTROLLERS:
            for comp in COMPENSATIONS:
                if only is not None and (ref, ctrl, comp) not in only:
                    continue
                sc = Scenario(ref, comp, dur, window_start_s=window_start_s(quick=quick))
                label = (
                    f"closed loop, {ctrl}, {compensation_text(comp)}, {ref} reference, {dur:g} s, "
                    f"{rate:g} Hz"
                )
                lum, oth = submit_pair(
                    store,
                    params,
                    mj_params,
                    sc,
                    partial(make_controller, ctrl),
                    make_plant,
                    options,
                    rate,
                    log_rate_hz,
                    name=f"closed_{ref}_{ctrl}_{comp}",
                )
                pending.append(((ref, ctrl, comp), label, lum, oth))
    return pending


def closed_loop_results(
    params: ParamSet, pending: Pending
) -> tuple[list[Check], list[dict[str, Any]], Runs]:
    """Returns :func:`closed_loop`'s checks, numbers and runs from its submitted runs."""
    checks: list[Check] = []
    infos: list[dict[str, Any]] = []
    runs: Runs = {}
    for key, label, lum_h, oth_h in pending:
        lum, oth = lum_h.result(), oth_h.result()
        c, info = agreement(lum, oth, params, label)
        checks += c
        infos.append(info)
        runs[key] = (lum, oth)
    return checks, infos, runs


def integrator_check(
    params: ParamSet, runs: Runs, rate_hz: float, store: RunStore | None = None
) -> list[dict[str, Any]]:
    """Returns, for each closed-loop scenario where only the MuJoCo run diverged, when the lumped
    plant diverges if stepped like MuJoCo (semi-implicit Euler at the same step).

    The same time as MuJoCo's points at the integration scheme, not the physics. The runs
    are not saved; ``store`` (its executor) makes them (default: here, one after another).
    """
    store = store or RunStore(None)
    todo = []
    for (ref, ctrl, comp), (lum, oth) in runs.items():
        if not (lum.metrics["stable"] and not oth.metrics["stable"]):
            continue
        t_div = oth.metrics["simulated_s"]
        sc = Scenario(ref, comp, min(lum.scenario.duration_s, t_div + 1.0))
        dt = 1.0 / rate_hz
        handle = store.submit(
            RunSpec.of(params, sc, control_rate_hz=rate_hz, log_rate_hz=DEFAULTS.run.log_rate_hz),
            make_controller=partial(make_controller, ctrl, params, dt),
            make_plant=partial(EulerLumpedPlant, params.device, dt),
        )
        todo.append((ref, ctrl, comp, t_div, lum, handle))
    rows = []
    for ref, ctrl, comp, t_div, lum, handle in todo:
        eul = handle.result()
        rows.append(
            {
                "scenario": f"{ctrl}, {compensation_text(comp)}, {ref} reference",
                "mujoco_diverged_at_s": t_div,
                "lumped_exact_ended": lum.metrics["ended"],
                "lumped_euler_ended": eul.metrics["ended"],
                "lumped_euler_diverged_at_s": None
                if eul.metrics["stable"]
                else eul.metrics["simulated_s"],
            }
        )
    return rows


def closed_loop_setup(
    params: ParamSet, options: dict[str, Any], *, rate_hz: float, quick: bool
) -> str:
    """Returns the closed-loop sentences of the report's set-up."""
    vp = params.validation
    w0 = window_start_s(quick=quick)
    window = (
        f" (quick mode: each plant's force errors over t = {w0:g}-{duration_s(quick=quick):g} s, "
        "the start of the rise, not the settled windows of the full report)"
        if w0 is not None else ""
    )
    return (
        f"Closed-loop agreement: Table 1 gains at {rate_hz:g} Hz, {duration_s(quick=quick):g} s "
        f"per scenario{window}, MuJoCo plant with the lumped assumptions holding ({options}: "
        "kinematic torso, no friction, two-sided massless rope, no trolley-1 mass beyond I_Z). "
        "Tolerances: "
        f"RMS difference of rope force <= {100 * vp.force_rms_fraction:g} % of the set force and "
        f"of motor angle <= {100 * vp.angle_rms_fraction:g} % of its range."
    )


def closed_loop_note(infos: list[dict[str, Any]]) -> str:
    """Returns the text above the closed-loop table: which runs stopped early, and why."""
    stopped = [
        i
        for i in infos
        if i["lumped"]["ended"] != "completed" or i["mujoco"]["ended"] != "completed"
    ]
    text = "Both plants with the same controller; a run that did not complete says when it stopped."
    if not stopped:
        return text + " Every run completed."
    text += " Runs that stopped early: " + "; ".join(i["scenario"] for i in stopped) + "."
    if all(f"adaptive, {compensation_text('none')}" in i["scenario"] for i in stopped):
        text += (
            " Without torso compensation the paper's adaptive law runs close to the sampled "
            "stability limit at this rate: a_hat_4 drifts down (`bws reproduce`, claim 4) and "
            "a_hat_6 swings widely each stride (large gamma_6); with Table 1 gains even the "
            "lumped run diverges just after 20 s. Where one plant diverges much earlier than the "
            "other, the two runs agree until a peak of a_hat_6 and part there; in such a marginal "
            "loop the integration scheme decides: the table below steps the lumped plant like "
            "MuJoCo (semi-implicit Euler) to tell that apart from a difference of physics."
        )
    return text


def closed_loop_markdown(infos: list[dict[str, Any]]) -> str:
    """Returns the closed-loop table: differences and each plant's force errors."""

    def run(r: dict[str, Any]) -> str:
        end = "" if r["ended"] == "completed" else f" **{r['ended']} at {r['simulated_s']:.3f} s**"
        verdict = f", verdict {verdict_cell(r, reasons=False)}"
        if r["max_force_error_N"] is None and r["rms_force_error_N"] is None:
            return "no errors: the run ended before its window" + end + verdict
        return f"{na(r['max_force_error_N'])} / {na(r['rms_force_error_N'])}{end}{verdict}"

    rows = []
    for i in infos:
        ratio = (
            i["rms_angle_difference_rad"] / i["motor_angle_range_rad"]
            if i["motor_angle_range_rad"]
            else None
        )
        rows.append(
            (
                i["scenario"],
                na(i["rms_force_difference_N"]),
                na(ratio),
                run(i["lumped"]),
                run(i["mujoco"]),
            )
        )
    return "\n".join(
        table(
            (
                "scenario",
                "RMS force difference [N]",
                "RMS angle difference / range",
                "lumped max / RMS F error [N], verdict",
                "MuJoCo max / RMS F error [N], verdict",
            ),
            rows,
        )
    )


def integrator_markdown(rows: list[dict[str, Any]]) -> str:
    """Returns the integration-scheme table (empty when no run needed it), led by two blank "
    "lines."""
    if not rows:
        return ""
    cells = []
    for r in rows:
        e = (
            f"diverged at {r['lumped_euler_diverged_at_s']:.4f} s"
            if r["lumped_euler_diverged_at_s"]
            else r["lumped_euler_ended"]
        )
        cells.append(
            (r["scenario"], f"{r['mujoco_diverged_at_s']:.4f}", r["lumped_exact_ended"], e)
        )
    intro = (
        "Integration scheme or physics? The lumped plant of the same scenario, stepped by "
        "semi-implicit Euler at the control period as MuJoCo steps (EulerLumpedPlant):"
    )
    return "\n".join(
        ["", "", intro, ""]
        + table(
            (
                "scenario",
                "MuJoCo diverged at [s]",
                "lumped, exact ZOH",
                "lumped, semi-implicit Euler",
            ),
            cells,
        )
    )


def plot_closed_loop(figures: Figures, runs: Runs) -> list[Path]:
    """Writes one overlay per reference (lumped and MuJoCo on the same axes); returns the paths."""
    plt = pyplot()
    paths = []
    cols = (
        ("force_N", "rope force [N]"),
        ("motor_angle_rad", "motor angle [rad]"),
        ("torque_Nm", "torque [N m]"),
        ("force_error_N", "force error [N]"),
    )
    for ref in REFERENCES:
        fig, axes = plt.subplots(
            len(cols), len(CONTROLLERS), figsize=(12, 10), sharex=True, squeeze=False
        )
        for j, ctrl in enumerate(CONTROLLERS):
            for comp, color in zip(COMPENSATIONS, ("tab:blue", "tab:orange", "tab:green")):
                if (ref, ctrl, comp) not in runs:
                    continue
                lum, oth = runs[(ref, ctrl, comp)]
                for i, (col, lab) in enumerate(cols):
                    ax = axes[i, j]
                    ax.plot(
                        lum["t_s"],
                        lum[col],
                        color=color,
                        lw=1.6,
                        alpha=0.5,
                        label=f"lumped, {comp}",
                    )
                    ax.plot(
                        oth["t_s"], oth[col], color=color, lw=0.8, ls="--", label=f"MuJoCo, {comp}"
                    )
                    ax.set_ylabel(lab)
                    ax.grid(alpha=0.3)
            for i, (col, _) in enumerate(cols):
                if col == "torque_Nm":  # the t = 0 step needs kN m: noted with its range
                    limit_y(axes[i, j], -2, 2, "N m")
            axes[0, j].set_title(f"{ctrl}, {ref} reference")
            axes[-1, j].set_xlabel("t [s]")
        axes[0, 0].legend(fontsize=7, ncol=2)
        fig.suptitle(
            "Closed loop: lumped (solid, wide) and MuJoCo (dashed) on the same axes"
        )
        paths.append(figures.save(fig, f"overlay_closed_loop_{ref}.png"))
    return paths
