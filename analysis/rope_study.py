"""Returns the rope study (``bws study rope``): shipped gain sets on each rope preset, on the
MuJoCo plant's sectioned rope with every rope effect, and with the pulleys' inertia at 0.5x
and 1x the solid disc (the sheave of a real preset lies between: 0.54-0.61x).

The controllers keep their own model (Table 1's k_l, 1e6 N/m); the plant's rope is the
preset's, up to 18x softer. Each run: the constant 300 N reference with full compensation,
force errors scored from reference.constant_window_start_s (5 s) to the end. Where the
pulley inertia changes a verdict (a run that holds at one inertia and not at the other),
the report says so. Adaptive and model-based sets on the same preset answer the paper's
question on real ropes: does adapting help there?
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from analysis.report import markdown, table, write_report
from analysis.tasks import submit
from bws_mj.errors import BwsError
from bws_mj.loop import simulate
from bws_mj.params import ROPE_PRESETS, load_params
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

#: Every effect of the sectioned rope (bws_mj.plants.mujoco.effects.EFFECTS).
ALL_ROPE_EFFECTS: dict[str, Any] = {
    "rope": "sectioned", "pulley_inertia": True, "bearing_friction": True,
    "capstan_slip": True, "length_stiffness": True, "rope_law": "fibre",
    "rope_damping": True, "permanent_elongation": True, "rope_mass": True,
}
#: The default gain sets: the 5 kHz set designed for the sectioned rope, and the 5 kHz
#: adaptive set (``--gainsets`` takes any shipped set or params file).
DEFAULT_GAINSETS = ("rate_5khz_rope", "adaptive_5khz")
#: Pulley inertia as a share of the solid disc's (pulley_density_kg_m3 scaled).
INERTIA_FACTORS = (0.5, 1.0)


def run_case(gs: str, preset: str, f: float, duration_s: float,
             max_error_n: float) -> dict[str, Any]:
    """Returns one row of the study: gain set ``gs`` on rope ``preset`` with the pulleys at
    ``f`` times the solid disc's inertia (a task of the sweep executor: plain arguments, a
    plain dict back)."""
    base = load_params(gs)
    ctl = (base.design.controllers or ("model-based",))[0]
    rate = base.design.control_rate_hz or None
    row: dict[str, Any] = {"gainset": gs, "controller": ctl, "preset": preset,
                           "pulley_inertia_of_disc": f}
    p = base.replace({"rope": {
        "preset": preset, "pulley_shape": "solid",
        "pulley_density_kg_m3": base.rope.pulley_density_kg_m3 * f}})
    step = p.multibody.max_timestep_s
    for _ in range(4):  # a lighter pulley needs a shorter physics step
        try:
            q = p.replace({"multibody": {"max_timestep_s": step}})
            r = simulate(
                RunSpec.of(q, Scenario("constant", "full", duration_s), ctl, plant="mujoco",
                           control_rate_hz=rate, log_rate_hz=100.0,
                           plant_options=dict(ALL_ROPE_EFFECTS)),
                progress=False,
            )
        except BwsError as exc:
            if "cannot resolve" not in str(exc):
                row.update(ended="refused", reason=str(exc))
                break
            row.update(ended="refused", reason=str(exc))
            step /= 2.0
            continue
        m = r.metrics
        row.update(ended=m["ended"], max_force_error_N=m.get("max_force_error_N"),
                   rms_force_error_N=m.get("rms_force_error_N"),
                   min_rope_force_N=m.get("min_rope_force_N"),
                   control_rate_hz=m.get("control_rate_hz"), max_timestep_s=step)
        row.pop("reason", None)
        break
    row["holds"] = None if row["ended"] == "refused" else (
        row["ended"] == "completed" and (row.get("min_rope_force_N") is None
                                         or row["min_rope_force_N"] > 0.0))
    err = row.get("max_force_error_N")
    row["meets"] = None if row["holds"] is None else bool(
        row["holds"] and err is not None and err <= max_error_n)
    return row


def run_study(out: Path, *, gainsets: tuple[str, ...] = DEFAULT_GAINSETS,
              presets: tuple[str, ...] = ROPE_PRESETS, duration_s: float = 10.0,
              max_error_n: float = 15.0, executor: Any = None,
              progress: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Runs every gain set on every preset at each pulley inertia; writes out/rope.md and
    out/rope.json; returns the data. A run *holds* where it completes with the rope taut,
    and *meets* the target where it also keeps max |F error| <= ``max_error_n``.

    Each run is a task of ``executor`` (``submit(fn, *args) -> handle`` with ``result()``:
    ``bws_mj.sweep.tasks.TaskExecutor``, as ``bws study controllers`` uses it); ``None``
    runs them here, one after another."""
    cases = [(gs, preset, f) for gs in gainsets for preset in presets for f in INERTIA_FACTORS]
    tasks = [submit(executor, run_case, gs, preset, f, duration_s, max_error_n)
             for gs, preset, f in cases]
    rows: list[dict[str, Any]] = []
    for task in tasks:  # in the order of the cases, whichever finishes first
        row = task.result()
        rows.append(row)
        if progress:
            progress(row)
    flips = _inertia_flips(rows, gainsets, presets)
    data = {"duration_s": duration_s, "max_error_N": max_error_n, "effects": ALL_ROPE_EFFECTS,
            "rows": rows,
            "verdicts_that_depend_on_pulley_inertia": flips}
    write_report(out, "rope", data, markdown(_report_lines(data, gainsets, presets)))
    return data


def _inertia_flips(rows: list[dict[str, Any]], gainsets: tuple[str, ...],
                   presets: tuple[str, ...]) -> list[dict[str, Any]]:
    """Returns the verdicts (holds, meets) of a gain set on a preset that differ between
    the pulley inertias (runs refused left out)."""
    flips = []
    for gs in gainsets:
        for preset in presets:
            pair = [r for r in rows if r["gainset"] == gs and r["preset"] == preset
                    and r["holds"] is not None]
            for what in ("holds", "meets"):
                if len({r[what] for r in pair}) > 1:
                    flips.append({"gainset": gs, "preset": preset, "verdict": what})
    return flips


def _report_lines(data: dict[str, Any], gainsets: tuple[str, ...],
                  presets: tuple[str, ...]) -> list[str]:
    """Returns the lines of rope.md: the setting, the table of runs, the verdicts that
    depend on the pulley inertia, whether adapting helps and the refused runs."""
    duration_s, max_error_n, rows = data["duration_s"], data["max_error_N"], data["rows"]
    flips = data["verdicts_that_depend_on_pulley_inertia"]
    lines = [
        "# Rope study: shipped gain sets on ropes that exist",
        "",
        (f"MuJoCo plant, sectioned rope with every rope effect "
        f"({', '.join(k for k, v in ALL_ROPE_EFFECTS.items() if v is True)}, rope law fibre); "
        f"constant 300 N, full compensation, {duration_s:g} s, errors from 5 s on. The "
        "controllers keep Table 1's k_l; the rope is the preset's (docs/guide/ropes.md). "
        "Pulley inertia: 0.5x and 1x the solid disc (a real preset's sheave: 0.54-0.61x). "
        f"Holds: completed with the rope taut; meets: also max |F error| <= {max_error_n:g} N."),
        "",
    ]

    def cell(v: Any, spec: str = ".3g") -> str:
        return "-" if v is None else format(v, spec)

    lines += table(
        ["gain set", "controller", "preset", "pulley I / disc", "physics step [s]", "ended",
         "holds", "meets", "max \\|F error\\| [N]", "RMS F error [N]", "min rope force [N]"],
        [[r["gainset"], r["controller"], r["preset"], f"{r['pulley_inertia_of_disc']:g}",
          cell(r.get("max_timestep_s")), r["ended"],
          {True: "yes", False: "no", None: "-"}[r["holds"]],
          {True: "yes", False: "no", None: "-"}[r["meets"]], cell(r.get("max_force_error_N")),
          cell(r.get("rms_force_error_N")), cell(r.get("min_rope_force_N"))] for r in rows])
    lines += ["", "## Verdicts that depend on the pulley inertia", ""]
    same = ["- none: every verdict is the same at 0.5x and 1x."]
    lines += ([f"- {x['gainset']} on {x['preset']}: {x['verdict']} at one inertia, not at "
               "the other." for x in flips] or same)
    lines += _adapting_lines(rows, gainsets, presets)
    refused = [r for r in rows if r["ended"] == "refused"]
    if refused:
        lines += ["", "## Refused runs", ""]
        lines += [f"- {r['gainset']} on {r['preset']} at {r['pulley_inertia_of_disc']:g}x: "
                  f"{r['reason']}" for r in refused]
    return lines


def _adapting_lines(rows: list[dict[str, Any]], gainsets: tuple[str, ...],
                    presets: tuple[str, ...]) -> list[str]:
    """Returns the section "Does adapting help?": the first adaptive set against the first
    fixed one on each preset, pulleys 1x (none without both kinds)."""
    adaptive = [g for g in gainsets if any(r["gainset"] == g and "adaptive" in r["controller"]
                                           for r in rows)]
    fixed = [g for g in gainsets if g not in adaptive]
    if not (adaptive and fixed):
        return []
    lines = ["", f"## Does adapting help? ({adaptive[0]} against {fixed[0]}, pulleys 1x)", ""]
    for preset in presets:
        a = next((r for r in rows if r["gainset"] == adaptive[0] and r["preset"] == preset
                  and r["pulley_inertia_of_disc"] == 1.0), None)
        b = next((r for r in rows if r["gainset"] == fixed[0] and r["preset"] == preset
                  and r["pulley_inertia_of_disc"] == 1.0), None)
        if a and b and a.get("max_force_error_N") is not None and b.get(
                "max_force_error_N") is not None:
            ea, eb = a["max_force_error_N"], b["max_force_error_N"]
            lines.append(f"- {preset}: max |F error| {ea:.3g} N adapting, {eb:.3g} N not: "
                         + ("adapting helps" if ea < eb else "adapting does not help"))
    return lines
