"""Returns the validation report: every study run, then report.json, report.md and the
figures written (:func:`run_validation`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from analysis import report as rw
from analysis.validate.closed_loop import (
    closed_loop_markdown,
    closed_loop_note,
    closed_loop_results,
    closed_loop_setup,
    integrator_check,
    integrator_markdown,
    plot_closed_loop,
    submit_closed_loop,
)
from analysis.validate.common import (
    LUMPED_ASSUMPTIONS,
    PRACTICAL_GAINSET,
    Check,
    PlantFactory,
    mujoco_factory,
    practical_params,
)
from analysis.validate.effects import (
    ROPE_EFFECTS_STUDY,
    effects_markdown,
    effects_rows,
    submit_effects,
)
from analysis.validate.envelope import (
    ENVELOPES,
    envelope_markdown,
    envelope_result,
    plot_envelope,
    submit_envelope,
)
from analysis.validate.open_loop import (
    frequency_response_markdown,
    open_loop_setup,
    plot_open_loop,
    submit_open_loop,
)
from analysis.validate.rope_checks import (
    gainset_rope_check,
    gainset_rope_markdown,
    stiffness_mismatch,
    stiffness_mismatch_markdown,
)
from bws_mj.params import ParamSet
from bws_mj.results import prepare_out_dir
from bws_mj.runner import RunStore
from bws_mj.stability import default_control_rate_hz

TITLE = "# Lumped model against the MuJoCo multibody model"


def write_report(out: Path, checks: list[Check], sections: dict[str, Any]) -> dict[str, Any]:
    """Writes report.json and report.md (the checks, then each of ``sections["markdown"]``);
    returns the report."""
    diverged, flags = diverged_rows(sections), flagged(sections)
    report = {
        "passed": all(c.passed for c in checks),
        "n_checks": len(checks),
        "n_failed": sum(not c.passed for c in checks),
        "checks": [asdict(c) for c in checks],
        "diverged_rows": diverged,
        "flags": flags,
        **sections,
    }
    rows = []
    for c in checks:
        v = "n/a" if c.value is None or not math.isfinite(c.value) else f"{c.value:.4g}"
        rows.append(
            (
                c.name,
                c.metric,
                f"{v} {c.unit}",
                f"{c.tolerance:g} {c.unit}",
                "yes" if c.passed else "**NO**",
                c.scenario,
            )
        )
    lines = [TITLE, "", headline(report), ""]
    lines += rw.table(("check", "metric", "value", "tolerance", "passed", "scenario"), rows)
    for title, body in sections.get("markdown", {}).items():
        lines += ["", f"## {title}", "", body]
    rw.write_report(out, "report", report, rw.markdown(lines))
    return report


def diverged_rows(sections: dict[str, Any]) -> list[str]:
    """Returns the rows of the report's tables whose MuJoCo (or lumped) run diverged, named
    by table and row: the closed-loop scenarios (their checks fail too), the effects and the
    envelope cells (no checks: counted by no headline but this one)."""
    out = []
    for i in sections.get("closed_loop") or []:
        for plant in ("lumped", "mujoco"):
            if not i[plant]["stable"]:
                out.append(f"closed loop: {i['scenario']} ({plant} diverged at "
                           f"{i[plant]['simulated_s']:.4g} s)")
    for r in sections.get("effects") or []:
        if not r["mujoco"]["stable"]:
            out.append(f"effects: {r['effect']}, {r['controller']}")
    for e in sections.get("envelopes") or []:
        for c in e["cells"]:
            if not c["mujoco_stable"]:
                out.append(f"envelope {e['name']}: {100 * c['peak_to_peak_m']:.1f} cm, "
                           f"{c['stride_frequency_hz']:g} Hz")
    return out


def flagged(sections: dict[str, Any]) -> list[str]:
    """Returns the report's flags: each envelope outside its tolerance (no check)."""
    return [f"envelope {e['name']}: {e['flag']}" for e in sections.get("envelopes") or []
            if e.get("flag")]


def headline(report: dict[str, Any]) -> str:
    """Returns the report's first line: the checks that pass (only checks are counted), then
    the rows that diverged and the flags, which are no checks."""
    n, failed = report["n_checks"], report["n_failed"]
    text = f"{n - failed} of {n} checks pass."
    if report["diverged_rows"]:
        rows = report["diverged_rows"]
        text += (f" **{len(rows)} row(s) of the tables below diverged** (the effects and "
                 "envelope rows are no checks): " + "; ".join(rows) + ".")
    if report["flags"]:
        text += " **Flagged:** " + "; ".join(report["flags"]) + "."
    return text


def run_validation(
    out: Path,
    *,
    quick: bool = False,
    params: ParamSet | None = None,
    mujoco_params: ParamSet | None = None,
    make_plant: PlantFactory = mujoco_factory,
    progress: Callable[[str], None] | None = None,
    seed: int = 0,
    mcap: bool = True,
    rope_effects: bool = False,
    executor: Any = None,
    viz_rate_hz: float | None = None,
) -> dict[str, Any]:
    """Runs every study, writes report.md, report.json and the plots; returns the report.

    ``params`` drives the lumped plant and the controllers (Table 1 by default);
    ``mujoco_params`` the MuJoCo plant (the same by default; a test breaks it on purpose).
    The closed-loop, effect and envelope runs are saved under DIR/runs/NNN_name/
    (metrics.json, timeseries.csv and, unless ``mcap`` is False, run.mcap); the open-loop
    runs (the sine dwells are logged at up to 100 kHz for the fit) are not.
    ``rope_effects`` adds the sectioned rope's effects (ROPE_EFFECTS_STUDY) to the effects
    table (off by default: the report without them is the one before issue 16).
    ``executor`` (``submit(fn, *args)`` -> handle with ``result()``; the command hands in one
    on Dask) makes the independent runs and the open-loop study in parallel; the report, its
    numbers and the run folders are those of the serial path (None: here, one after another).
    ``viz_rate_hz``: rate of the 3D scene in each run.mcap (None: ``bws_mj.mcap.VIZ_RATE_HZ``).
    """
    out = prepare_out_dir(out)
    store = RunStore(out / "runs", mcap=mcap, executor=executor, viz_rate_hz=viz_rate_hz)
    params = params or ParamSet()
    mj_params = mujoco_params or params
    say = progress or (lambda s: None)
    rate = default_control_rate_hz(params)
    # Every run is submitted first, in the order of the serial report (the store numbers its
    # folders so), then the results are taken in that order; without an executor each is
    # made as it is submitted, one after another, as the studies always ran.
    say("open loop: torque step, frequency response, torso with the motor held")
    ol = submit_open_loop(store, params, mj_params, make_plant, LUMPED_ASSUMPTIONS, quick=quick)
    say("closed loop: 2 controllers x 3 variants x 2 references on both plants")
    cl = submit_closed_loop(
        params, mj_params, make_plant, LUMPED_ASSUMPTIONS, quick=quick, rate_hz=rate, store=store
    )
    if executor is None:  # the order the serial report always had
        cl_checks, cl_infos, runs = closed_loop_results(params, cl)
        integ = integrator_check(params, runs, rate, store)
    prac = practical_params()
    prac_rate = prac.design.control_rate_hz  # before a device override un-states the design
    if mujoco_params:
        prac = prac.replace({"device": asdict(mj_params.device)})
    v = _Validation(params, make_plant, store, quick=quick, seed=seed, rate_hz=rate,
                    practical=prac, practical_rate_hz=prac_rate)
    eff = _submit_effects(v, rope_effects=rope_effects, say=say)
    rope_pending = None
    if rope_effects:
        say("shipped gain sets on the sectioned rope; rope-stiffness mismatch")
        rope_pending = (store.call(gainset_rope_check, quick=quick),
                        store.call(stiffness_mismatch, quick=quick))
    say("validity envelopes over torso amplitude and stride frequency")
    env_pending = _submit_envelopes(v)
    if executor is not None:
        cl_checks, cl_infos, runs = closed_loop_results(params, cl)
        integ = integrator_check(params, runs, rate, store)
    ol_checks, ol_info = ol.result()
    res = _Results(
        cl_infos, runs, integ, ol_info,
        eff_rows=[row for pending in eff for row in effects_rows(pending)],
        envs=[envelope_result(pending) for pending in env_pending],
        rope_rows=[h.result() for h in rope_pending] if rope_pending else None)
    return write_report(out, ol_checks + cl_checks, _sections(v, res, rw.Figures(out)))


@dataclass(frozen=True)
class _Validation:
    """What every study of a validation runs with: the parameters of the lumped plant and
    the controllers, the MuJoCo plant's factory, the run store, quick mode, the noise seed,
    the control rate [Hz], and the practical gain set (on the MuJoCo plant's device) with
    the rate [Hz] it was designed for."""

    params: ParamSet
    make_plant: PlantFactory
    store: Any
    quick: bool
    seed: int
    rate_hz: float
    practical: ParamSet
    practical_rate_hz: float

    @property
    def practical_label(self) -> str:
        return f"{self.practical_rate_hz / 1000:g} kHz gain set"


@dataclass(frozen=True)
class _Results:
    """The studies' results the report is written from."""

    cl_infos: Any
    runs: Any
    integ: Any
    ol_info: dict[str, Any]
    eff_rows: list[Any]
    envs: list[Any]
    rope_rows: list[Any] | None


def _submit_effects(v: _Validation, *, rope_effects: bool, say: Callable[[str], None]
                    ) -> list[Any]:
    """Submits the effects studies (the practical set; and Table 1's gains, but in quick
    mode; with ``rope_effects`` those of the sectioned rope too); returns them pending."""
    prac, prac_rate, prac_label = v.practical, v.practical_rate_hz, v.practical_label
    quick = v.quick
    params, make_plant, rate, seed, store = v.params, v.make_plant, v.rate_hz, v.seed, v.store
    say("effects of the richer MuJoCo model")
    eff = [
        submit_effects(
            prac,
            make_plant,
            quick=quick,
            rate_hz=prac_rate,
            label=f"{prac_label} ({PRACTICAL_GAINSET}.toml)",
            controllers=("model-based",),
            seed=seed,
            store=store,
        )
    ]
    if not quick:
        eff.append(submit_effects(
            params,
            make_plant,
            quick=quick,
            rate_hz=rate,
            label="Table 1 gains",
            seed=seed,
            store=store,
        ))
    if rope_effects:
        say("effects of the sectioned rope")
        eff.append(submit_effects(
            prac, make_plant, quick=quick, rate_hz=prac_rate,
            label=f"{prac_label} ({PRACTICAL_GAINSET}.toml)", controllers=("model-based",),
            seed=seed, store=store, studies=ROPE_EFFECTS_STUDY,
        ))
        if not quick:
            eff.append(submit_effects(
                params, make_plant, quick=quick, rate_hz=rate, label="Table 1 gains", seed=seed,
                store=store, studies=ROPE_EFFECTS_STUDY,
            ))
    return eff


def _submit_envelopes(v: _Validation) -> list[Any]:
    """Submits the validity envelopes of the practical set (ENVELOPES); returns them pending."""
    return [
        submit_envelope(
            v.practical,
            v.make_plant,
            quick=v.quick,
            rate_hz=v.practical_rate_hz,
            effects=e,
            name=n,
            seed=v.seed,
            store=v.store,
        )
        for n, e in ENVELOPES.items()
    ]


def _sections(v: _Validation, res: _Results, figures: rw.Figures) -> dict[str, Any]:
    """Plots the studies into ``figures``; returns the report's sections (its markdown
    included)."""
    params, rate, quick = v.params, v.rate_hz, v.quick
    plot_closed_loop(figures, res.runs)
    plot_open_loop(figures, res.ol_info)
    for e in res.envs:
        plot_envelope(figures, e)
    fr = res.ol_info["frequency_response"]
    rope_rows = res.rope_rows
    md = {
        "Set-up": " ".join(
            (
                "Both plants run the same controller objects in the same loop.",
                closed_loop_setup(params, LUMPED_ASSUMPTIONS, rate_hz=rate, quick=quick),
                open_loop_setup(params, fr),
            )
        )
        + (" **Quick mode: short horizons.**" if quick else ""),
        "Closed-loop agreement": (
            closed_loop_note(res.cl_infos)
            + "\n\n"
            + closed_loop_markdown(res.cl_infos)
            + integrator_markdown(res.integ)
        ),
        "Frequency response (motor torque to rope force)": frequency_response_markdown(fr),
        "Where the lumped model breaks": effects_markdown(
            res.eff_rows, params,
            quick_note=f"Quick mode: {v.practical_label} only." if quick else ""
        ),
        "Validity envelope": "\n\n".join(envelope_markdown(e) for e in res.envs),
        "Figures": "\n".join(rw.figure_links(figures.paths)),
    }
    if rope_rows:
        figures_md = md.pop("Figures")
        md["Shipped gain sets on the sectioned rope"] = gainset_rope_markdown(rope_rows[0],
                                                                          quick=quick)
        md["Validity envelope: rope-stiffness mismatch"] = stiffness_mismatch_markdown(
            rope_rows[1], quick=quick)
        md["Figures"] = figures_md
    return {
        "quick": quick,
        "control_rate_hz": rate,
        "closed_loop": res.cl_infos,
        "frequency_response": fr,
        "effects": res.eff_rows,
        "envelopes": res.envs,
        "integrator_check": res.integ,
        "figures": [p.name for p in figures.paths],
        "rope_gainsets": rope_rows[0] if rope_rows else None,
        "rope_stiffness_mismatch": rope_rows[1] if rope_rows else None,
        "markdown": md,
    }
