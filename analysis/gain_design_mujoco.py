"""Returns the MuJoCo plant's checks of the gain design (:mod:`analysis.gain_design`).

Steps 6 and 7 of the design procedure on the multibody model: :func:`evaluate_mujoco`
runs a gain set's evaluation scenario with the MuJoCo plant's richer effects, one by one
and together; :func:`search_on_rope` re-checks the lumped grid of
:func:`analysis.gain_design.search` by the MuJoCo plant's sampled map with the sectioned
rope's pulley and rope modes, which makes the ``*_rope`` sets.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

from analysis.gain_design import (
    EVAL_COMPENSATION,
    EVAL_DURATION_S,
    MAX_ERROR_TARGET_N,
    MAX_TORQUE_TARGET_NM,
    RADIUS_TARGET,
    GainSet,
    _with_gains,
    search,
)
from bws_mj import stability as st
from bws_mj.loop import simulate
from bws_mj.params import DEFAULTS, ParamSet
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

#: The MuJoCo plant's richer effects (bws_mj.plants.mujoco.effects.EFFECTS) evaluated one by one,
#: then all together without and with the servo torque limit.
MUJOCO_EFFECT_CASES: dict[str, dict[str, Any]] = {
    "lumped assumptions": {},
    "trolley1_mass": {"trolley1_mass": True},
    "friction": {"friction": True},
    "rope_damping": {"rope_damping": True},
    "force_noise": {"force_noise": True},
    "force_quantization": {"force_quantization": True},
    "measurement_delay": {"measurement_delay": True},
    "compliant": {"compliant": True},
    "torque_limit": {"torque_limit": True},
    "all but torque_limit": {"trolley1_mass": True, "friction": True, "rope_damping": True,
                             "force_noise": True, "force_quantization": True,
                             "measurement_delay": True, "compliant": True},
    "all": {"trolley1_mass": True, "friction": True, "rope_damping": True, "torque_limit": True,
            "force_noise": True, "force_quantization": True, "measurement_delay": True,
            "compliant": True},
}
#: Physics substeps per control period on the MuJoCo plant (the 99 Hz rope mode and the
#: rope's stiffness need a step well below 1 ms).
MUJOCO_SUBSTEPS = int(DEFAULTS.design_targets.mujoco_substeps)


def evaluate_mujoco(
    gs: GainSet,
    cases: dict[str, dict[str, Any]] | None = None,
    *,
    duration_s: float = EVAL_DURATION_S,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Returns the evaluation scenario's figures on the MuJoCo plant, one row per effect case.

    Needs :mod:`bws_mj.plants.mujoco`; the physics step is period / MUJOCO_SUBSTEPS.
    """
    # Here, not at the top: it loads mujoco, which importing this module does not.
    from bws_mj.plants.mujoco.plant import MujocoPlant

    rate = gs.control_rate_hz
    p = gs.params.replace({"multibody": {"timestep_s": 1.0 / rate / MUJOCO_SUBSTEPS}})
    rows = []
    for label, effects in (cases or MUJOCO_EFFECT_CASES).items():
        ctrl = st.build_controller(gs.controller_spec(), p, 1.0 / rate)
        plant = MujocoPlant(p, 1.0 / rate, seed=seed, **effects)
        r = simulate(
            RunSpec.of(p, Scenario("constant", EVAL_COMPENSATION, duration_s), ctrl, plant=plant,
                       control_rate_hz=rate),
            progress=False,
        )
        m = r.metrics
        err, tq = m["max_force_error_N"], m["max_abs_torque_window_Nm"]
        rows.append({
            "gainset": gs.name, "case": label, "effects": effects, "ended": m["ended"],
            "max_force_error_after_5s_N": err, "max_abs_torque_after_5s_Nm": tq,
            "max_abs_torque_whole_run_Nm": m["max_abs_torque_Nm"],
            "meets_error": bool(m["stable"] and err is not None and err <= MAX_ERROR_TARGET_N),
            "meets_torque_after_5s": bool(m["stable"] and tq is not None
                                          and tq <= MAX_TORQUE_TARGET_NM),
        })
    return rows


#: The sectioned rope a rope-aware set is designed on (issue 16): turning pulleys with their
#: inertia, rope damping and the rope's mass, the rope two-sided at rest.
ROPE_DESIGN_PLANT = {"rope": "sectioned", "pulley_inertia": True, "rope_damping": True,
                     "rope_mass": True}


def search_on_rope(
    rate_hz: float,
    *,
    base: ParamSet | None = None,
    plant_options: dict[str, Any] | None = None,
    radius_target: float = RADIUS_TARGET,
    n_grid: int = 10,
    max_candidates: int | None = 80,
    robust_to_delay: bool = False,
    perturbations: Sequence[float | None] = (None,),
    max_found: int | None = None,
) -> list[dict[str, Any]]:
    """Returns model-based candidates that hold radius_target on the sectioned rope, best
    (smallest predicted error, then radius) first: the lumped grid of :func:`search` (its
    radius target relaxed to 0.999, so that sets the lumped map finds slow are kept), each
    re-checked by the MuJoCo plant's sampled map with the rope and pulley modes
    (:func:`bws_mj.stability.spectral_radius_mujoco` on ``plant_options``, default
    ROPE_DESIGN_PLANT) and by the tendon rope's, both <= radius_target.

    ``max_candidates``: how many of the lumped grid's best-predicted candidates are
    re-checked (None: all). ``max_found``: stop once that many have passed (they are met
    in order of predicted error, so the first is the best; None: check all).
    ``robust_to_delay``: the lumped grid is :func:`search`'s with the delay (radius_target
    with and without it, as the ``*_delay_robust`` sets) and both MuJoCo maps are checked
    also with the plant's one-period measurement delay. ``perturbations``: the sizes of the
    central differences each MuJoCo radius is taken at (None: the default
    stability.MUJOCO_PERTURBATION); the sectioned rope's map can be ill-conditioned, so a
    radius that holds at two sizes is one to trust. The radii reported are the largest
    over delay and perturbation.
    """
    base = base or ParamSet()
    opts = dict(ROPE_DESIGN_PLANT if plant_options is None else plant_options)
    lumped = search(rate_hz, base=base, radius_target=radius_target if robust_to_delay else 0.999,
                    n_grid=n_grid, robust_to_delay=robust_to_delay)
    lumped.sort(key=lambda c: c["predicted_error_N"])
    delays = (False, True) if robust_to_delay else (False,)

    def radius(p: ParamSet, o: dict[str, Any]) -> float:
        """Returns the largest radius over delays and perturbations (stops above target)."""
        worst = 0.0
        for d, eps in itertools.product(delays, perturbations):
            worst = max(worst, st.spectral_radius_mujoco(
                p, "model-based", rate_hz, {**o, "measurement_delay": d}, perturbation=eps))
            if worst > radius_target:
                break
        return worst

    out: list[dict[str, Any]] = []
    for c in lumped[:max_candidates]:
        p = _with_gains(base, c["lambda_a"], c["k_da"], c["lambda_p"], c["k_dp"])
        rho = radius(p, opts)
        if rho > radius_target:
            continue
        rho_t = radius(p, {})
        if rho_t <= radius_target:
            out.append({**c, "lumped_radius": c["radius"], "rope_radius": rho,
                        "tendon_radius": rho_t})
            if max_found is not None and len(out) >= max_found:
                break
    return sorted(out, key=lambda c: (c["predicted_error_N"], c["rope_radius"]))
