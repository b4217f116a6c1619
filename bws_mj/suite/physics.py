"""Returns the BWS device as a dm_control ``Physics``: the MuJoCo plant of ``bws simulate``.

:class:`Physics` wraps the ``MjModel``/``MjData`` of a
:class:`bws_mj.plants.mujoco.plant.MujocoPlant` (dm_control's wrapper around the same
arrays, not a copy) and steps it through the plant's own Python interface, which does
exactly what the loop's MuJoCo driver does (tests/test_mujoco_plant.py: bit-equal runs).
So the environment has the loop's physics by construction: the same model patched from the
parameters, the same effects (sensor noise, quantization, delay, torque limit, fall, ...),
the same substeps per control period and the same timing within a period
(:mod:`bws_mj.plants.mujoco.plant`):

- the measurement of period k is taken at t = k T (``measure``: MuJoCo's position and
  velocity stages with the torso at z_p(t));
- the torque set by the task is held for T (one ``step`` of ``n_sub_steps`` = the plant's
  substeps, no other count is accepted);
- the kinematic torso moves linearly from z_p(t) to z_p(t + T) over the substeps.

A step after which MuJoCo flags the state as invalid (a huge acceleration of a diverging
loop) does not raise ``PhysicsError`` from ``env.step``: :meth:`Physics.invalid_state`
records the first complaint, and the episode ends where the loop ends such a run, at its
divergence test (non-finite, or beyond the thresholds), with discount 0.

Time is the loop's t = k T (``time()``), not MuJoCo's sum of substeps.
"""

from __future__ import annotations

import copy
from typing import Any

import mujoco as mj
import numpy as np
from dm_control import mujoco
from dm_control.mujoco import wrapper
from dm_control.rl.control import PhysicsError

from bws_mj.errors import ScenarioError
from bws_mj.plants.mujoco.kernels import rope_tension_from_py
from bws_mj.plants.mujoco.model import TORSO_JOINT
from bws_mj.plants.mujoco.plant import MujocoPlant
from bws_mj.scenarios import torso
from bws_mj.state import from_vector, restore_state, save_state, state_vector


class Physics(mujoco.Physics):
    """Returns the device's physics with named accessors, driven one control period a step.

    Build it with :meth:`from_plant`. ``set_control([u])`` sets the torque [N m] held over
    the next period; ``step(n)`` advances one control period (n must be the plant's
    substeps) and takes the next measurement.
    """

    _plant: MujocoPlant
    _invalid: str | None  # the first invalid state met, recorded for the loop

    @classmethod
    def from_plant(cls, plant: MujocoPlant, scenario_vector: np.ndarray) -> Physics:
        """Returns the physics of ``plant`` with the torso motion of the scenario vector
        (:meth:`bws_mj.scenarios.Scenario.vector`)."""
        if not isinstance(plant, MujocoPlant):
            raise ScenarioError(
                f"Physics.from_plant needs a MujocoPlant, got {type(plant).__name__}")
        obj = cls.__new__(cls)
        obj._plant = plant
        obj._sv = np.array(scenario_vector, dtype=float)
        obj._k = 0
        obj._u = 0.0
        obj._zp = np.zeros(3)
        obj._zp1 = np.zeros(3)
        obj._meas = np.zeros(4)
        obj._extra = np.zeros(4)
        obj._invalid = None
        m = plant.model
        obj._gear = plant.model_options.screw == "gear"
        obj._compliant = plant.options["compliant"]
        body = m.body("torso")
        obj._znom = float(m.body_pos[body.id, 2])
        mujoco.Physics.__init__(obj, wrapper.MjData(plant.data))
        return obj

    @classmethod
    def from_model(cls, model: Any) -> Physics:
        """Refuses: the physics needs the plant's configuration, not only its model."""
        raise ScenarioError("build the BWS physics with Physics.from_plant(MujocoPlant(...), sv)")

    def copy(self, share_model: bool = False) -> Physics:
        """Returns an independent physics in this one's whole state: a plant built as this
        one's (parameters, effects, substeps, noise seed), with a copy of this MjModel (the
        same one where ``share_model``) and its own MjData, this state restored into it
        (:meth:`get_state`: MuJoCo's, the plant's own, the period's). The same actions on
        both give the same observations, bit for bit."""
        src = self._plant
        eff = {k: v for k, v in src.options.items() if k != "seed"}
        plant = MujocoPlant(src.params, src.period_s, seed=src.seed, substeps=src.substeps,
                            scene=src.scene, **eff)
        plant.model = src.model if share_model else copy.copy(src.model)  # user edits kept
        plant.data = mj.MjData(plant.model)
        new = Physics.from_plant(plant, self._sv)
        new.set_state(self.get_state())
        new._invalid = self._invalid
        return new

    # -- the whole state: MuJoCo's, the plant's own, the period's ------------------------
    def _own_state(self) -> np.ndarray:
        """Returns the period's state this physics holds: [k, u, noise seed, z_p (3),
        measurement (4), extras]."""
        return np.concatenate([[float(self._k), self._u, float(self._plant.config[0]["seed"])],
                               self._zp, self._meas, self._extra])

    def get_state(self, sig: int | None = None) -> np.ndarray:
        """Returns the whole state as one float array: MuJoCo's (mj_getState, the full
        physics and the inputs held), the plant's own (delay buffer, rope nodes, slip,
        highest tension, the period index that counts the noise draws) and the period's
        (bws_mj.state). ``sig``: MuJoCo's state of those ``mjtState`` bits only (dm_control's
        meaning; that alone does not restore a run)."""
        if sig is not None:
            return super().get_state(sig)
        return np.concatenate([state_vector(save_state(self._plant)), self._own_state()])

    def set_state(self, physics_state: Any, sig: int | None = None) -> None:
        """Sets the whole state from :meth:`get_state`'s array (of this physics or one
        built the same way); refuses an array of another size. ``sig``: MuJoCo's state of
        those bits only (dm_control's meaning)."""
        if sig is not None:
            super().set_state(physics_state, sig)
            return
        v = np.asarray(physics_state, dtype=float)
        template = save_state(self._plant)
        n_plant = state_vector(template).size
        n_own = self._own_state().size
        if v.shape != (n_plant + n_own,):
            raise ScenarioError(f"a BWS physics state has shape ({n_plant + n_own},); got "
                                f"{v.shape} (from another plant or from get_state(sig)?)")
        restore_state(self._plant, from_vector(template, v[:n_plant]))
        own = v[n_plant:]
        self._k, self._u = int(own[0]), float(own[1])
        self.set_noise_seed(int(own[2]))
        self._zp[:] = own[3:6]
        self._meas[:] = own[6:10]
        self._extra[:] = own[10:]

    # -- the control period ------------------------------------------------------------
    @property
    def plant(self) -> MujocoPlant:
        """Returns the MuJoCo plant this physics steps."""
        return self._plant

    @property
    def period_s(self) -> float:
        """Returns the control period T [s] (the plant's)."""
        return self._plant.period_s

    @property
    def period_index(self) -> int:
        """Returns the control period k the state is at (t = k T)."""
        return self._k

    def time(self) -> float:
        """Returns the time of the current control period, t = k T [s] (as the loop)."""
        return self._k * self._plant.period_s

    def set_control(self, control: Any) -> None:
        """Sets the servo torque [N m] held over the next control period (one value)."""
        self._u = float(np.asarray(control, dtype=float).reshape(-1)[0])

    def control(self) -> np.ndarray:
        """Returns the torque [N m] held over the next period, shape (1,)."""
        return np.array([self._u])

    def step(self, nstep: int = 1) -> None:
        """Advances one control period of ``nstep`` physics steps (the plant's substeps):
        the torque held, the torso moved z_p(t) -> z_p(t + T); then measures at t + T."""
        n = self._plant.substeps
        if nstep != n:
            raise ScenarioError(
                f"one environment step is one control period of {n} physics steps; got "
                f"n_sub_steps = {nstep} (set the rate with control_rate_hz and substeps)"
            )
        try:
            with self.check_invalid_state():  # checks MuJoCo's warnings after the block
                dt = self._plant.period_s
                t = self._k * dt
                torso(t + dt, self._sv, self._zp1)  # the loop's z_p(t + dt), bit for bit
                self._plant.advance(self._u, self._zp[0], self._zp1[0])
                self._k += 1
                self._sense()
        except PhysicsError as exc:
            # Recorded, not raised: the loop runs on until its own divergence test (finite,
            # thresholds) ends the run, and so does the task, at the same period.
            if self._invalid is None:
                self._invalid = f"t = {self.time():.6f} s: {exc}"

    def invalid_state(self) -> str | None:
        """Returns MuJoCo's first complaint about the state since the reset (a bad
        acceleration of a diverging loop), with its time, or None."""
        return self._invalid

    def _sense(self) -> None:
        torso(self._k * self._plant.period_s, self._sv, self._zp)
        self._meas[:] = self._plant.measure(self._zp)
        self._extra = self._plant.extras()  # 4, and the sectioned rope its state after them

    def reset(self, keyframe_id: int | None = None) -> None:
        """Returns the device to t = 0: phi = 0, motor at rest, rope just taut (the loop's
        start for the scenario's torso motion)."""
        if keyframe_id is not None:
            raise ScenarioError("the BWS physics has no keyframes; reset() starts at t = 0")
        zp0 = np.zeros(3)
        torso(0.0, self._sv, zp0)
        self._plant.reset(zp0)
        self._k = 0
        self._u = 0.0
        self._invalid = None

    def after_reset(self) -> None:
        """Takes the measurement of period 0 (after the task has set the episode up)."""
        with self.check_invalid_state():
            self._sense()

    def set_noise_seed(self, seed: int) -> None:
        """Sets the seed of the force-sensor noise (``bws simulate --seed``) for the episode."""
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
            raise ScenarioError(f"seed must be an integer >= 0, got {seed!r}")
        self._plant.seed = int(seed)
        self._plant.options["seed"] = int(seed)
        self._plant.config[0]["seed"] = int(seed)

    def noise_seed(self) -> int:
        """Returns the seed of the force-sensor noise of this episode."""
        return int(self._plant.config[0]["seed"])

    # -- named accessors ---------------------------------------------------------------
    def measurement(self) -> np.ndarray:
        """Returns [theta_a rad, theta_a' rad/s, F N, F' N/s] as the controller sees them
        (sensor effects applied), shape (4,)."""
        return self._meas.copy()

    def torso_motion(self) -> np.ndarray:
        """Returns the scenario's torso motion [z_p m, z_p' m/s, z_p'' m/s^2] at t, (3,)."""
        return self._zp.copy()

    def rope_force(self) -> float:
        """Returns the true rope tension [N] (tendon ``rope``, before any sensor effect)."""
        length = self.named.data.ten_length["rope"]
        cfg = self._plant.config
        rate = self.named.data.ten_velocity["rope"] + cfg[0]["cz"] * self._zp[1]
        f, _ = rope_tension_from_py(cfg, float(length), float(rate))
        return float(f)

    def measured_force(self) -> float:
        """Returns the rope force [N] the force sensor gives the controller."""
        return float(self._meas[2])

    def motor_angle(self) -> float:
        """Returns the motor angle theta_a [rad] (joint ``motor``; x1 / r with the gear screw)."""
        if self._gear:
            return float(self.named.data.qpos["x1"][0] / self._plant.params.device.r_m_per_rad)
        return float(self.named.data.qpos["motor"][0])

    def motor_velocity(self) -> float:
        """Returns the motor velocity theta_a' [rad/s]."""
        if self._gear:
            return float(self.named.data.qvel["x1"][0] / self._plant.params.device.r_m_per_rad)
        return float(self.named.data.qvel["motor"][0])

    def torso_height(self) -> float:
        """Returns the torso height z [m] from its walking origin (joint ``torso_z`` of the
        compliant patient, else the kinematic torso body)."""
        if self._compliant:
            return float(self.named.data.qpos[TORSO_JOINT][0])
        return float(self.named.data.mocap_pos["torso", "z"] - self._znom)

    def trolley_positions(self) -> np.ndarray:
        """Returns [x_1, x_w] [m] of trolley 1 and trolley 2 (joints ``x1``, ``xw``), (2,)."""
        return np.array([self.named.data.qpos["x1"][0], self.named.data.qpos["xw"][0]])
