"""Returns the MuJoCo model of the BWS device built from mjcf/bws.xml and a parameter set.

The XML holds the layout (positions, sizes, colours and names); every dynamic number is
written here from :class:`bws_mj.params.ParamSet` through :class:`mujoco.MjSpec`, so that
``--params FILE`` changes the multibody plant exactly as it changes the lumped one:

========================  =========================================================
element                   value written
========================  =========================================================
joint ``motor``           armature J_rotor = I_Z - m_1 r^2, damping b_Z
body ``trolley1``         mass m_1 (reduced inertia at the motor: J_rotor + m_1 r^2 = I_Z)
equality ``ball_screw``   phi = (2 pi / h) x_1 (joint1 = rotor, docs/mujoco_notes.md section 1)
body ``trolley2``         mass m_w
tendon ``springs``        stiffness k_s, damping b_s on x_w - x_1
tendon ``rope``           stiffness k_l, damping 0, spring length deadband [0, L0]
========================  =========================================================

L0 is the rope length of the compiled geometry with x_w = 0 and the torso at z_p = 0, so
that the rope is just taut there: F_l = k_l max(2 x_w - z_p, 0) (Eq. (10) with the rope
tension only). The 2:1 of the moving pulley comes from the wrapping, not from a factor.

Two screw models: ``"equality"`` (default) keeps the rotor angle as a degree of freedom;
``"gear"`` folds the rotor into trolley 1 (armature J_rotor / r^2, damping b_Z / r^2,
motor gear 1 / r): the same dynamics with one DOF and no constraint, about 1.5 x faster.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from bws_mj.errors import ParameterError
from bws_mj.params import ParamSet
from bws_mj.plants.mujoco.model_rope import (
    PULLEYS,
    ROPE_SECTIONS,
    ROPE_SPANS,
    add_sections,
    pulley_disc,
    section_layout,
)

SCREWS = ("equality", "gear")
#: Rope models: one spatial tendon (default, the lumped rope's assumptions) or sections.
ROPES = ("tendon", "sectioned")
ROPE_LAWS = ("linear", "fibre")

#: Slide joint of the compliant torso and its leg actuator.
TORSO_JOINT = "torso_z"
LEG_ACTUATOR = "leg"
ROPE_DAMPER_ACTUATOR = "rope_damper"
VIEW_TENDONS = ("spring_left_view", "spring_right_view")
#: Geoms the rope wraps: the only geoms with a role in the dynamics.
WRAP_GEOMS = ("pulley_moving", "pulley_fixed")


@dataclass(frozen=True)
class ModelOptions:
    """Returns the structural choices of a compiled model (effects that change the MJCF)."""

    screw: str = "equality"
    #: True: trolley 1 carries m_1 on top of I_Z (the paper's I_Z then misses m_1 r^2).
    trolley1_mass: bool = False
    #: True: Coulomb friction on the screw (rotor) and on both rails.
    friction: bool = False
    #: True: the rope carries tension only (deadband [0, L0]); False: a two-sided spring.
    rope_slack: bool = True
    #: True: adds the motor on the rope tendon through which the plant applies rope damping.
    rope_damping: bool = False
    #: True: torso with mass on a leg slide joint instead of the kinematic (mocap) torso.
    compliant: bool = False
    #: False drops everything only drawn (geoms other than the rope's pulleys, the two
    #: zero-stiffness spring tendons and their sites) and fuses static bodies: the same
    #: dynamics (every body has an explicit inertial), ~10-20 % faster steps. The plant
    #: uses it; scene_model() and the shipped files keep the visuals.
    visual: bool = True
    #: "sectioned": the rope as sections between the pulleys, each with its own tension,
    #: applied by the plant (docs/rope_model.md, "Sectioned rope"); "tendon": one spatial tendon.
    rope: str = "tendon"
    #: True (sectioned rope only): the pulleys turn on hinges with their inertia; False:
    #: massless, frictionless pulleys (one tension in every section).
    pulley_inertia: bool = False
    #: True (sectioned rope, implies pulley_inertia): viscous and Coulomb bearing friction.
    bearing_friction: bool = False
    #: True (sectioned rope): rope mass; the half segment at each moving end of a section
    #: (trolley 2, the compliant torso) rides on that body (docs/rope_model.md, "Rope mass").
    rope_mass: bool = False

    def __post_init__(self) -> None:
        if self.screw not in SCREWS:
            raise ParameterError(f"unknown screw model {self.screw!r}; valid: {', '.join(SCREWS)}")
        if self.rope not in ROPES:
            raise ParameterError(f"unknown rope model {self.rope!r}; valid: {', '.join(ROPES)}")


def asset_path(name: str) -> str:
    """Returns the file path of a shipped MJCF file ("bws.xml" or "scene.xml")."""
    try:  # installed: mjcf/ ships as the package bws_mj.mjcf
        return str(resources.files("bws_mj.mjcf").joinpath(name))
    except ModuleNotFoundError:  # a source checkout on sys.path: mjcf/ beside bws_mj/
        return str(Path(__file__).resolve().parents[3] / "mjcf" / name)


def rotor_inertia_split(params: ParamSet, options: ModelOptions | None = None) -> tuple[float, float]:
    """Returns (J_rotor [kg m^2], m_1 [kg]) such that J_rotor + m_1 r^2 = I_Z.

    With ``options.trolley1_mass`` the rotor keeps all of I_Z and trolley 1 adds m_1 r^2.
    """
    options = options or ModelOptions()
    dev, mb = params.device, params.multibody
    r = dev.r_m_per_rad
    m1 = mb.trolley1_mass_kg
    if options.trolley1_mass:
        return dev.rotor_inertia_kgm2, m1
    j = dev.rotor_inertia_kgm2 - m1 * r * r
    if j <= 0.0:
        raise ParameterError(
            f"multibody.trolley1_mass_kg = {m1} kg gives m_1 r^2 = {m1 * r * r:.3g} kg m^2 >= "
            f"device.rotor_inertia_kgm2 = {dev.rotor_inertia_kgm2} kg m^2; valid: m_1 < "
            f"I_Z / r^2 = {dev.rotor_inertia_kgm2 / (r * r):.4g} kg"
        )
    return j, m1


def _patch(spec: mujoco.MjSpec, params: ParamSet, options: ModelOptions) -> None:
    """Writes every dynamic number of ``params`` into ``spec`` (the table above) and makes
    the structural choices of ``options``."""
    dev, mb = params.device, params.multibody
    spec.option.gravity = np.array([0.0, 0.0, -mb.gravity_m_per_s2])
    spec.body("trolley2").mass = dev.trolley2_mass_kg
    spec.joint("xw").frictionloss = mb.rail_friction_n if options.friction else 0.0
    _patch_screw(spec, params, options)
    springs = spec.tendon("springs")
    springs.stiffness = np.array([dev.spring_stiffness_n_per_m, 0.0, 0.0])
    springs.damping = np.array([dev.spring_damping_ns_per_m, 0.0, 0.0])
    springs.springlength = np.array([0.0, 0.0])

    rope = spec.tendon("rope")
    rope.stiffness = np.array([dev.rope_stiffness_n_per_m, 0.0, 0.0])
    rope.damping = np.zeros(3)  # tendon damping ignores the deadband: the plant applies it
    if options.rope_damping and options.rope == "tendon":  # sections: in their tensions
        _add_motor(spec, ROPE_DAMPER_ACTUATOR, mujoco.mjtTrn.mjTRN_TENDON, "rope")

    if options.rope == "sectioned":
        add_sections(spec, params, options)

    if not options.visual:
        for name in VIEW_TENDONS:
            spec.delete(spec.tendon(name))
        for geom in list(spec.geoms):
            if geom.name not in WRAP_GEOMS and not geom.name.endswith("_wheel_disc"):
                spec.delete(geom)
        for site in list(spec.sites):
            if site.name.startswith("spring_"):
                spec.delete(site)
        spec.compiler.fusestatic = True

    if options.compliant:
        torso = spec.body("torso")
        torso.mocap = False
        torso.mass = mb.torso_mass_kg
        torso.ipos = np.array([0.0, 0.0, -mb.torso_com_below_m])
        torso.inertia = np.array(mb.torso_inertia_kgm2)
        torso.explicitinertial = True
        jz = torso.add_joint()
        jz.name = TORSO_JOINT
        jz.type = mujoco.mjtJoint.mjJNT_SLIDE
        jz.axis = np.array([0.0, 0.0, 1.0])
        _add_motor(spec, LEG_ACTUATOR, mujoco.mjtTrn.mjTRN_JOINT, TORSO_JOINT)


def _add_motor(spec: mujoco.MjSpec, name: str, trntype: Any, target: str) -> None:
    """Adds a motor of gear 1 called ``name`` on the tendon or joint ``target``."""
    act = spec.add_actuator()
    act.name = name
    act.set_to_motor()
    act.trntype = trntype
    act.target = target
    g = np.zeros(6)
    g[0] = 1.0
    act.gear = g


def _patch_screw(spec: mujoco.MjSpec, params: ParamSet, options: ModelOptions) -> None:
    """Writes trolley 1 and the ball screw: the rotor DOF and its equality (``equality``),
    or the rotor folded into trolley 1 through the servo's gear (``gear``)."""
    dev, mb = params.device, params.multibody
    r = dev.r_m_per_rad
    j_rotor, m1 = rotor_inertia_split(params, options)
    spec.body("trolley1").mass = m1
    x1 = spec.joint("x1")
    rail_f = mb.rail_friction_n if options.friction else 0.0
    if options.screw == "equality":
        motor = spec.joint("motor")
        motor.armature = j_rotor
        motor.damping = np.array([dev.motor_damping_nms, 0.0, 0.0])
        motor.frictionloss = mb.screw_friction_nm if options.friction else 0.0
        eq = spec.equality("ball_screw")
        data = np.zeros_like(np.asarray(eq.data))
        data[1] = 1.0 / r
        eq.data = data
        eq.solref = np.array(mb.screw_solref)
        eq.solimp = np.array(mb.screw_solimp)
        x1.armature = 0.0
        x1.damping = np.zeros(3)
        x1.frictionloss = rail_f
        return
    # No rotor DOF: rotor inertia, damping and friction reflected through the screw.
    spec.delete(spec.equality("ball_screw"))
    spec.delete(spec.joint("motor"))
    act = spec.actuator("servo")
    act.target = "x1"
    gear = np.zeros(6)
    gear[0] = 1.0 / r
    act.gear = gear
    x1.armature = j_rotor / (r * r)
    x1.damping = np.array([dev.motor_damping_nms / (r * r), 0.0, 0.0])
    x1.frictionloss = rail_f + (mb.screw_friction_nm / r if options.friction else 0.0)
    for name in ("motor_angle", "motor_velocity"):
        spec.delete(spec.sensor(name))
    for name, stype in (("motor_angle", mujoco.mjtSensor.mjSENS_ACTUATORPOS),
                        ("motor_velocity", mujoco.mjtSensor.mjSENS_ACTUATORVEL)):
        sensor = spec.add_sensor()
        sensor.name = name
        sensor.type = stype
        sensor.objtype = mujoco.mjtObj.mjOBJ_ACTUATOR
        sensor.objname = "servo"


def rope_rest_length_m(model: mujoco.MjModel) -> float:
    """Returns the rope length [m] of ``model`` at its reference pose (x_w = 0, z_p = 0)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return float(data.ten_length[model.tendon("rope").id])


#: Side [px] of each texture in :func:`geometry_model`: the scene's builtin textures
#: (a 512 px skybox of 6 faces, a 512 px checker) are 90 % of its compile time.
GEOMETRY_TEXTURE_PX = 8


def geometry_model(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Returns ``spec`` compiled with every texture GEOMETRY_TEXTURE_PX px a side (spec
    itself unchanged): the same bodies, geoms, sites, tendons, cameras, materials' colours
    and masses, only the textures' pixels fewer; for what needs only the geometry (the rope
    length L0, the MCAP's 3D scene). Without textures (bws.xml) it is ``spec.compile()``."""
    if not len(spec.textures):
        return spec.compile()
    small = spec.copy()
    for tex in small.textures:
        tex.width = tex.height = GEOMETRY_TEXTURE_PX
    return small.compile()


def build_spec(
    params: ParamSet, *, scene: bool = False, options: ModelOptions | None = None
) -> mujoco.MjSpec:
    """Returns the MjSpec of bws.xml (or scene.xml) with every number taken from ``params``."""
    options = options or ModelOptions()
    spec = mujoco.MjSpec.from_file(asset_path("scene.xml" if scene else "bws.xml"))
    _patch(spec, params, options)
    # L0 from the compiled geometry, then the tension-only deadband [0, L0].
    model = geometry_model(spec)
    l0 = rope_rest_length_m(model)
    rope = spec.tendon("rope")
    rope.springlength = np.array([0.0, l0]) if options.rope_slack else np.array([l0, l0])
    if options.rope == "sectioned":
        rope.springlength = np.array([l0, l0])  # stiffness 0: the drawn path only
        if options.rope_mass:
            _add_end_masses(spec, model, params, options)
    return spec


def section_lengths_m(model: mujoco.MjModel) -> tuple[float, float, float]:
    """Returns each rope section's reference length L_i [m] of a sectioned-rope model (its
    run at the reference pose plus its share of the wraps: half of each wrap to either side)."""
    lay = section_layout(mujoco.MjSpec.from_file(asset_path("bws.xml")))
    am, af = float(lay["arc_moving"]), float(lay["arc_fixed"])
    arcs = (0.5 * am, 0.5 * am + 0.5 * af, 0.5 * af)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return tuple(float(data.ten_length[model.tendon(span).id]) + a
                 for span, a in zip(ROPE_SPANS, arcs))  # type: ignore[return-value]


def _add_end_masses(spec: mujoco.MjSpec, model: mujoco.MjModel, params: ParamSet,
                    options: ModelOptions) -> None:
    """Puts the half segment of rope at each section's moving end on the body there: the
    ends of sections 0 and 1 at the moving pulley on trolley 2, section 2's at the harness on
    the compliant torso (a kinematic torso carries it whatever its mass). The rope's
    interior nodes carry the rest (the plant's kernels); the halves at the frame are held."""
    rp = params.rope
    n = int(rp.mass_segments)
    rho_a = rp.linear_density_kg_m()
    lengths = section_lengths_m(model)
    t2 = spec.body("trolley2")
    t2.mass = t2.mass + rho_a * (lengths[0] + lengths[1]) / (2 * n)
    if options.compliant:
        torso = spec.body("torso")
        torso.mass = torso.mass + rho_a * lengths[2] / (2 * n)


def build_model(
    params: ParamSet, *, scene: bool = False, options: ModelOptions | None = None
) -> mujoco.MjModel:
    """Returns the compiled MjModel of the device (or of the scene) for ``params``."""
    return build_spec(params, scene=scene, options=options).compile()


def model_xml(params: ParamSet, *, scene: bool = False, options: ModelOptions | None = None) -> str:
    """Returns the patched model as one MJCF string (what `bws export` or a viewer can load)."""
    return build_spec(params, scene=scene, options=options).to_xml()


def reduced_motor_inertia_kgm2(model: mujoco.MjModel, params: ParamSet) -> float:
    """Returns the inertia [kg m^2] the servo torque sees: 1 N m / (rotor acceleration at rest)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    data.ctrl[model.actuator("servo").id] = 1.0
    mujoco.mj_forward(model, data)
    if model.njnt and _has_joint(model, "motor"):
        acc = data.qacc[model.jnt_dofadr[model.joint("motor").id]]
    else:
        acc = data.qacc[model.jnt_dofadr[model.joint("x1").id]] / params.device.r_m_per_rad
    return float(1.0 / acc)


def _has_joint(model: mujoco.MjModel, name: str) -> bool:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0


def has_joint(model: mujoco.MjModel, name: str) -> bool:
    """Returns True when ``model`` has a joint called ``name``."""
    return _has_joint(model, name)


def passive_frequency_hz(params: ParamSet) -> float:
    """Returns the lumped trolley-2 mode sqrt((k_s + 4 k_l) / m_w) / (2 pi) [Hz] (motor held)."""
    return params.device.passive_frequency_hz()


__all__ = [
    "PULLEYS",
    "ROPES",
    "ROPE_LAWS",
    "ROPE_SECTIONS",
    "ROPE_SPANS",
    "SCREWS",
    "ModelOptions",
    "asset_path",
    "build_model",
    "build_spec",
    "geometry_model",
    "has_joint",
    "model_xml",
    "passive_frequency_hz",
    "pulley_disc",
    "reduced_motor_inertia_kgm2",
    "rope_rest_length_m",
    "rotor_inertia_split",
    "section_layout",
    "section_lengths_m",
]
