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
from bws_mj.plants.mujoco import kernels as K, model, rope_nodes
from bws_mj.plants.mujoco.effects import EFFECTS, options_from, substeps_for
from bws_mj.plants.mujoco.kernels import (
    I_ACT_DAMP,
    I_ACT_LEG,
    I_ACT_SERVO,
    I_MOCAPZ,
    I_QMOTOR,
    I_QTORSO,
    I_QX1,
    I_QXW,
    I_ROPE,
    I_VMOTOR,
    I_VTORSO,
    P_BL,
    P_BLEG,
    P_COMPLIANT,
    P_CZ,
    P_DELAY,
    P_FALL_DUR,
    P_FALL_FRAC,
    P_FALL_T,
    P_FNOM,
    P_G,
    P_GEAR,
    P_KL,
    P_KLEG,
    P_L0,
    P_MT,
    P_NOISE,
    P_NSUB,
    P_QUANT,
    P_R,
    P_SEED,
    P_SLACK,
    P_TLIM,
    P_ZNOM,
    PCFG_SIZE,
    PST_SIZE,
    MujocoKernels,
    plant_extras,
    plant_forces,
    plant_measure,
    rope_force,
    section_tensions,
    sense,
)
from bws_mj.plants.mujoco.model import (
    LEG_ACTUATOR,
    PULLEYS,
    ROPE_DAMPER_ACTUATOR,
    ROPE_SECTION_ACTUATORS,
    ROPE_SECTIONS,
    ROPE_SPANS,
    TORSO_JOINT,
    ModelOptions,
    section_layout,
)
from bws_mj.plants.mujoco.slots import S_WORK
from bws_mj.signals import PLANT_STATE, PULLEY_STATE, ROPE_TENSIONS

#: Longest backward-Euler step of the rope's nodes [s] (rope mass; a numerical choice:
#: :meth:`MujocoPlant._rope_mass_pcfg`).
NODE_STEP_S = 25e-6

__all__ = ["EFFECTS", "MujocoPlant", "replay_pose", "scene_model", "substeps_for"]


def _mujoco_warning(message: str) -> None:
    from bws_mj.runlabel import current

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
        self.pcfg = self._make_pcfg(eff)
        self.pstate = np.zeros(PST_SIZE)
        self._zp = np.zeros(3)
        self._k = 0
        self._measured = False
        self.reset(np.zeros(3))

    @classmethod
    def from_params(cls, params: ParamSet, period_s: float, **options: Any) -> MujocoPlant:
        """Returns the plant for ``params`` and the control period [s] (options: see __init__)."""
        return cls(params, period_s, **options)

    # -- configuration ------------------------------------------------------------------
    def _make_pcfg(self, eff: dict[str, Any]) -> np.ndarray:
        m, p = self.model, self.params
        dev, mb = p.device, p.multibody
        pc = np.zeros(PCFG_SIZE)
        rope = m.tendon("rope").id
        pc[P_KL] = m.tendon_stiffness[rope]
        pc[P_L0] = m.tendon_lengthspring[rope, 1]
        pc[P_BL] = mb.rope_damping_ns_per_m if eff["rope_damping"] else 0.0
        pc[P_SLACK] = 1.0 if eff["rope_slack"] else 0.0
        pc[P_TLIM] = mb.servo_torque_limit_nm if eff["torque_limit"] else np.inf
        pc[P_NOISE] = mb.force_noise_std_n if eff["force_noise"] else 0.0
        pc[P_QUANT] = mb.force_quantum_n if eff["force_quantization"] else 0.0
        pc[P_DELAY] = 1.0 if eff["measurement_delay"] else 0.0
        pc[P_SEED] = float(self.seed)
        pc[P_NSUB] = float(self.substeps)
        pc[P_COMPLIANT] = 1.0 if eff["compliant"] else 0.0
        pc[P_FALL_T] = mb.fall_at_s if eff["fall"] else -1.0
        pc[P_FALL_DUR] = mb.fall_duration_s
        pc[P_FALL_FRAC] = mb.fall_leg_force_fraction
        pc[P_MT] = mb.torso_mass_kg
        pc[P_KLEG] = mb.leg_stiffness_n_per_m
        pc[P_BLEG] = mb.leg_damping_ns_per_m
        pc[P_FNOM] = p.reference.constant_force_n
        pc[P_G] = -float(m.opt.gravity[2])
        pc[P_R] = dev.r_m_per_rad
        gear = self.model_options.screw == "gear"
        pc[P_GEAR] = 1.0 if gear else 0.0
        jm = m.joint("x1" if gear else "motor").id
        pc[I_QMOTOR] = m.jnt_qposadr[jm]
        pc[I_VMOTOR] = m.jnt_dofadr[jm]
        pc[I_QX1] = m.jnt_qposadr[m.joint("x1").id]
        pc[I_QXW] = m.jnt_qposadr[m.joint("xw").id]
        pc[I_ROPE] = rope
        pc[I_ACT_SERVO] = m.actuator("servo").id
        sectioned = eff["rope"] == "sectioned"
        pc[I_ACT_DAMP] = (m.actuator(ROPE_DAMPER_ACTUATOR).id
                          if eff["rope_damping"] and not sectioned else -1)
        pc[I_ACT_LEG] = -1
        pc[K.P_NSEG] = 1.0  # one segment per section: no rope mass
        body = m.body("torso")
        if eff["compliant"]:
            jt = m.joint(TORSO_JOINT).id
            pc[I_QTORSO] = m.jnt_qposadr[jt]
            pc[I_VTORSO] = m.jnt_dofadr[jt]
            pc[I_ACT_LEG] = m.actuator(LEG_ACTUATOR).id
            pc[P_CZ] = 0.0
            pc[P_ZNOM] = m.body_pos[body.id, 2]
        else:
            mid = m.body_mocapid[body.id]
            pc[I_MOCAPZ] = 3 * mid + 2
            pc[P_ZNOM] = m.body_pos[body.id, 2]
            pc[P_CZ] = self._rope_dl_dz()
        if sectioned:
            self._sections_pcfg(pc, eff)
        return pc

    def _sections_pcfg(self, pc: np.ndarray, eff: dict[str, Any]) -> None:
        """Fills the sectioned rope's slots: each section's reference (just taut) length, its
        wrapped share, the pulleys' radii and addresses, the stiffness law."""
        m, p = self.model, self.params
        spec = mujoco.MjSpec.from_file(model.asset_path("bws.xml"))
        lay = section_layout(spec)
        am, af = float(lay["arc_moving"]), float(lay["arc_fixed"])
        arcs = (0.5 * am, 0.5 * am + 0.5 * af, 0.5 * af)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)  # reference pose: x_w = 0, z_p = 0 (rope just taut)
        pc[K.P_SECT] = 1.0
        pc[K.P_PULLEYS] = 1.0 if eff["pulley_inertia"] else 0.0
        for i, span in enumerate(ROPE_SPANS):
            tid = m.tendon(span).id
            pc[K.I_TSPAN0 + i] = tid
            pc[K.P_ARC0 + i] = arcs[i]
            pc[K.P_LU0 + i] = d.ten_length[tid] + arcs[i]
            pc[K.I_ACT_SEC0 + i] = m.actuator(ROPE_SECTION_ACTUATORS[i]).id
        total = sum(pc[K.P_LU0 + i] for i in range(3))
        pc[P_KL] = p.device.rope_stiffness_n_per_m  # the rope tendon's own stiffness is 0 here
        rp = p.rope
        # EA = k_l L0: the Table 1 rope when one tension; a rope preset's own dynamic EA.
        pc[K.P_EA] = rp.axial_stiffness_n if rp.axial_stiffness_n > 0.0 else pc[P_KL] * total
        pc[P_L0] = total
        if eff["rope_damping"] and rp.damping_ratio > 0.0:  # tau_d = P_BL / P_KL in the sections
            pc[P_BL] = rp.damping_time_s(pc[K.P_EA], total, p.device) * pc[P_KL]
        pc[K.P_RPM] = float(spec.geom(PULLEYS[0][0]).size[0])
        pc[K.P_RPF] = float(spec.geom(PULLEYS[1][0]).size[0])
        if eff["pulley_inertia"]:
            for (_, _, hinge, motor), iq, iv, ia in (
                    (PULLEYS[0], K.I_QPM, K.I_VPM, K.I_ACT_PM), (PULLEYS[1], K.I_QPF, K.I_VPF, K.I_ACT_PF)):
                j = m.joint(hinge).id
                pc[iq] = m.jnt_qposadr[j]
                pc[iv] = m.jnt_dofadr[j]
                pc[ia] = m.actuator(motor).id
        pc[K.P_LENDEP] = 1.0 if eff["length_stiffness"] else 0.0
        if eff["capstan_slip"]:
            mu = p.rope.capstan_mu
            pc[K.P_CAPM] = math.exp(mu * float(lay["wrap_moving"]))
            pc[K.P_CAPF] = math.exp(mu * float(lay["wrap_fixed"]))
        rp = p.rope
        pc[K.P_FIBRE] = 1.0 if eff["rope_law"] == "fibre" else 0.0
        pc[K.P_FA], pc[K.P_FB] = rp.fibre_ab()
        pc[K.P_TAUM] = rp.mean_tension_time_s
        pc[K.P_PERM] = rp.permanent_strain_at_mbs / rp.mbs_n if eff["permanent_elongation"] else 0.0
        pc[K.P_H] = self.timestep_s
        # The harness section's dL/dz (the drop is the third span): -1 for this layout.
        pc[P_CZ] = self._rope_dl_dz(ROPE_SPANS[2]) if not eff["compliant"] else 0.0
        if eff["pulley_inertia"]:
            self._check_pulley_step(pc, int(rp.mass_segments) if eff["rope_mass"] else 1)
        if eff["rope_mass"]:
            self._rope_mass_pcfg(pc, d)

    def _rope_mass_pcfg(self, pc: np.ndarray, d: mujoco.MjData) -> None:
        """Fills the rope mass's slots: segments per section, mass per length, gravity along
        each section (from its fixed end), and the node steps per physics step.

        With rope damping the nodes move by backward Euler (:func:`rope_nodes._nodes_step`),
        stable at any step: P_RSUB steps of h / P_RSUB, at least 2 and none longer than
        NODE_STEP_S. Against the explicit scheme resolved in time (semi-implicit Euler with
        w h_r <= 1 and h_r tau_d w^2 <= 1, w = 2 n c / L_i the chain's highest mode: 35-137
        substeps at h = 25 us for 4-8 segments) the closed-loop maximum force error differs
        by 0.21-0.23 % with one step per physics step and by 0.085-0.12 % with two (h = 25 and
        50 us; docs/rope_model.md, "Rope mass"). Without rope damping they take the explicit
        steps, w h_r <= 1 (3 at h = 25 us for 4 segments).
        """
        m, p = self.model, self.params
        rp = p.rope
        n = int(rp.mass_segments)
        rho_a = rp.linear_density_kg_m()
        pc[K.P_NSEG] = float(n)
        pc[K.P_RHOA] = rho_a
        h = self.timestep_s
        if pc[P_BL] > 0.0:
            need = max(2.0, h / NODE_STEP_S)
        else:
            a, b = rp.fibre_ab()
            ea = max(pc[K.P_EA], a + b * 4.0 * p.reference.constant_force_n)
            need = max(2.0 * n * math.sqrt(ea / rho_a) / pc[K.P_LU0 + i] * h for i in range(3))
        pc[K.P_RSUB] = float(max(1, math.ceil(need * (1.0 - 1e-12))))
        # Unit vectors from each section's fixed end to its moving end (reference pose).
        g = np.asarray(m.opt.gravity, float)
        ends = (("rope_anchor", "rope_moving_top"), ("rope_fixed_top", "rope_moving_bottom"),
                ("rope_fixed_side", "harness"))
        for i, (fixed, moving) in enumerate(ends):
            u = d.site_xpos[m.site(moving).id] - d.site_xpos[m.site(fixed).id]
            pc[K.P_GS0 + i] = float(g @ (u / np.linalg.norm(u)))

    def _check_pulley_step(self, pc: np.ndarray, nseg: int = 1) -> None:
        """Refuses a physics step that cannot resolve a pulley between its rope sections.

        The sections' tensions are explicit forces (semi-implicit Euler), so a pulley of
        inertia I between sections of stiffness k_a, k_b has the mode w = r sqrt((k_a + k_b) / I)
        and needs w h <= 1 (the method's limit is 2), and its rope damping h c / I <= 1.
        """
        m, p = self.model, self.params
        rp = p.rope
        a, b = rp.fibre_ab()
        ea = max(pc[K.P_EA], a + b * 4.0 * p.reference.constant_force_n)
        tau_d = pc[P_BL] / pc[P_KL]
        h = self.timestep_s
        for idx, (geom, wheel, hinge, _) in enumerate(PULLEYS):
            r = pc[K.P_RPM] if idx == 0 else pc[K.P_RPF]
            # The segments beside it (rope mass: L_i / n long, n times stiffer).
            k_rot = (ea * nseg / pc[K.P_LU0 + idx] + ea * nseg / pc[K.P_LU0 + idx + 1]) * r * r
            inertia = float(m.dof_armature[m.jnt_dofadr[m.joint(hinge).id]]
                            + m.body_inertia[m.body(wheel).id, 1])
            w = math.sqrt(k_rot / inertia)
            lim = 1.0
            if w * h > lim or h * tau_d * k_rot / inertia > lim:
                need = rp.pulley_density_kg_m3 * max((w * h / lim) ** 2, h * tau_d * k_rot / inertia / lim)
                raise ScenarioError(
                    f"the sectioned rope's {geom} ({inertia:.3g} kg m^2 from rope.pulley_density_kg_m3 "
                    f"= {rp.pulley_density_kg_m3:g} kg/m^3) turns between rope sections at "
                    f"{w / (2 * math.pi):.4g} Hz, which the physics step h = {h:.3g} s cannot "
                    f"resolve (w h = {w * h:.3g}, rope damping h c / I = {h * tau_d * k_rot / inertia:.3g}); "
                    f"valid: w h <= {lim:g} and h c / I <= {lim:g}: rope.pulley_density_kg_m3 >= {need:.4g} kg/m^3, "
                    "or a smaller multibody.max_timestep_s (or more --substeps)"
                    + (f", or fewer rope.mass_segments (now {nseg})" if nseg > 1 else "")
                )

    def _rope_dl_dz(self, tendon: str = "rope") -> float:
        """Returns dL/dz of the harness [m/m] by a central difference (-1 for this layout)."""
        m, d = self.model, mujoco.MjData(self.model)
        mid = m.body_mocapid[m.body("torso").id]
        rope = m.tendon(tendon).id
        dz = 1e-4
        lengths = []
        for s in (1.0, -1.0):
            d.mocap_pos[mid, 2] = m.body_pos[m.body("torso").id, 2] + s * dz
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_tendon(m, d)
            lengths.append(d.ten_length[rope])
        return float((lengths[0] - lengths[1]) / (2 * dz))

    # -- plant protocol ------------------------------------------------------------------
    def state_arrays(self) -> dict[str, np.ndarray]:
        """Returns its own state between periods by name (MuJoCo's state apart, in its data):
        the live pstate without the compiled steps' scratch (bws_mj.loop.snapshot)."""
        return {"pstate": self.pstate[:S_WORK]}

    def reset(self, zp0: np.ndarray) -> None:
        """Sets phi = 0, motor at rest, rope just taut (F = F' = 0) for torso motion zp0 (3,)."""
        m, d, pc = self.model, self.data, self.pcfg
        mujoco.mj_resetData(m, d)
        z0, zd0 = float(zp0[0]), float(zp0[1])
        d.qpos[int(pc[I_QXW])] = z0 / 2.0
        d.qvel[m.jnt_dofadr[m.joint("xw").id]] = zd0 / 2.0
        if pc[P_COMPLIANT] != 0.0:
            d.qpos[int(pc[I_QTORSO])] = z0
            d.qvel[int(pc[I_VTORSO])] = zd0
        else:
            d.mocap_pos.reshape(-1)[int(pc[I_MOCAPZ])] = pc[P_ZNOM] + z0
        self.pstate[:] = 0.0
        if pc[K.P_NSEG] > 1.0:  # rope mass: the nodes evenly along each section's run
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_tendon(m, d)
            mujoco.mj_fwdVelocity(m, d)
            rope_nodes.init_rope_nodes(pc, self.pstate, d.qpos, d.qvel, d.ten_length,
                                       d.ten_velocity, float(zp0[1]))
        self._zp = np.asarray(zp0, float).copy()
        self._k = 0
        self._measured = False

    def measure(self, zp: np.ndarray) -> np.ndarray:
        """Returns [theta_a, theta_a', theta_p, theta_p'] (rad, rad/s, N, N/s) at the torso motion zp."""
        m, d, pc = self.model, self.data, self.pcfg
        self._zp = np.asarray(zp, float).copy()
        if pc[P_COMPLIANT] == 0.0:
            d.mocap_pos.reshape(-1)[int(pc[I_MOCAPZ])] = pc[P_ZNOM] + self._zp[0]
        mujoco.mj_step1(m, d)
        out = np.zeros(4)
        plant_measure(pc, self.pstate, d.qpos, d.qvel, d.ten_length, d.ten_velocity,
                      self._zp, self._k, out)
        self._measured = True
        return out

    def advance(self, u: float, z0: float, z1: float) -> None:
        """Advances one control period with torque u [N m] held and the torso moved z0 -> z1 [m]."""
        m, d, pc = self.model, self.data, self.pcfg
        n = self.substeps
        mocap = d.mocap_pos.reshape(-1)
        for j in range(n):
            if j > 0 or not self._measured:
                if pc[P_COMPLIANT] == 0.0:
                    mocap[int(pc[I_MOCAPZ])] = pc[P_ZNOM] + (z0 + (z1 - z0) * j / n)
                mujoco.mj_step1(m, d)
            zc = z0 + (z1 - z0) * j / n
            plant_forces(pc, self.pstate, d.qpos, d.qvel, d.ten_length, d.ten_velocity, d.ctrl, float(u),
                         zc, self._zp[1], self._zp[2], (self._k + j / n) * self.period_s)
            mujoco.mj_step2(m, d)
        self._measured = False
        self._k += 1

    def extras(self) -> np.ndarray:
        """Returns [torso_z_m, trolley1_x_m, trolley2_x_m, true rope force N] of the state,
        and with the sectioned rope its state after them (bws_mj.signals.PLANT_STATE)."""
        extra = np.zeros(4 + (len(PLANT_STATE) if self.log_signals else 0))
        d = self.data
        plant_extras(self.pcfg, self.pstate, d.qpos, d.qvel, d.mocap_pos.reshape(-1), d.ten_length,
                     d.ten_velocity, self._zp, extra)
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
        d, pc = self.data, self.pcfg
        f, _ = rope_force(pc, self.pstate, d.qpos, d.qvel, d.ten_length, d.ten_velocity, self._zp[1])
        return float(f)

    def section_tensions_n(self) -> np.ndarray:
        """Returns each rope section's tension [N], from the drum to the harness (ROPE_SECTIONS;
        the tendon rope: its one tension three times)."""
        d, pc = self.data, self.pcfg
        if pc[K.P_SECT] == 0.0:
            return np.full(len(ROPE_SECTIONS), self.rope_force_n())
        tens, rates = np.zeros(3), np.zeros(3)
        section_tensions(pc, self.pstate, d.qpos, d.qvel, d.ten_length, d.ten_velocity,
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

