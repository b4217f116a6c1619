"""Returns the effects study of ``bws validate``: each richer effect of the MuJoCo plant
switched on alone, the lumped assumption it breaks, and how much it changes each
controller's force error against the MuJoCo baseline with the lumped assumptions holding.
"""

from __future__ import annotations

from functools import partial
from typing import Any

from analysis.report import na, table, verdict_cell
from analysis.validate.common import LUMPED_ASSUMPTIONS, PlantFactory, lumped_factory
from bws_mj.loop import RunResult
from bws_mj.params import DEFAULTS, ParamSet
from bws_mj.runner import RunStore
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from controllers import CONTROLLERS, make_controller

#: Each richer effect of the MuJoCo plant: its options and the lumped assumption it breaks.
EFFECTS_STUDY: dict[str, tuple[dict[str, Any], str]] = {
    "trolley-1 mass": (
        {"trolley1_mass": True},
        "the reduced inertia I_Z already holds trolley 1 (here m_1 r^2 is added on top)",
    ),
    "screw and rail friction": (
        {"friction": True},
        "only viscous losses b_Z, b_s (no Coulomb friction)",
    ),
    "rope slack (tension only)": (
        {"rope_slack": True},
        "the rope is a linear two-sided spring (pushes when slack)",
    ),
    "rope damping": ({"rope_damping": True}, "the rope is purely elastic"),
    "servo torque limit": ({"torque_limit": True}, "the servo delivers any torque"),
    "force-sensor noise": ({"force_noise": True}, "the rope force is measured exactly"),
    "force-sensor quantization": (
        {"force_quantization": True},
        "the rope force is measured with infinite resolution",
    ),
    "one-sample measurement delay": ({"measurement_delay": True}, "measurements are instantaneous"),
    "compliant patient": (
        {"compliant": True},
        "the torso follows z_p(t) whatever the rope force (kinematic)",
    ),
}
#: The sectioned rope's effects (issue 16, ``bws validate --rope-effects``), each on the
#: sectioned rope (which with all of them off is the tendon rope exactly, so the MuJoCo
#: baseline stays the comparison). Rope damping is the existing effect above.
_SECT = {"rope": "sectioned"}
ROPE_EFFECTS_STUDY: dict[str, tuple[dict[str, Any], str]] = {
    "rope sections, pulley inertia": (
        {**_SECT, "pulley_inertia": True},
        "one tension along the rope; the pulleys have no inertia",
    ),
    "pulley bearing friction": (
        {**_SECT, "bearing_friction": True},
        "no friction on the pulleys (implies pulley inertia)",
    ),
    "capstan slip": (
        {**_SECT, "capstan_slip": True},
        "the rope neither slides on the pulleys nor loses grip (implies pulley inertia)",
    ),
    "length-dependent stiffness": (
        {**_SECT, "pulley_inertia": True, "length_stiffness": True},
        "one stiffness k_l whatever the sections' lengths (with pulley inertia)",
    ),
    "fibre-rope law": (
        {**_SECT, "rope_law": "fibre"},
        "the rope is linear (its stiffness does not rise with the mean tension)",
    ),
    "permanent elongation": (
        {**_SECT, "permanent_elongation": True},
        "the rope does not change with its load history",
    ),
    "rope mass (with rope damping)": (
        {**_SECT, "rope_mass": True, "rope_damping": True},
        ("the rope is massless (no axial modes of its own); its material damping on, as an "
        "undamped massive rope rings (compare the rope damping row)"),
    ),
    "all rope effects together": (
        {**_SECT, "bearing_friction": True, "capstan_slip": True, "length_stiffness": True,
         "rope_law": "fibre", "permanent_elongation": True, "rope_mass": True,
         "rope_damping": True},
        "all of the above, with rope damping",
    ),
}
#: The scenario of the study: constant set force, partial compensation (the paper's
#: experimental variant).
REFERENCE, COMPENSATION = "constant", "partial"
#: Log rate [Hz] of the study's runs.
LOG_RATE_HZ = DEFAULTS.run.log_rate_hz
#: Metrics of each run quoted in report.json.
ERROR_METRICS = (
    "stable",
    "verdict",
    "reasons",
    "max_force_error_N",
    "rms_force_error_N",
    "min_rope_force_N",
    "max_abs_torque_window_Nm",
)


def _scenario(*, quick: bool, rate_hz: float) -> Scenario:
    # Table 1 gains need ~500 kHz: 8 s (3 strides after the 5 s start) keeps the full report
    # to minutes; practical rates run the paper's 20 s.
    dur, w0 = (2.0, 1.0) if quick else ((8.0, 5.0) if rate_hz > 1e4 else (20.0, 5.0))
    return Scenario(REFERENCE, COMPENSATION, dur, window_start_s=w0)


def effects_study(
    params: ParamSet,
    make_plant: PlantFactory,
    *,
    quick: bool,
    rate_hz: float,
    label: str,
    store: RunStore,
    controllers: tuple[str, ...] = CONTROLLERS,
    seed: int = 0,
    studies: dict[str, tuple[dict[str, Any], str]] | None = None,
) -> list[dict[str, Any]]:
    """Returns, per effect and controller, the force error with the effect on vs off.

    Each run is saved in ``store`` as effects_RATEHz_CTRL_... (lumped, MuJoCo baseline,
    then one per effect). ``studies`` replaces EFFECTS_STUDY (e.g. ROPE_EFFECTS_STUDY) and
    leaves out the baseline rows (the runs are still made, for the comparison).
    """
    return effects_rows(submit_effects(params, make_plant, quick=quick, rate_hz=rate_hz,
                                       label=label, store=store, controllers=controllers,
                                       seed=seed, studies=studies))


def submit_effects(
    params: ParamSet,
    make_plant: PlantFactory,
    *,
    quick: bool,
    rate_hz: float,
    label: str,
    store: RunStore,
    controllers: tuple[str, ...] = CONTROLLERS,
    seed: int = 0,
    studies: dict[str, tuple[dict[str, Any], str]] | None = None,
) -> dict[str, Any]:
    """Returns the handles of :func:`effects_study`'s runs, submitted to ``store`` in its
    order, with what :func:`effects_rows` needs."""
    sc = _scenario(quick=quick, rate_hz=rate_hz)
    scenario = _label(sc, params, rate_hz, label)
    dt = 1.0 / rate_hz

    def run(ctrl: str, plant: Any, name: str) -> Any:
        return store.submit(
            RunSpec.of(params, sc, control_rate_hz=rate_hz, log_rate_hz=LOG_RATE_HZ),
            make_controller=partial(make_controller, ctrl, params, dt),
            make_plant=plant,
            name=f"effects_{rate_hz:g}Hz_{ctrl}_{name}",
        )

    base = {}
    for ctrl in controllers:
        lum = run(ctrl, partial(lumped_factory, params, dt), "lumped")
        base[ctrl] = (lum, run(ctrl, partial(make_plant, params, dt, seed=seed,
                                             **LUMPED_ASSUMPTIONS), "mujoco_baseline"))
    effects = []
    for name, (opts, breaks) in (EFFECTS_STUDY if studies is None else studies).items():
        for ctrl in controllers:
            h = run(ctrl, partial(make_plant, params, dt, seed=seed,
                                  **{**LUMPED_ASSUMPTIONS, **opts}), name)
            effects.append((name, breaks, ctrl, h))
    return {"scenario": scenario, "base": base, "effects": effects,
            "baseline_rows": studies is None}


def effects_rows(pending: dict[str, Any]) -> list[dict[str, Any]]:
    """Returns :func:`effects_study`'s rows from its submitted runs."""
    scenario = pending["scenario"]
    rows = []
    base: dict[str, RunResult] = {}
    for ctrl, (lum_h, base_h) in pending["base"].items():
        lum, base[ctrl] = lum_h.result(), base_h.result()
        rows.append(
            {
                "effect": "none (lumped assumptions hold)",
                "breaks": "-",
                "controller": ctrl,
                "lumped": _err(lum),
                "mujoco": _err(base[ctrl]),
                "change_max_force_error_N": 0.0,
                "scenario": scenario,
            }
        )
    if not pending["baseline_rows"]:  # another table of effects: its baseline rows are there
        rows = []
    for name, breaks, ctrl, h in pending["effects"]:
        e = _err(h.result())
        b = _err(base[ctrl])
        change = (
            None
            if e["max_force_error_N"] is None or b["max_force_error_N"] is None
            else e["max_force_error_N"] - b["max_force_error_N"]
        )
        rows.append(
            {
                "effect": name,
                "breaks": breaks,
                "controller": ctrl,
                "mujoco": e,
                "baseline_mujoco": b,
                "change_max_force_error_N": change,
                "scenario": scenario,
            }
        )
    return rows


def _label(sc: Scenario, params: ParamSet, rate_hz: float, label: str) -> str:
    w0, w1 = sc.evaluation_window(params)
    return (
        f"{label}, {sc.reference} {params.reference.constant_force_n:g} N, {sc.compensation} "
        f"compensation, {sc.duration_s:g} s at {rate_hz:g} Hz, errors over t = {w0:g}-{w1:g} s"
    )


def _err(r: RunResult) -> dict[str, Any]:
    return {k: r.metrics[k] for k in ERROR_METRICS}


def effects_markdown(rows: list[dict[str, Any]], params: ParamSet, *, quick_note: str) -> str:
    """Returns the effects section: what it compares, then one row per effect and controller.

    ``quick_note`` ends the introduction (empty for the full report).
    """
    intro = (
        "Each effect of the MuJoCo plant switched on alone against the MuJoCo baseline with the "
        "lumped assumptions holding; the first rows give the lumped plant itself. Scenario: "
        f"{REFERENCE} {params.reference.constant_force_n:g} N, {COMPENSATION} compensation (the "
        "paper's experimental variant). " + quick_note
    )
    cells = []
    for r in rows:
        e = r["mujoco"]
        cells.append(
            (
                r["effect"],
                r["breaks"],
                r["controller"],
                verdict_cell(e),
                na(e["max_force_error_N"]),
                na(r["change_max_force_error_N"]),
                na(e["rms_force_error_N"]),
                na(e["min_rope_force_N"]),
            )
        )
    return (
        intro
        + "\n\n"
        + "\n".join(
            table(
                (
                    "effect",
                    "lumped assumption it breaks",
                    "controller",
                    "verdict",
                    "max \\|F error\\| [N]",
                    "change vs MuJoCo baseline [N]",
                    "RMS F error [N]",
                    "min F [N]",
                ),
                cells,
            )
        )
    )
