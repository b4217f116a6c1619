"""Returns the reproduction of the paper's Section 7: 2 controllers x 3 variants, the constant
set force of (100) (``reference.constant_force_n``), 20 s by default (the paper's duration).

Writes figures equivalent to Figs. 5-10, ``summary.json`` (one entry per run with its
metrics) and ``summary.md`` (a table, and for each claim of Section 7 whether it holds
here, with the numbers and, where it does not hold, the reason found).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from analysis.plotting import SERIES_STYLES, limit_y, pyplot, range_text
from analysis.report import Figures, figure_links, markdown, table, verdict_cell, write_report
from bws_mj.errors import ScenarioError
from bws_mj.loop import RunResult
from bws_mj.mcap.provenance import reproducible
from bws_mj.params import ParamSet
from bws_mj.results import prepare_out_dir
from bws_mj.runner import run_and_save
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import COMPENSATIONS, Scenario
from controllers import CONTROLLERS

VARIANT_LABEL = {"full": "variant 1 (full)", "partial": "variant 2 (partial)",
                 "none": "variant 3 (none)"}
#: "Nearly identical" (claim 1): RMS difference of the force traces over the window, as a
#: fraction of the set force.
IDENTICAL_RMS_FRACTION = 0.01
#: "Estimates stay bounded" (claim 4): every |a_hat_i| stays below this multiple of
#: max(|a_i|, |a_hat_i(0)|), and finite.
BOUNDED_FACTOR = 10.0


def run_all(
    params: ParamSet,
    out: Path,
    *,
    duration_s: float = 20.0,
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


def _window_mask(r: RunResult) -> np.ndarray:
    w0, w1 = r.metrics["evaluation_window_s"]
    t = r["t_s"]
    return (t >= w0) & (t <= w1)


def evaluate_claims(
    runs: dict[tuple[str, str], RunResult], params: ParamSet
) -> list[dict[str, Any]]:
    """Returns one record per claim of Section 7: claim, holds (bool), numbers, reason."""
    claims = []
    f_set = params.reference.constant_force_n

    # Claim 1: variants 1 and 2 nearly identical, for each controller.
    nums = {}
    ok = True
    for ctrl in CONTROLLERS:
        a, b = runs[(ctrl, "full")], runs[(ctrl, "partial")]
        n = min(len(a.data), len(b.data))
        m = _window_mask(a)[:n]
        diff = a["force_N"][:n][m] - b["force_N"][:n][m]
        rms = float(np.sqrt(np.mean(diff**2))) if diff.size else math.nan
        nums[ctrl] = {
            "rms_force_difference_N": rms,
            "max_force_error_full_N": a.metrics["max_force_error_N"],
            "max_force_error_partial_N": b.metrics["max_force_error_N"],
        }
        ok &= bool(np.isfinite(rms) and rms <= IDENTICAL_RMS_FRACTION * f_set)
    claims.append({
        "claim": "Variants 1 (full) and 2 (partial compensation) give nearly identical rope force",
        "criterion": (f"RMS difference of the force traces over the window <= "
                      f"{IDENTICAL_RMS_FRACTION:.0%} of the set force "
                      f"({IDENTICAL_RMS_FRACTION * f_set:g} N), each controller"),
        "holds": ok,
        "numbers": nums,
    })

    # Claim 2: the rope stays taut.
    mins = {f"{c}/{v}": runs[(c, v)].metrics["min_rope_force_N"]
            for c in CONTROLLERS for v in COMPENSATIONS}
    ok = all(v is not None and v > 0 for v in mins.values())
    claims.append({
        "claim": "The rope stays taut (F > 0 for t > 0)",
        "criterion": "minimum rope force for t > 0.05 s is > 0 N in every run",
        "holds": ok,
        "numbers": {"min_rope_force_N": mins},
    })

    # Claim 3: adaptive better without compensation.
    mb, ad = runs[("model-based", "none")].metrics, runs[("adaptive", "none")].metrics
    ok = (
        mb["stable"] and ad["stable"] and ad["rms_force_error_N"] is not None
        and ad["rms_force_error_N"] < mb["rms_force_error_N"]
        and ad["max_force_error_N"] < mb["max_force_error_N"]
    )
    r_ad = runs[("adaptive", "none")]
    m = _window_mask(r_ad)
    t, e = r_ad["t_s"][m], r_ad["force_error_N"][m]
    half = t < (t[0] + t[-1]) / 2 if t.size else m
    trend = {
        "adaptive_rms_first_half_N": float(np.sqrt(np.mean(e[half] ** 2))) if t.size else None,
        "adaptive_rms_second_half_N": float(np.sqrt(np.mean(e[~half] ** 2))) if t.size else None,
    }
    # 1 - RMS_adaptive / RMS_model-based: positive where the adaptive controller does better,
    # negative where it does worse; None only where a run has no RMS error (diverged).
    gain = None
    if mb["rms_force_error_N"] and ad["rms_force_error_N"] is not None:
        gain = 1 - ad["rms_force_error_N"] / mb["rms_force_error_N"]
    reason3 = None
    if not ok and mb["stable"] and ad["stable"]:
        a_hat_end = r_ad.metrics.get("final_estimates") or [math.nan] * 8
        a0 = params.device.a_vector() * params.adaptation.initial_estimate_ratio
        a4, a6 = r_ad["a_hat_4"], r_ad["a_hat_6"]
        reason3 = (
            "in variant 3 the torso terms (a8 z''/2 + a4 z'/2 + a6 z/2 of (A9)) are absent from "
            "the regressor, so no estimate can represent the disturbance; the adaptation, driven "
            f"by s, moves a_hat_4 from {a0[3]:.4g} to {a_hat_end[3]:.4g} N s/m (over the run "
            f"{range_text(float(a4.min()), float(a4.max()), 'N s/m')}) and a_hat_6 from "
            f"{a0[5]:.4g} to {a_hat_end[5]:.4g} N/m, swinging over "
            f"{range_text(float(a6.min()), float(a6.max()), 'N/m')} (Fig. 10), instead of "
            "reducing the error (RMS first half "
            f"{trend['adaptive_rms_first_half_N']:.3g} N, second half "
            f"{trend['adaptive_rms_second_half_N']:.3g} N); "
            "the paper's initial estimates are not given (here a_hat(0) = "
            f"{params.adaptation.initial_estimate_ratio:g} a), and `bws stability` shows the "
            "sensitivity to them"
        )
    claims.append({
        "claim": ("Without compensation (variant 3) the adaptive controller does better than "
                  "the model-based one"),
        "criterion": "adaptive has lower RMS and lower maximum force error over the window",
        "holds": bool(ok),
        "numbers": {
            "model_based": {k: mb[k] for k in ("max_force_error_N", "rms_force_error_N")},
            "adaptive": {k: ad[k] for k in ("max_force_error_N", "rms_force_error_N")},
            "relative_rms_improvement": gain,
            **trend,
        },
        "note": reason3,
    })

    # Claim 4: estimates stay bounded.
    a_true = params.device.a_vector()
    a0 = a_true * params.adaptation.initial_estimate_ratio
    nums = {}
    ok = True
    for comp in COMPENSATIONS:
        r = runs[("adaptive", comp)]
        ah = np.stack([r[f"a_hat_{i}"] for i in range(1, 9)], axis=1)
        bound = BOUNDED_FACTOR * np.maximum(np.abs(a_true), np.abs(a0))
        finite = bool(np.all(np.isfinite(ah)))
        within = bool(finite and np.all(np.abs(ah) <= bound))
        ok &= within and r.metrics["stable"]
        # a_hat_4 divides the set velocity (A9): report its trend and projected zero crossing.
        tt, a4 = r["t_s"], ah[:, 3]
        sel = tt >= min(params.reference.constant_window_start_s, tt[-1] / 2)
        slope = float(np.polyfit(tt[sel], a4[sel], 1)[0]) if sel.sum() > 2 else math.nan
        cross = float(tt[-1] + a4[-1] / -slope) if slope < 0 else None
        if cross is not None and cross > 10 * tt[-1]:
            cross = None  # no drift worth naming within ten run lengths
        # The sampled loop with the estimates frozen where the run ended (bws_mj.stability).
        rho_end = None
        if finite:
            from bws_mj.stability import sampled_map

            J = sampled_map(params, "adaptive", r.metrics["control_rate_hz"], estimates=ah[-1])
            lam = np.linalg.eigvals(J)
            fast = lam[np.abs(lam - 1.0) > 0.01]  # leave out the slow poles at -Lambda, -k_s/b_s
            rho_end = float(np.max(np.abs(fast))) if fast.size else None
        nums[comp] = {
            "fast_mode_radius_at_final_estimates": rho_end,
            "max_ratio_to_bound": float(np.max(np.abs(ah) / bound)) if finite else None,
            "a_hat_4_final": float(a4[-1]),
            "a_hat_4_slope_per_s": slope,
            "a_hat_4_projected_zero_s": cross,
            "stable": r.metrics["stable"],
            "verdict": r.metrics["verdict"],
        }
    reason = None
    drift = [c for c in COMPENSATIONS if nums[c]["a_hat_4_projected_zero_s"] is not None]
    if drift:
        reason = (
            "bounded over the run, but a_hat_4 (= b_s, which (A9) divides by) drifts down "
            "linearly in "
            + ", ".join(f"{c} ({nums[c]['a_hat_4_slope_per_s']:.2f} N s/m per s, zero at "
                        f"~{nums[c]['a_hat_4_projected_zero_s']:.0f} s)" for c in drift)
            + "; nothing in (A11) stops it (docs/paper_notes.md), so boundedness is not guaranteed "
            "for longer runs"
        )
        near = [c for c in drift if (nums[c]["fast_mode_radius_at_final_estimates"] or 0) > 0.99]
        if near:
            reason += (
                ". Well before zero the sampled loop itself gives way: with the estimates frozen "
                "where the run ended, the radius of its fast modes is "
                + ", ".join(f"{nums[c]['fast_mode_radius_at_final_estimates']:.4f} ({c})"
                            for c in near)
                + " at this control rate (1 is the stability limit), so a slightly longer run "
                "diverges (try `bws simulate --controller adaptive --compensation none "
                "--duration 22`; `bws stability --adaptive-safety` finds the floor of a_hat_4 at "
                "which that happens)"
            )
    claims.append({
        "claim": "Parameter estimates remain bounded (Fig. 10)",
        "criterion": (f"every a_hat_i finite and |a_hat_i| <= {BOUNDED_FACTOR:g} x "
                      "max(|a_i|, |a_hat_i(0)|) over the run"),
        "holds": bool(ok),
        "numbers": nums,
        "note": reason,
    })
    return claims


#: Units of the adaptive estimates a_hat_i, i = 1..8, the entries of a in Eq. (33).
ESTIMATE_UNITS = ("kg m²", "s²", "N m s/rad", "N s/m", "s", "N/m", "1", "kg")
#: The panels of Fig. 10: estimates on one axis share a unit; a_1, a_2, a_3, a_5 differ by
#: orders of magnitude and are drawn relative to their nominal values.
ESTIMATE_PANELS = (((1, 2, 3, 5), True), ((4,), False), ((6,), False), ((7,), False), ((8,), False))


def figures(runs: dict[tuple[str, str], RunResult], params: ParamSet) -> list[tuple[str, Any]]:
    """Returns the figures of Figs. 5-10 as (file name, matplotlib figure), not yet saved.

    Series on one axis have distinct styles (:data:`analysis.plotting.SERIES_STYLES`:
    variants 1 and 2 coincide and both show); an axis that leaves part of its lines out says
    which range (:func:`analysis.plotting.limit_y`); every axis has a unit.
    """
    plt = pyplot()
    out: list[tuple[str, Any]] = []
    colors = {"full": "tab:blue", "partial": "tab:orange", "none": "tab:green"}
    style = {comp: SERIES_STYLES[i] for i, comp in enumerate(COMPENSATIONS)}

    # Fig. 5: the disturbance.
    r0 = runs[("model-based", "full")]
    t = r0["t_s"]
    from bws_mj.scenarios import torso_series

    sel = t <= 3.0
    zz = torso_series(t[sel], r0.scenario.vector(params))
    fig, ax = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for i, (lab, unit) in enumerate((("z_p", "m"), ("z_p'", "m/s"), ("z_p''", "m/s²"))):
        ax[i].plot(t[sel], zz[:, i])
        ax[i].set_ylabel(f"{lab} [{unit}]")
        ax[i].grid(alpha=0.3)
    ax[0].set_title("Fig. 5 equivalent: torso motion, Eq. (101) (derivatives consistent with z_p)")
    ax[-1].set_xlabel("t [s]")
    out.append(("fig05_torso_motion.png", fig))

    def per_controller(col, ylabel, unit, title, name, ylim=None, ref=False):
        fig, ax = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
        for i, ctrl in enumerate(CONTROLLERS):
            for comp in COMPENSATIONS:
                r = runs[(ctrl, comp)]
                ax[i].plot(r["t_s"], r[col], color=colors[comp], label=VARIANT_LABEL[comp],
                           **style[comp])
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
        out.append((name, fig))

    f_set = params.reference.constant_force_n
    per_controller("force_N", "F_l", "N", "Fig. 6 equivalent: rope force", "fig06_rope_force.png",
                   ylim=(0, 1.4 * f_set), ref=True)
    per_controller("torque_Nm", "M_Z", "N m", "Fig. 7 equivalent: total control torque",
                   "fig07_control_torque.png", ylim=(-2, 2))

    for fig_no, ctrl in ((8, "model-based"), (9, "adaptive")):
        fig, ax = plt.subplots(2, 1, figsize=(8, 7.5), sharex=True)
        for comp in COMPENSATIONS:
            r = runs[(ctrl, comp)]
            ax[0].plot(r["t_s"], -r["force_error_N"], color=colors[comp],
                       label=VARIANT_LABEL[comp], **style[comp])
            e_a = r["motor_angle_ref_rad"] - r["motor_angle_rad"]
            ax[1].plot(r["t_s"], e_a, color=colors[comp], **style[comp])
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
        out.append((f"fig{fig_no:02d}_tracking_errors_{ctrl.replace('-', '_')}.png", fig))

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
    out.append(("fig10_estimates_variant3.png", fig))
    return out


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
    duration_s: float = 20.0,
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
