"""Returns the tasks of the BWS environment: hold a force, follow (102), catch a fall.

One :class:`SupportTask` serves all three (``bws_mj.suite.TASKS``); they differ in the
reference, the compensation variant's default and the fall. Observations are what the
controller would have (:data:`bws_mj.signals.OBSERVATIONS`, the torso entries only where
the variant measures them); the action is the servo torque, bounded by the servo's limit
(``multibody.servo_torque_limit_nm``) when the torque-limit effect is on, as it is by
default: an action beyond the bounds is clipped to them (the servo saturates; the plant
clips at the same bound), a non-finite or misshapen one is refused.

Reward (each factor in [0, 1], built with ``dm_control.utils.rewards.tolerance``):
the force error within ``suite.force_bound_fraction`` of the set force gives 1, falling to
``suite.value_at_margin`` at ``suite.force_margin_fraction`` beyond; times
``suite.slack_reward_scale`` while the rope is slack (true force <= ``safety.slack_force_n``);
in ``legs_give_way`` times the drop of the torso below its gait path (free up to
``suite.drop_free_m``, margin ``suite.drop_margin_m``). An episode ends with discount 0
when the state diverges (the loop's thresholds, ``suite.diverge_*``).
"""

from __future__ import annotations

import collections
from typing import Any

import numpy as np
from dm_control.suite import base
from dm_control.utils import rewards
from dm_env import specs

from bws_mj.errors import ScenarioError
from bws_mj.params import ParamSet
from bws_mj.scenarios import COMPENSATION_MASK, SV_MASK_Z, reference
from bws_mj.signals import ACTION, MEASUREMENT, REFERENCE, TORSO_SEEN
from bws_mj.suite.physics import Physics

#: The largest torque of an unbounded action spec [N m] (dm_control's mjMAXVAL).
UNBOUNDED_NM = 1e10


def observed_names(compensation: str) -> tuple[str, ...]:
    """Returns the observation names of a compensation variant (Table 2), in order."""
    if compensation not in COMPENSATION_MASK:
        raise ScenarioError(
            f"unknown compensation {compensation!r}; valid: {', '.join(COMPENSATION_MASK)}"
        )
    mask = COMPENSATION_MASK[compensation]
    torso = tuple(n for n, m in zip(TORSO_SEEN, mask) if m != 0.0)
    return MEASUREMENT[:4] + torso + REFERENCE


class SupportTask(base.Task):
    """Returns a task of the BWS device: the set force of ``reference`` ("constant" (100) or
    "sigmoid" (102)) under the compensation variant, optionally with the legs giving way.

    ``seed``: the force-sensor noise seed of every episode; None draws one per episode from
    ``random`` (so the same ``random`` gives the same episodes).
    """

    def __init__(self, params: ParamSet, *, compensation: str, scenario_vector: np.ndarray,
                 torque_limit_nm: float | None, fall: bool = False, seed: int | None = None,
                 random: Any = None):
        super().__init__(random=random)
        self.params = params
        self.compensation = compensation
        self.names = observed_names(compensation)
        self._sv = np.array(scenario_vector, dtype=float)
        self._mask = self._sv[SV_MASK_Z : SV_MASK_Z + 3].copy()
        self._limit = UNBOUNDED_NM if torque_limit_nm is None else float(torque_limit_nm)
        self.fall = bool(fall)
        if seed is not None and (not isinstance(seed, (int, np.integer)) or isinstance(seed, bool)
                                 or seed < 0):
            raise ScenarioError(f"seed must be an integer >= 0 or None, got {seed!r}")
        self.seed = seed
        self._ref = np.zeros(3)

    # -- episode -----------------------------------------------------------------------
    def initialize_episode(self, physics: Physics) -> None:
        """Sets the episode's noise seed (fixed, or drawn from ``random``)."""
        seed = self.seed if self.seed is not None else int(self.random.randint(0, 2**31 - 1))
        physics.set_noise_seed(seed)
        super().initialize_episode(physics)

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        """Returns the servo torque [N m], shape (1,), within the servo's limit."""
        return specs.BoundedArray(shape=(1,), dtype=float, minimum=[-self._limit],
                                  maximum=[self._limit], name=ACTION[0])

    def before_step(self, action: Any, physics: Physics) -> None:
        """Holds the action's torque over the next period, clipped to the spec's bounds."""
        a = np.asarray(action, dtype=float)
        if a.size != 1:
            raise ScenarioError(f"the action is one torque [N m], shape (1,); got shape {a.shape}")
        u = float(a.reshape(-1)[0])
        if not np.isfinite(u):
            raise ScenarioError(f"the action must be a finite torque [N m], got {u!r}")
        physics.set_control([min(max(u, -self._limit), self._limit)])

    # -- observation, reward, termination ----------------------------------------------
    def reference_at(self, t: float) -> np.ndarray:
        """Returns the set force [N, N/s, N/s^2] at t [s] (Eq. (100) or (102))."""
        reference(t, self._sv, self._ref)
        return self._ref.copy()

    def observation_spec(self, physics: Physics) -> collections.OrderedDict:
        """Returns one float array (1,) per observed name."""
        return collections.OrderedDict(
            (n, specs.Array(shape=(1,), dtype=np.float64, name=n)) for n in self.names)

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        """Returns what the controller sees at t (the variant masks the torso)."""
        meas = physics.measurement()
        zp = physics.torso_motion()
        ref = self.reference_at(physics.time())
        values = dict(zip(MEASUREMENT[:4], meas))
        values.update(zip(TORSO_SEEN, self._mask * zp))  # the loop's meas[4:7]
        values.update(zip(REFERENCE, ref))
        return collections.OrderedDict((n, np.array([values[n]])) for n in self.names)

    def get_reward(self, physics: Physics) -> float:
        """Returns the reward in [0, 1] of the state at t (see the module docstring)."""
        s = self.params.suite
        f_ref = self.reference_at(physics.time())[0]
        f = physics.rope_force()
        bound = s.force_bound_fraction * abs(f_ref)
        r = float(rewards.tolerance(f - f_ref, bounds=(-bound, bound),
                                    margin=s.force_margin_fraction * abs(f_ref),
                                    value_at_margin=s.value_at_margin))
        if f <= self.params.safety.slack_force_n:
            r *= s.slack_reward_scale
        if self.fall:
            drop = physics.torso_motion()[0] - physics.torso_height()
            r *= float(rewards.tolerance(drop, bounds=(-np.inf, s.drop_free_m),
                                         margin=s.drop_margin_m, value_at_margin=s.value_at_margin))
        return r

    def diverged(self, physics: Physics) -> bool:
        """Returns whether the state has diverged (the loop's test: non-finite, or beyond
        ``run.diverge_force_n`` / ``run.diverge_angle_rad``), at the same period as the
        loop; a state MuJoCo flagged (``physics.invalid_state()``) alone does not end it."""
        s = self.params.run
        f, fs, th = physics.rope_force(), physics.measured_force(), physics.motor_angle()
        if not (np.isfinite(f) and np.isfinite(fs) and np.isfinite(th)):
            return True
        return abs(f) > s.diverge_force_n or abs(th) > s.diverge_angle_rad

    def get_termination(self, physics: Physics) -> float | None:
        """Returns 0 (no future) when the state has diverged, else None (go on)."""
        return 0.0 if self.diverged(physics) else None
