"""Returns the evidence for the adaptive controller's safety (issue 7, item 6).

(A9) divides by a_hat_4 (the estimate of b_s), and nothing in (A11) keeps it positive:
with partial or no compensation the unmodelled torso terms make a_hat_4' = gamma_4 (r s_a
- s_p)(r theta_a' - z'/2) drift down. ``AdaptationGains.projection`` clips a_hat_4 at
``a4_min_ns_per_m`` (the kernel does it after each update: a projection onto
{a_hat_4 >= a4_min}). :func:`projection_study` runs the adaptive law with and without it;
:func:`initial_estimate_sweep` shows how the results depend on a_hat(0) = ratio x a.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from bws_mj import stability as st
from bws_mj.loop import RunResult, simulate
from bws_mj.params import ParamSet
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario


def table1_rate_hz() -> float:
    """Returns the rate [Hz] the Table 1 gains were designed for (ParamSet().design).

    The studies here are of the paper's adaptive law with the Table 1 gains, so they run
    at that rate whatever the parameters' own design says.
    """
    return ParamSet().design.control_rate_hz


def a4_drift(result: RunResult) -> dict[str, Any]:
    """Returns a_hat_4 [N s/m] at start and end, its minimum and mean drift rate [(N s/m)/s]."""
    t = result["t_s"]
    a4 = result["a_hat_4"]
    ok = np.isfinite(a4)
    t, a4 = t[ok], a4[ok]
    slope = float(np.polyfit(t, a4, 1)[0]) if t.size > 2 else 0.0
    return {
        "a_hat_4_start": float(a4[0]),
        "a_hat_4_end": float(a4[-1]),
        "a_hat_4_min": float(a4.min()),
        "drift_rate_per_s": slope,
    }


def projection_study(
    params: ParamSet | None = None,
    *,
    compensations: Sequence[str] = ("partial", "none"),
    duration_s: float = 40.0,
    rate_hz: float | None = None,
    a4_min_ns_per_m: float | None = None,
) -> list[dict[str, Any]]:
    """Returns one row per (compensation, projection off/on): drift, ended, errors.

    Constant reference (100), adaptive law, a_hat(0) = ratio x a (params.adaptation);
    ``rate_hz`` None: :func:`table1_rate_hz`.
    """
    base = params or ParamSet()
    rate_hz = rate_hz or table1_rate_hz()
    rows = []
    for comp in compensations:
        for proj in (False, True):
            ad: dict[str, Any] = {"projection": proj}
            if a4_min_ns_per_m is not None:
                ad["a4_min_ns_per_m"] = a4_min_ns_per_m
            p = base.replace({"adaptation": ad})
            r = simulate(
                RunSpec.of(p, Scenario("constant", comp, duration_s), "adaptive",
                           control_rate_hz=rate_hz, log_rate_hz=100.0),
                progress=False,
            )
            m = r.metrics
            rows.append({
                "compensation": comp,
                "projection": proj,
                "a4_min_ns_per_m": p.adaptation.a4_min_ns_per_m,
                "ended": m["ended"],
                "simulated_s": m["simulated_s"],
                "max_force_error_N": m["max_force_error_N"],
                "rms_force_error_N": m["rms_force_error_N"],
                **a4_drift(r),
            })
    return rows


def initial_estimate_sweep(
    params: ParamSet | None = None,
    *,
    ratios: Sequence[float] = (0.25, 0.5, 1.0, 1.5, 2.0),
    compensation: str = "partial",
    duration_s: float = 10.0,
    rate_hz: float | None = None,
    projection: bool = True,
) -> list[dict[str, Any]]:
    """Returns one row per initial_estimate_ratio: ended, max/RMS force error, final a_hat.

    ``rate_hz`` None: :func:`table1_rate_hz`.
    """
    base = params or ParamSet()
    rate_hz = rate_hz or table1_rate_hz()
    rows = []
    for ratio in ratios:
        p = base.replace({"adaptation": {"initial_estimate_ratio": float(ratio), "projection": projection}})
        r = simulate(
            RunSpec.of(p, Scenario("constant", compensation, duration_s), "adaptive",
                       control_rate_hz=rate_hz, log_rate_hz=100.0),
            progress=False,
        )
        m = r.metrics
        rows.append({
            "initial_estimate_ratio": float(ratio),
            "compensation": compensation,
            "ended": m["ended"],
            "max_force_error_N": m["max_force_error_N"],
            "rms_force_error_N": m["rms_force_error_N"],
            "max_abs_torque_window_Nm": m["max_abs_torque_window_Nm"],
            "final_estimate_over_true": (
                np.asarray(m["final_estimates"]) / p.device.a_vector()
            ).tolist() if "final_estimates" in m else None,
            **a4_drift(r),
        })
    return rows


def a4_stability_floor(
    params: ParamSet | None = None,
    *,
    rate_hz: float | None = None,
    estimates: np.ndarray | None = None,
    rel_tol: float = 1e-3,
) -> float:
    """Returns the smallest a_hat_4 [N s/m] at which the frozen sampled loop is still stable.

    The set velocity (A9) is divided by a_hat_4, so a low estimate raises the passive
    loop gain by a4 / a_hat_4 until the sampled loop at ``rate_hz`` is unstable, long
    before a_hat_4 reaches 0. ``estimates`` are the other frozen estimates (default
    a_hat(0) with a_hat_6 = a6, which (A11) reaches within a second). Bisection on
    [1e-3 a4, a4]; assumes one crossing. ``rate_hz`` None: :func:`table1_rate_hz`.
    """
    p = params or ParamSet()
    rate_hz = rate_hz or table1_rate_hz()
    a = p.device.a_vector()
    if estimates is None:
        estimates = a * p.adaptation.initial_estimate_ratio
        estimates[5] = a[5]
    est = np.array(estimates, float)

    def stable(a4: float) -> bool:
        e = est.copy()
        e[3] = a4
        m = st.sampled_map(p, "adaptive", rate_hz, estimates=e)
        return float(np.max(np.abs(np.linalg.eigvals(m)))) < 1.0

    lo, hi = 1e-3 * a[3], a[3]
    if not stable(hi):
        return float("inf")
    if stable(lo):
        return lo
    while hi / lo > 1 + rel_tol:
        mid = float(np.sqrt(lo * hi))
        if stable(mid):
            hi = mid
        else:
            lo = mid
    return hi
