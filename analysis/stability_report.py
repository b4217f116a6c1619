"""Returns the stability report of `bws stability`: markdown, JSON and PNG plots.

Sections: continuous eigenvalues (with an independent finite-difference check), the
sampled loop at the control rate, the minimum stable rate (bisection, cross-checked by
simulation just above and just below it), Lyapunov functions along simulated runs of
both controllers, and optionally the shipped gain sets and the adaptive-safety study.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from analysis import adaptive_safety as ads, gain_design as gd, gain_design_mujoco as gdm, lyapunov
from analysis.gain_design import (
    RADIUS_TARGET,
    design_rates_hz,
    evaluate_all,
    load_gainset,
    paper_structure_gainset_names,
    paper_structure_limit,
    run as gd_run,
)
from analysis.gain_design_mujoco import evaluate_mujoco
from analysis.report import markdown, table, write_report
from analysis.stability_plots import plot_all
from bws_mj import stability as st
from bws_mj.loop import default_rate_hz, simulate
from bws_mj.params import DEFAULTS, ParamSet
from bws_mj.results import prepare_out_dir
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

#: Rates of the simulation cross-check, relative to the bracket of the minimum rate.
CHECK_ABOVE, CHECK_BELOW = 1.05, 0.95
CHECK_DURATION_S = 0.2
CHECK_MAX_DURATION_S = 20.0
#: A cross-check run "settles" when |s_p| at its end is below this fraction of its peak
#: (the fast modes that decide stability have decayed; the slow -Lambda modes need not).
SETTLED_SP_FRACTION = 1e-3
LYAPUNOV_AFTER_S = 0.05
#: Length [s] of the start run logged at every control period.
LYAPUNOV_START_S = 0.005
#: The controllers whose Lyapunov functions (73) and (90) the paper states.
PAPER_CONTROLLERS = ("model-based", "adaptive")


def continuous_section(params: ParamSet, controller: str) -> dict[str, Any]:
    """Returns the continuous eigenvalues, modal table and the independent check."""
    ctl = controller if controller in ("model-based", "adaptive") else "model-based"
    A = st.continuous_matrix(params, ctl)
    ev = st.continuous_eigenvalues(params, ctl)
    a_ctrl = st._controller_a(params, ctl, None)
    scales = np.array([1e-3, 1e-6, 1e-3, 1e-6, 1e-3])
    J = st.finite_difference_jacobian(
        lambda x: st.closed_loop_rhs(0.0, x, params, estimates=a_ctrl), np.zeros(5), scales
    )
    ev_fd = np.linalg.eigvals(J)
    a_sorted, b_sorted = np.sort_complex(ev), np.sort_complex(ev_fd)
    rel = float(np.max(np.abs(a_sorted - b_sorted) / np.maximum(np.abs(a_sorted), 1e-12)))
    return {
        "controller_analysed": ctl,
        "note": ("force-integral: continuous analysis of its model-based core (Lambda_i = 0)"
                 if ctl != controller else ""),
        "labels": list(st.CONTINUOUS_LABELS),
        "matrix": A.tolist(),
        "eigenvalues_per_s": [[float(v.real), float(v.imag)] for v in a_sorted],
        "modes": st.modal_table(ev),
        "predicted_poles_exact_model": st.predicted_continuous_poles(params),
        "finite_difference_eigenvalues_per_s": [[float(v.real), float(v.imag)] for v in b_sorted],
        "max_relative_difference": rel,
    }


def sampled_section(params: ParamSet, controller: st.ControllerSpec, rate_hz: float) -> dict[str, Any]:
    """Returns the sampled eigenvalues at ``rate_hz``, their continuous equivalents, radius."""
    ev = st.sampled_eigenvalues(params, controller, rate_hz)
    rho = float(np.max(np.abs(ev)))
    eq = st.equivalent_continuous(ev, rate_hz)
    return {
        "control_rate_hz": rate_hz,
        "spectral_radius": rho,
        "stable": rho < 1.0,
        "eigenvalues_z": [[float(z.real), float(z.imag), float(abs(z))] for z in ev],
        "equivalent_continuous_per_s": [[float(v.real), float(v.imag)] for v in eq],
        # The keys name the design procedure's radius target (analysis.gain_design).
        "margin_0p98_all_eigenvalues": rho <= RADIUS_TARGET,
        "lambda_needed_for_0p98_per_s": -math.log(RADIUS_TARGET) * rate_hz,
    }


def minimum_rate_section(
    params: ParamSet, controller: st.ControllerSpec, *, check: bool = True,
    run: Callable[..., Any] | None = None,
) -> dict[str, Any]:
    """Returns the bracket of the minimum stable rate and the simulation cross-check.

    Constant 300 N without torso motion (the free response), at CHECK_ABOVE x the stable end and CHECK_BELOW x
    the unstable end, each run long enough for its slowest mode (from the radius): the first must stay bounded with |s_p| at the end below
    SETTLED_SP_FRACTION of its peak, the second must diverge (metrics["stable"] False).
    """
    lo, hi = st.stable_rate_bracket(params, controller)
    out: dict[str, Any] = {
        "unstable_hz": lo, "stable_hz": hi, "minimum_stable_rate_hz": hi,
        "radius_at_unstable": st.spectral_radius(params, controller, lo) if lo > 0 else None,
        "radius_at_stable": st.spectral_radius(params, controller, hi),
    }
    if check and lo > 0:
        runner = run or (lambda p, sc, c, rate: simulate(
            RunSpec.of(p, sc, c, control_rate_hz=rate, log_rate_hz=DEFAULTS.run.log_rate_hz),
            progress=False,
        ))
        f_above, f_below = CHECK_ABOVE * hi, CHECK_BELOW * lo
        rho_above = st.spectral_radius(params, controller, f_above)
        rho_below = st.spectral_radius(params, controller, f_below)
        # Long enough for the slowest mode to decay by SETTLED_SP_FRACTION (above) and for
        # the growing one to pass the divergence limits (below), at least CHECK_DURATION_S.
        dur_above = float(np.clip(3.0 * math.log(1 / SETTLED_SP_FRACTION) / -math.log(rho_above)
                                  / f_above, CHECK_DURATION_S, CHECK_MAX_DURATION_S))
        dur_below = float(np.clip(3.0 * math.log(1e6) / math.log(rho_below) / f_below,
                                  CHECK_DURATION_S, CHECK_MAX_DURATION_S))
        # No torso motion: the check sees the free response to the 300 N step only.
        still = params.replace({"torso": {"amplitude_m": 0.0}})
        above = runner(still, Scenario("constant", "full", dur_above), controller, f_above)
        below = runner(still, Scenario("constant", "full", dur_below), controller, f_below)
        sp = np.abs(above["s_p_N_per_s"])
        decay = float(sp[-1] / max(sp.max(), 1e-300))
        settled = bool(above.metrics["stable"] and decay <= SETTLED_SP_FRACTION)
        out["check"] = {
            "set_force_N": still.reference.constant_force_n,
            "duration_above_s": dur_above,
            "duration_below_s": dur_below,
            "radius_above": rho_above,
            "radius_below": rho_below,
            "above_rate_hz": f_above,
            "above_stable": bool(above.metrics["stable"]),
            "above_final_force_error_N": float(abs(above["force_error_N"][-1])),
            "above_final_over_peak_s_p": decay,
            "above_settled": settled,
            "below_rate_hz": f_below,
            "below_stable": bool(below.metrics["stable"]),
            "below_diverged_at_s": below.metrics["simulated_s"],
            "agrees": bool(settled and not below.metrics["stable"]),
        }
    return out


def lyapunov_section(
    params: ParamSet, rate_hz: float, *, duration_s: float = 1.0,
    compensations: tuple[str, ...] = ("full", "partial"),
    controllers: tuple[str, ...] = PAPER_CONTROLLERS,
) -> tuple[dict[str, Any], dict[str, dict[str, np.ndarray]]]:
    """Returns the L / L' summaries of the paper's controllers and the series (for plots)."""
    summaries: dict[str, Any] = {}
    series: dict[str, dict[str, np.ndarray]] = {}
    log_rate = min(rate_hz, 50e3)
    for ctl in controllers:
        for comp in compensations:
            r = simulate(
                RunSpec.of(params, Scenario("constant", comp, duration_s), ctl,
                           control_rate_hz=rate_hz, log_rate_hz=log_rate),
                progress=False,
            )
            key = f"{ctl}/{comp}"
            s = lyapunov.lyapunov_series(r)
            series[key] = s
            # The start, logged at every control period (the fast poles act here).
            r0 = simulate(
                RunSpec.of(params, Scenario("constant", comp, LYAPUNOV_START_S), ctl,
                           control_rate_hz=rate_hz, log_rate_hz=rate_hz),
                progress=False,
            )
            summaries[key] = {
                "ended": r.metrics["ended"],
                "log_rate_hz": log_rate,
                "whole_run": lyapunov.summarize(s, after_s=0.0),
                f"after_{LYAPUNOV_AFTER_S:g}s": lyapunov.summarize(s, after_s=LYAPUNOV_AFTER_S),
                "start_every_period": lyapunov.summarize(lyapunov.lyapunov_series(r0), after_s=0.0),
            }
    return summaries, series


def build(
    params: ParamSet,
    controller: str,
    control_rate_hz: float | None,
    out: Path,
    *,
    spec: st.ControllerSpec | None = None,
    lyapunov_duration_s: float = 1.0,
    gainsets: bool = False,
    adaptive_safety: bool = False,
    mujoco: bool = False,
    plots: bool = True,
    design: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Returns the report dict and writes DIR/stability.md, DIR/stability.json and PNGs.

    ``spec`` overrides how the controller is built for the sampled analysis (a factory,
    e.g. a force-integral gain set's, with its Lambda_i); ``controller`` names it.
    ``control_rate_hz`` None: the default rate of the gains (:func:`bws_mj.loop.default_rate_hz`,
    their design rate where they state one). ``design``: what the report records of the
    design (the command's control_rate_source and design_overridden); unless it says
    design_overridden, the Lyapunov runs skip a paper controller the gains were not
    designed for.
    """
    out = prepare_out_dir(out)
    spec = spec if spec is not None else controller
    rate = control_rate_hz or default_rate_hz(params, "model-based")
    rep: dict[str, Any] = {
        "controller": controller,
        "control_rate_hz": rate,
        **(design or {}),
        "gains": params.to_dict()["gains"],
    }
    li = getattr(st.build_controller(spec, params, 1.0 / rate), "lambda_i_per_s2", None)
    if li is not None:
        rep["lambda_i_per_s2"] = li
    rep["continuous"] = continuous_section(params, controller)
    rep["sampled"] = sampled_section(params, spec, rate)
    rep["sampled"]["spectral_radius_with_delay"] = st.spectral_radius(
        params, spec, rate, measurement_delay=True)
    runner = None
    if controller == "force-integral" or callable(spec):
        runner = lambda p, sc, c, f: gd_run(p, sc, c, f)
    rep["minimum_rate"] = minimum_rate_section(params, spec, run=runner)
    series: dict[str, dict[str, np.ndarray]] = {}
    if lyapunov_duration_s > 0:
        series = _lyapunov_runs(rep, params, rate, lyapunov_duration_s,
                                forced=bool((design or {}).get("design_overridden")))
    rep.update(_design_studies(params, gainsets=gainsets, mujoco=mujoco,
                               adaptive_safety=adaptive_safety))
    rep["plots"] = (plot_all(out, rep, params, spec, series, after_s=LYAPUNOV_AFTER_S)
                    if plots else [])
    write_report(out, "stability", rep, to_markdown(rep))
    return rep


def _lyapunov_runs(rep: dict[str, Any], params: ParamSet, rate: float, duration_s: float, *,
                   forced: bool) -> dict[str, dict[str, np.ndarray]]:
    """Adds the Lyapunov section to ``rep`` (the paper controllers the gains were designed
    for, or both where ``forced``); returns the runs' Lyapunov series."""
    ctls = tuple(c for c in PAPER_CONTROLLERS if forced or params.design.allows(c))
    skipped = [c for c in PAPER_CONTROLLERS if c not in ctls]
    if skipped:
        rep["lyapunov_skipped"] = skipped
    rep["lyapunov"], series = lyapunov_section(params, rate, duration_s=duration_s,
                                               controllers=ctls)
    return series


def _design_studies(params: ParamSet, *, gainsets: bool, mujoco: bool,
                    adaptive_safety: bool) -> dict[str, Any]:
    """Returns the optional sections: the shipped gain sets (lumped; on the MuJoCo plant)
    and the adaptive-safety study."""
    studies: dict[str, Any] = {}
    if gainsets:
        studies["gainsets"] = evaluate_all()
        # At the rates the shipped gain sets were designed for.
        studies["paper_structure_limit"] = [paper_structure_limit(f) for f in design_rates_hz()]
    if mujoco:
        studies["mujoco"] = [row for n in paper_structure_gainset_names()
                             for row in evaluate_mujoco(load_gainset(n))]
    if adaptive_safety:
        floor = ads.a4_stability_floor(params)
        studies["adaptive_safety"] = {
            "a4_stability_floor_ns_per_m": floor,
            "projection_floor_1": ads.projection_study(params),
            "projection_floor_1.25x_stability": ads.projection_study(
                params, compensations=("none",), a4_min_ns_per_m=round(1.25 * floor, 1)),
            "initial_estimate_sweep": ads.initial_estimate_sweep(params),
        }
    return studies


def _c(v: list[float]) -> str:
    re, im = v[0], v[1]
    return f"{re:.6g}" if abs(im) < 1e-9 * max(1.0, abs(re)) else f"{re:.6g} {'+' if im >= 0 else '-'} {abs(im):.6g}j"


def summary_lines(rep: dict[str, Any]) -> list[str]:
    """Returns the few lines `bws stability` prints."""
    s, m = rep["sampled"], rep["minimum_rate"]
    lines = [
        f"{rep['controller']}: continuous eigenvalues [1/s]: "
        + ", ".join(_c(v) for v in rep["continuous"]["eigenvalues_per_s"]),
        (f"sampled at {s['control_rate_hz']:g} Hz: spectral radius {s['spectral_radius']:.6f} "
        f"({'stable' if s['stable'] else 'UNSTABLE'}; margin {RADIUS_TARGET:g} {'met' if s['margin_0p98_all_eigenvalues'] else 'not met'})"),
        f"minimum stable rate: {m['stable_hz']:.6g} Hz (unstable at {m['unstable_hz']:.6g} Hz)",
    ]
    if "check" in m:
        c = m["check"]
        lines.append(
            f"simulation check: {c['above_rate_hz']:.6g} Hz {'settles' if c['above_settled'] else 'does NOT settle'}, "
            f"{c['below_rate_hz']:.6g} Hz {'diverges' if not c['below_stable'] else 'does NOT diverge'}"
            f" -> {'agrees' if c['agrees'] else 'DISAGREES'}"
        )
    for key, v in rep.get("lyapunov", {}).items():
        a = v[f"after_{LYAPUNOV_AFTER_S:g}s"]
        lines.append(f"L' along {key}: > 0 on {100 * a['fraction_L_dot_positive']:.1f} % of t >= "
                     f"{LYAPUNOV_AFTER_S:g} s, max {a['max_L_dot_W']:.3g} W")
    for g in rep.get("gainsets", []):
        lines.append(f"gain set {g['name']}: radius {g['spectral_radius']:.4f}, max error "
                     f"{g['max_force_error_after_5s_N']:.3f} N, |torque| {g['max_abs_torque_after_5s_Nm']:.3f} N m "
                     f"after 5 s -> {'meets targets' if g['meets_all'] else 'does NOT meet targets'}")
    return lines


def to_markdown(rep: dict[str, Any]) -> str:
    """Returns the report as markdown."""
    L = [f"# Stability report: {rep['controller']}", ""]
    L += ["Gains: " + ", ".join(f"{k} = {v:g}" for k, v in rep["gains"].items())
          + (f", Lambda_i = {rep['lambda_i_per_s2']:g} 1/s^2" if "lambda_i_per_s2" in rep else ""), ""]
    L += _md_continuous(rep["continuous"])
    L += _md_sampled(rep["sampled"])
    L += _md_minimum_rate(rep["minimum_rate"])
    if "lyapunov" in rep:
        L += _md_lyapunov(rep["lyapunov"])
    if rep.get("lyapunov_skipped"):
        L += ["", (f"Lyapunov runs not made for {' and '.join(rep['lyapunov_skipped'])}: the gains "
              "were not designed for it ([design]; `--force` runs it)."), ""]
    if "gainsets" in rep:
        L += _md_gainsets(rep)
    if "mujoco" in rep:
        L += _md_mujoco(rep["mujoco"])
    if "adaptive_safety" in rep:
        L += _md_adaptive_safety(rep["adaptive_safety"])
    L += ["", "Plots: " + ", ".join(rep.get("plots", []))]
    return markdown(L)


def _md_continuous(c: dict[str, Any]) -> list[str]:
    """Returns the section of the continuous-time loop."""
    L: list[str] = []
    L += ["## Continuous time (lumped plant, Eq. (1), law (A6)-(A8))", ""]
    if c["note"]:
        L += [c["note"], ""]
    L += table(("eigenvalue [1/s]", "natural frequency [Hz]", "damping ratio"),
               [(_c([mode["real_per_s"], mode["imag_rad_per_s"]]), f"{mode['frequency_hz']:.5g}",
                 f"{mode['damping_ratio']:.4f}") for mode in c["modes"]])
    L += ["", "Poles the error dynamics predict for the exact model: "
          + ", ".join(f"{k} = {v:.6g}" for k, v in c["predicted_poles_exact_model"].items()) + ".",
          (f"Independent check (finite-difference Jacobian of `closed_loop_rhs`): max relative "
          f"eigenvalue difference {c['max_relative_difference']:.2e}."), ""]
    return L


def _md_sampled(s: dict[str, Any]) -> list[str]:
    """Returns the section of the sampled loop."""
    L: list[str] = []
    L += [f"## Sampled loop at {s['control_rate_hz']:g} Hz", "",
          (f"Spectral radius {s['spectral_radius']:.6f}: {'stable' if s['stable'] else '**unstable**'}. "
          f"Margin {RADIUS_TARGET:g} on all eigenvalues: {'met' if s['margin_0p98_all_eigenvalues'] else 'not met'} "
          f"(a slow pole -Lambda needs Lambda >= {s['lambda_needed_for_0p98_per_s']:.3g}/s for it). "
          f"With a one-period measurement delay the radius is {s['spectral_radius_with_delay']:.6f}."), ""]
    L += table(("z", "abs(z)", "equivalent continuous [1/s]"),
               [(_c(zz[:2]), f"{zz[2]:.6f}", _c(eq))
                for zz, eq in zip(s["eigenvalues_z"], s["equivalent_continuous_per_s"])])
    return L


def _md_minimum_rate(m: dict[str, Any]) -> list[str]:
    """Returns the section of the minimum stable control rate (and its simulation check)."""
    L: list[str] = []
    L += ["", "## Minimum stable control rate", "",
          f"Bisection: stable at {m['stable_hz']:.6g} Hz (radius {m['radius_at_stable']:.6f}), "
          f"unstable at {m['unstable_hz']:.6g} Hz"
          + (f" (radius {m['radius_at_unstable']:.6f})." if m["radius_at_unstable"] is not None else ".")]
    if "check" in m:
        ck = m["check"]
        L += ["", (f"Simulation ({ck['set_force_N']:g} N step, torso at rest; {ck['duration_above_s']:.3g} s and {ck['duration_below_s']:.3g} s): at {ck['above_rate_hz']:.6g} Hz "
              f"stable={ck['above_stable']}, final abs(s_p)/peak {ck['above_final_over_peak_s_p']:.2e}; at "
              f"{ck['below_rate_hz']:.6g} Hz stable={ck['below_stable']} (ended at {ck['below_diverged_at_s']:.4g} s). "
              f"Agreement: {ck['agrees']}.")]
    return L


def _md_lyapunov(lyapunov: dict[str, Any]) -> list[str]:
    """Returns the section of the Lyapunov functions along simulated runs."""
    L: list[str] = []
    L += ["", "## Lyapunov functions along simulated runs", "",
          ("L = 1/2 s^T M1 s (73) with M1 = diag(a1, a2/2), plus 1/2 a~^T Gamma^-1 a~ (90) for the "
          "adaptive law. The proofs claim L' = -s^T K_D s. The step docs/paper_notes.md "
          "points to "
          "((69)/(86): the actual motor velocity put into the set-velocity equation) leaves the "
          "cross term a4 r s_p (theta_ad' - theta_a'); hidden torso terms add s^T d. Figures for "
          f"t >= {LYAPUNOV_AFTER_S:g} s (the log cannot resolve the first poles, ~4e5/s):"), ""]
    after = [(key, v["ended"], v[f"after_{LYAPUNOV_AFTER_S:g}s"]) for key, v in lyapunov.items()]
    L += table(("run", "ended", "L' > 0 [% of t]", "max L' [W]", "at t [s]", "rms -s^T K_D s [W]",
                "rms cross [W]", "max abs(cross)/abs(claimed)", "rms s^T d [W]", "rms residual [W]"),
               [(key, ended, f"{100 * a['fraction_L_dot_positive']:.2f}", f"{a['max_L_dot_W']:.3g}",
                 f"{a['t_of_max_L_dot_s']:.4g}", f"{a['rms_claimed_W']:.3g}", f"{a['rms_cross_W']:.3g}",
                 f"{a['max_cross_over_claimed']:.3g}", f"{a['rms_disturbance_W']:.3g}",
                 f"{a['rms_residual_W']:.3g}") for key, ended, a in after])
    L += ["", f"The start (first {LYAPUNOV_START_S * 1e3:g} ms, logged every control period):", ""]
    nan = float("nan")
    start = [(key, v["start_every_period"]) for key, v in lyapunov.items()]
    L += table(("run", "L(0) [J]", "L(end) [J]", "L' > 0 [% of t]", "max L' [W]", "rms -s^T K_D s [W]",
                "rms cross [W]", "rms residual [W]"),
               [(key, f"{a['L_start_J']:.6g}", f"{a['L_end_J']:.6g}", f"{100 * a['fraction_L_dot_positive']:.2f}",
                 f"{a['max_L_dot_W']:.3g}", f"{a.get('rms_claimed_W', nan):.3g}",
                 f"{a.get('rms_cross_W', nan):.3g}", f"{a.get('rms_residual_W', nan):.3g}")
                for key, a in start])
    return L


def _md_gainsets(rep: dict[str, Any]) -> list[str]:
    """Returns the section of the gain sets for practical rates (lumped plant)."""
    L: list[str] = []
    force_n = ParamSet().reference.constant_force_n  # the gain sets keep the reference
    L += ["", (f"## Gain sets for practical rates (lumped, {gd.EVAL_COMPENSATION} compensation, "
          f"{force_n:g} N, torso (101))"), "",
          ("| set | controller | rate [Hz] | radius | radius, 1-period delay | min rate [Hz] | max error t>=5 s [N] | max abs(torque) t>=5 s [N m] | "
          f"abs(torque) <= {gd.MAX_TORQUE_TARGET_NM:g} from [s] | whole-run max abs(torque) [N m] | sigmoid (102) whole-run [N m] | targets |"),
          "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for g in rep["gainsets"]:
        L.append(f"| {g['name']} | {g['controller']} | {g['control_rate_hz']:g} | {g['spectral_radius']:.4f} | "
                 f"{g['spectral_radius_with_delay']:.4f} | "
                 f"{g['minimum_stable_rate_hz']:.4g} | {g['max_force_error_after_5s_N']:.3f} | "
                 f"{g['max_abs_torque_after_5s_Nm']:.3f} | {g['torque_within_target_from_s']:.4g} | "
                 f"{g['max_abs_torque_whole_run_Nm']:.4g} | {g.get('sigmoid_max_abs_torque_whole_run_Nm', float('nan')):.4g} | "
                 f"{'met' if g['meets_all'] else 'NOT met'} |")
    for lim in rep.get("paper_structure_limit", []):
        if lim.get("candidates"):
            L.append(f"\nPaper structure at {lim['rate_hz']:g} Hz: largest K_Dp Lambda_p with radius <= {RADIUS_TARGET:g} "
                     f"{lim['max_kdp_lambda_p']:.3g} (about {lim['needed_kdp_lambda_p_approx']:.3g} needed); best "
                     f"predicted error {lim['best_predicted_error_N']:.3g} N.")
    return L


def _md_mujoco(rows: list[dict[str, Any]]) -> list[str]:
    """Returns the section of the gain sets on the MuJoCo plant."""
    L: list[str] = []
    force_n = ParamSet().reference.constant_force_n
    L += ["", (f"## Gain sets on the MuJoCo plant ({gd.EVAL_COMPENSATION} compensation, {force_n:g} N, "
          f"{gd.EVAL_DURATION_S:g} s, {gdm.MUJOCO_SUBSTEPS} physics steps per period)"), "",
          "| set | effects | ended | max error t>=5 s [N] | max abs(torque) t>=5 s [N m] | targets |", "|---|---|---|---|---|---|"]
    for r in rows:
        e, q = r["max_force_error_after_5s_N"], r["max_abs_torque_after_5s_Nm"]
        L.append(f"| {r['gainset']} | {r['case']} | {r['ended']} | {e if e is None else f'{e:.4g}'} | "
                 f"{q if q is None else f'{q:.4g}'} | "
                 f"{'met' if r['meets_error'] and r['meets_torque_after_5s'] else 'NOT met'} |")
    return L


def _md_adaptive_safety(a: dict[str, Any]) -> list[str]:
    """Returns the section of the adaptive law's projection and initial estimates."""
    L: list[str] = []
    L += ["", "## Adaptive law: projection of a_hat_4 and initial estimates", "",
          f"Sampled-stability floor of a_hat_4 at the Table 1 rate: {a['a4_stability_floor_ns_per_m']:.4g} N s/m.", ""]
    L += table(("compensation", "projection", "floor [N s/m]", "ended", "simulated [s]",
                "a_hat_4 drift [(N s/m)/s]", "min a_hat_4", "max error [N]"),
               [(r["compensation"], r["projection"], f"{r['a4_min_ns_per_m']:g}", r["ended"],
                 f"{r['simulated_s']:.4g}", f"{r['drift_rate_per_s']:.3g}", f"{r['a_hat_4_min']:.4g}",
                 r["max_force_error_N"] if r["max_force_error_N"] is None else round(r["max_force_error_N"], 3))
                for r in a["projection_floor_1"] + a["projection_floor_1.25x_stability"]])
    L += [""] + table(("a_hat(0)/a", "ended", "max error [N]", "rms error [N]", "a_hat_4 drift [(N s/m)/s]"),
                      [(f"{r['initial_estimate_ratio']:g}", r["ended"], f"{r['max_force_error_N']:.3f}",
                        f"{r['rms_force_error_N']:.3f}", f"{r['drift_rate_per_s']:.3g}")
                       for r in a["initial_estimate_sweep"]])
    return L
