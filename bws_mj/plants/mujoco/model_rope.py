"""Returns the sectioned rope's part of the MuJoCo model (docs/rope_model.md, "Sectioned
rope"): the names of its sections, spans, pulleys and motors, the layout's tangent points,
and the tendons, motors and pulley wheels :func:`bws_mj.plants.mujoco.model.build_spec`
adds for it.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from bws_mj.errors import ParameterError
from bws_mj.params import ParamSet

#: The sectioned rope's sections, from the drum to the harness (issue 16): the straight run
#: of each is a site-to-site spatial tendon (ROPE_SPANS), the wrapped arcs are split half
#: and half between the sections on either side of a pulley.
ROPE_SECTIONS = ("drum_moving", "moving_fixed", "fixed_harness")
ROPE_SPANS = tuple(f"rope_{name}" for name in ROPE_SECTIONS)
#: Each pulley the sectioned rope turns: (geom, wheel body, hinge, hinge motor).
PULLEYS = (
    ("pulley_moving", "pulley_moving_wheel", "pulley_moving_turn", "pulley_moving_torque"),
    ("pulley_fixed", "pulley_fixed_wheel", "pulley_fixed_turn", "pulley_fixed_torque"),
)
#: Tendon motors through which the plant applies each section's tension to its span.
ROPE_SECTION_ACTUATORS = tuple(f"rope_{name}_tension" for name in ROPE_SECTIONS)


def pulley_disc(spec: mujoco.MjSpec, geom: str,
                params: ParamSet) -> tuple[float, float, float, float]:
    """Returns (radius [m], half width [m], mass [kg], axial inertia [kg m^2]) of a pulley of
    the layout's cylinder ``geom`` in rope.pulley_density_kg_m3: a solid disc, or with
    rope.pulley_shape sheave a grooved sheave (RopeParams.pulley_mass_inertia)."""
    g = spec.geom(geom)
    r, hw = float(g.size[0]), float(g.size[1])
    mass, inertia = params.rope.pulley_mass_inertia(r, hw)
    return r, hw, mass, inertia


def _site(body: mujoco.MjsBody, name: str, pos: np.ndarray) -> None:
    site = body.add_site()
    site.name = name
    site.pos = np.asarray(pos, float)


def section_layout(spec: mujoco.MjSpec) -> dict[str, np.ndarray]:
    """Returns the tangent points of the rope on the pulleys, in the frame of each pulley's
    body, for the layout of bws.xml (runs parallel to the rails, vertical drop), and checks
    that the layout is that one."""
    pm, pf = spec.geom("pulley_moving"), spec.geom("pulley_fixed")
    rm, rf = float(pm.size[0]), float(pf.size[0])
    cm, cf = np.asarray(pm.pos, float), np.asarray(pf.pos, float)
    anchor = np.asarray(spec.site("rope_anchor").pos, float)
    frame_z = float(spec.body("frame").pos[2])
    t2_z = float(spec.body("trolley2").pos[2])
    torso_x = float(spec.body("torso").pos[0]) + float(spec.site("harness").pos[0])
    # Upper run at the top of the moving pulley; lower run at its bottom = top of the fixed
    # pulley; the drop to the harness from the fixed pulley's -x side.
    ok = (abs((frame_z + anchor[2]) - (t2_z + cm[2] + rm)) < 1e-9
          and abs((t2_z + cm[2] - rm) - (frame_z + cf[2] + rf)) < 1e-9
          and abs(torso_x - (cf[0] - rf)) < 1e-9)
    if not ok:
        raise ParameterError(
            "the sectioned rope needs the layout of mjcf/bws.xml: upper run at the top of "
            "pulley_moving, lower run from its bottom to the top of pulley_fixed, harness "
            "vertically below the -x side of pulley_fixed"
        )
    return {
        "moving_top": cm + np.array([0.0, 0.0, rm]),
        "moving_bottom": cm + np.array([0.0, 0.0, -rm]),
        "fixed_top": cf + np.array([0.0, 0.0, rf]),
        "fixed_side": cf + np.array([-rf, 0.0, 0.0]),
        "arc_moving": np.array(math.pi * rm),  # half wrap
        "arc_fixed": np.array(0.5 * math.pi * rf),  # quarter wrap
        "wrap_moving": np.array(math.pi),  # wrap angles [rad]
        "wrap_fixed": np.array(0.5 * math.pi),
    }


def add_sections(spec: mujoco.MjSpec, params: ParamSet, options: Any) -> None:
    """Adds the sectioned rope: the straight runs as spatial tendons with a tension motor
    each, and (with pulley inertia) each pulley as a wheel body turning on a hinge with a
    torque motor, its inertia from its size and material and its bearing friction."""
    lay = section_layout(spec)
    rope = spec.tendon("rope")  # kept as the drawn rope (its length is the total path)
    rope.stiffness = np.zeros(3)
    frame, t2 = spec.body("frame"), spec.body("trolley2")
    _site(t2, "rope_moving_top", lay["moving_top"])
    _site(t2, "rope_moving_bottom", lay["moving_bottom"])
    _site(frame, "rope_fixed_top", lay["fixed_top"])
    _site(frame, "rope_fixed_side", lay["fixed_side"])
    ends = (("rope_anchor", "rope_moving_top"), ("rope_moving_bottom", "rope_fixed_top"),
            ("rope_fixed_side", "harness"))
    gear = np.zeros(6)
    gear[0] = 1.0
    for span, act_name, (a, b) in zip(ROPE_SPANS, ROPE_SECTION_ACTUATORS, ends):
        ten = spec.add_tendon()
        ten.name = span
        ten.wrap_site(a)
        ten.wrap_site(b)
        act = spec.add_actuator()
        act.name = act_name
        act.set_to_motor()
        act.trntype = mujoco.mjtTrn.mjTRN_TENDON
        act.target = span
        act.gear = gear
    if not (options.pulley_inertia or options.bearing_friction):
        return
    for geom, wheel, hinge, motor in PULLEYS:
        _add_pulley_wheel(spec, params, options, (geom, wheel, hinge, motor), gear)


def _add_pulley_wheel(spec: mujoco.MjSpec, params: ParamSet, options: Any,
                      names: tuple[str, str, str, str], gear: np.ndarray) -> None:
    """Adds one pulley (names: its geom, wheel body, hinge, hinge motor) as a wheel body on
    its parent (trolley 2 or the frame) turning on a hinge with a torque motor."""
    geom, wheel, hinge, motor = names
    rp = params.rope
    frame, t2 = spec.body("frame"), spec.body("trolley2")
    g = spec.geom(geom)
    parent = t2 if geom == "pulley_moving" else frame
    r, hw, mass, iax = pulley_disc(spec, geom, params)
    body = parent.add_body()
    body.name = wheel
    body.pos = np.asarray(g.pos, float)
    body.mass = mass
    # Axis y (the cylinder's axis); across: a disc's m (3 r^2 + w^2) / 12.
    cross = mass * (3.0 * r * r + (2.0 * hw) ** 2) / 12.0
    if rp.pulley_shape != "solid":  # rings about a diameter: I_axial / 2 + m w^2 / 12
        cross = 0.5 * iax + mass * (2.0 * hw) ** 2 / 12.0
    body.ipos = np.zeros(3)
    body.iquat = np.array([1.0, 0.0, 0.0, 0.0])
    body.inertia = np.array([cross, iax, cross])
    body.explicitinertial = True
    j = body.add_joint()
    j.name = hinge
    j.type = mujoco.mjtJoint.mjJNT_HINGE
    j.axis = np.array([0.0, 1.0, 0.0])
    if options.bearing_friction:
        j.damping = np.array([rp.bearing_viscous_nms, 0.0, 0.0])
        j.frictionloss = rp.bearing_friction_nm
        # MuJoCo's friction loss is a soft constraint: with the default solref (0.02 s)
        # a slowly turning pulley carries only part of tau_f (measured: 0.145 of 0.2 N m
        # at 0.05 rad/s); a short time constant makes it saturate (Coulomb) when turning.
        j.solref_friction = np.array(params.multibody.bearing_solref)
        j.solimp_friction = np.array(params.multibody.bearing_solimp)
    # A spoke marker so that a picture shows the wheel turning (visual only).
    disc = body.add_geom()
    disc.name = f"{wheel}_disc"
    disc.type = mujoco.mjtGeom.mjGEOM_BOX
    disc.size = np.array([0.8 * r, 1.1 * hw, 0.1 * r])
    disc.contype = 0
    disc.conaffinity = 0
    disc.group = 1
    disc.mass = 0.0
    act = spec.add_actuator()
    act.name = motor
    act.set_to_motor()
    act.trntype = mujoco.mjtTrn.mjTRN_JOINT
    act.target = hinge
    act.gear = gear
    if geom == "pulley_moving":
        # The wheel's mass is part of Table 1's m_w: trolley 2 keeps m_w in all.
        t2.mass = params.device.trolley2_mass_kg - mass
        if t2.mass <= 0.0:
            raise ParameterError(
                f"rope.pulley_density_kg_m3 = {rp.pulley_density_kg_m3} gives a moving pulley of "
                f"{mass:.4g} kg >= device.trolley2_mass_kg; valid: a pulley lighter than trolley 2"
            )
