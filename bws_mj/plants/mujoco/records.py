"""Returns the MuJoCo plant's named records: its configuration (:data:`CONFIG`), its own state
between steps (:data:`STATE`) and the shape of its compiled steps' scratch (:data:`W_ROWS` x
:data:`W_COLS`, apart from the state).

Each record is a numpy structured dtype (numba reads its fields as ``pc.kl``,
``ps.rope.node_x[i, j]``); the plant holds one of each as an array of shape (1,) and passes
its element to the compiled steps (``kernels``, ``rope_sections``, ``rope_nodes`` beside this
module). Every field's meaning and unit is in :data:`DOCS` (tests/test_mujoco_records.py ties
each field to its entry there and to a read in the compiled steps).
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Most segments per section (rope mass): each section has at most MAX_SEG - 1 nodes.
MAX_SEG = 16
#: Rows of the compiled steps' scratch (the plant's ``work``, W_ROWS x W_COLS, not state):
#: 0-9 the node step's system (rope_nodes._nodes_step), W_SPRING the springs' nodes (2),
#: W_SEGT the segments' tension, rate, stiffness, stretch (4), W_ENDS / W_ENDS + 1 two sets
#: of ends (runs at 0-5, feeds at 6-9).
W_SPRING = 10
W_SEGT = 12
W_ENDS = 16
W_ROWS = 18
#: ... and its columns (3 MAX_SEG segments, at least the 10 of W_ENDS' row).
W_COLS = max(3 * MAX_SEG, 10)
#: ... the node step's rows: each spring's stretch e_s0, end rate q_s, stiffness k_s; the
#: tridiagonal system (diagonal, upper, lower, right side); the nodes' speeds along the rope
#: at the start; 1 where a spring is taut; the speeds at the end.
R_E = 0
R_Q = 1
R_K = 2
R_DIAG = 3
R_UP = 4
R_LO = 5
R_RHS = 6
R_W0 = 7
R_TAUT = 8
R_W1 = 9

F8 = np.float64
I8 = np.int64

#: MuJoCo addresses the compiled steps read and write (ints; -1: none).
ADDRESSES = np.dtype([
    ("q_motor", I8), ("v_motor", I8), ("q_x1", I8), ("q_xw", I8), ("q_torso", I8),
    ("v_torso", I8), ("mocap_z", I8), ("rope", I8), ("act_servo", I8), ("act_damp", I8),
    ("act_leg", I8), ("span", I8, (3,)), ("act_section", I8, (3,)), ("q_pulley", I8, (2,)),
    ("v_pulley", I8, (2,)), ("act_pulley", I8, (2,)),
], align=True)

#: The sectioned rope's configuration (zero with the tendon rope).
ROPE_CONFIG = np.dtype([
    ("on", F8), ("pulleys", F8), ("ea", F8), ("lu", F8, (3,)), ("arc", F8, (3,)),
    ("radius", F8, (2,)), ("length_dep", F8), ("fibre", F8), ("fa", F8), ("fb", F8),
    ("tau_mean", F8), ("perm", F8), ("h", F8), ("capstan", F8, (2,)), ("nseg", I8),
    ("rho_a", F8), ("rsub", I8), ("g_along", F8, (3,)),
], align=True)

#: The plant's configuration: fixed for a run.
CONFIG = np.dtype([
    ("kl", F8), ("l0", F8), ("bl", F8), ("slack", F8), ("cz", F8), ("torque_limit", F8),
    ("noise_std", F8), ("quantum", F8), ("delay", F8), ("seed", I8), ("substeps", I8),
    ("compliant", F8), ("torso_mass", F8), ("k_leg", F8), ("b_leg", F8), ("f_nom", F8),
    ("g", F8), ("r", F8), ("z_nom", F8), ("gear", F8), ("fall_t", F8), ("fall_dur", F8),
    ("fall_frac", F8), ("adr", ADDRESSES), ("rope", ROPE_CONFIG),
], align=True)

#: The rope mass's state (the sectioned rope with rope.mass_segments > 1).
ROPE_STATE = np.dtype([
    ("node_x", F8, (3, MAX_SEG - 1)), ("node_v", F8, (3, MAX_SEG - 1)),
    ("ends", F8, (3,)), ("feeds", F8, (2,)), ("end_rates", F8, (3,)), ("feed_rates", F8, (2,)),
    ("due", F8),
], align=True)

#: The plant's own state between steps (all float64: :func:`flat` views it as one vector).
STATE = np.dtype([
    ("held", F8), ("prev", F8, (4,)), ("t_mean", F8, (3,)), ("t_hist", F8, (3,)),
    ("slip", F8, (2,)), ("rope", ROPE_STATE),
], align=True)

#: Each field's meaning and unit, by its path in its record.
DOCS: dict[str, str] = {
    # -- CONFIG
    "kl": "rope stiffness k_l [N/m]",
    "l0": "rope rest length L0 [m]",
    "bl": "rope damping b_l [N s/m] (0: effect off)",
    "slack": "1: the rope is tension-only",
    "cz": "dL/dz of the harness [m/m] (kinematic torso)",
    "torque_limit": "servo torque limit [N m] (inf: effect off)",
    "noise_std": "force-sensor noise std [N]",
    "quantum": "force quantum [N] (0: off)",
    "delay": "1: one-period measurement delay",
    "seed": "noise seed",
    "substeps": "physics substeps per control period",
    "compliant": "1: torso on legs (compliant patient)",
    "torso_mass": "torso mass [kg]",
    "k_leg": "leg stiffness [N/m]",
    "b_leg": "leg damping [N s/m]",
    "f_nom": "nominal support force [N] the legs do not carry",
    "g": "gravity [m/s^2]",
    "r": "screw lead r [m/rad]",
    "z_nom": "harness height of the model at z_p = 0 [m]",
    "gear": "1: gear screw (rotor folded into trolley 1)",
    "fall_t": "time the legs give way [s] (-1: no fall)",
    "fall_dur": "duration of the fall [s]",
    "fall_frac": "leg force left after the fall [-]",
    "adr": "MuJoCo addresses (ints; -1: none)",
    "adr.q_motor": "qpos address of the motor angle (trolley 1 with the gear screw)",
    "adr.v_motor": "dof address of the motor velocity",
    "adr.q_x1": "qpos address of trolley 1",
    "adr.q_xw": "qpos address of trolley 2",
    "adr.q_torso": "qpos address of the torso (compliant)",
    "adr.v_torso": "dof address of the torso (compliant)",
    "adr.mocap_z": "flat mocap_pos index of the torso height",
    "adr.rope": "tendon id of the rope",
    "adr.act_servo": "actuator id of the servo",
    "adr.act_damp": "actuator id of the rope damper (-1: none)",
    "adr.act_leg": "actuator id of the legs (-1: none)",
    "adr.span": "tendon id of each section's straight run (3, drum to harness)",
    "adr.act_section": "actuator id of each section's tension motor (3)",
    "adr.q_pulley": "qpos address of the moving and the fixed pulley's angle (pulley inertia)",
    "adr.v_pulley": "dof address of the moving and the fixed pulley (pulley inertia)",
    "adr.act_pulley": "actuator id of the moving and the fixed pulley's torque motor",
    "rope": "the sectioned rope (config: zero with the tendon rope; state: its rope mass)",
    "rope.on": "1: sectioned rope (the tension is computed here, not by the rope tendon)",
    "rope.pulleys": "1: the pulleys turn on hinges (pulley inertia); 0: massless, frictionless",
    "rope.ea": "axial stiffness EA [N] of the linear law (k_l L0)",
    "rope.lu": "unstretched length of each section at the reference pose [m] (3)",
    "rope.arc": "constant (wrapped) part of each section's path [m] (3)",
    "rope.radius": "moving and fixed pulley radius [m] (2)",
    "rope.length_dep": "1: a section's stiffness is EA / its current unstretched length",
    "rope.fibre": "1: fibre law EA = A + B T_mean",
    "rope.fa": "fibre law A [N]",
    "rope.fb": "fibre law B [-]",
    "rope.tau_mean": "time constant of the mean tension [s]",
    "rope.perm": "permanent strain per N of the highest mean tension [1/N] (0: off)",
    "rope.h": "physics step [s]",
    "rope.capstan": "capstan limit exp(mu theta) of the moving, fixed pulley (0: never slips)",
    "rope.nseg": "segments per section (1: massless sections, no nodes)",
    "rope.rho_a": "rope mass per length [kg/m] (rope mass)",
    "rope.rsub": "node steps per physics step (rope mass)",
    "rope.g_along": "gravity along each section from its fixed end [m/s^2] (3)",
    # -- STATE
    "held": "1: a delayed measurement is held",
    "prev": "delayed measurement [theta_a rad, theta_a' rad/s, F N, F' N/s]",
    "t_mean": "sectioned rope: mean tension of each section [N] (3)",
    "t_hist": "sectioned rope: highest mean tension seen by each section [N] (3)",
    "slip": "sectioned rope: rope slipped over each pulley, drum to harness side [m] (2)",
    "rope.node_x": ("rope mass: each node's distance from its section's fixed end [m] "
                    "(3 sections x MAX_SEG - 1 nodes)"),
    "rope.node_v": "rope mass: each node's speed along its section [m/s]",
    "rope.ends": "rope mass: the runs' lengths [m] (3) the nodes were last advanced to",
    "rope.feeds": "rope mass: the pulleys' feeds r theta + slip [m] (2) at that time",
    "rope.end_rates": ("rope mass: the runs' rates [m/s] (3) over the step the nodes were last "
                       "advanced by (the ends' path)"),
    "rope.feed_rates": "rope mass: the pulleys' feed rates [m/s] (2) over that step",
    "rope.due": "rope mass: 1 when the bodies have stepped since the nodes were advanced",
}


def _sub(dtype: np.dtype, name: str) -> tuple[np.dtype, int]:
    """Returns (dtype, byte offset) of the field ``name`` of the record ``dtype``."""
    if dtype.fields is None:
        raise KeyError(f"{name}: {dtype} is not a record")
    entry = dtype.fields[name]
    return entry[0], int(entry[1])


def fields(dtype: np.dtype, prefix: str = "") -> list[str]:
    """Returns every field's path in ``dtype`` (``"rope.node_x"``), nested records' too."""
    out = []
    for name in dtype.names or ():
        sub = _sub(dtype, name)[0]
        path = prefix + name
        out.append(path)
        if sub.names:
            out += fields(sub, path + ".")
    return out


def field_dtype(dtype: np.dtype, path: str) -> np.dtype:
    """Returns the dtype (with its shape) of the field ``path`` of the record ``dtype``."""
    for part in path.split("."):
        dtype = _sub(dtype, part)[0]
    return dtype


def new(dtype: np.dtype) -> np.ndarray:
    """Returns a zeroed record of ``dtype`` as an array of shape (1,)."""
    return np.zeros(1, dtype)


def flat(state: np.ndarray) -> np.ndarray:
    """Returns the live float64 view of a :data:`STATE` record array (shape (1,)), one vector
    in the order of :func:`flat_index` (every STATE field is float64, without padding:
    tests/test_mujoco_records.py)."""
    if state.dtype != STATE:
        raise TypeError("flat() views a STATE record")
    return state.view(F8)


def flat_index(path: str, index: Any = ()) -> int:
    """Returns where element ``index`` of the state field ``path`` lies in :func:`flat`."""
    dt, off = STATE, 0
    for part in path.split("."):
        dt, o = _sub(dt, part)
        off += o
    if dt.shape and index != ():
        off += int(np.ravel_multi_index(tuple(np.atleast_1d(index)), dt.shape)) * 8
    return off // 8


def flat_slots(path: str) -> list[int]:
    """Returns every element's index of the state field ``path`` in :func:`flat`."""
    first = flat_index(path)
    return list(range(first, first + max(1, int(np.prod(field_dtype(STATE, path).shape)))))
