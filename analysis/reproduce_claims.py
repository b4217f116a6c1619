"""Returns the claims of the paper's Section 7 checked on the six runs of
:mod:`analysis.reproduce` (:func:`evaluate_claims`): the variants 1 and 2 nearly identical,
the rope taut, the adaptive controller better without compensation, the estimates bounded;
each with its criterion, whether it holds, the numbers and, where it does not, the reason
found."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from analysis.plotting import range_text
from bws_mj.loop import RunResult
from bws_mj.params import ParamSet
from bws_mj.scenarios import COMPENSATIONS
from bws_mj.stability import sampled_map
from controllers import CONTROLLERS

#: "Nearly identical" (claim 1): RMS difference of the force traces over the window, as a
#: fraction of the set force.
IDENTICAL_RMS_FRACTION = 0.01
#: "Estimates stay bounded" (claim 4): every |a_hat_i| stays below this multiple of
#: max(|a_i|, |a_hat_i(0)|), and finite.
BOUNDED_FACTOR = 10.0


def _window_mask(r: RunResult) -> np.ndarray:
    w0, w1 = r.metrics["evaluation_window_s"]
    t = r["t_s"]
    return (t >= w0) & (t <= w1)


def evaluate_claims(
    runs: dict[tuple[str, str], RunResult], params: ParamSet
) -> list[dict[str, Any]]:
    """Returns one record per claim of Section 7: claim, holds (bool), numbers, reason."""
    return [
        _claim_identical(runs, params.reference.constant_force_n),
        _claim_taut(runs),
        _claim_adaptive_better(runs, params),
        _claim_bounded(runs, params),
    ]


def _claim_identical(runs: dict[tuple[str, str], RunResult], f_set: float) -> dict[str, Any]:
    """Claim 1: variants 1 and 2 nearly identical, for each controller."""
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
    return {
        "claim": "Variants 1 (full) and 2 (partial compensation) give nearly identical rope force",
        "criterion": (f"RMS difference of the force traces over the window <= "
                      f"{IDENTICAL_RMS_FRACTION:.0%} of the set force "
                      f"({IDENTICAL_RMS_FRACTION * f_set:g} N), each controller"),
        "holds": ok,
        "numbers": nums,
    }


def _claim_taut(runs: dict[tuple[str, str], RunResult]) -> dict[str, Any]:
    """Claim 2: the rope stays taut."""
    mins = {f"{c}/{v}": runs[(c, v)].metrics["min_rope_force_N"]
            for c in CONTROLLERS for v in COMPENSATIONS}
    ok = all(v is not None and v > 0 for v in mins.values())
    return {
        "claim": "The rope stays taut (F > 0 for t > 0)",
        "criterion": "minimum rope force for t > 0.05 s is > 0 N in every run",
        "holds": ok,
        "numbers": {"min_rope_force_N": mins},
    }


def _claim_adaptive_better(runs: dict[tuple[str, str], RunResult],
                           params: ParamSet) -> dict[str, Any]:
    """Claim 3: without compensation the adaptive controller does better."""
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
        reason3 = _variant3_reason(r_ad, params, trend)
    return {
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
    }


def _variant3_reason(r_ad: RunResult, params: ParamSet, trend: dict[str, Any]) -> str:
    """Returns why the adaptive controller does not do better in variant 3: its
    estimates swing instead of reducing the error."""
    a_hat_end = r_ad.metrics.get("final_estimates") or [math.nan] * 8
    a0 = params.device.a_vector() * params.adaptation.initial_estimate_ratio
    a4, a6 = r_ad["a_hat_4"], r_ad["a_hat_6"]
    return (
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


def _claim_bounded(runs: dict[tuple[str, str], RunResult], params: ParamSet) -> dict[str, Any]:
    """Claim 4: the estimates stay bounded."""
    nums = {}
    ok = True
    for comp in COMPENSATIONS:
        nums[comp], within = _estimates_numbers(runs[("adaptive", comp)], params)
        ok &= within and runs[("adaptive", comp)].metrics["stable"]
    reason = _drift_reason(nums)
    return {
        "claim": "Parameter estimates remain bounded (Fig. 10)",
        "criterion": (f"every a_hat_i finite and |a_hat_i| <= {BOUNDED_FACTOR:g} x "
                      "max(|a_i|, |a_hat_i(0)|) over the run"),
        "holds": bool(ok),
        "numbers": nums,
        "note": reason,
    }


def _estimates_numbers(r: RunResult, params: ParamSet) -> tuple[dict[str, Any], bool]:
    """Returns the numbers of an adaptive run's estimates (their largest ratio to the bound,
    a_hat_4's trend, the fast modes' radius at the final estimates) and whether they stayed
    finite and within the bound."""
    a_true = params.device.a_vector()
    a0 = a_true * params.adaptation.initial_estimate_ratio
    ah = np.stack([r[f"a_hat_{i}"] for i in range(1, 9)], axis=1)
    bound = BOUNDED_FACTOR * np.maximum(np.abs(a_true), np.abs(a0))
    finite = bool(np.all(np.isfinite(ah)))
    within = bool(finite and np.all(np.abs(ah) <= bound))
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
        J = sampled_map(params, "adaptive", r.metrics["control_rate_hz"], estimates=ah[-1])
        lam = np.linalg.eigvals(J)
        fast = lam[np.abs(lam - 1.0) > 0.01]  # leave out the slow poles at -Lambda, -k_s/b_s
        rho_end = float(np.max(np.abs(fast))) if fast.size else None
    numbers = {
        "fast_mode_radius_at_final_estimates": rho_end,
        "max_ratio_to_bound": float(np.max(np.abs(ah) / bound)) if finite else None,
        "a_hat_4_final": float(a4[-1]),
        "a_hat_4_slope_per_s": slope,
        "a_hat_4_projected_zero_s": cross,
        "stable": r.metrics["stable"],
        "verdict": r.metrics["verdict"],
    }
    return numbers, within


def _drift_reason(nums: dict[str, dict[str, Any]]) -> str | None:
    """Returns why boundedness is not guaranteed where a_hat_4 drifts towards zero (None
    where it does not)."""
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
    return reason
