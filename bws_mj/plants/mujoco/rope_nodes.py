"""Returns the compiled steps of the rope's mass: nodes along each section that the physics
step's ends drag, advanced by backward Euler with rope damping and semi-implicit Euler
without it (docs/rope_model.md, "Rope mass").
"""

from __future__ import annotations

import numba
import numpy as np

from bws_mj.plants.mujoco.records import (
    R_DIAG,
    R_E,
    R_K,
    R_LO,
    R_Q,
    R_RHS,
    R_TAUT,
    R_UP,
    R_W0,
    R_W1,
    W_ENDS,
    W_SEGT,
    W_SPRING,
)
from bws_mj.plants.mujoco.rope_sections import (
    _ends,
    _segment_geometry,
    _segments,
)


@numba.njit(cache=True)
def init_rope_nodes(pc, ps, qpos, qvel, ten_length, ten_velocity, zd):  # pragma: no cover
    """Places each section's nodes (rope mass) evenly along its straight run, moving with it
    in proportion (the static shape of a section without gravity along it), and records the
    ends they were placed at."""
    n = pc.rope.nseg
    if n < 2:
        return
    spans = np.empty(6)
    feeds = np.empty(4)
    _ends(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, spans, feeds)
    for i in range(3):
        for j in range(1, n):
            f = j / n if i != 1 else 1.0 - j / n
            ps.rope.node_x[i, j - 1] = f * spans[i]
            ps.rope.node_v[i, j - 1] = f * spans[3 + i]
    _store_ends(ps, spans, feeds)
    _store_rates(ps, spans, feeds)
    ps.rope.due = 0.0


@numba.njit(cache=True)
def _store_ends(ps, spans, feeds):  # pragma: no cover
    for i in range(3):
        ps.rope.ends[i] = spans[i]
    ps.rope.feeds[0] = feeds[0]
    ps.rope.feeds[1] = feeds[1]


@numba.njit(cache=True)
def _store_rates(ps, spans, feeds):  # pragma: no cover
    for i in range(3):
        ps.rope.end_rates[i] = spans[3 + i]
    ps.rope.feed_rates[0] = feeds[2]
    ps.rope.feed_rates[1] = feeds[3]


@numba.njit(cache=True)
def _nodes_step(pc, ps, spans, feeds, hr, work, pa, pb):  # pragma: no cover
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
    n = pc.rope.nseg
    m = 3 * n
    tau_d = pc.bl / pc.kl
    slack = pc.slack != 0.0
    _nodes_springs(pc, ps, spans, feeds, work, pa, pb, n, tau_d, slack)
    for _it in range(5):
        _nodes_system(pc, work, pa, pb, hr, n, tau_d)
        _thomas(work, 3 * (n - 1))
        if not slack:
            break
        if _taut_again(work, pa, pb, hr, m, tau_d):
            break
    for i in range(3):
        sig = 1.0 if i != 1 else -1.0
        for j in range(1, n):
            v = sig * work[R_W1, i * (n - 1) + j - 1]
            ps.rope.node_v[i, j - 1] = v
            ps.rope.node_x[i, j - 1] += hr * v


@numba.njit(cache=True, inline="always")
def _nodes_springs(pc, ps, spans, feeds, work, pa, pb, n, tau_d, slack):  # pragma: no cover
    """Writes each spring's stretch, end rate and stiffness (the segments beside a massless
    pulley joined into one), the nodes' speeds along the rope at the step's start, and the
    taut set there into ``work`` (:func:`_nodes_step`)."""
    m = 3 * n
    _segment_geometry(pc, ps, spans, feeds, 0.0, work[R_Q], work[R_K], work[R_E])
    if pc.rope.pulleys == 0.0:  # a massless pulley: the segments beside it are one spring
        for jn in range(2):
            a = jn * n + n - 1
            work[R_K, a] = 1.0 / (1.0 / work[R_K, a] + 1.0 / work[R_K, a + 1])
            work[R_E, a] += work[R_E, a + 1]
            work[R_Q, a] += work[R_Q, a + 1]
            work[R_K, a + 1] = 0.0
    for i in range(3):
        sig = 1.0 if i != 1 else -1.0
        for j in range(1, n):
            work[R_W0, i * (n - 1) + j - 1] = sig * ps.rope.node_v[i, j - 1]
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


@numba.njit(cache=True, inline="always")
def _nodes_system(pc, work, pa, pb, hr, n, tau_d):  # pragma: no cover
    """Writes the nodes' tridiagonal system of one backward-Euler step of hr [s] (diagonal,
    upper, lower, right side) with the taut springs of ``work`` (:func:`_nodes_step`)."""
    for i in range(3):
        mass = pc.rope.rho_a * pc.rope.lu[i] / n
        gs = hr * (1.0 if i != 1 else -1.0) * pc.rope.g_along[i]
        for j in range(1, n):
            p = i * (n - 1) + j - 1
            work[R_DIAG, p] = mass
            work[R_UP, p] = 0.0
            work[R_LO, p] = 0.0
            work[R_RHS, p] = mass * (work[R_W0, p] + gs)
    for s in range(3 * n):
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


@numba.njit(cache=True, inline="always")
def _thomas(work, nn):  # pragma: no cover - compiled
    """Solves the tridiagonal system of ``work`` for the nodes' speeds at the step's end
    (row R_W1) by the Thomas algorithm (diagonally dominant: the masses are on the
    diagonal)."""
    for p in range(1, nn):
        f = work[R_LO, p] / work[R_DIAG, p - 1]
        work[R_DIAG, p] -= f * work[R_UP, p - 1]
        work[R_RHS, p] -= f * work[R_RHS, p - 1]
    work[R_W1, nn - 1] = work[R_RHS, nn - 1] / work[R_DIAG, nn - 1]
    for p in range(nn - 2, -1, -1):
        work[R_W1, p] = (work[R_RHS, p] - work[R_UP, p] * work[R_W1, p + 1]) / work[R_DIAG, p]


@numba.njit(cache=True, inline="always")
def _taut_again(work, pa, pb, hr, m, tau_d):  # pragma: no cover - compiled
    """Returns True when the taut set of ``work`` holds at the step's end; else writes the
    new set (a slack rope, :func:`_nodes_step`)."""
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
    return same


@numba.njit(cache=True)
def _nodes_step_explicit(pc, ps, spans, feeds, hr, work):  # pragma: no cover
    """Advances every rope node by one semi-implicit Euler step of hr [s] (as MuJoCo's:
    v += hr f / m, then x += hr v) with the segments' tensions at the step's start, the ends
    and feeds there (spans, feeds): symplectic, an undamped chain's energy oscillates without
    drift; stable for w hr < 2, w = 2 n c / L_i the chain's highest mode."""
    n = pc.rope.nseg
    st = work[W_SEGT]
    _segments(pc, ps, spans, feeds, 1.0, st, work[W_SEGT + 1], work[W_SEGT + 2],
              work[W_SEGT + 3])
    for i in range(3):
        sig = 1.0 if i != 1 else -1.0
        mass = pc.rope.rho_a * pc.rope.lu[i] / n
        g = pc.rope.g_along[i]
        for j in range(1, n):
            # Node j between segment j - 1 (drum side) and j (harness side).
            f = sig * (st[i * n + j] - st[i * n + j - 1]) + mass * g
            v = ps.rope.node_v[i, j - 1] + hr * f / mass
            ps.rope.node_v[i, j - 1] = v
            ps.rope.node_x[i, j - 1] += hr * v


@numba.njit(cache=True)
def _spring_nodes(pc, pa, pb):  # pragma: no cover - compiled
    """Writes the nodes (their index along the rope) at each segment's drum end into pa and
    at its harness end into pb (3 n each; -1: a section's end, a body or the frame); with
    massless pulleys the segment before a pulley is the spring across it."""
    n = pc.rope.nseg
    for i in range(3):
        for j in range(n):
            s = i * n + j
            pa[s] = i * (n - 1) + j - 1 if j > 0 else -1
            pb[s] = i * (n - 1) + j if j < n - 1 else -1
    if pc.rope.pulleys == 0.0:
        for jn in range(2):
            pb[jn * n + n - 1] = (jn + 1) * (n - 1)  # the first node of the next section
            pa[jn * n + n] = -1
            pb[jn * n + n] = -1


@numba.njit(cache=True)
def rope_nodes_catch_up(pc, ps, work, qpos, qvel, ten_length, ten_velocity, zd):  # pragma: no cover
    """Advances the rope's nodes (rope mass) over the physics step the bodies have just made,
    if they have (rope.due), in rope.rsub steps: backward Euler (:func:`_nodes_step`) with rope
    damping, whose stiff decay (rate tau_d w^2) an explicit step would have to resolve,
    semi-implicit Euler (:func:`_nodes_step_explicit`) without it, which keeps an undamped
    rope's ringing (backward Euler would damp it by ~w h_r / 2 and could turn a growing
    closed loop stable). The sections' moving ends and the pulleys' feeds go linearly from
    where the nodes last saw them to where they are now, which is the path MuJoCo's step gave
    them (x_j = x_{j-1} + h v_j). The bodies then get the tensions at the new state, as
    explicit forces, for the next step (docs/rope_model.md, "Rope mass")."""
    _catch_up(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, work)


@numba.njit(cache=True)
def _catch_up(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, work):  # pragma: no cover
    """:func:`rope_nodes_catch_up` in the scratch ``work``."""
    if pc.rope.nseg < 2.0 or ps.rope.due == 0.0:
        return
    nsub = pc.rope.rsub
    hr = pc.rope.h / nsub
    spans1 = work[W_ENDS + 1, :6]
    feeds1 = work[W_ENDS + 1, 6:10]
    _ends(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, spans1, feeds1)
    spans = work[W_ENDS, :6]
    feeds = work[W_ENDS, 6:10]
    inv_h = 1.0 / pc.rope.h
    for i in range(3):
        spans[3 + i] = (spans1[i] - ps.rope.ends[i]) * inv_h
    feeds[2] = (feeds1[0] - ps.rope.feeds[0]) * inv_h
    feeds[3] = (feeds1[1] - ps.rope.feeds[1]) * inv_h
    implicit = pc.bl > 0.0
    pa = work[W_SPRING]
    pb = work[W_SPRING + 1]
    if implicit:
        _spring_nodes(pc, pa, pb)
    for q in range(nsub):
        # Backward Euler takes the ends at the substep's end, the explicit step at its start.
        tau = (q + 1) * hr if implicit else q * hr
        for i in range(3):
            spans[i] = ps.rope.ends[i] + spans[3 + i] * tau
        feeds[0] = ps.rope.feeds[0] + feeds[2] * tau
        feeds[1] = ps.rope.feeds[1] + feeds[3] * tau
        if implicit:
            _nodes_step(pc, ps, spans, feeds, hr, work, pa, pb)
        else:
            _nodes_step_explicit(pc, ps, spans, feeds, hr, work)
    _store_ends(ps, spans1, feeds1)
    _store_rates(ps, spans, feeds)
    ps.rope.due = 0.0
