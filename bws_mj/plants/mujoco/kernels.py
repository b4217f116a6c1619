"""Returns the compiled steps of the MuJoCo plant: measurement, actuator inputs, extras.

They read MuJoCo's arrays (``d.qpos``, ``d.ten_length``, ...) and the plant's two records
(:mod:`bws_mj.plants.mujoco.records`): ``pc`` (its configuration, a ``CONFIG`` record) and
``ps`` (its own state between steps, a ``STATE`` record), and write their intermediate rows
into ``work`` (the plant's scratch, W_ROWS x W_COLS floats, not state). The Python methods of
the plant and the loop's MuJoCo driver call the same functions, so both paths give the same
run.

Rope force (no MuJoCo sensor gives a tendon's passive force):
F = k_l max(L - L0, 0) (+ b_l L' while taut with the rope-damping effect), where L is the
rope tendon length; F' = k_l (L' + dL/dz z_p') while taut (the kinematic torso is a mocap
body, whose velocity MuJoCo does not see; dL/dz = -1 is measured at build time).
With the sectioned rope (issue 16) the force is the harness section's tension
(:func:`section_tensions`), and :func:`plant_forces` applies every section's tension through
the tendon and hinge motors the model adds (docs/rope_model.md, "Sectioned rope").
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numba
import numpy as np

from bws_mj.plants.mujoco.records import W_ENDS, W_SEGT
from bws_mj.plants.mujoco.rope_nodes import (
    _catch_up,
    _store_ends,
    rope_nodes_catch_up,
)
from bws_mj.plants.mujoco.rope_sections import (
    _all_segments,
    _capstan,
    _segments_now,
    _unstretched_total,
    section_tensions,
)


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
def rope_tension(pc, length_m, rate_m_per_s):  # pragma: no cover - compiled
    """Returns (F [N], F' [N/s]) of the rope of length L and rate L' (taut only if slack)."""
    stretch = length_m - pc.l0
    if pc.slack != 0.0 and stretch <= 0.0:
        return 0.0, 0.0
    f = pc.kl * stretch + pc.bl * rate_m_per_s
    if pc.slack != 0.0 and f < 0.0:
        f = 0.0
    return f, pc.kl * rate_m_per_s


@numba.njit(cache=True)
def rope_force(pc, ps, qpos, qvel, ten_length, ten_velocity, zd):  # pragma: no cover
    """Returns (F [N], F' [N/s]) at the harness: the rope tendon's, or the harness section's.

    With rope mass F is the harness segment's tension (the rope's axial modes in it) and F'
    the rate of the harness section's tension as a massless section: its stiffness times the
    rate of its ends' stretch from the bodies' speeds and z_p'(t), what a BWS computes from
    its encoders (k_l times a relative speed) and what the tendon and the massless sectioned
    rope give, so that a gain set sees one kind of F' on every rope. The harness segment's
    own rate carries the axial modes (c / 2 L = 5.6 kHz for the harness section held at both
    ends), above the Nyquist frequency of any shipped loop, which a sampled F' would alias:
    with it the maximum force error rises by 6-17 % (docs/rope_model.md, "Rope mass")."""
    if pc.rope.on != 0.0 and pc.rope.nseg > 1.0:
        n = pc.rope.nseg
        m = 3 * n
        segt = np.empty(m)
        segr = np.empty(m)
        segk = np.empty(m)
        sege = np.empty(m)
        _all_segments(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, 1.0, segt, segr,
                      segk, sege)
        f = segt[m - 1]
        if f <= 0.0 and pc.slack != 0.0:
            return f, 0.0
        v = ten_velocity[pc.adr.span[2]] + pc.cz * zd
        if pc.rope.pulleys != 0.0:
            v -= pc.rope.radius[1] * qvel[pc.adr.v_pulley[1]]
            return f, segk[m - 1] / n * v
        # Massless pulleys: the rope slides over them, one massless tension along it.
        comp = 0.0
        for i in range(3):
            comp += n / segk[i * n]
        v += ten_velocity[pc.adr.span[0]] + ten_velocity[pc.adr.span[1]]
        return f, v / comp
    if pc.rope.on != 0.0:
        tens = np.empty(3)
        rates = np.empty(3)
        section_tensions(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, tens, rates)
        return tens[2], rates[2]
    ir = pc.adr.rope
    return rope_tension(pc, ten_length[ir], ten_velocity[ir] + pc.cz * zd)


@numba.njit(cache=True)
def plant_measure(pc, ps, work, qpos, qvel, ten_length, ten_velocity, zp, k,
                  out):  # pragma: no cover
    """Writes [theta_a rad, theta_a' rad/s, F N, F' N/s] as the controller sees them into out.

    Applies the force-sensor noise, quantization and the one-sample delay when enabled.
    """
    if pc.rope.on != 0.0:
        rope_nodes_catch_up(pc, ps, work, qpos, qvel, ten_length, ten_velocity, zp[1])
    iq = pc.adr.q_motor
    iv = pc.adr.v_motor
    if pc.gear != 0.0:
        th = qpos[iq] / pc.r
        dth = qvel[iv] / pc.r
    else:
        th = qpos[iq]
        dth = qvel[iv]
    f, df = rope_force(pc, ps, qpos, qvel, ten_length, ten_velocity, zp[1])
    if pc.noise_std > 0.0:
        f += pc.noise_std * gauss(pc.seed, k)
    if pc.quantum > 0.0:
        f = pc.quantum * math.floor(f / pc.quantum + 0.5)
    if pc.delay != 0.0:
        if ps.held != 0.0:
            out[0] = ps.prev[0]
            out[1] = ps.prev[1]
            out[2] = ps.prev[2]
            out[3] = ps.prev[3]
        else:
            out[0] = th
            out[1] = dth
            out[2] = f
            out[3] = df
        ps.prev[0] = th
        ps.prev[1] = dth
        ps.prev[2] = f
        ps.prev[3] = df
        ps.held = 1.0
    else:
        out[0] = th
        out[1] = dth
        out[2] = f
        out[3] = df


@numba.njit(cache=True)
def plant_forces(pc, ps, work, qpos, qvel, ten_length, ten_velocity, ctrl, u, zc, zd, zdd,
                 t):  # pragma: no cover
    """Writes the actuator inputs of one physics step (at time t [s]) into ctrl.

    Servo torque u [N m] (clipped with the torque limit); the rope damping force (only
    while taut, and never making the rope push); the compliant patient's leg force
    m (g + z_p'') - F_nom + k_leg (z_p - z) + b_leg (z_p' - z') [N], scaled down from 1 to
    the fall fraction over the fall duration once a fall has started. With the sectioned
    rope: each section's tension on its straight run (a tendon motor) and on the pulleys
    (hinge motors, r (T_harness side - T_drum side)), and one step of each section's mean
    tension and highest mean tension (fibre law, permanent elongation).
    """
    if pc.rope.on != 0.0:
        _catch_up(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, work)
        if pc.rope.capstan[0] > 0.0 or pc.rope.capstan[1] > 0.0:
            _capstan(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, work)
        n = pc.rope.nseg
        segt = work[W_SEGT]
        spans = work[W_ENDS, :6]
        feeds = work[W_ENDS, 6:10]
        _segments_now(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, 1.0, spans, feeds,
                      segt, work[W_SEGT + 1], work[W_SEGT + 2], work[W_SEGT + 3])
        if n > 1:  # rope mass: the nodes move on with the bodies' next step
            _store_ends(ps, spans, feeds)  # the slip just made included
            ps.rope.due = 1.0
        # Each run's tendon motor pulls its moving end (trolley 2, the harness) with the
        # tension of the segment there: the last one of sections 0 and 2, the first of 1.
        ctrl[pc.adr.act_section[0]] = -segt[n - 1]  # a positive motor force lengthens
        ctrl[pc.adr.act_section[1]] = -segt[n]
        ctrl[pc.adr.act_section[2]] = -segt[3 * n - 1]
        if pc.rope.pulleys != 0.0:
            ctrl[pc.adr.act_pulley[0]] = pc.rope.radius[0] * (segt[n] - segt[n - 1])
            ctrl[pc.adr.act_pulley[1]] = pc.rope.radius[1] * (segt[2 * n] - segt[2 * n - 1])
        if pc.rope.fibre != 0.0 or pc.rope.perm > 0.0:
            a = pc.rope.h / pc.rope.tau_mean
            for i in range(3):
                ti = 0.0
                for j in range(n):
                    ti += segt[i * n + j]
                mt = ps.t_mean[i] + a * (ti / n - ps.t_mean[i])
                ps.t_mean[i] = mt
                if mt > ps.t_hist[i]:
                    ps.t_hist[i] = mt
    tl = pc.torque_limit
    if u > tl:
        u = tl
    elif u < -tl:
        u = -tl
    ctrl[pc.adr.act_servo] = u
    ia = pc.adr.act_damp
    if ia >= 0:
        ir = pc.adr.rope
        stretch = ten_length[ir] - pc.l0
        rate = ten_velocity[ir] + pc.cz * zd
        damp = 0.0
        if pc.slack == 0.0 or stretch > 0.0:
            damp = pc.bl * rate
            elastic = pc.kl * stretch
            if pc.slack != 0.0 and elastic + damp < 0.0:
                damp = -elastic
        ctrl[ia] = -damp  # a tendon motor's positive force lengthens the tendon
    il = pc.adr.act_leg
    if il >= 0:
        z = qpos[pc.adr.q_torso]
        v = qvel[pc.adr.v_torso]
        leg = (
            pc.torso_mass * (pc.g + zdd) - pc.f_nom
            + pc.k_leg * (zc - z) + pc.b_leg * (zd - v)
        )
        tf = pc.fall_t
        if tf >= 0.0 and t > tf:
            gone = (t - tf) / pc.fall_dur
            if gone > 1.0:
                gone = 1.0
            leg *= 1.0 - gone * (1.0 - pc.fall_frac)
        ctrl[il] = leg


@numba.njit(cache=True)
def plant_extras(pc, ps, qpos, qvel, mocap_pos, ten_length, ten_velocity, zp,
                 extra):  # pragma: no cover
    """Writes [torso_z_m, trolley1_x_m, trolley2_x_m, true rope force N] into extra, and
    with the sectioned rope, where extra has room, its state after them (:func:`rope_state`).

    The true force is what the rope carries, before any sensor noise, quantization or delay.
    """
    if pc.compliant != 0.0:
        extra[0] = qpos[pc.adr.q_torso]
    else:
        extra[0] = mocap_pos[pc.adr.mocap_z] - pc.z_nom
    extra[1] = qpos[pc.adr.q_x1]
    extra[2] = qpos[pc.adr.q_xw]
    f, _ = rope_force(pc, ps, qpos, qvel, ten_length, ten_velocity, zp[1])
    extra[3] = f
    if pc.rope.on != 0.0 and extra.shape[0] >= 4 + N_ROPE_STATE:
        rope_state(pc, ps, qpos, qvel, ten_length, ten_velocity, zp[1], extra[4:])


#: Values :func:`rope_state` writes (bws_mj.signals.PLANT_STATE, in that order).
N_ROPE_STATE = 8


@numba.njit(cache=True)
def rope_state(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, out):  # pragma: no cover
    """Writes the sectioned rope's state into out (8), as bws_mj.signals.PLANT_STATE names it:
    each section's tension [N] from the drum to the harness; the moving and the fixed
    pulley's angle [rad] and speed [rad/s] (0 where the pulleys do not turn); the rope's
    unstretched length [m] (the sections' together: slip moves rope between them, permanent
    elongation adds to it)."""
    tens = np.empty(3)
    rates = np.empty(3)
    section_tensions(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, tens, rates)
    for i in range(3):
        out[i] = tens[i]
    if pc.rope.pulleys != 0.0:
        out[3] = qpos[pc.adr.q_pulley[0]]
        out[4] = qvel[pc.adr.v_pulley[0]]
        out[5] = qpos[pc.adr.q_pulley[1]]
        out[6] = qvel[pc.adr.v_pulley[1]]
    else:
        for i in range(3):
            out[3 + i] = 0.0
        out[6] = 0.0
    total = _unstretched_total(pc, ps, qpos)
    out[7] = total


@numba.njit(cache=True)
def sense(plant, k, zp, meas4, extra):  # pragma: no cover - compiled
    """Writes the measurement of period k into meas4 and the true extras into extra.

    plant = (pc, ps, work, qpos, qvel, ten_length, ten_velocity, mocap_pos): the plant's
    records and scratch and MuJoCo's arrays, read after the position and velocity stages of
    the step.
    """
    pc, ps, work, qpos, qvel, tl, tv, mocap = plant
    plant_measure(pc, ps, work, qpos, qvel, tl, tv, zp, k, meas4)
    plant_extras(pc, ps, qpos, qvel, mocap, tl, tv, zp, extra)


class MujocoKernels(NamedTuple):
    """Returns what the loop's MuJoCo driver needs of a plant: the plant (its model, data,
    ``config``, ``state``, ``work``, ``substeps``) and its compiled :func:`sense` and
    :func:`plant_forces`."""

    plant: Any
    sense: Any = sense
    forces: Any = None


# ---- entry points for Python callers: the records as arrays of one (numba types an array
# of records from its cached fingerprint in ~0.5 us; a record scalar costs ~10 us a call)
@numba.njit(cache=True)
def measure_from_py(config, state, work, qpos, qvel, ten_length, ten_velocity, zp, k,
                    out):  # pragma: no cover
    """:func:`plant_measure` on the plant's records ``config``, ``state`` (shape (1,))."""
    plant_measure(config[0], state[0], work, qpos, qvel, ten_length, ten_velocity, zp, k, out)


@numba.njit(cache=True)
def forces_from_py(config, state, work, qpos, qvel, ten_length, ten_velocity, ctrl, u, zc, zd,
                   zdd, t):  # pragma: no cover
    """:func:`plant_forces` on the plant's records ``config``, ``state`` (shape (1,))."""
    plant_forces(config[0], state[0], work, qpos, qvel, ten_length, ten_velocity, ctrl, u, zc,
                 zd, zdd, t)


@numba.njit(cache=True)
def extras_from_py(config, state, qpos, qvel, mocap_pos, ten_length, ten_velocity, zp,
                   extra):  # pragma: no cover
    """:func:`plant_extras` on the plant's records ``config``, ``state`` (shape (1,))."""
    plant_extras(config[0], state[0], qpos, qvel, mocap_pos, ten_length, ten_velocity, zp,
                 extra)


@numba.njit(cache=True)
def rope_tension_from_py(config, length_m, rate_m_per_s):  # pragma: no cover - compiled
    """:func:`rope_tension` on the plant's record ``config`` (shape (1,))."""
    return rope_tension(config[0], length_m, rate_m_per_s)
