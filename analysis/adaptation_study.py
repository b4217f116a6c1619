"""Returns the adaptation study (issue 15): is adapting worth it, and does it stay bounded?

Two parts, one report (``bws study adaptation --out DIR``: adaptation.md/.json and figures):

1. **Rope mismatch** (:func:`mismatch`): the controller keeps its nominal rope stiffness
   k_l while the true rope is 0.5x to 2x as stiff (the plant's k_l; a2 = m_w/k_l,
   a5 = b_s/k_l and a7 = k_s/k_l of Eq. (33) change with it). At 2 kHz, partial
   compensation, constant 300 N, torso motion (101): the adaptive set against the model-based
   and the force-integral sets at the same rate; max and RMS force error after 5 s, and
   where the rope estimates end against their true values (do they approach them?).
   The fibre law, pulley friction and permanent elongation of the rope issue (16) are not
   in the models yet: the mismatch here is the linear stiffness only.
2. **Long runs** (:func:`long_runs`, ``--long``): every adaptive set, each compensation
   variant, constant and sigmoid references, on the lumped plant and on the MuJoCo plant
   with every realistic effect (friction, sensor noise, quantization, torque limit, a
   one-period delay), for ``long_duration_s`` (600 s by default): no divergence, every
   estimate inside its box, and the max |force error| of the last minute no larger than
   that of the first minute after settling (5-65 s). Also Table 1's gains with a robust law
   at 500 kHz, variant none (the published law diverges at 20.5 s there).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from analysis import adaptive_design as ad
from analysis.plotting import pyplot
from analysis.report import Figures, markdown, na, table, verdict_cell, write_report
from bws_mj.loop import RunResult, simulate
from bws_mj.params import DEFAULTS, ParamSet, load_params
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from controllers import make_controller

#: The sets compared at 2 kHz: name -> controller.
MISMATCH_SETS = {
    "adaptive_2khz": "adaptive-force-integral",
    "rate_2khz_delay_robust": "force-integral",
    "rate_2khz": "model-based",
}
STIFFNESS_FACTORS = (0.5, 0.75, 1.0, 1.5, 2.0)
COMPENSATION = "partial"
DURATION_S = DEFAULTS.run.duration_s
#: The rope estimates and how each depends on k_l: a_i proportional to k_l ** power.
ROPE_ESTIMATES = {2: -1.0, 5: -1.0, 7: -1.0}
#: Simulated time [s] of the settling runs (lumped plant, the design scenario).
SETTLE_DURATION_S = 120.0
LONG_SETS = ("adaptive_1khz", "adaptive_2khz", "adaptive_5khz")
LONG_DURATION_S = DEFAULTS.design_targets.long_duration_s
#: Windows [s] of the long-run check: the first minute after settling, and the last minute.
FIRST_MINUTE = (5.0, 65.0)
#: Effects of the MuJoCo plant in the long runs (every realistic one).
MUJOCO_EFFECTS = {"trolley1_mass": True, "friction": True, "rope_damping": True,
                  "torque_limit": True, "force_noise": True, "force_quantization": True,
                  "measurement_delay": True, "compliant": True}
MUJOCO_SUBSTEPS = int(DEFAULTS.design_targets.mujoco_substeps)


def _with_rope(p: ParamSet, factor: float) -> ParamSet:
    k = p.device.rope_stiffness_n_per_m * factor
    return p.replace({"device": {"rope_stiffness_n_per_m": k}, "design": p.to_dict()["design"]})


def _errors(r: RunResult, t0: float, t1: float) -> tuple[float, float]:
    t = r.column("t_s")
    e = r.column("force_error_N")[(t >= t0) & (t <= t1)]
    if len(e) == 0:
        return float("nan"), float("nan")
    return float(np.max(np.abs(e))), float(np.sqrt(np.mean(e**2)))


def mismatch(factors: tuple[float, ...] = STIFFNESS_FACTORS, *, duration_s: float = DURATION_S,
             plant: str = "lumped") -> list[dict[str, Any]]:
    """Returns one row per (set, true-stiffness factor): errors after 5 s and the rope
    estimates at the end against the true values (ratios to the nominal)."""
    rows = []
    for name, ctl in MISMATCH_SETS.items():
        nominal = load_params(name)
        rate = nominal.design.control_rate_hz
        a_nom = nominal.device.a_vector()
        for f in factors:
            true = _with_rope(nominal, f)
            a_true = true.device.a_vector()
            opts: dict[str, Any] = {}
            if plant == "mujoco":
                true = true.replace({"multibody": {"timestep_s": 1.0 / rate / MUJOCO_SUBSTEPS},
                                     "design": true.to_dict()["design"]})
                opts = dict(MUJOCO_EFFECTS)
            ctrl = make_controller(ctl, nominal, 1.0 / rate)  # the controller keeps nominal k_l
            r = simulate(
                RunSpec.of(true, Scenario("constant", COMPENSATION, duration_s), ctrl, plant=plant,
                           control_rate_hz=rate, plant_options=opts),
                progress=False,
            )
            mx, rms = _errors(r, 5.0, duration_s)
            row: dict[str, Any] = {"gainset": name, "controller": ctl, "plant": plant,
                                   "stiffness_factor": f, "ended": r.metrics["ended"],
                                   "verdict": r.metrics["verdict"], "reasons": r.metrics["reasons"],
                                   "max_force_error_after_5s_N": mx,
                                   "rms_force_error_after_5s_N": rms}
            if ctrl.adaptive:
                for i in ROPE_ESTIMATES:
                    row[f"a_hat_{i}_end_over_nominal"] = float(r.column(f"a_hat_{i}")[-1] / a_nom[i - 1])
                    row[f"a_{i}_true_over_nominal"] = float(a_true[i - 1] / a_nom[i - 1])
            rows.append(row)
    return rows


#: Targets of issue 15 on the MuJoCo plant with every effect: set -> max |error| after 5 s [N].
TARGETS_N = {"adaptive_1khz": 15.0, "adaptive_2khz": 9.0, "adaptive_5khz": 9.0}
TORQUE_TARGET_NM = DEFAULTS.design_targets.max_torque_nm


def paper_structure_2khz() -> ParamSet:
    """Returns the best adaptive set of the paper's own structure at 2 kHz, designed as the
    shipped ones (analysis.adaptive_design) on the PD part of rate_2khz (not delay-robust:
    no delay-robust gains of that structure exist at 2 kHz below ~32 N, analysis.gain_design)."""
    base = load_params("rate_2khz")
    base = base.replace({"adaptation": {"initial_estimate_ratio": 1.0, "box_low_ratio": 1.0,
                                        "box_high_ratio": 1.0}, "design": base.to_dict()["design"]})
    lo, hi, _ = ad.design_box(base, "adaptive", 2000.0)
    a = base.device.a_vector()
    g = ad.design_gammas(base, "adaptive", 2000.0, (lo * a, hi * a))
    design = {"controllers": ["adaptive"], "control_rate_hz": 2000.0, "robust_to_delay": False}
    return base.replace({"adaptation": {"law": "projection", "box_low_ratio": list(lo),
                                        "box_high_ratio": list(hi),
                                        **{f"gamma_{i + 1}": float(v) for i, v in enumerate(g)}},
                         "design": design})


def targets(*, duration_s: float = DURATION_S, seed: int = 0) -> list[dict[str, Any]]:
    """Returns the issue's target scenario for every adaptive set and the paper-structure one:
    MuJoCo plant with every realistic effect, partial compensation, constant 300 N."""
    cases = [(n, load_params(n)) for n in TARGETS_N] + [("paper structure, 2 kHz", paper_structure_2khz())]
    rows = []
    for name, p in cases:
        rate = p.design.control_rate_hz
        p = p.replace({"multibody": {"timestep_s": 1.0 / rate / MUJOCO_SUBSTEPS},
                       "design": p.to_dict()["design"]})
        r = simulate(
            RunSpec.of(p, Scenario("constant", COMPENSATION, duration_s), p.design.controllers[0],
                       plant="mujoco", plant_options={**MUJOCO_EFFECTS, "seed": seed}),
            progress=False,
        )
        m = r.metrics
        target = TARGETS_N.get(name, TARGETS_N["adaptive_2khz"])
        err, tq = m["max_force_error_N"], m["max_abs_torque_window_Nm"]
        rows.append({"gainset": name, "controller": p.design.controllers[0], "rate_hz": rate,
                     "ended": m["ended"], "verdict": m["verdict"], "reasons": m["reasons"],
                     "max_force_error_after_5s_N": err,
                     "rms_force_error_after_5s_N": m["rms_force_error_N"],
                     "max_abs_torque_after_5s_Nm": tq, "target_N": target,
                     "meets_error": bool(m["stable"] and err is not None and err <= target),
                     "meets_torque": bool(m["stable"] and tq is not None and tq <= TORQUE_TARGET_NM)})
    return rows


def _ended(row: dict[str, Any]) -> str:
    """Returns a row's "ended, verdict" cell (the verdict with its reasons where not ok)."""
    return f"{row['ended']}, {verdict_cell(row)}" if "verdict" in row else str(row["ended"])


def _long_case(name: str, compensation: str, reference: str, plant: str,
               duration_s: float) -> dict[str, Any]:
    p = load_params(name)
    rate = p.design.control_rate_hz
    opts: dict[str, Any] = {}
    if plant == "mujoco":
        p = p.replace({"multibody": {"timestep_s": 1.0 / rate / MUJOCO_SUBSTEPS},
                       "design": p.to_dict()["design"]})
        opts = dict(MUJOCO_EFFECTS)
    r = simulate(
        RunSpec.of(p, Scenario(reference, compensation, duration_s), p.design.controllers[0],
                   plant=plant, plant_options=opts, log_rate_hz=100.0),
        progress=False,
    )
    return _long_row(name, p, r, compensation, reference, plant, duration_s)


def _long_row(name: str, p: ParamSet, r: RunResult, compensation: str, reference: str,
              plant: str, duration_s: float) -> dict[str, Any]:
    lo, hi = p.adaptation.box(p.device.a_vector())
    est = np.column_stack([r.column(f"a_hat_{i}") for i in range(1, 9)])
    inside = bool(np.all(est >= lo * (1 - 1e-12)) and np.all(est <= hi * (1 + 1e-12)))
    if p.adaptation.law != "projection":
        inside = bool(np.all(np.isfinite(est)))
    first, _ = _errors(r, *FIRST_MINUTE)
    last, _ = _errors(r, duration_s - 60.0, duration_s)
    return {"gainset": name, "law": p.adaptation.law, "compensation": compensation,
            "reference": reference, "plant": plant, "duration_s": duration_s,
            "ended": r.metrics["ended"], "verdict": r.metrics["verdict"],
            "reasons": r.metrics["reasons"], "estimates_inside_box": inside,
            "max_error_first_minute_N": first, "max_error_last_minute_N": last,
            "last_no_worse": bool(last <= first), "max_abs_torque_after_5s_Nm":
            r.metrics["max_abs_torque_window_Nm"]}


def long_runs(*, duration_s: float = LONG_DURATION_S, plants: tuple[str, ...] = ("lumped", "mujoco"),
              sets: tuple[str, ...] = LONG_SETS, progress: Any = None) -> list[dict[str, Any]]:
    """Returns one row per long run (see the module doc), Table 1 with projection last."""
    rows = []
    cases = [(n, c, ref, pl) for pl in plants for n in sets for c in ("full", "partial", "none")
             for ref in ("constant", "sigmoid")]
    for n, c, ref, pl in cases:
        rows.append(_long_case(n, c, ref, pl, duration_s))
        if progress is not None:
            progress(rows[-1])
    p = ParamSet().replace({"adaptation": {"law": "projection"}, "design": ParamSet().to_dict()["design"]})
    r = simulate(
        RunSpec.of(p, Scenario("constant", "none", duration_s), "adaptive", log_rate_hz=100.0),
        progress=False,
    )
    rows.append(_long_row("table1 + projection", p, r, "none", "constant", "lumped", duration_s))
    if progress is not None:
        progress(rows[-1])
    return rows


def _plot(out: Path, rows: list[dict[str, Any]]) -> list[Path]:
    figs = Figures(out)
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for name in MISMATCH_SETS:
        rs = [r for r in rows if r["gainset"] == name]
        f = [r["stiffness_factor"] for r in rs]
        axes[0].plot(f, [r["max_force_error_after_5s_N"] for r in rs], "o-", label=name)
        axes[1].plot(f, [r["rms_force_error_after_5s_N"] for r in rs], "o-", label=name)
    for ax, what in zip(axes, ("max", "RMS")):
        ax.set_xscale("log", base=2)
        ax.set_xlabel("true rope stiffness / nominal k_l")
        ax.set_ylabel(f"{what} |force error| after 5 s [N]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Rope mismatch at 2 kHz, {COMPENSATION} compensation, constant 300 N")
    figs.save(fig, "mismatch_errors.png")
    return figs.paths


def run_study(out: Path, *, long: bool = False, long_duration_s: float = LONG_DURATION_S,
              plants: tuple[str, ...] = ("lumped",), progress: Any = None) -> dict[str, Any]:
    """Runs the study, writes out/adaptation.{json,md} and figures; returns the data."""
    out = Path(out)
    rows = [row for pl in plants for row in mismatch(plant=pl)]
    data: dict[str, Any] = {"mismatch": rows, "targets": targets(),
                            "settling": [ad.evaluate(n, duration_s=SETTLE_DURATION_S)
                                         for n in ad.ADAPTIVE_SETS]}
    if long:
        data["long_runs"] = long_runs(duration_s=long_duration_s, progress=progress)
    figs = _plot(out, [r for r in rows if r["plant"] == plants[0]])
    lines = ["# Adaptation study (issue 15)", "",
             (f"Rope mismatch: the controller keeps the nominal k_l, the plant's rope is the factor "
             f"x as stiff; 2 kHz, {COMPENSATION} compensation, constant 300 N, torso motion (101), "
             f"{DURATION_S:g} s; errors over t >= 5 s [N]."), ""]
    lines += table(["plant", "set", "controller", "k_l factor", "ended, verdict", "max |e| [N]", "RMS e [N]",
                    "a_hat_2 / true a_2 at the end (1: found)"],
                   [[r["plant"], r["gainset"], r["controller"], f"{r['stiffness_factor']:g}", _ended(r),
                     na(r["max_force_error_after_5s_N"], ".2f"), na(r["rms_force_error_after_5s_N"], ".2f"),
                     (f"{r['a_hat_2_end_over_nominal'] / r['a_2_true_over_nominal']:.3f}"
                      if "a_hat_2_end_over_nominal" in r else "-")] for r in rows])
    lines += ["", (f"Targets: MuJoCo plant with every realistic effect ({', '.join(MUJOCO_EFFECTS)}), "
              f"{COMPENSATION} compensation, constant 300 N, {DURATION_S:g} s; over t >= 5 s."), ""]
    lines += table(["set", "controller", "rate [Hz]", "ended, verdict", "max |e| [N]", "target [N]", "RMS e [N]",
                    "max |torque| [N m]"],
                   [[r["gainset"], r["controller"], f"{r['rate_hz']:g}", _ended(r),
                     na(r["max_force_error_after_5s_N"], ".2f"), f"{r['target_N']:g}",
                     na(r["rms_force_error_after_5s_N"], ".2f"), na(r["max_abs_torque_after_5s_Nm"], ".2f")]
                    for r in data["targets"]])
    lines += ["", (f"How the estimates move: lumped plant, {COMPENSATION} compensation, constant 300 N, "
              f"{SETTLE_DURATION_S:g} s, a_hat(0) = a. Settling: the time after which an estimate's "
              "mean over each 1 s gait period stays within 1 % of its box width of the last one; "
              "'on bound': the share of the run it rests on a bound of its box."), ""]
    lines += table(["set", "max |e| [N]"] + [f"a{i}: settle [s] / on bound / end [x a]" for i in range(1, 9)],
                   [[r["gainset"], na(r["max_force_error_after_5s_N"], ".2f")]
                    + [f"{s_:g} / {b:.2f} / {e:.3f}" for s_, b, e in
                       zip(r["estimates_settle_s"], r["fraction_at_bound"], r["estimates_end_over_a"])]
                    for r in data["settling"]])
    if long:
        lines += ["", (f"Long runs ({long_duration_s:g} s): first minute after settling = "
                  f"{FIRST_MINUTE[0]:g}-{FIRST_MINUTE[1]:g} s, last minute = the last 60 s."), ""]
        lines += table(["set", "law", "plant", "compensation", "reference", "ended, verdict", "inside box",
                        "max |e| first min [N]", "max |e| last min [N]", "last <= first"],
                       [[r["gainset"], r["law"], r["plant"], r["compensation"], r["reference"], _ended(r),
                         r["estimates_inside_box"], na(r["max_error_first_minute_N"], ".2f"),
                         na(r["max_error_last_minute_N"], ".2f"), r["last_no_worse"]]
                        for r in data["long_runs"]])
    lines += [""] + [f"![{p.stem}]({p.name})" for p in figs]
    write_report(out, "adaptation", data, markdown(lines))
    return data
