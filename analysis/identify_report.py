"""Writes what ``bws identify`` found: ``identified.toml`` (a params file, each fitted value
with its 95 % interval and the log's run id), ``identify.json``, ``identify.md`` with the
parameters, their correlations, the residuals and the fit plots."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from analysis.identify_fit import FitResult
from analysis.identify_log import CHANNELS, Log
from analysis.plotting import pyplot, save_figure
from bws_mj.params import ParamSet
from bws_mj.results import write_json

#: The model of each --plant, as identify.md names it.
MODEL_TEXT = {
    "lumped": ("the lumped plant, Eq. (1), with the [identify] terms; simulated open loop from "
               "the first row (its state's offsets fitted with the parameters), driven by the "
               "logged torque and torso height."),
    "mujoco": ("the MuJoCo plant of the log (its effects), rolled out by mujoco.rollout from "
               "the run's reset state, driven by the logged torque and torso height."),
}
#: How the 95 % intervals are computed (identify.md, identify.json).
INTERVAL_METHOD = ("value +- 1.96 std, std the larger of the white-noise (J^T J)^-1 and the "
                   "HAC (Newey-West, Bartlett window) sandwich of the weighted Jacobian at the "
                   "optimum")


def identified_toml(result: FitResult, log: Log, params_label: str) -> str:
    """Returns identified.toml: the sections of the fitted parameters, every field of each
    (the fitted ones with their 95 % interval and the run id as source), as a params file."""
    lo95, hi95 = result.interval()
    table = result.table
    fitted = {(table[n].section, table[n].field): i for i, n in enumerate(result.names)}
    sections = sorted({table[n].section for n in result.names},
                      key=lambda s: ("device", "multibody", "identify").index(s))
    meta = {(r["section"], r["name"]): r for r in ParamSet.describe()}
    lines = [
        f"# bws identify: parameters fitted to the log of run {log.run_id} ({log.source}).",
        f"# Start values and every field not fitted: {params_label}. Converged: {result.message}",
        "# A params file: bws simulate --params identified.toml. Intervals: 95 %, from the",
        "# weighted Jacobian at the optimum (the larger of the white-noise and the HAC std;",
        "# the residual's spread and colour, not a model error's bias).",
    ]
    for s in sections:
        lines.append(f"[{s}]")
        for f in dataclasses.fields(getattr(result.params, s)):
            v = getattr(getattr(result.params, s), f.name)
            unit = meta[(s, f.name)]["unit"]
            if (s, f.name) in fitted:
                i = fitted[(s, f.name)]
                n = result.names[i]
                note = (f"identified ({n}) from run {log.run_id}: 95 % interval "
                        f"[{lo95[i]:.8g}, {hi95[i]:.8g}]")
                if n in result.weak:
                    note += f"; NOT IDENTIFIED WELL: {result.weak[n]}"
            else:
                note = f"not fitted: {params_label}"
            if isinstance(v, bool):
                text = "true" if v else "false"
            elif isinstance(v, str):
                text = json.dumps(v)
            elif isinstance(v, tuple):  # a list of numbers (a solref, an inertia's diagonal)
                text = "[" + ", ".join(repr(float(x)) for x in v) + "]"
            else:
                text = repr(float(v))
            lines.append(f"{f.name} = {text}  # [{unit}] {note}")
        lines.append("")
    return "\n".join(lines) + "\n"


def write_report(result: FitResult, log: Log, out: Path, *, params_label: str,
                 plots: bool = True) -> dict[str, Any]:
    """Writes identified.toml, identify.json, identify.md and the plots into ``out``; returns
    the JSON report."""
    lo95, hi95 = result.interval()
    floor = result.params.identify.force_sigma_n
    misfit = None
    if result.rms["force"] > 3.0 * floor:
        misfit = (f"the force residual ({result.rms['force']:.3g} N RMS) is over 3x the load "
                  f"cell's noise floor (identify.force_sigma_n = {floor:g} N): the model does "
                  "not match the log (a richer plant, friction the tanh law does not hold, or a "
                  "local minimum: try other start values); the intervals count the residual's "
                  "spread and colour, not the bias the missing effect gives the values; read "
                  "the residual's spectrum")
    friction = None
    coulomb = [n for n in ("tau_c", "F_c") if n in result.names]
    if misfit and result.plant == "lumped" and coulomb:
        friction = (f"{' and '.join(coulomb)} absorb part of the mismatch: on a chirp of the "
                    "MuJoCo plant with --friction, the lumped friction law with the plant's own "
                    "values leaves 1.9 N RMS (0.04 N without friction) and the fit gives "
                    "F_c = 3.3 N for 2 N (its tanh of the speed, applied once per row, cannot "
                    "stick at a velocity reversal: the likely cause); do not read them as the "
                    "device's friction (a log of the MuJoCo plant: --plant mujoco --fit "
                    "F_rail,tau_screw)")
    rep = {
        "run_id": log.run_id, "model_mismatch": misfit, "friction_warning": friction,
        "log": log.source, "rows": int(log.t.size),
        "window_s": [float(log.t[0]), float(log.t[-1])], "period_s": log.period_s,
        "converged": result.converged, "message": result.message, "evaluations": result.nfev,
        "wall_time_s": result.wall_s, "channels": result.channels, "sigma": result.sigma,
        "rms_residual": result.rms, "plant": result.plant,
        "interval": {"method": INTERVAL_METHOD, "hac_lag_rows": result.hac_lag,
                     "score_lag1_autocorrelation": result.rho1},
        "initial_state": {k: {"offset": v, "std": sd, "unit": u}
                          for k, (v, sd, u) in (result.initial_state or {}).items()},
        "parameters": {
            n: {"section": result.table[n].section, "field": result.table[n].field,
                "unit": result.table[n].unit, "start": float(result.start[i]),
                "value": float(result.value[i]), "std": float(result.std[i]),
                "std_white_noise": (None if result.std_white is None
                                    else float(result.std_white[i])),
                "ci95": [float(lo95[i]), float(hi95[i])],
                "bounds": [float(result.low[i]), float(result.high[i])],
                "at_bound": n in result.at_bound, "not_identified": result.weak.get(n)}
            for i, n in enumerate(result.names)},
        "correlations": {a: {b: (None if not np.isfinite(result.corr[i, j])
                                 else float(result.corr[i, j]))
                             for j, b in enumerate(result.names)}
                         for i, a in enumerate(result.names)},
        "notes": log.notes,
    }
    (out / "identified.toml").write_text(identified_toml(result, log, params_label),
                                         encoding="utf-8")
    write_json(out / "identify.json", rep)
    figs = _plots(result, log, out) if plots else []
    (out / "identify.md").write_text(_markdown(result, log, rep, figs), encoding="utf-8")
    return rep


def _markdown(result: FitResult, log: Log, rep: dict[str, Any], figs: list[str]) -> str:
    lo95, hi95 = result.interval()
    meas_f = log.columns["force_measured_N"]
    lines = [
        "# Identification",
        "",
        (f"Log: `{log.source}` (run {log.run_id}), {log.t.size} rows at {1 / log.period_s:g} Hz, "
        f"t = {log.t[0]:g}..{log.t[-1]:g} s. Model: {MODEL_TEXT[result.plant]} "
        "Fit: scipy.optimize.least_squares (trf, box bounds), "
        f"{result.nfev} model evaluations, {result.wall_s:.2f} s: {result.message}"),
        "",
        (f"Intervals: {INTERVAL_METHOD}; the HAC lag window is {result.hac_lag} rows (the "
         f"scores' lag-1 autocorrelation {result.rho1:.3f})."),
        "",
    ]
    if result.weak or rep.get("model_mismatch"):
        lines += ["## Warnings", ""]
        if rep.get("model_mismatch"):
            lines.append(f"- **The model does not match the log**: {rep['model_mismatch']}.")
        if rep.get("friction_warning"):
            lines.append(f"- **The friction terms are not the device's**: "
                         f"{rep['friction_warning']}.")
        for n, why in result.weak.items():
            lines.append(f"- **{n} is not excited enough by this log to identify it**: {why}.")
        lines.append("")
    if result.at_bound:
        lines += [(f"- At a bound of its box: {', '.join(result.at_bound)} (the value is the "
                  "bound's, not the optimum's)."), ""]
    for note in log.notes:
        lines.append(f"- Note: {note}.")
    if log.notes:
        lines.append("")
    lines += [
        "## Parameters (95 % intervals)",
        "",
        "| name | field | start | fitted | 95 % interval | +- [%] | box |",
        "|---|---|---|---|---|---|---|",
    ]
    for i, n in enumerate(result.names):
        fp = result.table[n]
        rel = 1.96 * result.std[i] / abs(result.value[i]) * 100 if result.value[i] else math.inf
        lines.append(
            f"| {n} | {fp.section}.{fp.field} [{fp.unit}] | {result.start[i]:.6g} | "
            f"{result.value[i]:.6g} | [{lo95[i]:.6g}, {hi95[i]:.6g}] | {rel:.3g} | "
            f"[{result.low[i]:.3g}, {result.high[i]:.3g}] |"
        )
    lines += ["", "## Correlations", "", "| | " + " | ".join(result.names) + " |",
              "|---" * (len(result.names) + 1) + "|"]
    for i, a in enumerate(result.names):
        cells = ["-" if not np.isfinite(c) else f"{c:+.3f}" for c in result.corr[i]]
        lines.append(f"| {a} | " + " | ".join(cells) + " |")
    lines += ["", "## Residuals", "",
              "| channel | weight sigma | RMS residual | RMS of the signal about its mean |",
              "|---|---|---|---|"]
    for c in result.channels:
        sig = log.columns[CHANNELS[c][0]]
        unit = CHANNELS[c][2]
        lines.append(f"| {c} | {result.sigma[c]:.4g} {unit} | {result.rms[c]:.4g} {unit} | "
                     f"{float(np.std(sig)):.4g} {unit} |")
    lines += ["", (f"Force: RMS residual {result.rms['force']:.4g} N, "
              f"{result.rms['force'] / max(abs(float(np.mean(meas_f))), 1e-9):.3%} of the mean "
              f"measured force ({float(np.mean(meas_f)):.4g} N)."), ""]
    for f in figs:
        lines += [f"![{f}]({f})", ""]
    return "\n".join(lines)


def _plots(result: FitResult, log: Log, out: Path) -> list[str]:
    # Here, not at the top: scipy.stats/signal: slow to import, only for this computation.
    from scipy.signal import welch

    plt = pyplot()
    t = log.t
    meas = log.columns["force_measured_N"]
    sim = result.simulated[0]
    names = []
    fig, axes = plt.subplots(2, 1, figsize=(9, 6))
    axes[0].plot(t, meas, lw=0.6, label="measured")
    axes[0].plot(t, sim, lw=0.6, label="simulated (fitted)")
    axes[0].set_ylabel("rope force [N]")
    axes[0].legend(loc="upper right")
    zoom = t >= t[-1] - min(0.2, 0.25 * (t[-1] - t[0]))
    axes[1].plot(t[zoom], meas[zoom], lw=0.8, label="measured")
    axes[1].plot(t[zoom], sim[zoom], lw=0.8, label="simulated")
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylabel("rope force [N] (last 0.2 s)")
    names.append(save_figure(fig, out / "fit_force.png").name)
    fig, ax = plt.subplots(1, 1, figsize=(9, 3))
    ax.plot(t, meas - sim, lw=0.5)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("force residual [N]")
    names.append(save_figure(fig, out / "residuals.png").name)
    fs = 1.0 / log.period_s
    nper = int(min(t.size, max(256, 2 ** int(math.log2(max(t.size // 8, 256))))))
    f1, p_res = welch(meas - sim, fs=fs, nperseg=nper)
    f2, p_meas = welch(meas - np.mean(meas), fs=fs, nperseg=nper)
    fig, ax = plt.subplots(1, 1, figsize=(9, 4))
    ax.loglog(f2[1:], p_meas[1:], lw=0.8, label="measured force")
    ax.loglog(f1[1:], p_res[1:], lw=0.8, label="residual")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD [N^2/Hz]")
    ax.legend()
    names.append(save_figure(fig, out / "residual_spectrum.png").name)
    return names

