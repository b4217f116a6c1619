"""Returns the MuJoCo multibody plant of the BWS device behind the loop's plant interface.

:class:`MujocoPlant` offers ``reset``, ``measure``, ``extras`` and ``advance`` like the
lumped plant (:class:`bws_mj.plants.base.Plant`) and, through :meth:`MujocoPlant.kernels`,
its compiled steps (:mod:`bws_mj.plants.mujoco.kernels`) for the loop's MuJoCo driver,
which runs each control period inside ``mj_step`` (:mod:`bws_mj.loop.mujoco_driver`).
Both paths call the same compiled measurement and force functions, and give the same run
(tests/test_mujoco_plant.py).

Timing within one control period k (t = k T, T = n h with n physics substeps of h):
the measurement is taken at the state of t (after MuJoCo's position and velocity stages);
the torque is held for T; the kinematic torso is moved linearly from z_p(t) to z_p(t + T)
over the substeps (the lumped plant's first-order hold).

Effects: :mod:`bws_mj.plants.mujoco.effects`.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any

import mujoco
import numpy as np

from bws_mj.errors import ScenarioError
from bws_mj.params import ParamSet
from bws_mj.plants.mujoco import model, records, rope_nodes
from bws_mj.plants.mujoco.config import make_config
from bws_mj.plants.mujoco.effects import EFFECTS, options_from, substeps_for
from bws_mj.plants.mujoco.kernels import (
    MujocoKernels,
    extras_from_py,
    forces_from_py,
    measure_from_py,
    plant_forces,
    rope_force,
    section_tensions,
    sense,
)
from bws_mj.plants.mujoco.model import ROPE_SECTIONS, TORSO_JOINT, ModelOptions
from bws_mj.runlabel import current
from bws_mj.signals import PLANT_STATE, PULLEY_STATE, ROPE_TENSIONS

__all__ = ["EFFECTS", "MujocoPlant", "replay_pose", "scene_model", "substeps_for"]


def _mujoco_warning(message: str) -> None:
    run = current()
    where = f" in run {run}" if run else ""
    print(f"MuJoCo warning{where}: {message.strip()}", file=sys.stderr)


def _route_mujoco_warnings() -> None:
    """Sends MuJoCo's warnings to stderr (by default it also writes MUJOCO_LOG.TXT into the
    working directory, outside --out)."""
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_mujoco_warning)


class MujocoPlant:
    """Returns the MuJoCo plant: the device of mjcf/bws.xml patched from ``params``.

    ``period_s`` is the control period [s]; the physics step is period_s / substeps
    (``substeps``, else ``multibody.timestep_s``, else the fewest substeps with a step <=
    ``multibody.max_timestep_s``: one step per period at 500 kHz, 10 at 2 kHz). ``seed``
    fixes the sensor noise. Effect keywords: see :data:`EFFECTS`.
    Attributes: ``model`` (MjModel), ``data`` (MjData), ``options`` (the effects used).
    """

    name = "mujoco"
    #: Python attributes of its state between periods (bws_mj.loop.snapshot): the period
    #: index (the noise's counter), whether the period is measured, the torso it measured at.
    state_attributes = ("_k", "_measured", "_zp")

    @staticmethod
    def log_signals_for(**options: Any) -> tuple[str, ...]:
        """Returns the signals of its own state (of bws_mj.signals.PLANT_STATE) that a plant
        with these options logs: the sectioned rope's section tensions, the pulleys' angles
        and speeds where they turn (pulley inertia), its unstretched length; none for the
        tendon rope. Options ``seed`` and ``substeps`` play no part."""
        _, eff = options_from({k: v for k, v in options.items() if k not in ("seed", "substeps")})
        if eff["rope"] != "sectioned":
            return ()
        return ROPE_TENSIONS + (PULLEY_STATE if eff["pulley_inertia"] else ()) + (
            "rope_unstretched_length_m",)

    def __init__(self, params: ParamSet, period_s: float, *, seed: int = 0,
                 substeps: int | None = None, scene: bool = False, **effects: Any):
        if not (isinstance(period_s, (int, float)) and math.isfinite(period_s) and period_s > 0):
            raise ScenarioError(f"control period must be a finite number of seconds > 0, got {period_s!r}")
        if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
            raise ScenarioError(f"seed must be an integer >= 0, got {seed!r}")
        self.params = params
        self.period_s = float(period_s)
        self.seed = int(seed)
        self.model_options, eff = options_from(effects)
        if params.rope.preset != "table1" and eff["rope"] != "sectioned":
            raise ScenarioError(
                f"rope.preset = {params.rope.preset!r} sets the sectioned rope's make; the tendon "
                "rope is Table 1's k_l whatever the preset; valid: add --rope sectioned, or "
                "rope.preset = 'table1'"
            )
        self.options = {**eff, "seed": self.seed}
        #: The signals of its state this plant logs (:meth:`log_signals_for`).
        self.log_signals = self.log_signals_for(**eff)
        self.substeps = substeps_for(params, self.period_s, substeps)
        self.timestep_s = self.period_s / self.substeps
        _route_mujoco_warnings()
        # scene: the model of mjcf/scene.xml (floor, lights, cameras, every drawn geom) for a
        # caller that renders it (the dm_control environment); the same dynamics, bit for
        # bit (tests/test_suite.py), the drawn geoms cost some speed.
        self.scene = bool(scene)
        if self.scene:
            self.model = model.build_model(
                params, scene=True, options=dataclasses.replace(self.model_options, visual=True))
        else:
            self.model = model.build_model(params, options=self.model_options)
        m = self.model
        m.opt.timestep = self.timestep_s
        # The plant reads d.ten_length and d.qpos directly; sensors would only cost time.
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        # A diverging run must stay diverged (the loop detects it), not be reset to qpos0.
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        # One equality row: island discovery costs ~10 % of a step and splits nothing.
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
        self.data = mujoco.MjData(m)
        #: The configuration record (records.CONFIG, shape (1,)), the plant's own state
        #: between steps (records.STATE) and the compiled steps' scratch (not state).
        self.config = make_config(m, params, eff, seed=self.seed, substeps=self.substeps,
                                  timestep_s=self.timestep_s,
                                  gear=self.model_options.screw == "gear")
        self.state = records.new(records.STATE)
        # What the Python steps read of the configuration each call (a record field read
        # from Python costs ~0.5 us; these are fixed for the plant's life).
        pc = self.config[0]
        self._kinematic = bool(pc["compliant"] == 0.0)
        self._mocap_z = int(pc["adr"]["mocap_z"])
        self._z_nom = pc["z_nom"]
        self.work = np.zeros((records.W_ROWS, records.W_COLS))
        self._zp = np.zeros(3)
        self._k = 0
        self._measured = False
        self.reset(np.zeros(3))

    @classmethod
    def from_params(cls, params: ParamSet, period_s: float, **options: Any) -> MujocoPlant:
        """Returns the plant for ``params`` and the control period [s] (options: see __init__)."""
        return cls(params, period_s, **options)

    # -- plant protocol ------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        """Returns its own state between periods by name, the live arrays (MuJoCo's state
        apart, in its data; not the configuration, not the scratch): the STATE record."""
        return {"state": self.state}

    def reset(self, zp0: np.ndarray) -> None:
        """Sets phi = 0, motor at rest, rope just taut (F = F' = 0) for torso motion zp0 (3,)."""
        m, d, pc = self.model, self.data, self.config[0]
        mujoco.mj_resetData(m, d)
        z0, zd0 = float(zp0[0]), float(zp0[1])
        d.qpos[pc["adr"]["q_xw"]] = z0 / 2.0
        d.qvel[m.jnt_dofadr[m.joint("xw").id]] = zd0 / 2.0
        if pc["compliant"] != 0.0:
            d.qpos[pc["adr"]["q_torso"]] = z0
            d.qvel[pc["adr"]["v_torso"]] = zd0
        else:
            d.mocap_pos.reshape(-1)[pc["adr"]["mocap_z"]] = pc["z_nom"] + z0
        self.state[...] = np.zeros((), records.STATE)
        if pc["rope"]["nseg"] > 1:  # rope mass: the nodes evenly along each section's run
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_tendon(m, d)
            mujoco.mj_fwdVelocity(m, d)
            rope_nodes.init_rope_nodes(pc, self.state[0], d.qpos, d.qvel, d.ten_length,
                                       d.ten_velocity, float(zp0[1]))
        self._zp = np.asarray(zp0, float).copy()
        self._k = 0
        self._measured = False

    def measure(self, zp: np.ndarray) -> np.ndarray:
        """Returns [theta_a, theta_a', theta_p, theta_p'] (rad, rad/s, N, N/s) at the torso motion zp."""
        m, d = self.model, self.data
        self._zp = np.asarray(zp, float).copy()
        if self._kinematic:
            d.mocap_pos.reshape(-1)[self._mocap_z] = self._z_nom + self._zp[0]
        mujoco.mj_step1(m, d)
        out = np.zeros(4)
        measure_from_py(self.config, self.state, self.work, d.qpos, d.qvel, d.ten_length,
                        d.ten_velocity, self._zp, self._k, out)
        self._measured = True
        return out

    def advance(self, u: float, z0: float, z1: float) -> None:
        """Advances one control period with torque u [N m] held and the torso moved z0 -> z1 [m]."""
        m, d = self.model, self.data
        n = self.substeps
        mocap = d.mocap_pos.reshape(-1)
        cfg, st = self.config, self.state
        mz, znom = self._mocap_z, self._z_nom
        for j in range(n):
            if j > 0 or not self._measured:
                if self._kinematic:
                    mocap[mz] = znom + (z0 + (z1 - z0) * j / n)
                mujoco.mj_step1(m, d)
            zc = z0 + (z1 - z0) * j / n
            forces_from_py(cfg, st, self.work, d.qpos, d.qvel, d.ten_length, d.ten_velocity,
                           d.ctrl, float(u), zc, self._zp[1], self._zp[2],
                           (self._k + j / n) * self.period_s)
            mujoco.mj_step2(m, d)
        self._measured = False
        self._k += 1

    def extras(self) -> np.ndarray:
        """Returns [torso_z_m, trolley1_x_m, trolley2_x_m, true rope force N] of the state,
        and with the sectioned rope its state after them (bws_mj.signals.PLANT_STATE)."""
        extra = np.zeros(4 + (len(PLANT_STATE) if self.log_signals else 0))
        d = self.data
        extras_from_py(self.config, self.state, d.qpos, d.qvel, d.mocap_pos.reshape(-1),
                       d.ten_length, d.ten_velocity, self._zp, extra)
        return extra

    def set_generalized_state(self, phi_rad: float, x_w_m: float, phi_dot_rad_per_s: float,
                              x_w_dot_m_per_s: float) -> None:
        """Sets the lumped coordinates q = [phi, x_w] and q' (after reset; rigid screw x1 = r phi)."""
        m, d = self.model, self.data
        r = self.params.device.r_m_per_rad
        for name, q, v in (("x1", r * phi_rad, r * phi_dot_rad_per_s), ("xw", x_w_m, x_w_dot_m_per_s)):
            j = m.joint(name).id
            d.qpos[m.jnt_qposadr[j]] = q
            d.qvel[m.jnt_dofadr[j]] = v
        if self.model_options.screw != "gear":
            j = m.joint("motor").id
            d.qpos[m.jnt_qposadr[j]] = phi_rad
            d.qvel[m.jnt_dofadr[j]] = phi_dot_rad_per_s
        mujoco.mj_forward(m, d)

    # -- compiled path ------------------------------------------------------------------
    def kernels(self) -> MujocoKernels:
        """Returns this plant for the loop's MuJoCo driver (its compiled sense and forces)."""
        return MujocoKernels(self, sense, plant_forces)

    @property
    def period_index(self) -> int:
        """Returns the control period k the plant is at."""
        return self._k

    def mark_period(self, k: int) -> None:
        """Records that a driver has advanced the plant to the start of period k."""
        self._k = int(k)
        self._measured = False

    # -- helpers -------------------------------------------------------------------------
    def rope_force_n(self) -> float:
        """Returns the true rope tension [N] of the current state (after measure or mj_forward)."""
        d, pc = self.data, self.config[0]
        f, _ = rope_force(pc, self.state[0], d.qpos, d.qvel, d.ten_length, d.ten_velocity,
                          self._zp[1])
        return float(f)

    def section_tensions_n(self) -> np.ndarray:
        """Returns each rope section's tension [N], from the drum to the harness (ROPE_SECTIONS;
        the tendon rope: its one tension three times)."""
        d, pc = self.data, self.config[0]
        if pc["rope"]["on"] == 0.0:
            return np.full(len(ROPE_SECTIONS), self.rope_force_n())
        tens, rates = np.zeros(3), np.zeros(3)
        section_tensions(pc, self.state[0], d.qpos, d.qvel, d.ten_length, d.ten_velocity,
                         self._zp[1], tens, rates)
        return tens

    def scene_model(self) -> mujoco.MjModel:
        """Returns the MjModel of scene.xml with this plant's parameters and effects applied."""
        return scene_model(self.params, **{k: v for k, v in self.options.items() if k != "seed"})


def scene_spec(params: ParamSet, **effects: Any) -> mujoco.MjSpec:
    """Returns the MjSpec of mjcf/scene.xml (floor, lights, cameras) patched from params:
    its compile() is :func:`scene_model`, its to_xml() :func:`scene_xml`."""
    opts, _ = options_from(effects)
    opts = ModelOptions(**{**opts.__dict__, "visual": True})
    return model.build_spec(params, scene=True, options=opts)


def scene_model(params: ParamSet, **effects: Any) -> mujoco.MjModel:
    """Returns the MjModel of mjcf/scene.xml (floor, lights, cameras) patched from params."""
    return scene_spec(params, **effects).compile()


def scene_xml(params: ParamSet, **effects: Any) -> str:
    """Returns the MJCF string of :func:`scene_model` (what the MCAP of a run attaches)."""
    return scene_spec(params, **effects).to_xml()


def pose_addresses(m: mujoco.MjModel) -> tuple[int, int, int, int, int, float]:
    """Returns where :func:`replay_pose` writes a pose in m: qpos addresses of the motor
    (-1 without one), trolleys and torso joint (-1 for a mocap torso), the torso's mocap id
    and its rest height [m] (looked up once per model: a name lookup costs microseconds)."""
    key = id(m)
    hit = _POSE_ADDRESSES.get(key)
    if hit is not None and hit[0] is m:
        return hit[1]
    def qadr(name: str) -> int:
        return int(m.jnt_qposadr[m.joint(name).id]) if model.has_joint(m, name) else -1
    body = m.body("torso").id
    addr = (qadr("motor"), qadr("x1"), qadr("xw"), qadr(TORSO_JOINT),
            int(m.body_mocapid[body]), float(m.body_pos[body, 2]))
    _POSE_ADDRESSES.clear()  # one model at a time is the common case
    _POSE_ADDRESSES[key] = (m, addr)
    return addr


_POSE_ADDRESSES: dict[int, tuple[mujoco.MjModel, tuple[int, int, int, int, int, float]]] = {}


def replay_pose(data: mujoco.MjData, motor_angle_rad: float, trolley1_x_m: float,
                trolley2_x_m: float, torso_z_m: float, *, kinematics_only: bool = False) -> None:
    """Sets the pose of a logged instant (time-series columns) into data and runs mj_forward.

    Works on any model from this module (device or scene, either screw, either torso).
    ``kinematics_only`` runs only what places bodies, tendon paths and cameras
    (mj_kinematics, mj_comPos, mj_tendon, mj_camlight) instead of mj_forward: what a
    picture needs (the MCAP's 3D scene poses a thousand instants a run). mj_forward also
    calls the process-global control callback, which does nothing for any mjData but its
    run's (bws_mj.loop.mujoco_driver, X_DATA).
    """
    pose_replayer(data, kinematics_only=kinematics_only)(
        motor_angle_rad, trolley1_x_m, trolley2_x_m, torso_z_m)


def pose_replayer(data: mujoco.MjData, *, kinematics_only: bool = False) -> Any:
    """Returns f(motor_angle_rad, trolley1_x_m, trolley2_x_m, torso_z_m): :func:`replay_pose`
    on ``data``, its addresses and arrays looked up once (the MCAP's 3D scene poses a
    thousand instants a run)."""
    m = data.model
    motor, x1, xw, torso, mocap, z0 = pose_addresses(m)
    qpos, qvel, mocap_pos = data.qpos, data.qvel, data.mocap_pos
    kin, com, ten, cam, fwd = (mujoco.mj_kinematics, mujoco.mj_comPos, mujoco.mj_tendon,
                               mujoco.mj_camlight, mujoco.mj_forward)

    def replay(motor_angle_rad: float, trolley1_x_m: float, trolley2_x_m: float,
               torso_z_m: float) -> None:
        if motor >= 0:
            qpos[motor] = motor_angle_rad
        qpos[x1] = trolley1_x_m
        qpos[xw] = trolley2_x_m
        if torso >= 0:
            qpos[torso] = torso_z_m
        else:
            mocap_pos[mocap, 2] = z0 + torso_z_m
        qvel[:] = 0.0
        if kinematics_only:
            kin(m, data)
            com(m, data)
            ten(m, data)
            cam(m, data)
        else:
            fwd(m, data)

    return replay

