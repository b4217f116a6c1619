"""Returns the MuJoCo plant's configuration record (:data:`records.CONFIG`) for a model, its
parameters and its effects: the rope's and the legs' numbers, the effects' switches, the
MuJoCo addresses the compiled steps read, and the sectioned rope's geometry, stiffness law
and rope mass.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from bws_mj.errors import ScenarioError
from bws_mj.params import ParamSet
from bws_mj.plants.mujoco import model
from bws_mj.plants.mujoco.model import (
    LEG_ACTUATOR,
    PULLEYS,
    ROPE_DAMPER_ACTUATOR,
    ROPE_SPANS,
    TORSO_JOINT,
    section_layout,
)
from bws_mj.plants.mujoco.model_rope import ROPE_SECTION_ACTUATORS
from bws_mj.plants.mujoco.records import CONFIG


def make_config(m: mujoco.MjModel, params: ParamSet, eff: dict[str, Any], *, seed: int,
                substeps: int, timestep_s: float, gear: bool) -> np.ndarray:
    """Returns the configuration record (shape (1,)) of a plant with model m, ``params``, the
    effects ``eff`` (:func:`effects.options_from`), its noise seed, substeps per period, physics
    step [s] and screw (``gear``: rotor folded into trolley 1)."""
    dev, mb = params.device, params.multibody
    rec = np.zeros(1, CONFIG)
    c, adr = rec[0], rec[0]["adr"]
    rope = m.tendon("rope").id
    c["kl"] = m.tendon_stiffness[rope]
    c["l0"] = m.tendon_lengthspring[rope, 1]
    c["bl"] = mb.rope_damping_ns_per_m if eff["rope_damping"] else 0.0
    c["slack"] = 1.0 if eff["rope_slack"] else 0.0
    c["torque_limit"] = mb.servo_torque_limit_nm if eff["torque_limit"] else np.inf
    c["noise_std"] = mb.force_noise_std_n if eff["force_noise"] else 0.0
    c["quantum"] = mb.force_quantum_n if eff["force_quantization"] else 0.0
    c["delay"] = 1.0 if eff["measurement_delay"] else 0.0
    c["seed"] = seed
    c["substeps"] = substeps
    c["compliant"] = 1.0 if eff["compliant"] else 0.0
    c["fall_t"] = mb.fall_at_s if eff["fall"] else -1.0
    c["fall_dur"] = mb.fall_duration_s
    c["fall_frac"] = mb.fall_leg_force_fraction
    c["torso_mass"] = mb.torso_mass_kg
    c["k_leg"] = mb.leg_stiffness_n_per_m
    c["b_leg"] = mb.leg_damping_ns_per_m
    c["f_nom"] = params.reference.constant_force_n
    c["g"] = -float(m.opt.gravity[2])
    c["r"] = dev.r_m_per_rad
    c["gear"] = 1.0 if gear else 0.0
    jm = m.joint("x1" if gear else "motor").id
    adr["q_motor"] = m.jnt_qposadr[jm]
    adr["v_motor"] = m.jnt_dofadr[jm]
    adr["q_x1"] = m.jnt_qposadr[m.joint("x1").id]
    adr["q_xw"] = m.jnt_qposadr[m.joint("xw").id]
    adr["rope"] = rope
    adr["act_servo"] = m.actuator("servo").id
    sectioned = eff["rope"] == "sectioned"
    adr["act_damp"] = (m.actuator(ROPE_DAMPER_ACTUATOR).id
                       if eff["rope_damping"] and not sectioned else -1)
    adr["act_leg"] = -1
    c["rope"]["nseg"] = 1  # one segment per section: no rope mass
    body = m.body("torso")
    if eff["compliant"]:
        jt = m.joint(TORSO_JOINT).id
        adr["q_torso"] = m.jnt_qposadr[jt]
        adr["v_torso"] = m.jnt_dofadr[jt]
        adr["act_leg"] = m.actuator(LEG_ACTUATOR).id
        c["cz"] = 0.0
        c["z_nom"] = m.body_pos[body.id, 2]
    else:
        mid = m.body_mocapid[body.id]
        adr["mocap_z"] = 3 * mid + 2
        c["z_nom"] = m.body_pos[body.id, 2]
        c["cz"] = rope_dl_dz(m)
    if sectioned:
        _sections(c, m, params, eff, timestep_s)
    return rec


def _sections(c: Any, m: mujoco.MjModel, p: ParamSet, eff: dict[str, Any],
              timestep_s: float) -> None:
    """Fills the sectioned rope's fields: each section's reference (just taut) length, its
    wrapped share, the pulleys' radii and addresses, the stiffness law."""
    rc, adr = c["rope"], c["adr"]
    spec = mujoco.MjSpec.from_file(model.asset_path("bws.xml"))
    lay = section_layout(spec)
    am, af = float(lay["arc_moving"]), float(lay["arc_fixed"])
    arcs = (0.5 * am, 0.5 * am + 0.5 * af, 0.5 * af)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)  # reference pose: x_w = 0, z_p = 0 (rope just taut)
    rc["on"] = 1.0
    rc["pulleys"] = 1.0 if eff["pulley_inertia"] else 0.0
    for i, span in enumerate(ROPE_SPANS):
        tid = m.tendon(span).id
        adr["span"][i] = tid
        rc["arc"][i] = arcs[i]
        rc["lu"][i] = d.ten_length[tid] + arcs[i]
        adr["act_section"][i] = m.actuator(ROPE_SECTION_ACTUATORS[i]).id
    total = sum(rc["lu"][i] for i in range(3))
    c["kl"] = p.device.rope_stiffness_n_per_m  # the rope tendon's own stiffness is 0 here
    rp = p.rope
    # EA = k_l L0: the Table 1 rope when one tension; a rope preset's own dynamic EA.
    rc["ea"] = rp.axial_stiffness_n if rp.axial_stiffness_n > 0.0 else c["kl"] * total
    c["l0"] = total
    if eff["rope_damping"] and rp.damping_ratio > 0.0:  # tau_d = bl / kl in the sections
        c["bl"] = rp.damping_time_s(rc["ea"], total, p.device) * c["kl"]
    rc["radius"][0] = float(spec.geom(PULLEYS[0][0]).size[0])
    rc["radius"][1] = float(spec.geom(PULLEYS[1][0]).size[0])
    if eff["pulley_inertia"]:
        for idx, (_, _, hinge, motor) in enumerate(PULLEYS):
            j = m.joint(hinge).id
            adr["q_pulley"][idx] = m.jnt_qposadr[j]
            adr["v_pulley"][idx] = m.jnt_dofadr[j]
            adr["act_pulley"][idx] = m.actuator(motor).id
    rc["length_dep"] = 1.0 if eff["length_stiffness"] else 0.0
    if eff["capstan_slip"]:
        mu = p.rope.capstan_mu
        rc["capstan"][0] = math.exp(mu * float(lay["wrap_moving"]))
        rc["capstan"][1] = math.exp(mu * float(lay["wrap_fixed"]))
    rc["fibre"] = 1.0 if eff["rope_law"] == "fibre" else 0.0
    rc["fa"], rc["fb"] = rp.fibre_ab()
    rc["tau_mean"] = rp.mean_tension_time_s
    rc["perm"] = rp.permanent_strain_at_mbs / rp.mbs_n if eff["permanent_elongation"] else 0.0
    rc["h"] = timestep_s
    # The harness section's dL/dz (the drop is the third span): -1 for this layout.
    c["cz"] = rope_dl_dz(m, ROPE_SPANS[2]) if not eff["compliant"] else 0.0
    if eff["pulley_inertia"]:
        check_pulley_step(c, m, p, timestep_s, int(rp.mass_segments) if eff["rope_mass"] else 1)
    if eff["rope_mass"]:
        _rope_mass(c, m, p, d, timestep_s)


def _rope_mass(c: Any, m: mujoco.MjModel, p: ParamSet, d: mujoco.MjData, h: float) -> None:
    """Fills the rope mass's fields: segments per section, mass per length, gravity along
    each section (from its fixed end), and the node steps per physics step of h [s].

    With rope damping the nodes move by backward Euler (:func:`rope_nodes._nodes_step`),
    stable at any step: rope.rsub steps of h / rope.rsub, at least 2 and none longer than
    rope.node_step_s. Against the explicit scheme resolved in time (semi-implicit Euler with
    w h_r <= 1 and h_r tau_d w^2 <= 1, w = 2 n c / L_i the chain's highest mode: 35-137
    substeps at h = 25 us for 4-8 segments) the closed-loop maximum force error differs
    by 0.21-0.23 % with one step per physics step and by 0.085-0.12 % with two (h = 25 and
    50 us; docs/rope_model.md, "Rope mass"). Without rope damping they take the explicit
    steps, w h_r <= 1 (3 at h = 25 us for 4 segments).
    """
    rc = c["rope"]
    rp = p.rope
    n = int(rp.mass_segments)
    rho_a = rp.linear_density_kg_m()
    rc["nseg"] = n
    rc["rho_a"] = rho_a
    if c["bl"] > 0.0:
        need = max(2.0, h / rp.node_step_s)
    else:
        a, b = rp.fibre_ab()
        ea = max(rc["ea"], a + b * 4.0 * p.reference.constant_force_n)
        need = max(2.0 * n * math.sqrt(ea / rho_a) / rc["lu"][i] * h for i in range(3))
    rc["rsub"] = max(1, math.ceil(need * (1.0 - 1e-12)))
    # Unit vectors from each section's fixed end to its moving end (reference pose).
    g = np.asarray(m.opt.gravity, float)
    ends = (("rope_anchor", "rope_moving_top"), ("rope_fixed_top", "rope_moving_bottom"),
            ("rope_fixed_side", "harness"))
    for i, (fixed, moving) in enumerate(ends):
        u = d.site_xpos[m.site(moving).id] - d.site_xpos[m.site(fixed).id]
        rc["g_along"][i] = float(g @ (u / np.linalg.norm(u)))


def check_pulley_step(c: Any, m: mujoco.MjModel, p: ParamSet, h: float, nseg: int = 1) -> None:
    """Refuses a physics step h [s] that cannot resolve a pulley between its rope sections.

    The sections' tensions are explicit forces (semi-implicit Euler), so a pulley of
    inertia I between sections of stiffness k_a, k_b has the mode w = r sqrt((k_a + k_b) / I)
    and needs w h <= 1 (the method's limit is 2), and its rope damping h c / I <= 1.
    """
    rc = c["rope"]
    rp = p.rope
    a, b = rp.fibre_ab()
    ea = max(rc["ea"], a + b * 4.0 * p.reference.constant_force_n)
    tau_d = c["bl"] / c["kl"]
    for idx, (geom, wheel, hinge, _) in enumerate(PULLEYS):
        r = rc["radius"][idx]
        # The segments beside it (rope mass: L_i / n long, n times stiffer).
        k_rot = (ea * nseg / rc["lu"][idx] + ea * nseg / rc["lu"][idx + 1]) * r * r
        inertia = float(m.dof_armature[m.jnt_dofadr[m.joint(hinge).id]]
                        + m.body_inertia[m.body(wheel).id, 1])
        w = math.sqrt(k_rot / inertia)
        lim = 1.0
        damp = h * tau_d * k_rot / inertia  # rope damping h c / I
        if w * h > lim or damp > lim:
            need = rp.pulley_density_kg_m3 * max((w * h / lim) ** 2, damp / lim)
            raise ScenarioError(
                f"the sectioned rope's {geom} ({inertia:.3g} kg m^2 from rope.pulley_density_kg_m3 "
                f"= {rp.pulley_density_kg_m3:g} kg/m^3) turns between rope sections at "
                f"{w / (2 * math.pi):.4g} Hz, which the physics step h = {h:.3g} s cannot "
                f"resolve (w h = {w * h:.3g}, rope damping h c / I = {damp:.3g}); "
                f"valid: w h <= {lim:g} and h c / I <= {lim:g}: "
                f"rope.pulley_density_kg_m3 >= {need:.4g} kg/m^3, "
                "or a smaller multibody.max_timestep_s (or more --substeps)"
                + (f", or fewer rope.mass_segments (now {nseg})" if nseg > 1 else "")
            )


def rope_dl_dz(m: mujoco.MjModel, tendon: str = "rope") -> float:
    """Returns dL/dz of the harness [m/m] by a central difference (-1 for this layout)."""
    d = mujoco.MjData(m)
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
