"""Returns the compiled steps of the MuJoCo plant: measurement, actuator inputs, extras.

They read MuJoCo's arrays (``d.qpos``, ``d.ten_length``, ...) and two float arrays of the
plant: ``pcfg`` (its configuration, slots named in :data:`PCFG`) and ``pstate`` (its state
between steps, :data:`PSTATE`). The Python methods of the plant and the loop's MuJoCo driver
call the same functions, so both paths give the same run.

Rope force (no MuJoCo sensor gives a tendon's passive force):
F = k_l max(L - L0, 0) (+ b_l L' while taut with the rope-damping effect), where L is the
rope tendon length; F' = k_l (L' + dL/dz z_p') while taut (the kinematic torso is a mocap
body, whose velocity MuJoCo does not see; dL/dz = -1 is measured at build time).
With the sectioned rope (issue 16) the force is the harness section's tension
(:func:`section_tensions`), and :func:`plant_forces` applies every section's tension through
the tendon and hinge motors the model adds (mjcf/README.md, "Sectioned rope").
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numba
import numpy as np

from bws_mj.signals import Layout

# ---- plant configuration (pcfg) and state (pstate): named slots ---------------------------
#: Slots of pcfg: (constant name, meaning). Numbers first, then MuJoCo addresses (I_*).
PCFG_SLOTS = (
    ("P_KL", "rope stiffness k_l [N/m]"),
    ("P_L0", "rope rest length L0 [m]"),
    ("P_BL", "rope damping b_l [N s/m] (0: effect off)"),
    ("P_SLACK", "1: the rope is tension-only"),
    ("P_CZ", "dL/dz of the harness [m/m] (kinematic torso)"),
    ("P_TLIM", "servo torque limit [N m] (inf: effect off)"),
    ("P_NOISE", "force-sensor noise std [N]"),
    ("P_QUANT", "force quantum [N]"),
    ("P_DELAY", "1: one-period measurement delay"),
    ("P_SEED", "noise seed"),
    ("P_NSUB", "physics substeps per control period"),
    ("P_COMPLIANT", "1: torso on legs (compliant patient)"),
    ("P_MT", "torso mass [kg]"),
    ("P_KLEG", "leg stiffness [N/m]"),
    ("P_BLEG", "leg damping [N s/m]"),
    ("P_FNOM", "nominal support force [N] the legs do not carry"),
    ("P_G", "gravity [m/s^2]"),
    ("P_R", "screw lead r [m/rad]"),
    ("P_ZNOM", "harness height of the model at z_p = 0 [m]"),
    ("P_GEAR", "1: gear screw (rotor folded into trolley 1)"),
    ("I_QMOTOR", "qpos address of the motor angle"),
    ("I_VMOTOR", "dof address of the motor velocity"),
    ("I_QX1", "qpos address of trolley 1"),
    ("I_QXW", "qpos address of trolley 2"),
    ("I_QTORSO", "qpos address of the torso (compliant)"),
    ("I_VTORSO", "dof address of the torso (compliant)"),
    ("I_MOCAPZ", "flat mocap_pos index of the torso height"),
    ("I_ROPE", "tendon id of the rope"),
    ("I_ACT_SERVO", "actuator id of the servo"),
    ("I_ACT_DAMP", "actuator id of the rope damper (-1: none)"),
    ("I_ACT_LEG", "actuator id of the legs (-1: none)"),
    ("P_FALL_T", "time the legs give way [s] (-1: no fall)"),
    ("P_FALL_DUR", "duration of the fall [s]"),
    ("P_FALL_FRAC", "leg force left after the fall [-]"),
    # ---- sectioned rope (issue 16); unused (0) with the tendon rope
    ("P_SECT", "1: sectioned rope (the tension is computed here, not by the rope tendon)"),
    ("P_PULLEYS", "1: the pulleys turn on hinges (pulley inertia); 0: massless, frictionless"),
    ("P_EA", "axial stiffness EA [N] of the linear law (k_l L0)"),
    ("P_LU0", "unstretched length of section 0 at the reference pose [m]"),
    ("P_LU1", "... section 1 [m]"), ("P_LU2", "... section 2 [m]"),
    ("P_ARC0", "constant (wrapped) part of section 0's path [m]"),
    ("P_ARC1", "... section 1 [m]"), ("P_ARC2", "... section 2 [m]"),
    ("P_RPM", "moving pulley radius [m]"), ("P_RPF", "fixed pulley radius [m]"),
    ("P_LENDEP", "1: a section's stiffness is EA / its current unstretched length"),
    ("P_FIBRE", "1: fibre law EA = A + B T_mean"),
    ("P_FA", "fibre law A [N]"), ("P_FB", "fibre law B [-]"),
    ("P_TAUM", "time constant of the mean tension [s]"),
    ("P_PERM", "permanent strain per N of the highest mean tension [1/N] (0: off)"),
    ("P_H", "physics step [s]"),
    ("I_TSPAN0", "tendon id of section 0's straight run"),
    ("I_TSPAN1", "... section 1"), ("I_TSPAN2", "... section 2"),
    ("I_ACT_SEC0", "actuator id of section 0's tension motor"),
    ("I_ACT_SEC1", "... section 1"), ("I_ACT_SEC2", "... section 2"),
    ("I_QPM", "qpos address of the moving pulley's angle (pulley inertia)"),
    ("I_QPF", "qpos address of the fixed pulley's angle"),
    ("I_VPM", "dof address of the moving pulley"), ("I_VPF", "dof address of the fixed pulley"),
    ("I_ACT_PM", "actuator id of the moving pulley's torque motor"),
    ("I_ACT_PF", "actuator id of the fixed pulley's torque motor"),
    ("P_CAPM", "capstan limit exp(mu theta) of the moving pulley (0: the rope never slips)"),
    ("P_CAPF", "capstan limit exp(mu theta) of the fixed pulley (0: never slips)"),
    # ---- rope mass (issue 16): each section as P_NSEG segments, P_NSEG - 1 lumped masses
    ("P_NSEG", "segments per section (1: massless sections, no nodes)"),
    ("P_RHOA", "rope mass per length [kg/m] (rope mass)"),
    ("P_RSUB", "node steps per physics step (rope mass; backward Euler with rope damping)"),
    ("P_GS0", "gravity along section 0 from its fixed end [m/s^2]"),
    ("P_GS1", "... section 1"), ("P_GS2", "... section 2"),
)
PCFG = Layout((tuple(name for name, _ in PCFG_SLOTS),))
PCFG_SIZE = PCFG.size
(P_KL, P_L0, P_BL, P_SLACK, P_CZ, P_TLIM, P_NOISE, P_QUANT, P_DELAY, P_SEED, P_NSUB,
 P_COMPLIANT, P_MT, P_KLEG, P_BLEG, P_FNOM, P_G, P_R, P_ZNOM, P_GEAR,
 I_QMOTOR, I_VMOTOR, I_QX1, I_QXW, I_QTORSO, I_VTORSO, I_MOCAPZ, I_ROPE,
 I_ACT_SERVO, I_ACT_DAMP, I_ACT_LEG, P_FALL_T, P_FALL_DUR, P_FALL_FRAC,
 P_SECT, P_PULLEYS, P_EA, P_LU0, P_LU1, P_LU2, P_ARC0, P_ARC1, P_ARC2, P_RPM, P_RPF,
 P_LENDEP, P_FIBRE, P_FA, P_FB, P_TAUM, P_PERM, P_H, I_TSPAN0, I_TSPAN1, I_TSPAN2,
 I_ACT_SEC0, I_ACT_SEC1, I_ACT_SEC2, I_QPM, I_QPF, I_VPM, I_VPF, I_ACT_PM, I_ACT_PF,
 P_CAPM, P_CAPF, P_NSEG, P_RHOA, P_RSUB, P_GS0, P_GS1, P_GS2) = (
    PCFG.index(name) for name, _ in PCFG_SLOTS)

#: Most segments per section (rope mass), and the node slots that needs in pstate.
MAX_SEG = 16
NODE_SLOTS = 3 * (MAX_SEG - 1)
#: Rows of the compiled steps' scratch (:func:`_scratch`), allocated once a physics step:
#: 0-9 the node step's system (:func:`_nodes_step`), W_SPRING the springs' nodes (2),
#: W_SEGT the segments' tension, rate, stiffness, stretch (4), W_ENDS / W_ENDS + 1 two sets
#: of ends (runs at 0-5, feeds at 6-9).
W_SPRING, W_SEGT, W_ENDS, W_ROWS = 10, 12, 16, 18
#: ... the node step's rows: each spring's stretch e_s0, end rate q_s, stiffness k_s; the
#: tridiagonal system (diagonal, upper, lower, right side); the nodes' speeds along the rope
#: at the start; 1 where a spring is taut; the speeds at the end.
R_E, R_Q, R_K, R_DIAG, R_UP, R_LO, R_RHS, R_W0, R_TAUT, R_W1 = range(10)
#: Which end of each section is on the frame: +1 its drum end (sections 0 and 2: the
#: anchor, the fixed pulley), -1 its harness end (section 1: the fixed pulley). A node's
#: coordinate is its distance from that end along the straight run (an inertial coordinate).
SECTION_SIGN = (1.0, -1.0, 1.0)

#: Slots of pstate: the driver's place in the run and the delayed measurement.
PSTATE_SLOTS = (
    ("S_K", "current control period k"),
    ("S_J", "physics substep j within the period"),
    ("S_Z0", "torso z_p(t) of the period [m]"),
    ("S_Z1", "torso z_p(t + T) [m]"),
    ("S_ZD", "torso z_p'(t) [m/s]"),
    ("S_ZDD", "torso z_p''(t) [m/s^2]"),
    ("S_U", "torque held over the period [N m]"),
    ("S_DIV", "1: the run diverged"),
    ("S_KDIV", "the period it diverged in"),
    ("S_K1", "the period the chunk ends before"),
    ("S_HAVEPREV", "1: a delayed measurement is held"),
    ("S_PREV", "delayed measurement (4)"), ("S_PREV_1", ""), ("S_PREV_2", ""), ("S_PREV_3", ""),
    ("S_ZP", "scratch: torso motion at the next period (3)"), ("S_ZP_1", ""), ("S_ZP_2", ""),
    ("S_TMEAN", "sectioned rope: mean tension of each section [N] (3)"),
    ("S_TMEAN_1", ""), ("S_TMEAN_2", ""),
    ("S_THIST", "sectioned rope: highest mean tension seen by each section [N] (3)"),
    ("S_THIST_1", ""), ("S_THIST_2", ""),
    ("S_SLIP", "sectioned rope: rope slipped over each pulley, drum to harness side [m] (2)"),
    ("S_SLIP_1", ""),
    ("S_NODE", "rope mass: each node's distance from its section's fixed end [m] "
               "(MAX_SEG - 1 per section)"),
    *((f"S_NODE_{i}", "") for i in range(1, 3 * (MAX_SEG - 1))),
    ("S_NODEV", "rope mass: each node's speed along its section [m/s]"),
    *((f"S_NODEV_{i}", "") for i in range(1, 3 * (MAX_SEG - 1))),
    ("S_ENDS", "rope mass: the runs' lengths [m] (3) and the pulleys' feeds [m] (2) the nodes "
               "were last advanced to"),
    ("S_ENDS_1", ""), ("S_ENDS_2", ""), ("S_ENDS_3", ""), ("S_ENDS_4", ""),
    ("S_NDUE", "rope mass: 1 when the bodies have stepped since the nodes were advanced"),
    ("S_ENDV", "rope mass: the runs' rates [m/s] (3) and the pulleys' feed rates [m/s] (2) "
               "over the step the nodes were last advanced by (the ends' path)"),
    ("S_ENDV_1", ""), ("S_ENDV_2", ""), ("S_ENDV_3", ""), ("S_ENDV_4", ""),
)
PSTATE = Layout((tuple(name for name, _ in PSTATE_SLOTS),))
PST_SIZE = PSTATE.size
(S_K, S_J, S_Z0, S_Z1, S_ZD, S_ZDD, S_U, S_DIV, S_KDIV, S_K1, S_HAVEPREV, S_PREV, S_ZP,
 S_TMEAN, S_THIST, S_SLIP, S_NODE, S_NODEV) = (
    PSTATE.index(n) for n in ("S_K", "S_J", "S_Z0", "S_Z1", "S_ZD", "S_ZDD", "S_U", "S_DIV",
                              "S_KDIV", "S_K1", "S_HAVEPREV", "S_PREV", "S_ZP", "S_TMEAN",
                              "S_THIST", "S_SLIP", "S_NODE", "S_NODEV"))
S_ENDS, S_NDUE, S_ENDV = (PSTATE.index(n) for n in ("S_ENDS", "S_NDUE", "S_ENDV"))
assert S_NODEV - S_NODE == NODE_SLOTS


@numba.njit(cache=True)
def _splitmix64(x):  # pragma: no cover - compiled
    x = x + np.uint64(0x9E3779B97F4A7C15)
    z = x
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@numba.njit(cache=True)
def gauss(seed, k):  # pragma: no cover - compiled
    """Returns a standard normal number fixed by (seed, k): counter-based, so any path or
    chunking of a run draws the same noise (Box-Muller on two splitmix64 draws)."""
    s = _splitmix64(np.uint64(seed) * np.uint64(0xD1B54A32D192ED03) + np.uint64(k))
    s2 = _splitmix64(s)
    u1 = (float(s >> np.uint64(11)) + 1.0) * (1.0 / 9007199254740992.0)
    u2 = float(s2 >> np.uint64(11)) * (1.0 / 9007199254740992.0)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@numba.njit(cache=True)
def rope_tension(pcfg, length_m, rate_m_per_s):  # pragma: no cover - compiled
    """Returns (F [N], F' [N/s]) of the rope of length L and rate L' (taut only if slack)."""
    stretch = length_m - pcfg[P_L0]
    if pcfg[P_SLACK] != 0.0 and stretch <= 0.0:
        return 0.0, 0.0
    f = pcfg[P_KL] * stretch + pcfg[P_BL] * rate_m_per_s
    if pcfg[P_SLACK] != 0.0 and f < 0.0:
        f = 0.0
    return f, pcfg[P_KL] * rate_m_per_s


@numba.njit(cache=True)
def section_tensions(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, tens, rates):  # pragma: no cover
    """Writes each rope section's tension [N] into tens (3) and its elastic rate [N/s] into
    rates (3), from the drum to the harness: :func:`_tensions` with the rope damping."""
    _tensions(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, tens, rates, 1.0)


@numba.njit(cache=True)
def _ends(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, spans, feeds):  # pragma: no cover
    """Writes each section's straight run [m] and its rate [m/s] into spans (6: lengths, then
    rates) and each pulley's feed r theta + slip [m] and its rate into feeds (4)."""
    for i in range(3):
        tid = int(pcfg[I_TSPAN0 + i])
        spans[i] = ten_length[tid]
        spans[3 + i] = ten_velocity[tid]
    spans[5] += pcfg[P_CZ] * zd  # the mocap torso's motion is not in ten_velocity
    if pcfg[P_PULLEYS] != 0.0:
        feeds[0] = pcfg[P_RPM] * qpos[int(pcfg[I_QPM])] + pstate[S_SLIP]
        feeds[1] = pcfg[P_RPF] * qpos[int(pcfg[I_QPF])] + pstate[S_SLIP + 1]
        feeds[2] = pcfg[P_RPM] * qvel[int(pcfg[I_VPM])]
        feeds[3] = pcfg[P_RPF] * qvel[int(pcfg[I_VPF])]
    else:
        feeds[0] = 0.0
        feeds[1] = 0.0
        feeds[2] = 0.0
        feeds[3] = 0.0


@numba.njit(cache=True)
def _scratch(pcfg):  # pragma: no cover - compiled
    """Returns the scratch of the compiled steps: W_ROWS rows of max(3 n, 10) (n = P_NSEG)."""
    return np.empty((W_ROWS, max(3 * int(pcfg[P_NSEG]), 10)))


@numba.njit(cache=True)
def _spring_tension(k, stretch, rate, tau_d, slack):  # pragma: no cover - compiled
    """Returns (tension [N], elastic rate [N/s]) of a rope piece of stiffness k [N/m] at its
    stretch [m] and stretch rate [m/s], with the rope's damping time tau_d [s]; a slack rope
    (``slack``) carries nothing when not stretched and never pushes."""
    if slack and stretch <= 0.0:
        return 0.0, 0.0
    t = k * stretch + tau_d * k * rate
    if slack and t < 0.0:
        t = 0.0
    return t, k * rate


@numba.njit(cache=True)
def _segment_geometry(pcfg, pstate, spans, feeds, vnode, segr, segk, sege):  # pragma: no cover
    """Writes every rope segment's stretch [m], stretch rate [m/s] and stiffness [N/m] into
    sege, segr, segk (3 n each, the order of :func:`_segments`); the nodes' speeds count
    times ``vnode`` (0: the rate the ends and the pulleys' feeds give alone)."""
    n = int(pcfg[P_NSEG])
    sm = feeds[0]
    sf = feeds[1]
    vm = feeds[2]
    vf = feeds[3]
    for i in range(3):
        if pcfg[P_FIBRE] != 0.0:
            ea = pcfg[P_FA] + pcfg[P_FB] * pstate[S_TMEAN + i]
        else:
            ea = pcfg[P_EA]
        sig = 1.0 if i != 1 else -1.0
        span = spans[i]
        spanv = spans[3 + i]
        base = S_NODE + i * (MAX_SEG - 1)
        lref = pcfg[P_LU0 + i] / n
        arc = pcfg[P_ARC0 + i] / n
        for j in range(n):
            s = i * n + j
            lc = lref
            lcd = 0.0
            if j == n - 1:  # the harness end of section i: the pulley there passes rope on
                if i == 0:
                    lc -= sm
                    lcd -= vm
                elif i == 1:
                    lc -= sf
                    lcd -= vf
            if j == 0:  # its drum end: the pulley there passes rope in
                if i == 1:
                    lc += sm
                    lcd += vm
                elif i == 2:
                    lc += sf
                    lcd += vf
            if pcfg[P_PERM] > 0.0:
                lc *= 1.0 + pcfg[P_PERM] * pstate[S_THIST + i]
            # Points j and j + 1 as distances from the fixed end (0) to the moving one (span).
            if j == 0:
                pa = 0.0 if sig > 0.0 else span
                va = 0.0 if sig > 0.0 else spanv
            else:
                pa = pstate[base + j - 1]
                va = vnode * pstate[base + NODE_SLOTS + j - 1]
            if j == n - 1:
                pb = span if sig > 0.0 else 0.0
                vb = spanv if sig > 0.0 else 0.0
            else:
                pb = pstate[base + j]
                vb = vnode * pstate[base + NODE_SLOTS + j]
            sege[s] = sig * (pb - pa) + arc - lc
            segr[s] = sig * (vb - va) - lcd  # stretch rate, for now
            ll = lc if pcfg[P_LENDEP] != 0.0 else lref
            segk[s] = ea / ll


@numba.njit(cache=True)
def _segments(pcfg, pstate, spans, feeds, damped, segt, segr, segk, sege):  # pragma: no cover
    """Writes every rope segment's tension [N], elastic rate [N/s], stiffness [N/m] and
    stretch [m] into segt, segr, segk, sege (3 n each, n = P_NSEG segments per section,
    segment j of section i at i n + j, from the drum to the harness; n = 1 without rope mass:
    a segment is a section) (mjcf/README.md, "Sectioned rope", "Rope mass").

    A segment's path is its straight part (between the nodes, the section's ends) plus 1/n of
    the section's wrapped share; its unstretched length is L_i / n, and the segment at a
    pulley less the rope the pulley has passed on at its drum end, plus what it passed in at
    its harness end (r theta + slip), times 1 + eps_p with permanent elongation. Stretch
    e = path - unstretched; tension (EA_i / l) e (+ damping), never pushing while slack.
    Massless frictionless pulleys (no pulley inertia): the two segments on either side of a
    pulley carry one tension, their series stiffness times their summed stretch (n = 1: one
    tension along the whole rope, EA / sum(L_i) times the summed stretch).
    """
    n = int(pcfg[P_NSEG])
    slack = pcfg[P_SLACK] != 0.0
    # Rope damping b_l as a material property: b_i / k_i = b_l / k_l in every segment.
    tau_d = damped * pcfg[P_BL] / pcfg[P_KL]
    _segment_geometry(pcfg, pstate, spans, feeds, 1.0, segr, segk, sege)
    m = 3 * n
    if pcfg[P_PULLEYS] == 0.0 and n == 1:
        comp = 0.0
        stretch = 0.0
        srate = 0.0
        for s in range(3):
            comp += 1.0 / segk[s]
            stretch += sege[s]
            srate += segr[s]
        t, r = _spring_tension(1.0 / comp, stretch, srate, tau_d, slack)
        for s in range(3):
            segt[s] = t
            segr[s] = r
        return
    # Massless pulleys with nodes (n > 1): each pulley joins the two segments beside it.
    pt0 = 0.0
    pr0 = 0.0
    pt1 = 0.0
    pr1 = 0.0
    if pcfg[P_PULLEYS] == 0.0:
        for jn in range(2):
            a = jn * n + n - 1
            b = a + 1
            k = 1.0 / (1.0 / segk[a] + 1.0 / segk[b])
            t, r = _spring_tension(k, sege[a] + sege[b], segr[a] + segr[b], tau_d, slack)
            if jn == 0:
                pt0 = t
                pr0 = r
            else:
                pt1 = t
                pr1 = r
    for s in range(m):
        segt[s], segr[s] = _spring_tension(segk[s], sege[s], segr[s], tau_d, slack)
    if pcfg[P_PULLEYS] == 0.0:
        segt[n - 1] = pt0
        segt[n] = pt0
        segr[n - 1] = pr0
        segr[n] = pr0
        segt[2 * n - 1] = pt1
        segt[2 * n] = pt1
        segr[2 * n - 1] = pr1
        segr[2 * n] = pr1


@numba.njit(cache=True)
def _all_segments(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, damped, segt, segr,
                  segk, sege):  # pragma: no cover
    """Writes every segment's tension, elastic rate, stiffness and stretch (:func:`_segments`)
    at the current state (:func:`_segments_now`)."""
    spans = np.empty(6)
    feeds = np.empty(4)
    _segments_now(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, damped, spans, feeds,
                  segt, segr, segk, sege)


@numba.njit(cache=True)
def _segments_now(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, damped, spans, feeds,
                  segt, segr, segk, sege):  # pragma: no cover
    """Writes every segment's tension, elastic rate, stiffness and stretch (:func:`_segments`)
    at the current state, and the ends it took into spans (6) and feeds (4). With rope mass
    the ends move at their rates over the step the nodes were last advanced by (S_ENDV), the
    rates the nodes' own motion came from: MuJoCo's ``ten_velocity`` does not see the
    kinematic torso, and the period's z_p'(t) is not the rate of its path within the period
    (z0 -> z1 linearly), a mismatch that a segment's damping, n times stiffer than its
    section's, would multiply by n."""
    _ends(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, spans, feeds)
    if pcfg[P_NSEG] > 1.0:
        for i in range(3):
            spans[3 + i] = pstate[S_ENDV + i]
        feeds[2] = pstate[S_ENDV + 3]
        feeds[3] = pstate[S_ENDV + 4]
    _segments(pcfg, pstate, spans, feeds, damped, segt, segr, segk, sege)


@numba.njit(cache=True)
def _tensions(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, tens, rates, damped):  # pragma: no cover
    """Writes each rope section's tension [N] into tens (3) and its elastic rate [N/s] into
    rates (3), from the drum to the harness (mjcf/README.md, "Sectioned rope"): the tension
    of its segment at the harness end (:func:`_segments`; without rope mass a section is
    one segment)."""
    m = 3 * int(pcfg[P_NSEG])
    segt = np.empty(m)
    segr = np.empty(m)
    segk = np.empty(m)
    sege = np.empty(m)
    _all_segments(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, damped, segt, segr,
                  segk, sege)
    n = m // 3
    for i in range(3):
        tens[i] = segt[i * n + n - 1]
        rates[i] = segr[i * n + n - 1]


@numba.njit(cache=True)
def capstan_slip(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd):  # pragma: no cover
    """Lets the rope slip over each pulley whose tension ratio exceeds exp(mu theta).

    The rope on the pulley is massless: while T_b > E T_a (E = exp(mu theta), a the segment
    on the drum side, b on the harness side) it slides towards b until T_b = E T_a
    (Euler-Eytelwein, kinetic = static mu), and the other way for T_a > E T_b; a slack side
    grips nothing. Solved on the elastic tensions (k e, rope damping left out), a few sweeps
    over both pulleys (they share section 1). The slip is added to pstate S_SLIP (material
    moved from a to b [m]).
    """
    _capstan(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd,
             _scratch(pcfg))


@numba.njit(cache=True)
def _capstan(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, work):  # pragma: no cover
    """:func:`capstan_slip` in the scratch ``work`` (:func:`_scratch`)."""
    n = int(pcfg[P_NSEG])
    segt = work[W_SEGT]
    segr = work[W_SEGT + 1]
    segk = work[W_SEGT + 2]
    sege = work[W_SEGT + 3]
    spans = work[W_ENDS, :6]
    feeds = work[W_ENDS, 6:10]
    slack = pcfg[P_SLACK] != 0.0
    for _sweep in range(4):
        moved = False
        fresh = False
        for j in range(2):
            lim = pcfg[P_CAPM + j]
            if lim <= 0.0:
                continue
            # With rope mass the two pulleys' segments are apart (section 1 has n >= 2
            # segments): a slip at one leaves the other's tensions as they were.
            a = j * n + n - 1
            b = a + 1
            if n == 1:
                _all_segments(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, 0.0,
                              segt, segr, segk, sege)
                ta = segt[a]
                tb = segt[b]
            else:
                if not fresh:  # the stretches alone: the elastic tensions of a and b
                    _ends(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, spans, feeds)
                    _segment_geometry(pcfg, pstate, spans, feeds, 0.0, segr, segk, sege)
                    fresh = True
                ta, _ = _spring_tension(segk[a], sege[a], 0.0, 0.0, slack)
                tb, _ = _spring_tension(segk[b], sege[b], 0.0, 0.0, slack)
            ka = segk[a]
            kb = segk[b]
            d = 0.0
            if tb > lim * ta:  # slides towards the harness side: a gains stretch, b loses
                # Slack side a first takes up its slack (d0, no grip), then T_b = E T_a.
                ea = sege[a]
                d0 = -ea if ea < 0.0 else 0.0
                ta0 = ta if d0 == 0.0 else 0.0
                if tb - kb * d0 <= 0.0:
                    d = tb / kb
                else:
                    d = d0 + (tb - kb * d0 - lim * ta0) / (kb + lim * ka)
            elif ta > lim * tb:
                eb = sege[b]
                d0 = -eb if eb < 0.0 else 0.0
                tb0 = tb if d0 == 0.0 else 0.0
                if ta - ka * d0 <= 0.0:
                    d = -ta / ka
                else:
                    d = -(d0 + (ta - ka * d0 - lim * tb0) / (ka + lim * kb))
            if d != 0.0:
                pstate[S_SLIP + j] += d
                moved = True
        if not moved:
            break


@numba.njit(cache=True)
def _unstretched_total(pcfg, pstate, qpos):  # pragma: no cover
    """Returns the rope's unstretched length [m]: the sections' together (slip moves rope
    between them, permanent elongation adds to it; the pulleys' feed cancels out)."""
    total = 0.0
    for i in range(3):
        lc = pcfg[P_LU0 + i]
        if pcfg[P_PULLEYS] != 0.0:
            sm = pcfg[P_RPM] * qpos[int(pcfg[I_QPM])] + pstate[S_SLIP]
            sf = pcfg[P_RPF] * qpos[int(pcfg[I_QPF])] + pstate[S_SLIP + 1]
            if i == 0:
                lc -= sm
            elif i == 1:
                lc += sm - sf
            else:
                lc += sf
        if pcfg[P_PERM] > 0.0:
            lc *= 1.0 + pcfg[P_PERM] * pstate[S_THIST + i]
        total += lc
    return total


@numba.njit(cache=True)
def init_rope_nodes(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd):  # pragma: no cover
    """Places each section's nodes (rope mass) evenly along its straight run, moving with it
    in proportion (the static shape of a section without gravity along it), and records the
    ends they were placed at."""
    n = int(pcfg[P_NSEG])
    if n < 2:
        return
    spans = np.empty(6)
    feeds = np.empty(4)
    _ends(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, spans, feeds)
    for i in range(3):
        base = S_NODE + i * (MAX_SEG - 1)
        for j in range(1, n):
            f = j / n if i != 1 else 1.0 - j / n
            pstate[base + j - 1] = f * spans[i]
            pstate[base + NODE_SLOTS + j - 1] = f * spans[3 + i]
    _store_ends(pstate, spans, feeds)
    _store_rates(pstate, spans, feeds)
    pstate[S_NDUE] = 0.0


@numba.njit(cache=True)
def _store_ends(pstate, spans, feeds):  # pragma: no cover
    for i in range(3):
        pstate[S_ENDS + i] = spans[i]
    pstate[S_ENDS + 3] = feeds[0]
    pstate[S_ENDS + 4] = feeds[1]


@numba.njit(cache=True)
def _store_rates(pstate, spans, feeds):  # pragma: no cover
    for i in range(3):
        pstate[S_ENDV + i] = spans[3 + i]
    pstate[S_ENDV + 3] = feeds[2]
    pstate[S_ENDV + 4] = feeds[3]


@numba.njit(cache=True)
def _nodes_step(pcfg, pstate, spans, feeds, hr, work, pa, pb):  # pragma: no cover
    """Advances every rope node by one backward-Euler step of hr [s] with the ends and the
    pulleys' feeds at their end-of-step positions and rates in spans, feeds (:func:`_ends`).

    Along the rope (w = +-x', drum to harness) a segment s between points A and B carries
    T_s = k_s (e_s + tau_d e_s'); at the step's end e_s = e_s0 + hr (w_B - w_A), with e_s0
    its stretch with the ends there and the nodes where they start, and e_s' = w_B - w_A +
    q_s (q_s: what the ends and the feeds give), so T_s = k_s (e_s0 + tau_d q_s) +
    c_s (w_B - w_A), c_s = k_s (hr + tau_d), and node p of mass m_p
    obeys m_p (w_p - w_p0) = hr (T_right - T_left + m_p g_p): one tridiagonal system along
    the whole rope (the segments beside a massless pulley are one spring; with turning
    pulleys the sections' chains are apart), solved by the Thomas algorithm. A slack rope's
    segments carry nothing while e <= 0 or T < 0 at the step's end: the set of taut segments
    is taken from the step's start and the step solved again while it changes (at most 4
    times). Linearised with the stiffness of the step's start (fibre law, length-dependent
    stiffness). ``work``: the scratch (its rows 0-9); pa, pb: each spring's nodes
    (:func:`_spring_nodes`)."""
    n = int(pcfg[P_NSEG])
    m = 3 * n
    nn = 3 * (n - 1)
    tau_d = pcfg[P_BL] / pcfg[P_KL]
    slack = pcfg[P_SLACK] != 0.0
    joined = pcfg[P_PULLEYS] == 0.0
    _segment_geometry(pcfg, pstate, spans, feeds, 0.0, work[R_Q], work[R_K], work[R_E])
    if joined:  # a massless pulley: the segments beside it are one spring
        for jn in range(2):
            a = jn * n + n - 1
            work[R_K, a] = 1.0 / (1.0 / work[R_K, a] + 1.0 / work[R_K, a + 1])
            work[R_E, a] += work[R_E, a + 1]
            work[R_Q, a] += work[R_Q, a + 1]
            work[R_K, a + 1] = 0.0
    # The nodes' speeds along the rope at the step's start, and the taut set there.
    for i in range(3):
        sig = 1.0 if i != 1 else -1.0
        base = S_NODE + i * (MAX_SEG - 1)
        for j in range(1, n):
            work[R_W0, i * (n - 1) + j - 1] = sig * pstate[base + NODE_SLOTS + j - 1]
    for s in range(m):
        if work[R_K, s] == 0.0:
            work[R_TAUT, s] = 0.0
            continue
        rate = work[R_Q, s]
        if int(pb[s]) >= 0:
            rate += work[R_W0, int(pb[s])]
        if int(pa[s]) >= 0:
            rate -= work[R_W0, int(pa[s])]
        taut = work[R_E, s] > 0.0 and work[R_E, s] + tau_d * rate > 0.0
        work[R_TAUT, s] = 1.0 if not slack or taut else 0.0
    for _it in range(5):
        for i in range(3):
            mass = pcfg[P_RHOA] * pcfg[P_LU0 + i] / n
            gs = hr * (1.0 if i != 1 else -1.0) * pcfg[P_GS0 + i]
            for j in range(1, n):
                p = i * (n - 1) + j - 1
                work[R_DIAG, p] = mass
                work[R_UP, p] = 0.0
                work[R_LO, p] = 0.0
                work[R_RHS, p] = mass * (work[R_W0, p] + gs)
        for s in range(m):
            if work[R_TAUT, s] == 0.0:
                continue
            hc = hr * work[R_K, s] * (hr + tau_d)
            ht0 = hr * work[R_K, s] * (work[R_E, s] + tau_d * work[R_Q, s])
            ia = int(pa[s])
            ib = int(pb[s])
            if ia >= 0:
                work[R_DIAG, ia] += hc
                work[R_RHS, ia] += ht0
                if ib >= 0:
                    work[R_UP, ia] -= hc
            if ib >= 0:
                work[R_DIAG, ib] += hc
                work[R_RHS, ib] -= ht0
                if ia >= 0:
                    work[R_LO, ib] -= hc
        # Thomas algorithm (diagonally dominant: the masses are on the diagonal).
        for p in range(1, nn):
            f = work[R_LO, p] / work[R_DIAG, p - 1]
            work[R_DIAG, p] -= f * work[R_UP, p - 1]
            work[R_RHS, p] -= f * work[R_RHS, p - 1]
        work[R_W1, nn - 1] = work[R_RHS, nn - 1] / work[R_DIAG, nn - 1]
        for p in range(nn - 2, -1, -1):
            work[R_W1, p] = (work[R_RHS, p] - work[R_UP, p] * work[R_W1, p + 1]) / work[R_DIAG, p]
        if not slack:
            break
        same = True
        for s in range(m):
            if work[R_K, s] == 0.0:
                continue
            dw = 0.0
            if int(pb[s]) >= 0:
                dw += work[R_W1, int(pb[s])]
            if int(pa[s]) >= 0:
                dw -= work[R_W1, int(pa[s])]
            e1 = work[R_E, s] + hr * dw
            taut = 1.0 if e1 > 0.0 and e1 + tau_d * (work[R_Q, s] + dw) > 0.0 else 0.0
            if taut != work[R_TAUT, s]:
                work[R_TAUT, s] = taut
                same = False
        if same:
            break
    for i in range(3):
        sig = 1.0 if i != 1 else -1.0
        base = S_NODE + i * (MAX_SEG - 1)
        for j in range(1, n):
            v = sig * work[R_W1, i * (n - 1) + j - 1]
            pstate[base + NODE_SLOTS + j - 1] = v
            pstate[base + j - 1] += hr * v


@numba.njit(cache=True)
def _nodes_step_explicit(pcfg, pstate, spans, feeds, hr, work):  # pragma: no cover
    """Advances every rope node by one semi-implicit Euler step of hr [s] (as MuJoCo's:
    v += hr f / m, then x += hr v) with the segments' tensions at the step's start, the ends
    and feeds there (spans, feeds): symplectic, an undamped chain's energy oscillates without
    drift; stable for w hr < 2, w = 2 n c / L_i the chain's highest mode."""
    n = int(pcfg[P_NSEG])
    st = work[W_SEGT]
    _segments(pcfg, pstate, spans, feeds, 1.0, st, work[W_SEGT + 1], work[W_SEGT + 2],
              work[W_SEGT + 3])
    for i in range(3):
        sig = 1.0 if i != 1 else -1.0
        mass = pcfg[P_RHOA] * pcfg[P_LU0 + i] / n
        g = pcfg[P_GS0 + i]
        base = S_NODE + i * (MAX_SEG - 1)
        for j in range(1, n):
            # Node j between segment j - 1 (drum side) and j (harness side).
            f = sig * (st[i * n + j] - st[i * n + j - 1]) + mass * g
            v = pstate[base + NODE_SLOTS + j - 1] + hr * f / mass
            pstate[base + NODE_SLOTS + j - 1] = v
            pstate[base + j - 1] += hr * v


@numba.njit(cache=True)
def _spring_nodes(pcfg, pa, pb):  # pragma: no cover - compiled
    """Writes the nodes (their index along the rope) at each segment's drum end into pa and
    at its harness end into pb (3 n each; -1: a section's end, a body or the frame); with
    massless pulleys the segment before a pulley is the spring across it."""
    n = int(pcfg[P_NSEG])
    for i in range(3):
        for j in range(n):
            s = i * n + j
            pa[s] = i * (n - 1) + j - 1 if j > 0 else -1
            pb[s] = i * (n - 1) + j if j < n - 1 else -1
    if pcfg[P_PULLEYS] == 0.0:
        for jn in range(2):
            pb[jn * n + n - 1] = (jn + 1) * (n - 1)  # the first node of the next section
            pa[jn * n + n] = -1
            pb[jn * n + n] = -1


@numba.njit(cache=True)
def rope_nodes_catch_up(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd):  # pragma: no cover
    """Advances the rope's nodes (rope mass) over the physics step the bodies have just made,
    if they have (S_NDUE), in P_RSUB steps: backward Euler (:func:`_nodes_step`) with rope
    damping, whose stiff decay (rate tau_d w^2) an explicit step would have to resolve,
    semi-implicit Euler (:func:`_nodes_step_explicit`) without it, which keeps an undamped
    rope's ringing (backward Euler would damp it by ~w h_r / 2 and could turn a growing
    closed loop stable). The sections' moving ends and the pulleys' feeds go linearly from
    where the nodes last saw them to where they are now, which is the path MuJoCo's step gave
    them (x_j = x_{j-1} + h v_j). The bodies then get the tensions at the new state, as
    explicit forces, for the next step (mjcf/README.md, "Rope mass")."""
    if pcfg[P_NSEG] < 2.0 or pstate[S_NDUE] == 0.0:
        return
    _catch_up(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd,
              _scratch(pcfg))


@numba.njit(cache=True)
def _catch_up(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, work):  # pragma: no cover
    """:func:`rope_nodes_catch_up` in the scratch ``work`` (:func:`_scratch`)."""
    if pcfg[P_NSEG] < 2.0 or pstate[S_NDUE] == 0.0:
        return
    nsub = int(pcfg[P_RSUB])
    hr = pcfg[P_H] / nsub
    spans1 = work[W_ENDS + 1, :6]
    feeds1 = work[W_ENDS + 1, 6:10]
    _ends(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, spans1, feeds1)
    spans = work[W_ENDS, :6]
    feeds = work[W_ENDS, 6:10]
    inv_h = 1.0 / pcfg[P_H]
    for i in range(3):
        spans[3 + i] = (spans1[i] - pstate[S_ENDS + i]) * inv_h
    feeds[2] = (feeds1[0] - pstate[S_ENDS + 3]) * inv_h
    feeds[3] = (feeds1[1] - pstate[S_ENDS + 4]) * inv_h
    implicit = pcfg[P_BL] > 0.0
    pa = work[W_SPRING]
    pb = work[W_SPRING + 1]
    if implicit:
        _spring_nodes(pcfg, pa, pb)
    for q in range(nsub):
        # Backward Euler takes the ends at the substep's end, the explicit step at its start.
        tau = (q + 1) * hr if implicit else q * hr
        for i in range(3):
            spans[i] = pstate[S_ENDS + i] + spans[3 + i] * tau
        feeds[0] = pstate[S_ENDS + 3] + feeds[2] * tau
        feeds[1] = pstate[S_ENDS + 4] + feeds[3] * tau
        if implicit:
            _nodes_step(pcfg, pstate, spans, feeds, hr, work, pa, pb)
        else:
            _nodes_step_explicit(pcfg, pstate, spans, feeds, hr, work)
    _store_ends(pstate, spans1, feeds1)
    _store_rates(pstate, spans, feeds)
    pstate[S_NDUE] = 0.0


@numba.njit(cache=True)
def rope_force(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd):  # pragma: no cover
    """Returns (F [N], F' [N/s]) at the harness: the rope tendon's, or the harness section's.

    With rope mass F is the harness segment's tension (the rope's axial modes in it) and F'
    the rate of the harness section's tension as a massless section: its stiffness times the
    rate of its ends' stretch from the bodies' speeds and z_p'(t), what a BWS computes from
    its encoders (k_l times a relative speed) and what the tendon and the massless sectioned
    rope give, so that a gain set sees one kind of F' on every rope. The harness segment's
    own rate carries the axial modes (c / 2 L = 5.6 kHz for the harness section held at both
    ends), above the Nyquist frequency of any shipped loop, which a sampled F' would alias:
    with it the maximum force error rises by 6-17 % (mjcf/README.md, "Rope mass")."""
    if pcfg[P_SECT] != 0.0 and pcfg[P_NSEG] > 1.0:
        n = int(pcfg[P_NSEG])
        m = 3 * n
        segt = np.empty(m)
        segr = np.empty(m)
        segk = np.empty(m)
        sege = np.empty(m)
        _all_segments(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, 1.0, segt, segr,
                      segk, sege)
        f = segt[m - 1]
        if f <= 0.0 and pcfg[P_SLACK] != 0.0:
            return f, 0.0
        v = ten_velocity[int(pcfg[I_TSPAN0 + 2])] + pcfg[P_CZ] * zd
        if pcfg[P_PULLEYS] != 0.0:
            v -= pcfg[P_RPF] * qvel[int(pcfg[I_VPF])]
            return f, segk[m - 1] / n * v
        # Massless pulleys: the rope slides over them, one massless tension along it.
        comp = 0.0
        for i in range(3):
            comp += n / segk[i * n]
        v += ten_velocity[int(pcfg[I_TSPAN0])] + ten_velocity[int(pcfg[I_TSPAN0 + 1])]
        return f, v / comp
    if pcfg[P_SECT] != 0.0:
        tens = np.empty(3)
        rates = np.empty(3)
        section_tensions(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, tens, rates)
        return tens[2], rates[2]
    ir = int(pcfg[I_ROPE])
    return rope_tension(pcfg, ten_length[ir], ten_velocity[ir] + pcfg[P_CZ] * zd)


@numba.njit(cache=True)
def plant_measure(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zp, k, out):  # pragma: no cover
    """Writes [theta_a rad, theta_a' rad/s, F N, F' N/s] as the controller sees them into out.

    Applies the force-sensor noise, quantization and the one-sample delay when enabled.
    """
    if pcfg[P_SECT] != 0.0:
        rope_nodes_catch_up(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zp[1])
    iq = int(pcfg[I_QMOTOR])
    iv = int(pcfg[I_VMOTOR])
    if pcfg[P_GEAR] != 0.0:
        th = qpos[iq] / pcfg[P_R]
        dth = qvel[iv] / pcfg[P_R]
    else:
        th = qpos[iq]
        dth = qvel[iv]
    f, df = rope_force(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zp[1])
    if pcfg[P_NOISE] > 0.0:
        f += pcfg[P_NOISE] * gauss(int(pcfg[P_SEED]), k)
    if pcfg[P_QUANT] > 0.0:
        f = pcfg[P_QUANT] * math.floor(f / pcfg[P_QUANT] + 0.5)
    if pcfg[P_DELAY] != 0.0:
        if pstate[S_HAVEPREV] != 0.0:
            out[0] = pstate[S_PREV]
            out[1] = pstate[S_PREV + 1]
            out[2] = pstate[S_PREV + 2]
            out[3] = pstate[S_PREV + 3]
        else:
            out[0] = th
            out[1] = dth
            out[2] = f
            out[3] = df
        pstate[S_PREV] = th
        pstate[S_PREV + 1] = dth
        pstate[S_PREV + 2] = f
        pstate[S_PREV + 3] = df
        pstate[S_HAVEPREV] = 1.0
    else:
        out[0] = th
        out[1] = dth
        out[2] = f
        out[3] = df


@numba.njit(cache=True)
def plant_forces(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, ctrl, u, zc, zd, zdd, t):  # pragma: no cover
    """Writes the actuator inputs of one physics step (at time t [s]) into ctrl.

    Servo torque u [N m] (clipped with the torque limit); the rope damping force (only
    while taut, and never making the rope push); the compliant patient's leg force
    m (g + z_p'') - F_nom + k_leg (z_p - z) + b_leg (z_p' - z') [N], scaled down from 1 to
    the fall fraction over the fall duration once a fall has started. With the sectioned
    rope: each section's tension on its straight run (a tendon motor) and on the pulleys
    (hinge motors, r (T_harness side - T_drum side)), and one step of each section's mean
    tension and highest mean tension (fibre law, permanent elongation).
    """
    if pcfg[P_SECT] != 0.0:
        work = _scratch(pcfg)  # one scratch for the whole step
        _catch_up(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, work)
        if pcfg[P_CAPM] > 0.0 or pcfg[P_CAPF] > 0.0:
            _capstan(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, work)
        n = int(pcfg[P_NSEG])
        segt = work[W_SEGT]
        spans = work[W_ENDS, :6]
        feeds = work[W_ENDS, 6:10]
        _segments_now(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, 1.0, spans, feeds,
                      segt, work[W_SEGT + 1], work[W_SEGT + 2], work[W_SEGT + 3])
        if n > 1:  # rope mass: the nodes move on with the bodies' next step
            _store_ends(pstate, spans, feeds)  # the slip just made included
            pstate[S_NDUE] = 1.0
        # Each run's tendon motor pulls its moving end (trolley 2, the harness) with the
        # tension of the segment there: the last one of sections 0 and 2, the first of 1.
        ctrl[int(pcfg[I_ACT_SEC0])] = -segt[n - 1]  # a positive motor force lengthens
        ctrl[int(pcfg[I_ACT_SEC1])] = -segt[n]
        ctrl[int(pcfg[I_ACT_SEC2])] = -segt[3 * n - 1]
        if pcfg[P_PULLEYS] != 0.0:
            ctrl[int(pcfg[I_ACT_PM])] = pcfg[P_RPM] * (segt[n] - segt[n - 1])
            ctrl[int(pcfg[I_ACT_PF])] = pcfg[P_RPF] * (segt[2 * n] - segt[2 * n - 1])
        if pcfg[P_FIBRE] != 0.0 or pcfg[P_PERM] > 0.0:
            a = pcfg[P_H] / pcfg[P_TAUM]
            for i in range(3):
                ti = 0.0
                for j in range(n):
                    ti += segt[i * n + j]
                mt = pstate[S_TMEAN + i] + a * (ti / n - pstate[S_TMEAN + i])
                pstate[S_TMEAN + i] = mt
                if mt > pstate[S_THIST + i]:
                    pstate[S_THIST + i] = mt
    tl = pcfg[P_TLIM]
    if u > tl:
        u = tl
    elif u < -tl:
        u = -tl
    ctrl[int(pcfg[I_ACT_SERVO])] = u
    ia = int(pcfg[I_ACT_DAMP])
    if ia >= 0:
        ir = int(pcfg[I_ROPE])
        stretch = ten_length[ir] - pcfg[P_L0]
        rate = ten_velocity[ir] + pcfg[P_CZ] * zd
        damp = 0.0
        if pcfg[P_SLACK] == 0.0 or stretch > 0.0:
            damp = pcfg[P_BL] * rate
            elastic = pcfg[P_KL] * stretch
            if pcfg[P_SLACK] != 0.0 and elastic + damp < 0.0:
                damp = -elastic
        ctrl[ia] = -damp  # a tendon motor's positive force lengthens the tendon
    il = int(pcfg[I_ACT_LEG])
    if il >= 0:
        z = qpos[int(pcfg[I_QTORSO])]
        v = qvel[int(pcfg[I_VTORSO])]
        leg = (
            pcfg[P_MT] * (pcfg[P_G] + zdd) - pcfg[P_FNOM]
            + pcfg[P_KLEG] * (zc - z) + pcfg[P_BLEG] * (zd - v)
        )
        tf = pcfg[P_FALL_T]
        if tf >= 0.0 and t > tf:
            gone = (t - tf) / pcfg[P_FALL_DUR]
            if gone > 1.0:
                gone = 1.0
            leg *= 1.0 - gone * (1.0 - pcfg[P_FALL_FRAC])
        ctrl[il] = leg


@numba.njit(cache=True)
def plant_extras(pcfg, pstate, qpos, qvel, mocap_pos, ten_length, ten_velocity, zp, extra):  # pragma: no cover
    """Writes [torso_z_m, trolley1_x_m, trolley2_x_m, true rope force N] into extra, and
    with the sectioned rope, where extra has room, its state after them (:func:`rope_state`).

    The true force is what the rope carries, before any sensor noise, quantization or delay.
    """
    if pcfg[P_COMPLIANT] != 0.0:
        extra[0] = qpos[int(pcfg[I_QTORSO])]
    else:
        extra[0] = mocap_pos[int(pcfg[I_MOCAPZ])] - pcfg[P_ZNOM]
    extra[1] = qpos[int(pcfg[I_QX1])]
    extra[2] = qpos[int(pcfg[I_QXW])]
    f, _ = rope_force(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zp[1])
    extra[3] = f
    if pcfg[P_SECT] != 0.0 and extra.shape[0] >= 4 + N_ROPE_STATE:
        rope_state(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zp[1], extra[4:])


#: Values :func:`rope_state` writes (bws_mj.signals.PLANT_STATE, in that order).
N_ROPE_STATE = 8


@numba.njit(cache=True)
def rope_state(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, out):  # pragma: no cover
    """Writes the sectioned rope's state into out (8), as bws_mj.signals.PLANT_STATE names it:
    each section's tension [N] from the drum to the harness; the moving and the fixed
    pulley's angle [rad] and speed [rad/s] (0 where the pulleys do not turn); the rope's
    unstretched length [m] (the sections' together: slip moves rope between them, permanent
    elongation adds to it)."""
    tens = np.empty(3)
    rates = np.empty(3)
    section_tensions(pcfg, pstate, qpos, qvel, ten_length, ten_velocity, zd, tens, rates)
    for i in range(3):
        out[i] = tens[i]
    if pcfg[P_PULLEYS] != 0.0:
        out[3] = qpos[int(pcfg[I_QPM])]
        out[4] = qvel[int(pcfg[I_VPM])]
        out[5] = qpos[int(pcfg[I_QPF])]
        out[6] = qvel[int(pcfg[I_VPF])]
    else:
        for i in range(3):
            out[3 + i] = 0.0
        out[6] = 0.0
    total = _unstretched_total(pcfg, pstate, qpos)
    out[7] = total



@numba.njit(cache=True)
def sense(plant, k, zp, meas4, extra):  # pragma: no cover - compiled
    """Writes the measurement of period k into meas4 and the true extras into extra.

    plant = (pcfg, pstate, qpos, qvel, ten_length, ten_velocity, mocap_pos): the plant's
    arrays and MuJoCo's, read after the position and velocity stages of the step.
    """
    pcfg, pstate, qpos, qvel, tl, tv, mocap = plant
    plant_measure(pcfg, pstate, qpos, qvel, tl, tv, zp, k, meas4)
    plant_extras(pcfg, pstate, qpos, qvel, mocap, tl, tv, zp, extra)


class MujocoKernels(NamedTuple):
    """Returns what the loop's MuJoCo driver needs of a plant: the plant (its model, data,
    ``pcfg``, ``pstate``, ``substeps``) and its compiled :func:`sense` and :func:`plant_forces`."""

    plant: Any
    sense: Any = sense
    forces: Any = None
