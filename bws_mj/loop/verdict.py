"""Returns the verdict of a run: ok, degraded or failed, with the reasons and their figures.

``stable`` says only whether the closed loop stayed bounded; the verdict says whether the
run did what a body-weight-support device is for. Its checks, with the thresholds of
``[verdict]`` (:class:`bws_mj.params.VerdictParams`, each with its reason):

- divergence: the loop diverged (failed);
- force error: the max |F - F_d| in the evaluation window over the error budget (the larger
  of ``error_budget_n`` and ``error_budget_fraction`` of the set force: degraded), over
  ``failed_error_fraction`` of the set force (failed); not judged where the run ended
  before the window;
- rope slack: the rope force at or below ``safety.slack_force_n`` after ``start_s``: any
  (degraded), a stretch longer than ``slack_max_s`` (failed);
- torque at its limit: the commanded torque at or over the servo's limit for a share of the
  judged span (the evaluation window, or from ``start_s`` on where the run ended before
  it) over ``torque_share_degraded`` / ``torque_share_failed``;
- estimates on their bounds: an adaptive estimate on its projection bound for a share of
  the judged span over ``estimate_bound_share`` (degraded);
- how the run ended: interrupted (degraded: judged over what ran), an error or a full disk
  (failed).

The figures the checks read are counted at every control period by
:func:`bws_mj.loop.period.bookkeep` (the accumulator's verdict figures,
:data:`bws_mj.loop.period.FIGURES`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from bws_mj.loop.period import new_accumulator
from bws_mj.params import ParamSet

#: The verdicts, from best to worst.
VERDICTS = ("ok", "degraded", "failed")


def set_force_n(params: ParamSet, reference: str) -> float:
    """Returns the support force the reference sets [N]: the constant force (100), or the
    sigmoid's F0 + Fd (102)."""
    ref = params.reference
    if reference == "constant":
        return float(ref.constant_force_n)
    return float(ref.sigmoid_f0_n + ref.sigmoid_fd_n)


def torque_limit_nm(params: ParamSet) -> float:
    """Returns the torque [N m] the verdict takes as the servo's limit: the servo's peak
    (``multibody.servo_torque_limit_nm``), or ``gains.torque_limit_nm`` where that is lower."""
    lim = float(params.multibody.servo_torque_limit_nm)
    own = float(params.gains.torque_limit_nm)
    return min(lim, own) if own > 0.0 else lim


def error_budget_n(params: ParamSet, reference: str) -> float:
    """Returns the error budget [N]: the larger of the paper's 15 N and ZeroG's 7.2 % of the
    set force (``[verdict]``)."""
    v = params.verdict
    return max(v.error_budget_n, v.error_budget_fraction * set_force_n(params, reference))


def verdict_accumulator(params: ParamSet, controller: Any) -> np.ndarray:
    """Returns the metrics accumulator of a run of ``controller`` with the verdict's settings."""
    bounds = controller.estimate_bounds() if hasattr(controller, "estimate_bounds") else None
    return new_accumulator(torque_limit_nm(params), params.verdict.start_s,
                           params.safety.slack_force_n, bounds)


def worst(*verdicts: str) -> str:
    """Returns the worst of the verdicts given ("ok" for none)."""
    return max(verdicts, key=VERDICTS.index, default="ok")


class _Checks(list):
    """Returns the checks made so far (records: check, level, value, unit, threshold, text)."""

    def add(self, check: str, level: str, value: float, unit: str, threshold: float,
            text: str) -> None:
        self.append({"check": check, "level": level, "value": float(value), "unit": unit,
                     "threshold": float(threshold), "text": text})


def _span(params: ParamSet, run: Any, window: tuple[float, float],
          t_end: float) -> tuple[bool, list[float], Any, Any, Any, str]:
    """Returns (in_window, span [s], periods, saturated periods, periods on a bound, where):
    the evaluation window's figures, or those from the verdict's start where the run ended
    before the window."""
    win0, win1 = window
    if run["n"] > 0:
        return (True, [float(win0), float(min(win1, t_end))], run["n"], run["sat_window"],
                run["est_window"],
                f"of the evaluation window t = {float(win0):g}-{float(min(win1, t_end)):g} s")
    start = float(params.verdict.start_s)
    return (False, [start, float(t_end)], run["n_after"], run["sat_after"], run["est_after"],
            f"of t = {start:g}-{float(t_end):g} s (the run ended before the evaluation window)")


def _check_force_error(checks: _Checks, params: ParamSet, reference: str, run: Any,
                       in_window: bool, ended: str) -> None:
    v = params.verdict
    f_set = set_force_n(params, reference)
    budget = error_budget_n(params, reference)
    if not in_window or ended == "diverged":
        return
    e = float(run["max_err"])
    fail_at = v.failed_error_fraction * f_set
    if not math.isfinite(e) or e > fail_at:
        checks.add("force_error", "failed", e, "N", fail_at,
                   f"max |force error| {e:.4g} N over {100 * v.failed_error_fraction:g} % of the "
                   f"{f_set:g} N set force ({fail_at:.4g} N)")
    elif e > budget:
        checks.add("force_error", "degraded", e, "N", budget,
                   f"max |force error| {e:.4g} N over the error budget {budget:.4g} N")


def _check_slack(checks: _Checks, params: ParamSet, run: Any, dt: float) -> dict[str, float]:
    v = params.verdict
    longest = float(run["slack_longest"]) * dt
    total = float(run["slack_n"]) * dt
    slack_f = params.safety.slack_force_n
    if longest > v.slack_max_s:
        checks.add("rope_slack", "failed", longest, "s", v.slack_max_s,
                   f"rope slack (<= {slack_f:g} N) for {longest:.4g} s without pause after "
                   f"t = {v.start_s:g} s ({total:.4g} s in all), over {v.slack_max_s:g} s")
    elif total > 0.0:
        checks.add("rope_slack", "degraded", total, "s", 0.0,
                   f"rope slack (<= {slack_f:g} N) for {total:.4g} s in all after "
                   f"t = {v.start_s:g} s (longest {longest:.4g} s)")
    return {"rope_slack_longest_s": longest, "rope_slack_total_s": total}


def _check_shares(checks: _Checks, params: ParamSet, n_span: Any, sat: Any, est: Any,
                  where: str, has_bounds: bool, limit_modelled: bool) -> dict[str, float]:
    """Checks the share of the judged span with the torque at its limit and with an estimate
    on its bound; returns their figures."""
    v = params.verdict
    limit = torque_limit_nm(params)
    share = float(sat / n_span)
    figures = {"torque_at_limit_share": share}
    levels: tuple[tuple[str, float], ...] = (("failed", v.torque_share_failed),
                                             ("degraded", v.torque_share_degraded))
    if not limit_modelled:
        levels = (("degraded", v.torque_share_degraded),)
    for level, thr in levels:
        if share > thr:
            note = "" if limit_modelled else (
                " (neither plant nor controller limits it here: a real servo would saturate)")
            checks.add("torque_at_limit", level, share, "-", thr,
                       f"commanded torque at or over the servo's {limit:g} N m limit for "
                       f"{100 * share:.3g} % {where}, over {100 * thr:g} %{note}")
            break
    if has_bounds:
        eshare = float(est / n_span)
        figures["estimates_on_bound_share"] = eshare
        if eshare > v.estimate_bound_share:
            checks.add("estimates_on_bound", "degraded", eshare, "-", v.estimate_bound_share,
                       f"an adaptive estimate on its bound for {100 * eshare:.3g} % {where}, "
                       f"over {100 * v.estimate_bound_share:g} %")
    return figures


def judge(params: ParamSet, reference: str, acc: np.ndarray, dt: float, *, ended: str,
          t_end: float, window: tuple[float, float], duration_s: float,
          has_bounds: bool, limit_modelled: bool = True) -> dict[str, Any]:
    """Returns the verdict's entries of the metrics: ``verdict``, ``reasons`` (one sentence
    each, with its figure and threshold), ``verdict_checks`` (the same as records: check,
    level, value, unit, threshold), ``verdict_not_judged`` (checks that could not be made)
    and the figures read, from the accumulator ``acc`` (:data:`bws_mj.loop.period.ACCUMULATOR`)
    of a run of period ``dt`` [s]. ``limit_modelled`` False: neither the plant nor the
    controller limits the torque, so a torque over the servo's limit still acted; the run is
    then at worst degraded by it (a real servo would have saturated)."""
    v = params.verdict
    run = acc[0]["run"]
    checks = _Checks()
    not_judged: list[str] = []
    in_window, span, n_span, sat, est, where = _span(params, run, window, t_end)
    figures: dict[str, Any] = {"verdict_span_s": span}
    if ended == "diverged":
        checks.add("divergence", "failed", t_end, "s", duration_s,
                   f"diverged at t = {t_end:.6g} s of {duration_s:g} s")
    elif ended == "interrupted":
        checks.add("interrupted", "degraded", t_end, "s", duration_s,
                   f"interrupted at t = {t_end:.6g} s of {duration_s:g} s: judged over what ran")
    figures["error_budget_N"] = error_budget_n(params, reference)
    _check_force_error(checks, params, reference, run, in_window, ended)
    if not in_window:
        not_judged.append(f"force error: the run ended at t = {t_end:.6g} s, before the "
                          f"evaluation window (t >= {window[0]:g} s)")
    figures.update(_check_slack(checks, params, run, dt))
    figures["torque_limit_Nm"] = torque_limit_nm(params)
    figures["torque_limit_modelled"] = bool(limit_modelled)
    if n_span > 0:
        figures.update(_check_shares(checks, params, n_span, sat, est, where, has_bounds,
                                     limit_modelled))
    elif ended != "diverged":
        not_judged.append(f"torque and estimates: the run ended at t = {t_end:.6g} s, before "
                          f"t = {v.start_s:g} s")
    return {
        "verdict": worst(*(c["level"] for c in checks)),
        "reasons": [c["text"] for c in checks],
        "verdict_checks": list(checks),
        "verdict_not_judged": not_judged,
        **figures,
    }


def failed_verdict(metrics: dict[str, Any], message: str) -> dict[str, Any]:
    """Returns the verdict's entries for a run that ended in an error (or a full disk): failed,
    with ``message`` as its reason, beside any checks the run's figures failed already."""
    checks = [c for c in metrics.get("verdict_checks", []) if isinstance(c, dict)]
    checks.append({"check": "error", "level": "failed", "value": None, "unit": "-",
                   "threshold": None, "text": message})
    return {"verdict": "failed", "reasons": [c["text"] for c in checks], "verdict_checks": checks}


def verdict_line(metrics: dict[str, Any]) -> str:
    """Returns the verdict in one line: "verdict failed: reason; reason" (or "verdict ok")."""
    verdict = metrics.get("verdict", "unknown")
    reasons = metrics.get("reasons") or []
    line = f"verdict {verdict}"
    if reasons:
        line += ": " + "; ".join(str(r) for r in reasons)
    nj = metrics.get("verdict_not_judged") or []
    if nj:
        line += " (not judged: " + "; ".join(str(n) for n in nj) + ")"
    return line
