"""Returns the sectioned-rope checks of ``bws validate --rope-effects`` (issue 16): every
shipped gain set re-checked on the sectioned rope (sampled-loop spectral radius of the
MuJoCo plant by finite differences, and a closed-loop run), and the validity envelope's
rope-stiffness-mismatch axis (the controller's k_l against the rope's true stiffness).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from analysis.gain_design import load_gainset, paper_structure_gainset_names
from analysis.report import table, verdict_cell
from bws_mj import stability as st
from bws_mj.loop import simulate
from bws_mj.params import ParamSet, load_params
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

#: The rope models of the gain-set check: the tendon rope (the lumped rope's assumptions),
#: the sectioned rope with turning pulleys, with the rope's damping, and with its mass too.
ROPE_VARIANTS: dict[str, dict[str, Any]] = {
    "tendon": {},
    "sections + pulleys": {"rope": "sectioned", "pulley_inertia": True},
    "+ rope damping": {"rope": "sectioned", "pulley_inertia": True, "rope_damping": True},
    "+ rope mass": {"rope": "sectioned", "pulley_inertia": True, "rope_damping": True,
                    "rope_mass": True},
}
#: The scenario of the closed-loop runs: constant 300 N, partial compensation (the
#: paper's experimental variant), the error taken after the start.
DURATION_S, WINDOW_S = 8.0, 3.0
QUICK_DURATION_S, QUICK_WINDOW_S = 2.0, 1.0
#: Controllers of the stiffness-mismatch axis, each with a shipped set it runs with.
MISMATCH_SETS = (("model-based", "rate_2khz"), ("adaptive", "rate_2khz"),
                 ("force-integral", "rate_2khz_delay_robust"),
                 ("adaptive-force-integral", "adaptive_2khz"))
#: The rope's true small-signal stiffness over the controller's k_l.
MISMATCH_FACTORS = (0.5, 0.71, 1.0, 1.41, 2.0)
QUICK_MISMATCH_FACTORS = (0.5, 1.0, 2.0)
#: The sets a quick report checks (all shipped sets otherwise).
QUICK_SETS = ("rate_2khz", "rate_2khz_delay_robust", "rate_2khz_rope")


def _scenario(quick: bool) -> Scenario:
    dur, w0 = (QUICK_DURATION_S, QUICK_WINDOW_S) if quick else (DURATION_S, WINDOW_S)
    return Scenario("constant", "partial", dur, window_start_s=w0)


def _run(params: ParamSet, controller: str, rate_hz: float, opts: dict[str, Any],
         quick: bool, controller_params: ParamSet | None = None) -> dict[str, Any]:
    """Returns stable, max and RMS force error [N] of one closed-loop MuJoCo run."""
    # Here, not at the top: it loads mujoco, which importing this module does not.
    from bws_mj.plants.mujoco.plant import MujocoPlant

    plant = MujocoPlant(params, 1.0 / rate_hz, **opts)  # the plant's own parameters
    res = simulate(
        RunSpec.of(controller_params or params, _scenario(quick), controller, plant=plant,
                   control_rate_hz=rate_hz),
        progress=False,
    )
    m = res.metrics
    ok = m["ended"] == "completed" and m.get("max_force_error_N") is not None
    return {"stable": bool(ok and m["max_force_error_N"] < params.reference.constant_force_n),
            "ended": m["ended"], "max_force_error_N": m.get("max_force_error_N") if ok else None,
            "rms_force_error_N": m.get("rms_force_error_N") if ok else None,
            "verdict": m["verdict"], "reasons": m["reasons"]}


def gainset_rope_check(*, quick: bool = False, names: list[str] | None = None) -> list[dict[str, Any]]:
    """Returns, per shipped gain set (``quick``: QUICK_SETS) and rope model, the MuJoCo
    sampled loop's spectral radius and a closed-loop run's force error (the set's design
    controller at its design rate)."""
    rows = []
    for name in names or (list(QUICK_SETS) if quick else paper_structure_gainset_names()):
        gs = load_gainset(name)
        spec, rate = gs.controller_spec(), gs.control_rate_hz
        row: dict[str, Any] = {"gainset": name, "controller": gs.controller, "rate_hz": rate,
                               "lumped_radius": st.spectral_radius(gs.params, spec, rate)}
        for label, opts in ROPE_VARIANTS.items():
            radius, spread = _radius(gs.params, spec, rate, opts)
            run = _run(gs.params, gs.controller, rate, opts, quick)
            row[label] = {"radius": radius, "radius_spread": spread, **run}
        rows.append(row)
    return rows


#: Base step of the second radius that checks the first (stability.MUJOCO_PERTURBATION over
#: bws_mj.loop.sampled_map.CHECK_RATIO; smaller, as at 1e-6 the force-integral sets' torque
#: bound clips at 5 kHz);
#: radii farther apart than RADIUS_SPREAD are marked as not a linear map's.
CHECK_PERTURBATION, RADIUS_SPREAD = 3e-8, 1e-3


def _radius(params: ParamSet, spec: st.ControllerSpec, rate: float, opts: dict[str, Any],
            controller_params: ParamSet | None = None) -> tuple[float, float]:
    """Returns (radius, |radius at CHECK_PERTURBATION - radius|) of the MuJoCo sampled map."""
    sm = st.mujoco_map(params, spec, rate, opts, controller_params=controller_params)
    assert sm.conditioning["check_step"] == CHECK_PERTURBATION
    return sm.radius, sm.conditioning["radius_spread"]


def _radius_cell(v: dict[str, Any]) -> str:
    if v.get("radius_spread", 0.0) > RADIUS_SPREAD:
        return f"{v['radius']:.4f} (? {v['radius_spread']:.2g} apart at {CHECK_PERTURBATION:g})"
    return f"{v['radius']:.4f}" + ("" if v["radius"] < 1.0 else " **unstable**")


def _num(v: Any, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def _outcome(r: dict[str, Any]) -> str:
    """Returns a run's cell: its max error, or how it failed (a run that completes with an
    error above the set force is one that grows)."""
    if r["stable"]:
        return f"max error {r['max_force_error_N']:.2f} N, verdict {verdict_cell(r, reasons=False)}"
    if r["max_force_error_N"] is not None:
        return f"**grows** (max error {r['max_force_error_N']:.3g} N)"
    return f"**{r['ended']}**"


def gainset_rope_markdown(rows: list[dict[str, Any]], *, quick: bool = False) -> str:
    """Returns the gain-set table of the report."""
    sc = _scenario(quick)
    head = ["gain set", "controller", "rate", "lumped radius"]
    for label in ROPE_VARIANTS:
        head += [f"{label}: radius", f"{label}: max error [N]"]
    body = []
    for r in rows:
        cells = [r["gainset"], r["controller"], f"{r['rate_hz'] / 1000:g} kHz",
                 f"{r['lumped_radius']:.4f}"]
        for label in ROPE_VARIANTS:
            v = r[label]
            cells += [_radius_cell(v), _outcome(v)]
        body.append(cells)
    lost = {label: [r["gainset"] for r in rows if r[label]["radius"] >= 1.0
                    and r[label].get("radius_spread", 0.0) <= RADIUS_SPREAD]
            for label in ROPE_VARIANTS}
    note = (
        f"Each shipped set with its design controller at its design rate. Radius: the sampled "
        f"loop's spectral radius (< 1 stable), lumped (exact ZOH, `bws_mj.stability`) and of the "
        f"MuJoCo plant linearised at rest by central differences of one control period on the "
        f"state a snapshot holds, each entry's step scaled to it (`stability.mujoco_map`: every "
        f"joint, the turning pulleys' inertia and the rope nodes in it; the rope two-sided "
        f"there). Max error: a closed-loop MuJoCo run, constant "
        f"300 N with partial compensation, {sc.duration_s:g} s, error from {sc.window_start_s:g} s; "
        f"\"grows\": it completed with an error above the set force (the rope slackening). "
        f"A radius marked ? changed by more than {RADIUS_SPREAD:g} with the perturbation "
        f"({st.MUJOCO_PERTURBATION:g} against {CHECK_PERTURBATION:g}): its eigenvalues are "
        f"ill-conditioned (or a torque bound clips), so that radius says little; the run is the "
        f"verdict there. "
        + " ".join(f"Radius >= 1 with {label}: {', '.join(v) if v else 'none'}."
                   for label, v in lost.items())
    )
    return note + "\n\n" + "\n".join(table(head, body))


def stiffness_mismatch(*, quick: bool = False) -> list[dict[str, Any]]:
    """Returns, per controller and factor, the loop with the controller's k_l against a rope
    of factor x k_l (the plant's device.rope_stiffness_n_per_m scaled; the sectioned rope's
    EA = k_l L0 with it): MuJoCo spectral radius and a closed-loop run (tendon rope)."""
    rows = []
    for controller, gains in MISMATCH_SETS:
        g = load_params(gains)
        rate = g.design.control_rate_hz
        gs = load_gainset(gains)
        spec: st.ControllerSpec = gs.controller_spec() if controller == gs.controller else controller
        for f in (QUICK_MISMATCH_FACTORS if quick else MISMATCH_FACTORS):
            dev = asdict(g.device)
            dev["rope_stiffness_n_per_m"] = f * g.device.rope_stiffness_n_per_m
            plant = g.replace({"device": dev})
            radius, spread = _radius(plant, spec, rate, {}, controller_params=g)
            run = _run(plant, controller, rate, {}, quick, controller_params=g)
            rows.append({"controller": controller, "gainset": gains, "factor": f,
                         "radius": radius, "radius_spread": spread, **run})
    return rows


def stiffness_mismatch_markdown(rows: list[dict[str, Any]], *, quick: bool = False) -> str:
    """Returns the stiffness-mismatch table: where each controller holds."""
    factors = sorted({r["factor"] for r in rows})
    ctrls = list(dict.fromkeys((r["controller"], r["gainset"]) for r in rows))
    head = ["controller (gain set)"] + [f"{f:g} x k_l" for f in factors] + ["holds over"]
    body = []
    for c, g in ctrls:
        cells = [f"{c} ({g})"]
        held = []
        for f in factors:
            r = next(x for x in rows if x["controller"] == c and x["factor"] == f)
            ok = r["radius"] < 1.0 and r["stable"]
            if ok:
                held.append(f)
            cells.append(f"radius {_radius_cell(r)}, " + _outcome(r))
        cells.append(f"{min(held):g}-{max(held):g} x" if held else "none")
        body.append(cells)
    sc = _scenario(quick)
    note = (
        "The rope's true small-signal stiffness against the controller's k_l "
        "(device.rope_stiffness_n_per_m of the plant scaled, the controller's left at Table 1): "
        "MuJoCo plant (tendon rope, which the sectioned rope with its effects off equals), "
        f"sampled-loop spectral radius and a closed-loop run ({sc.duration_s:g} s, constant 300 N, "
        f"partial compensation, error from {sc.window_start_s:g} s). \"holds over\": the factors "
        "with radius < 1 and a completed run (the range they span; a gap would show as a row "
        "cell)."
    )
    for c, g in ctrls:
        mine = [x for x in rows if x["controller"] == c]
        nominal = [x for x in mine if x["factor"] == 1.0]
        if nominal and nominal[0]["radius"] < 1.0 and not nominal[0]["stable"]:
            note += (f" {c} with {g} fails at 1 x k_l too, with a (frozen-estimate) radius < 1: "
                     "there the adaptation, not the stiffness mismatch, is what fails.")
    return note + "\n\n" + "\n".join(table(head, body))
