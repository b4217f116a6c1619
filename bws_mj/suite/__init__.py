"""Returns the BWS device as a dm_control environment, like the Control Suite's domains.

    from bws_mj import suite
    env = suite.load("hold_force", random=0)   # DEFAULT_GAINSET at its design rate, 2 kHz
    policy = suite.controller_policy(env)      # the task's default controller
    time_step = env.reset()
    while not time_step.last():
        time_step = env.step(policy(time_step))

Tasks (:data:`TASKS`): ``hold_force`` (the constant 300 N of (100) under the paper's torso
motion (101)), ``sigmoid_profile`` (tighten, support, release: (102)) and ``legs_give_way``
(the fall of ``bws safety``: compliant patient, legs giving way at ``multibody.fall_at_s``).
The physics is the one of ``bws simulate --plant mujoco`` with the same parameters,
effects, substeps and seed (:mod:`bws_mj.suite.physics`); the environment's step is one
control period (``n_sub_steps`` = the plant's substeps). This package sits beside the loop
(floor 3): it composes the MuJoCo plant with a task, and controllers as policies.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dm_control.rl import control

from bws_mj.errors import ScenarioError
from bws_mj.params import ParamSet, load_params
from bws_mj.plants.mujoco.plant import MujocoPlant
from bws_mj.scenarios import COMPENSATIONS, Scenario
from bws_mj.suite.physics import Physics
from bws_mj.suite.tasks import SupportTask, observed_names
from controllers import ControllerPolicy, as_policy
from controllers.fall_arrest import FallArrestController

__all__ = [
    "DEFAULT_GAINSET",
    "ROPES",
    "TASKS",
    "Physics",
    "SupportTask",
    "TaskSpec",
    "controller_policy",
    "default_controller",
    "load",
    "observed_names",
]

#: The gain set the environment's parameters come from by default (designed for 2 kHz).
#: The environment's default gain set, and the controller of its [design] (force-integral):
#: it holds the set force with the servo's torque limit on, as the environment has it by
#: default. Measured on the MuJoCo plant with the limit, 2 kHz, 6-14 s episodes: hold_force
#: max |F - F_ref| 0.020 N after 5 s, sigmoid_profile 0.020 N, the torque never at the 3.8
#: N m limit after the start; legs_give_way inside the fall-arrest supervisor: the rope never
#: slack, at the limit only while the lock catches the fall (23.5 ms, 0.7 % of 3.5 s). The
#: paper's model-based set (rate_2khz) does not: its torque demand (up to 2.9e5 N m) sits at
#: the limit and the force swings 0-12.7 kN.
DEFAULT_GAINSET = "rate_2khz_delay_robust"
#: Rope models: the tension-only rope of the MuJoCo plant, or the lumped two-sided spring.
ROPES = {"tension-only": True, "two-sided": False}


@dataclass(frozen=True)
class TaskSpec:
    """Returns what makes one task: its reference, default variant, fall and time limit."""

    reference: str
    compensation: str
    fall: bool
    time_limit_field: str  # the field of ParamSet.suite with the default time limit [s]
    doc: str


TASKS: dict[str, TaskSpec] = {
    "hold_force": TaskSpec("constant", "full", False, "hold_force_time_limit_s",
                           "hold the constant set force (100) under the torso motion (101)"),
    "sigmoid_profile": TaskSpec("sigmoid", "full", False, "sigmoid_profile_time_limit_s",
                                "tighten, support and release along the sigmoid (102)"),
    "legs_give_way": TaskSpec("constant", "partial", True, "legs_give_way_time_limit_s",
                              "hold 300 N while the compliant patient's legs give way"),
}


def _params(params: ParamSet | str | Path | None) -> ParamSet:
    if isinstance(params, ParamSet):
        return params
    return load_params(params)


def _effects(spec: TaskSpec, effects: Mapping[str, Any] | None, rope: str) -> dict[str, Any]:
    if rope not in ROPES:
        raise ScenarioError(f"unknown rope {rope!r}; valid: {', '.join(ROPES)}")
    given = dict(effects or {})
    for key in ("seed", "substeps"):
        if key in given:
            raise ScenarioError(f"give {key} as load(..., {key}=...), not among the effects")
    if "rope_slack" in given and bool(given["rope_slack"]) != ROPES[rope]:
        raise ScenarioError(f"effects rope_slack={given['rope_slack']!r} contradicts rope={rope!r}")
    if spec.fall and given.get("fall", True) is not True:
        raise ScenarioError("legs_give_way is the fall: its effects cannot set fall=False")
    out = {"torque_limit": True, "rope_slack": ROPES[rope], **given}
    if spec.fall:
        out["fall"] = True
    return out


def load(task: str, *, params: ParamSet | str | Path | None = DEFAULT_GAINSET,
         control_rate_hz: float | None = None, compensation: str | None = None,
         effects: Mapping[str, Any] | None = None, rope: str = "tension-only",
         substeps: int | None = None, seed: int | None = None, time_limit: float | None = None,
         random: Any = None, environment_kwargs: Mapping[str, Any] | None = None
         ) -> control.Environment:
    """Returns the ``dm_control.rl.control.Environment`` of ``task`` (one of :data:`TASKS`).

    ``params``: a ParamSet, a TOML file or a shipped gain set (its device and multibody
    parameters make the physics; its gains are for the policies, :func:`controller_policy`).
    ``control_rate_hz`` [Hz]: one environment step per control period (None: the gain
    set's design rate, ``[design] control_rate_hz``). ``compensation``:
    the variant whose torso entries are observed (None: the task's default). ``effects``:
    the MuJoCo plant's effect keywords (``bws_mj.plants.mujoco.effects.EFFECTS``); the
    torque limit is on unless ``effects={"torque_limit": False}`` (then the action is
    unbounded, as plain ``bws simulate``). ``rope``: a key of :data:`ROPES`. ``substeps``:
    physics steps per period (None: the plant's automatic choice, 10 at 2 kHz). ``seed``:
    the noise seed of every episode (``bws simulate --seed``); None draws one per episode
    from ``random``. ``time_limit`` [s]: the episode length (None: the task's, ``[suite]``).
    """
    if task not in TASKS:
        raise ScenarioError(f"unknown task {task!r}; valid: {', '.join(TASKS)}")
    spec = TASKS[task]
    p = _params(params)
    if control_rate_hz is None:
        if not p.design.control_rate_hz > 0:
            raise ScenarioError("the gain set states no design rate ([design] control_rate_hz); "
                                "give load(..., control_rate_hz=...)")
        control_rate_hz = p.design.control_rate_hz
    control_rate_hz = p.limits.check_control_rate(control_rate_hz, "control rate (control_rate_hz)")
    comp = spec.compensation if compensation is None else compensation
    if comp not in COMPENSATIONS:
        raise ScenarioError(f"unknown compensation {comp!r}; valid: {', '.join(COMPENSATIONS)}")
    limit_s = getattr(p.suite, spec.time_limit_field) if time_limit is None else time_limit
    if not (isinstance(limit_s, (int, float)) and limit_s > 0 and not math.isnan(limit_s)):
        raise ScenarioError(f"time limit must be a number of seconds > 0, got {limit_s!r}")
    kwargs = dict(environment_kwargs or {})
    for key in ("n_sub_steps", "control_timestep", "time_limit"):
        if key in kwargs:
            raise ScenarioError(
                f"environment_kwargs cannot set {key}: the control period is 1/control_rate_hz "
                "of `substeps` physics steps, and the episode length is load(time_limit=...)"
            )
    period_s = 1.0 / control_rate_hz
    eff = _effects(spec, effects, rope)
    plant = MujocoPlant(p, period_s, seed=0 if seed is None else seed, substeps=substeps,
                        scene=True, **eff)
    duration = limit_s if math.isfinite(limit_s) else 1.0  # the vector does not use it
    sv = Scenario(spec.reference, comp, duration).vector(p)
    physics = Physics.from_plant(plant, sv)
    limit_nm = p.multibody.servo_torque_limit_nm if plant.options["torque_limit"] else None
    task_obj = SupportTask(p, compensation=comp, scenario_vector=sv, torque_limit_nm=limit_nm,
                           fall=spec.fall, seed=seed, random=random)
    # The Environment counts steps against time_limit / control_timestep; half a period less
    # than n periods ends the episode after exactly n steps whatever the float rounding.
    control_dt = physics.timestep() * plant.substeps
    if math.isfinite(limit_s):
        n = max(1, round(limit_s * control_rate_hz))
        env_limit = (n - 0.5) * control_dt
    else:
        env_limit = float("inf")
    return control.Environment(physics, task_obj, time_limit=env_limit,
                               n_sub_steps=plant.substeps, **kwargs)


def default_controller(env: control.Environment) -> str:
    """Returns the name of the task's default controller: the one the gain set was designed
    for (its [design]; model-based where it states none)."""
    return (env.task.params.design.controllers or ("model-based",))[0]


def controller_policy(env: control.Environment, controller: str | None = None,
                      **options: Any) -> ControllerPolicy:
    """Returns a registered controller as a policy of ``env``: built from the environment's
    parameters (its gain set) and control period, as ``bws simulate`` builds it.

    None: the task's default, :func:`default_controller` (the gain set's design controller:
    force-integral for :data:`DEFAULT_GAINSET`), inside the fall-arrest supervisor of ``bws
    safety`` for a task with a fall (``legs_give_way``: without it the law winds the rope
    after the falling patient and sits at the torque limit)."""
    if controller is not None:
        return as_policy(controller, env.task.params, env.physics.period_s, **options)
    name = default_controller(env)
    if getattr(env.task, "fall", False):
        return as_policy(FallArrestController(env.task.params, env.physics.period_s, name))
    return as_policy(name, env.task.params, env.physics.period_s, **options)
