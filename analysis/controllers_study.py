"""Returns ``bws study controllers``: every controller designed by ``bws design`` at each rate,
with and without one period of delay, then run on the realistic MuJoCo plant.

The grid (:class:`Grid`; ``--quick``: :data:`QUICK`): each controller of
:data:`CONTROLLERS` at 500 Hz, 1, 2 and 5 kHz, without and with one period of delay
between the measurement and its torque, designed by ``analysis.drive_design`` (the margins
over the rope 0.5-2x; one design for the noiseless torso sensor and one for the noisy one,
``bws design --torso-noise``; the adaptive law adapts with the ``[adaptation]`` of the
shipped adaptive set nearest in rate, :func:`adaptation_source`), then each design run on
the MuJoCo plant with every effect (friction, force noise, quantisation, servo limit,
compliant patient; the measurement delay where the design has one) on the tendon rope and
on the sectioned rope with pulley inertia, bearing friction and rope damping; the plant's
rope 0.5, 1 and 2 x as stiff as the controller assumes; the torso sensor exact or with
0.1 mm RMS Gaussian noise (added to the z the controller reads,
``analysis.cascade_design.DelayedController``). Constant 300 N, partial compensation (only
z is measured); max |force error| over 5 s to the end.

Every design and every run is a task of ``executor`` (``submit(fn, *args) -> handle`` with
``result()``: ``bws_mj.sweep.tasks.TaskExecutor``, the engine of ``bws sweep``, which the
command hands in; None: here, one after another). The tasks are module functions
(:func:`design_task`, :func:`run_task`) of plain arguments, so any worker runs them.

The conclusion (:func:`adaptation_findings`) is measured, not assumed: the adaptive
force-integral law against the same structure without adaptation (force-integral) and
against the best controller of a good structure (lqg, cascade), point by point.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from analysis import drive_design as dd, loop_margins as lm
from analysis.cascade_design import DelayedController
from analysis.plotting import pyplot
from analysis.report import Figures, figure_links, markdown, table, write_report
from analysis.tasks import submit
from bws_mj.errors import ParameterError
from bws_mj.loop import simulate
from bws_mj.params import DEFAULTS, ParamSet, load_params, shipped_gainsets
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from controllers import make_controller

CONTROLLERS = ("model-based", "force-integral", "adaptive-force-integral", "lqg", "cascade")
RATES_HZ = (500.0, 1000.0, 2000.0, 5000.0)
DELAYS = (0, 1)
ROPES = ("tendon", "sectioned")
ROPE_SCALES = (0.5, 1.0, 2.0)
TORSO_NOISES_M = (0.0, 1.0e-4)
#: Simulated time of each run [s] (the window is 5 s to the end).
DURATION_S = DEFAULTS.run.duration_s
#: The structures judged good for a drive with delay (the conclusion compares with them).
GOOD_STRUCTURE = ("lqg", "cascade")
#: Relative difference below which two errors count as the same in the conclusion.
SAME_WITHIN = 0.10


@dataclass(frozen=True)
class Grid:
    """Returns the axes of the study."""

    controllers: tuple[str, ...] = CONTROLLERS
    rates_hz: tuple[float, ...] = RATES_HZ
    delays: tuple[int, ...] = DELAYS
    ropes: tuple[str, ...] = ROPES
    rope_scales: tuple[float, ...] = ROPE_SCALES
    torso_noises_m: tuple[float, ...] = TORSO_NOISES_M
    duration_s: float = DURATION_S

    @property
    def runs(self) -> int:
        """Returns the number of MuJoCo runs."""
        return (len(self.controllers) * len(self.rates_hz) * len(self.delays) * len(self.ropes)
                * len(self.rope_scales) * len(self.torso_noises_m))


#: ``--quick``: a handful of points (the cascade, whose design is the fastest, at 1 kHz with
#: one period of delay, both rope models at 1x, both torso sensors, 6 s runs: 4 runs).
QUICK = Grid(controllers=("cascade",), rates_hz=(1000.0,), delays=(1,), rope_scales=(1.0,),
             duration_s=6.0)



def design_task(controller: str, rate_hz: float, delay_periods: int, torso_noise_m: float,
                torque_limit_nm: float) -> dict[str, Any]:
    """Returns one design of Table 1's device (``bws design``), as plain data: its TOML
    sections, margins over the rope range, predicted error; ``error`` where it cannot be
    designed (a ParameterError's message)."""
    params = ParamSet()
    head = {"controller": controller, "rate_hz": rate_hz, "delay_periods": delay_periods,
            "torso_noise_m": torso_noise_m, "adaptation_from": None}
    extra: dict[str, Any] = {}
    try:
        if controller.startswith("adaptive"):
            name = adaptation_source(rate_hz)
            extra = {"adaptation": load_params(name).to_dict()["adaptation"]}
            params = params.replace(extra)
            head["adaptation_from"] = name
        spec = dd.DesignSpec(rate_hz, delay_periods, torque_limit_nm, 0.0, torso_noise_m,
                             lm.MarginTargets.of(params))
        d = dd.make_design(params, controller, spec)
    except ParameterError as exc:
        return {**head, "error": str(exc)}
    except Exception as exc:  # noqa: BLE001 -- a design that raises is a row, not the study's end
        return {**head, "error": f"{type(exc).__name__}: {exc}"}
    w = d.worst
    return {**head, "error": None, "sections": {**d.sections, **extra}, "margins_met": d.met,
            "failures": d.failures[:3], "candidates": d.candidates,
            "gain_margin_db": min(w["gain_margin_up_db"], w["gain_margin_down_db"]),
            "phase_margin_deg": w["phase_margin_deg"],
            "delay_margin_periods": w["delay_margin_periods"],
            "modulus_margin": w["modulus_margin"], "radius": w["radius"],
            "predicted_n": d.predicted["max_estimate_n"]}


def adaptation_source(rate_hz: float) -> str:
    """Returns the shipped adaptive gain set whose design rate is nearest ``rate_hz`` (on a
    log scale): its ``[adaptation]`` (law, box, designed gammas) is the one the study's
    adaptive designs adapt with (``bws design`` designs the PD and integral gains only)."""
    best: tuple[float, str] | None = None
    for name in sorted(shipped_gainsets()):
        d = load_params(name).design
        if d.controllers and d.controllers[0].startswith("adaptive"):
            dist = abs(math.log(d.control_rate_hz / rate_hz))
            if best is None or dist < best[0]:
                best = (dist, name)
    if best is None:
        raise ParameterError("no shipped adaptive gain set gives an [adaptation] to adapt with")
    return best[1]


def run_task(design: dict[str, Any], rope: str, rope_scale: float, duration_s: float,
             seed: int = 0) -> dict[str, Any]:
    """Returns one MuJoCo run of a design (:func:`design_task`) with every effect, the rope
    ``rope_scale`` x as stiff as the controller assumes, the design's torso noise; a run that
    raises is a row with ``error`` set."""
    t0 = time.perf_counter()
    c, rate, zn = design["controller"], design["rate_hz"], design["torso_noise_m"]
    head = {"controller": c, "rate_hz": rate, "delay_periods": design["delay_periods"],
            "torso_noise_m": zn, "rope": rope, "rope_scale": rope_scale}
    try:
        return {**head, **_run(design, rope, rope_scale, duration_s, seed), "error": None,
                "run_wall_s": time.perf_counter() - t0}
    except Exception as exc:  # noqa: BLE001 -- a run that raises is a row, not the study's end
        return {**head, "ended": "error", "stable": False, "max_force_error_n": math.inf,
                "rms_force_error_n": math.inf, "max_abs_torque_after_start_nm": None,
                "error": f"{type(exc).__name__}: {exc}", "run_wall_s": time.perf_counter() - t0}


def _run(design: dict[str, Any], rope: str, rope_scale: float, duration_s: float,
         seed: int) -> dict[str, Any]:
    c, rate, zn = design["controller"], design["rate_hz"], design["torso_noise_m"]
    params = ParamSet().replace(design["sections"])  # what the controller assumes
    k = params.device.rope_stiffness_n_per_m * rope_scale
    true = params.replace({"device": {"rope_stiffness_n_per_m": k},
                           "design": params.to_dict()["design"]})
    eff = {**dd.MUJOCO_EFFECTS, **dd.MUJOCO_ROPES[rope],
           "measurement_delay": design["delay_periods"] >= 1}
    ctrl: Any = make_controller(c, params, 1.0 / rate)
    if zn > 0.0:  # the torso sensor's noise on the z the controller reads
        ctrl = DelayedController(ctrl, 0, 0.0, seed, zn)
    r = simulate(
        RunSpec.of(true, Scenario("constant", "partial", duration_s), ctrl, plant="mujoco",
                   control_rate_hz=rate, plant_options={**eff, "seed": seed}),
        progress=False, keep_data=False,
    )
    m = r.metrics
    ok = bool(m["stable"]) and m["ended"] == "completed"
    return {"ended": m["ended"], "stable": ok,
            "max_force_error_n": float(m["max_force_error_N"]) if ok else math.inf,
            "rms_force_error_n": float(m["rms_force_error_N"]) if ok else math.inf,
            "max_abs_torque_after_start_nm": m.get("max_abs_torque_window_Nm")}


def run_study(out: Path, *, grid: Grid = Grid(), executor: Any = None,
              progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Writes out/controllers.md, .json, .csv and the figures; returns the data."""
    t0 = time.perf_counter()
    umax = ParamSet().multibody.servo_torque_limit_nm
    say = progress or (lambda s: None)
    cases = [(c, f, n) for c in grid.controllers for f in grid.rates_hz for n in grid.delays]
    dtasks = {(c, f, n, z): submit(executor, design_task, c, f, n, z, umax)
              for c, f, n in cases for z in grid.torso_noises_m}
    designs: dict[tuple, dict[str, Any]] = {}
    rtasks: dict[tuple, Any] = {}
    for key, task in dtasks.items():  # each design's runs go out as soon as it is made
        d = designs[key] = task.result()
        if d["error"] is None:
            for rope in grid.ropes:
                for s in grid.rope_scales:
                    rtasks[key + (rope, s)] = submit(executor, run_task, d, rope, s,
                                                      grid.duration_s)
    say(f"{len(designs)} designs made, {len(rtasks)} MuJoCo runs submitted "
        f"({time.perf_counter() - t0:.0f} s)")
    runs: dict[tuple, dict[str, Any]] = {}
    for done, (key, task) in enumerate(rtasks.items(), start=1):
        runs[key] = task.result()
        if done % max(1, len(rtasks) // 20) == 0 or done == len(rtasks):
            say(f"{done}/{len(rtasks)} runs ({time.perf_counter() - t0:.0f} s)")
    rows = _rows(grid, cases, designs, runs)
    wall = time.perf_counter() - t0
    data = {"grid": {**grid.__dict__, "runs": grid.runs}, "rows": rows,
            "runs": list(runs.values()), "designs": [_lean(d) for d in designs.values()],
            "findings": adaptation_findings(list(runs.values())), "wall_s": wall}
    _write(out, grid, data)
    return data


def _lean(d: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in d.items() if k != "sections"} | (
        {"gains": {s: v for s, v in d["sections"].items() if s != "design"}}
        if d.get("sections") else {})


def _rows(grid: Grid, cases: list[tuple], designs: dict[tuple, dict[str, Any]],
          runs: dict[tuple, dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for c, f, n in cases:
        d = designs[(c, f, n, grid.torso_noises_m[0])]
        row: dict[str, Any] = {"controller": c, "rate_hz": f, "delay_periods": n,
                               "error": d["error"], "errors_n": {}}
        if d["error"] is None:
            row.update({k: d[k] for k in ("margins_met", "gain_margin_db", "phase_margin_deg",
                                          "delay_margin_periods", "modulus_margin",
                                          "predicted_n")})
        for rope in grid.ropes:
            for z in grid.torso_noises_m:
                row["errors_n"][_col(rope, z)] = [
                    runs[(c, f, n, z, rope, s)]["max_force_error_n"]
                    if (c, f, n, z, rope, s) in runs else None for s in grid.rope_scales]
        rows.append(row)
    return rows


def _col(rope: str, z: float) -> str:
    return f"{rope}, torso noise {z * 1e3:g} mm"


def adaptation_findings(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Returns, over the points where both ran, how the adaptive force-integral law compares
    with force-integral (the same structure, no adaptation) and with the best of the good
    structures (:data:`GOOD_STRUCTURE`): counts better / same / worse (within
    :data:`SAME_WITHIN`) and the points where it is better."""
    def key(r: dict[str, Any]) -> tuple:
        return (r["rate_hz"], r["delay_periods"], r["torso_noise_m"], r["rope"],
                r["rope_scale"])

    by: dict[str, dict[tuple, float]] = {}
    for r in runs:
        by.setdefault(r["controller"], {})[key(r)] = r["max_force_error_n"]
    ad = by.get("adaptive-force-integral", {})
    out: dict[str, Any] = {}
    good = {k: min(by[c][k] for c in GOOD_STRUCTURE if c in by and k in by[c])
            for k in ad if any(c in by and k in by[c] for c in GOOD_STRUCTURE)}
    for name, other in (("vs_force_integral", by.get("force-integral", {})),
                        ("vs_good_structure", good)):
        better, same, worse, wins = 0, 0, 0, []
        for k, e in ad.items():
            if k not in other:
                continue
            o = other[k]
            if not (math.isfinite(e) or math.isfinite(o)):
                same += 1
            elif e < o * (1.0 - SAME_WITHIN):
                better += 1
                wins.append({"rate_hz": k[0], "delay_periods": k[1], "torso_noise_m": k[2],
                             "rope": k[3], "rope_scale": k[4], "adaptive_n": e, "other_n": o})
            elif e > o * (1.0 + SAME_WITHIN):
                worse += 1
            else:
                same += 1
        out[name] = {"better": better, "same": same, "worse": worse, "points": wins}
    return out


def _f(v: float | None, s: str = ".2f") -> str:
    if v is None:
        return "-"
    return "diverged" if not math.isfinite(v) else f"{v:{s}}"


def _write(out: Path, grid: Grid, data: dict[str, Any]) -> None:
    rows = data["rows"]
    cols = [_col(r, z) for r in grid.ropes for z in grid.torso_noises_m]
    scales = " / ".join(f"{s:g}x" for s in grid.rope_scales)
    lines = ["# bws study controllers", "",
             (f"Each controller designed by `bws design` (margins over the rope 0.5-2x) at each "
             "rate, without and with one period of delay, then run on the MuJoCo plant with "
             "every effect (friction, force noise, quantisation, the "
             f"{ParamSet().multibody.servo_torque_limit_nm:g} N m servo limit, compliant patient, "
             "the measurement delay where the design has one), on the tendon rope and on the "
             "sectioned rope with pulley inertia, bearing friction and rope damping. Constant "
             f"300 N, partial compensation, {grid.duration_s:g} s runs: max |force error| [N] "
             f"over 5-{grid.duration_s:g} s, the plant's rope {scales} as stiff as the "
             "controller assumes (one cell). Torso noise: Gaussian, RMS, on the z the "
             "controller reads; the noisy runs use the design for that noise. Margins and the "
             "prediction: the design for the exact torso sensor, lumped plant. The adaptive "
             "law adapts with the [adaptation] (law, box, gammas) of the shipped adaptive set "
             "nearest in rate (adaptive_1khz, _2khz, _5khz)."), "",
             f"{len(data['runs'])} runs; wall time {data['wall_s']:.0f} s.", ""]
    lines += table(["controller", "rate [Hz]", "delay", "margins met", "GM [dB]", "PM [deg]",
                    "predicted [N]"] + [f"{c} [N]" for c in cols],
                   [[r["controller"], f"{r['rate_hz']:g}", r["delay_periods"],
                     ("yes" if r["margins_met"] else "no") if r["error"] is None else "error",
                     _f(r.get("gain_margin_db")), _f(r.get("phase_margin_deg"), ".1f"),
                     _f(r.get("predicted_n"))]
                    + [" / ".join(_f(v) for v in r["errors_n"][c]) for c in cols]
                    for r in rows])
    errs = [f"- {r['controller']} {r['rate_hz']:g} Hz delay {r['delay_periods']}: {r['error']}"
            for r in rows if r["error"]]
    if errs:
        lines += ["", "Not designed:"] + errs
    lines += ["", "## Does adapting still add something?", ""] + _findings_text(data["findings"])
    figs = Figures(out)
    _plots(figs, grid, rows)
    lines += [""] + figure_links(figs.paths) + [""]
    write_report(out, "controllers", data, markdown(lines))
    with open(out / "controllers.csv", "w", newline="", encoding="utf-8") as fh:
        keys = ["controller", "rate_hz", "delay_periods", "torso_noise_m", "rope", "rope_scale",
                "ended", "stable", "max_force_error_n", "rms_force_error_n",
                "max_abs_torque_after_start_nm", "run_wall_s", "error"]
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for r in data["runs"]:
            w.writerow({k: r.get(k) for k in keys})


def _findings_text(fd: dict[str, Any]) -> list[str]:
    a, g = fd.get("vs_force_integral"), fd.get("vs_good_structure")
    lines = []
    if a and a["better"] + a["same"] + a["worse"]:
        lines.append(f"Adaptive force-integral against force-integral (the same structure, "
                     f"designed the same way, no adaptation), point by point: better at "
                     f"{a['better']}, the same (within {SAME_WITHIN:.0%}) at {a['same']}, worse "
                     f"at {a['worse']}.")
        lines += [f"- {p['rate_hz']:g} Hz, delay {p['delay_periods']}, {p['rope']} rope "
                  f"{p['rope_scale']:g}x, torso noise {p['torso_noise_m'] * 1e3:g} mm: "
                  f"{_f(p['adaptive_n'])} N against {_f(p['other_n'])} N"
                  for p in a["points"][:12]]
        if len(a["points"]) > 12:
            lines.append(f"- and {len(a['points']) - 12} more (controllers.json)")
        lines.append("")
    if g and g["better"] + g["same"] + g["worse"]:
        lines.append(f"Against the better of lqg and cascade at the same point: better at "
                     f"{g['better']}, the same at {g['same']}, worse at {g['worse']}.")
        for p in g["points"][:12]:
            lines.append(f"- {p['rate_hz']:g} Hz, delay {p['delay_periods']}, {p['rope']} rope "
                         f"{p['rope_scale']:g}x, torso noise {p['torso_noise_m'] * 1e3:g} mm: "
                         f"{_f(p['adaptive_n'])} N against {_f(p['other_n'])} N")
    return lines or ["Not measured here (the grid lacks the adaptive law or a comparison)."]


def _plots(figs: Figures, grid: Grid, rows: list[dict[str, Any]]) -> None:
    plt = pyplot()
    nd, nr = len(grid.delays), len(grid.ropes)
    fig, axes = plt.subplots(nd, nr, figsize=(5 * nr, 3.4 * nd), squeeze=False, sharey=True)
    for i, n in enumerate(grid.delays):
        for j, rope in enumerate(grid.ropes):
            ax = axes[i][j]
            for c in grid.controllers:
                rr = [r for r in rows if r["controller"] == c and r["delay_periods"] == n]
                for z, style in zip(grid.torso_noises_m, ("o-", "x--")):
                    ys = []
                    for r in rr:  # the worst over the rope scales, capped for the log axis
                        v = [e for e in r["errors_n"][_col(rope, z)] if e is not None]
                        ys.append(min(max(v), 1e3) if v else math.nan)
                    ax.plot([r["rate_hz"] for r in rr], ys, style,
                            label=f"{c}{', noisy z' if z else ''}")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_title(f"{rope} rope, delay {n}", fontsize=9)
            ax.set_xlabel("control rate [Hz]")
            ax.set_ylabel("max |force error| [N], worst rope x (cap 1 kN)", fontsize=8)
            ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=6)
    fig.tight_layout()
    figs.save(fig, "controllers.png")
