"""Returns the reproduction of the paper's Section 7: 2 controllers x 3 variants, the constant
set force of (100) (``reference.constant_force_n``), 20 s by default (the paper's duration).

Writes figures equivalent to Figs. 5-10, ``summary.json`` (one entry per run with its
metrics) and ``summary.md`` (a table, and for each claim of Section 7 whether it holds
here, with the numbers and, where it does not hold, the reason found).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from analysis.plotting import SERIES_STYLES, limit_y, pyplot
from analysis.report import Figures, figure_links, markdown, table, verdict_cell, write_report
from analysis.reproduce_claims import evaluate_claims
from bws_mj.errors import ScenarioError
from bws_mj.loop import RunResult
from bws_mj.mcap.provenance import reproducible
from bws_mj.params import DEFAULTS, ParamSet
from bws_mj.results import prepare_out_dir
from bws_mj.runner import run_and_save
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import COMPENSATIONS, Scenario, torso_series
from controllers import CONTROLLERS

VARIANT_LABEL = {"full": "variant 1 (full)", "partial": "variant 2 (partial)",
                 "none": "variant 3 (none)"}


def run_all(
    params: ParamSet,
    out: Path,
    *,
    duration_s: float = DEFAULTS.run.duration_s,
    control_rate_hz: float | None = None,
    mcap: bool = True,
    progress: Callable[[str], None] | None = None,
) -> dict[tuple[str, str], RunResult]:
    """Returns the six runs of Section 7, each saved under out/<controller>_<variant>/."""
    runs = {}
    for ctrl in CONTROLLERS:
        for comp in COMPENSATIONS:
            if progress:
                progress(f"{ctrl} / {VARIANT_LABEL[comp]}")
            runs[(ctrl, comp)] = run_and_save(
                RunSpec.of(params, Scenario("constant", comp, duration_s), ctrl,
                           control_rate_hz=control_rate_hz, mcap=mcap),
                out=out / f"{ctrl}_{comp}",
            )
    return runs


#: Units of the adaptive estimates a_hat_i, i = 1..8, the entries of a in Eq. (33).
ESTIMATE_UNITS = ("kg m²", "s²", "N m s/rad", "N s/m", "s", "N/m", "1", "kg")
#: The panels of Fig. 10: estimates on one axis share a unit; a_1, a_2, a_3, a_5 differ by
#: orders of magnitude and are drawn relative to their nominal values.
ESTIMATE_PANELS = (((1, 2, 3, 5), True), ((4,), False), ((6,), False), ((7,), False), ((8,), False))


#: The colour and the line style of each variant's series.
_COLORS = {"full": "tab:blue", "partial": "tab:orange", "none": "tab:green"}
_STYLE = {comp: SERIES_STYLES[i] for i, comp in enumerate(COMPENSATIONS)}


def figures(runs: dict[tuple[str, str], RunResult], params: ParamSet) -> list[tuple[str, Any]]:
    """Returns the figures of Figs. 5-10 as (file name, matplotlib figure), not yet saved.

    Series on one axis have distinct styles (:data:`analysis.plotting.SERIES_STYLES`:
    variants 1 and 2 coincide and both show); an axis that leaves part of its lines out says
    which range (:func:`analysis.plotting.limit_y`); every axis has a unit.
    """
    plt = pyplot()
    out: list[tuple[str, Any]] = [_fig05_torso(plt, runs, params)]
    f_set = params.reference.constant_force_n
    out.append(_per_controller(plt, runs, "force_N", "F_l", "N", "Fig. 6 equivalent: rope force",
                               "fig06_rope_force.png", ylim=(0, 1.4 * f_set), ref=True))
    out.append(_per_controller(plt, runs, "torque_Nm", "M_Z", "N m",
                               "Fig. 7 equivalent: total control torque",
                               "fig07_control_torque.png", ylim=(-2, 2)))
    for fig_no, ctrl in ((8, "model-based"), (9, "adaptive")):
        out.append(_tracking_errors(plt, runs, fig_no, ctrl))
    out.append(_fig10_estimates(plt, runs, params))
    return out


def _fig05_torso(plt: Any, runs: dict[tuple[str, str], RunResult],
                 params: ParamSet) -> tuple[str, Any]:
    """Fig. 5: the disturbance."""
    r0 = runs[("model-based", "full")]
    t = r0["t_s"]
    sel = t <= 3.0
    zz = torso_series(t[sel], r0.scenario.vector(params))
    fig, ax = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for i, (lab, unit) in enumerate((("z_p", "m"), ("z_p'", "m/s"), ("z_p''", "m/s²"))):
        ax[i].plot(t[sel], zz[:, i])
        ax[i].set_ylabel(f"{lab} [{unit}]")
        ax[i].grid(alpha=0.3)
    ax[0].set_title("Fig. 5 equivalent: torso motion, Eq. (101) (derivatives consistent with z_p)")
    ax[-1].set_xlabel("t [s]")
    return ("fig05_torso_motion.png", fig)


def _per_controller(plt: Any, runs: dict[tuple[str, str], RunResult], col: str, ylabel: str,
                    unit: str, title: str, name: str, ylim: tuple[float, float] | None = None,
                    ref: bool = False) -> tuple[str, Any]:
    """Figs. 6 and 7: column ``col`` of each variant, a panel per controller."""
    fig, ax = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for i, ctrl in enumerate(CONTROLLERS):
        for comp in COMPENSATIONS:
            r = runs[(ctrl, comp)]
            ax[i].plot(r["t_s"], r[col], color=_COLORS[comp], label=VARIANT_LABEL[comp],
                       **_STYLE[comp])
        if ref:
            r = runs[(ctrl, "full")]
            ax[i].plot(r["t_s"], r["force_ref_N"], "k:", lw=1.0, label="set force")
        ax[i].set_title(f"({'ab'[i]}) {ctrl}")
        ax[i].set_ylabel(f"{ylabel} [{unit}]")
        ax[i].grid(alpha=0.3)
        if ylim is not None:
            limit_y(ax[i], *ylim, unit)
    ax[0].legend(fontsize=8, loc="center right")
    ax[-1].set_xlabel("t [s]")
    fig.suptitle(title)
    return (name, fig)


def _tracking_errors(plt: Any, runs: dict[tuple[str, str], RunResult], fig_no: int,
                     ctrl: str) -> tuple[str, Any]:
    """Figs. 8 and 9: the force and the motor angle errors of a controller's variants."""
    fig, ax = plt.subplots(2, 1, figsize=(8, 7.5), sharex=True)
    for comp in COMPENSATIONS:
        r = runs[(ctrl, comp)]
        ax[0].plot(r["t_s"], -r["force_error_N"], color=_COLORS[comp],
                   label=VARIANT_LABEL[comp], **_STYLE[comp])
        e_a = r["motor_angle_ref_rad"] - r["motor_angle_rad"]
        ax[1].plot(r["t_s"], e_a, color=_COLORS[comp], **_STYLE[comp])
    ax[0].set_ylabel("e_p = F_d - F [N]")
    limit_y(ax[0], -100, 100, "N", inset=True)
    ax[1].set_ylabel("e_a = φ_d - φ [rad]")
    ax[0].set_title("(a) force error (passive part)")
    ax[1].set_title("(b) motor angle error (active part)")
    for a in ax:
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8, loc="upper right")
    ax[-1].set_xlabel("t [s]")
    fig.suptitle(f"Fig. {fig_no} equivalent: tracking errors, {ctrl}")
    return (f"fig{fig_no:02d}_tracking_errors_{ctrl.replace('-', '_')}.png", fig)


def _fig10_estimates(plt: Any, runs: dict[tuple[str, str], RunResult],
                     params: ParamSet) -> tuple[str, Any]:
    """Fig. 10: the adaptive estimates of variant 3, a panel per unit (ESTIMATE_PANELS)."""
    r = runs[("adaptive", "none")]
    a_true = params.device.a_vector()
    fig, axs = plt.subplots(3, 2, figsize=(10, 9), sharex=True)
    for k, (a, (idx, relative)) in enumerate(zip(axs.flat, ESTIMATE_PANELS)):
        for j, i in enumerate(idx):
            y = r[f"a_hat_{i}"] / a_true[i - 1] if relative else r[f"a_hat_{i}"]
            st = SERIES_STYLES[j] if len(idx) > 1 else {"lw": 0.9}
            a.plot(r["t_s"], y, label=f"â{i}", **st)
        lab = f"({'abcde'[k]})"
        if relative:
            a.set_title(f"{lab} estimates / nominal (â_i / a_i)")
            a.set_ylabel("â_i / a_i [1]")
            a.legend(fontsize=8)
        else:
            (i,) = idx
            a.set_title(f"{lab} â{i}")
            a.set_ylabel(f"â{i} [{ESTIMATE_UNITS[i - 1]}]")
        a.grid(alpha=0.3)
    axs.flat[-1].set_visible(False)
    axs.flat[-3].xaxis.set_tick_params(labelbottom=True)  # above the hidden panel
    for a in (axs.flat[-2], axs.flat[-3]):
        a.set_xlabel("t [s]")
    fig.suptitle("Fig. 10 equivalent: adaptive estimates, variant 3 (no compensation)")
    return ("fig10_estimates_variant3.png", fig)


def _plot(runs: dict[tuple[str, str], RunResult], params: ParamSet, out: Path) -> list[Path]:
    saved = Figures(out, dpi=110)
    for name, fig in figures(runs, params):
        saved.save(fig, name)
    return saved.paths


def _fmt(v: Any, nd: int = 3) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{nd}g}" if abs(v) >= 1e4 or (v != 0 and abs(v) < 1e-3) else f"{v:.{nd}f}"
    return str(v)


def write_summary(
    runs: dict[tuple[str, str], RunResult], params: ParamSet, out: Path, figures: list[Path]
) -> dict[str, Any]:
    """Writes summary.json and summary.md; returns the summary."""
    claims = evaluate_claims(runs, params)
    entries: list[dict[str, Any]] = []
    for (ctrl, comp), r in runs.items():
        entries.append({"controller": ctrl, "compensation": comp, "dir": f"{ctrl}_{comp}",
                        "metrics": r.metrics})
    any_run = next(iter(runs.values()))
    f_set = params.reference.constant_force_n
    summary = {
        "scenario": (f"Section 7: constant {f_set:g} N (Eq. 100), torso motion (101), "
                     f"{any_run.scenario.duration_s:g} s, lumped plant"),
        "control_rate_hz": any_run.metrics["control_rate_hz"],
        "runs": entries,
        "claims": claims,
        "figures": [p.name for p in figures],
        "parameters": params.to_dict(),
    }

    w0, w1 = any_run.metrics["evaluation_window_s"]
    lines = [
        "# Reproduction of Section 7 (Gembalczyk et al., Sensors 2021)",
        "",
        (f"Lumped plant (Eq. 1), Table 1 parameters and gains, constant set force "
        f"{f_set:g} N (Eq. 100), torso motion (101), "
        f"{any_run.scenario.duration_s:g} s, control rate "
        f"{any_run.metrics['control_rate_hz']:g} Hz "
        "(the project's stable default for the Table 1 gains, `bws stability`). "
        f"Errors are over the evaluation window t = {w0:g}-{w1:g} s; the minimum rope force over "
        f"t > 0.05 s; torques over the whole run (the {f_set:g} N step error at t = 0 gives the "
        "peak) and over the window."),
        "",
    ]
    lines += table(
        ("controller", "variant", "stable", "verdict", "max \\|F error\\| [N]", "RMS F error [N]", "min F [N]",
         "max \\|M_Z\\| run [N m]", "max \\|M_Z\\| window [N m]", "wall [s]"),
        [(e["controller"], VARIANT_LABEL[e["compensation"]], _fmt(m["stable"]), verdict_cell(m),
          _fmt(m["max_force_error_N"]),
          _fmt(m["rms_force_error_N"]), _fmt(m["min_rope_force_N"]), _fmt(m["max_abs_torque_Nm"]),
          _fmt(m["max_abs_torque_window_Nm"]), _fmt(reproducible(m).get("wall_time_s"), 2))
         for e in entries for m in (e["metrics"],)],
    )
    lines += ["", "## Claims of Section 7", ""]
    for c in claims:
        lines.append(f"### {'HOLDS' if c['holds'] else 'DOES NOT HOLD'}: {c['claim']}")
        lines.append("")
        lines.append(f"Criterion: {c['criterion']}.")
        lines.append("")
        lines.append("```")
        lines.append(_numbers_text(c["numbers"]))
        lines.append("```")
        if c.get("note"):
            lines.append("")
            lines.append(f"Note: {c['note']}.")
        lines.append("")
    lines += ["## Figures", ""] + figure_links(figures)
    write_report(out, "summary", summary, markdown(lines))
    return summary


def _numbers_text(d: Any, indent: int = 0) -> str:
    pad = "  " * indent
    if isinstance(d, dict):
        rows = []
        for k, v in d.items():
            if isinstance(v, dict):
                rows.append(f"{pad}{k}:")
                rows.append(_numbers_text(v, indent + 1))
            else:
                rows.append(f"{pad}{k}: {_fmt(v, 4)}")
        return "\n".join(rows)
    return f"{pad}{_fmt(d)}"


def reproduce(
    params: ParamSet,
    out: Path,
    *,
    duration_s: float = DEFAULTS.run.duration_s,
    control_rate_hz: float | None = None,
    mcap: bool = True,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Runs Section 7 and writes its figures and summaries under out; returns the summary.

    A duration that ends before the evaluation window starts is refused (ScenarioError):
    the claims are judged on the window's errors.
    """
    win0, _ = Scenario("constant", "full", duration_s).evaluation_window(params)
    if duration_s <= win0:
        raise ScenarioError(
            f"--duration {duration_s:g} s ends before the evaluation window starts "
            f"(reference.constant_window_start_s = {win0:g} s); valid: a duration > {win0:g} s "
            "(the paper's Section 7: 20 s)"
        )
    out = prepare_out_dir(out)
    runs = run_all(params, out, duration_s=duration_s, control_rate_hz=control_rate_hz, mcap=mcap,
                   progress=progress)
    figures = _plot(runs, params, out)
    return write_summary(runs, params, out, figures)
