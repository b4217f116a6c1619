"""Returns the sectioned rope's compiled steps: each section's straight run and the pulleys'
feeds, every segment's stretch and tension, the sections' tensions, the capstan slip over
the pulleys and the rope's unstretched length (docs/rope_model.md, "Sectioned rope").
"""

from __future__ import annotations

import numba
import numpy as np

from bws_mj.plants.mujoco.records import W_ENDS, W_SEGT


@numba.njit(cache=True)
def section_tensions(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, tens,
                     rates):  # pragma: no cover
    """Writes each rope section's tension [N] into tens (3) and its elastic rate [N/s] into
    rates (3), from the drum to the harness: :func:`_tensions` with the rope damping."""
    _tensions(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, tens, rates, 1.0)


@numba.njit(cache=True)
def _ends(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, spans, feeds):  # pragma: no cover
    """Writes each section's straight run [m] and its rate [m/s] into spans (6: lengths, then
    rates) and each pulley's feed r theta + slip [m] and its rate into feeds (4)."""
    for i in range(3):
        tid = pc.adr.span[i]
        spans[i] = ten_length[tid]
        spans[3 + i] = ten_velocity[tid]
    spans[5] += pc.cz * zd  # the mocap torso's motion is not in ten_velocity
    if pc.rope.pulleys != 0.0:
        feeds[0] = pc.rope.radius[0] * qpos[pc.adr.q_pulley[0]] + ps.slip[0]
        feeds[1] = pc.rope.radius[1] * qpos[pc.adr.q_pulley[1]] + ps.slip[1]
        feeds[2] = pc.rope.radius[0] * qvel[pc.adr.v_pulley[0]]
        feeds[3] = pc.rope.radius[1] * qvel[pc.adr.v_pulley[1]]
    else:
        feeds[0] = 0.0
        feeds[1] = 0.0
        feeds[2] = 0.0
        feeds[3] = 0.0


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
def _segment_geometry(pc, ps, spans, feeds, vnode, segr, segk, sege):  # pragma: no cover
    """Writes every rope segment's stretch [m], stretch rate [m/s] and stiffness [N/m] into
    sege, segr, segk (3 n each, the order of :func:`_segments`); the nodes' speeds count
    times ``vnode`` (0: the rate the ends and the pulleys' feeds give alone)."""
    n = pc.rope.nseg
    sm = feeds[0]
    sf = feeds[1]
    vm = feeds[2]
    vf = feeds[3]
    for i in range(3):
        if pc.rope.fibre != 0.0:
            ea = pc.rope.fa + pc.rope.fb * ps.t_mean[i]
        else:
            ea = pc.rope.ea
        sig = 1.0 if i != 1 else -1.0
        span = spans[i]
        spanv = spans[3 + i]
        lref = pc.rope.lu[i] / n
        arc = pc.rope.arc[i] / n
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
            if pc.rope.perm > 0.0:
                lc *= 1.0 + pc.rope.perm * ps.t_hist[i]
            # Points j and j + 1 as distances from the fixed end (0) to the moving one (span).
            if j == 0:
                pa = 0.0 if sig > 0.0 else span
                va = 0.0 if sig > 0.0 else spanv
            else:
                pa = ps.rope.node_x[i, j - 1]
                va = vnode * ps.rope.node_v[i, j - 1]
            if j == n - 1:
                pb = span if sig > 0.0 else 0.0
                vb = spanv if sig > 0.0 else 0.0
            else:
                pb = ps.rope.node_x[i, j]
                vb = vnode * ps.rope.node_v[i, j]
            sege[s] = sig * (pb - pa) + arc - lc
            segr[s] = sig * (vb - va) - lcd  # stretch rate, for now
            ll = lc if pc.rope.length_dep != 0.0 else lref
            segk[s] = ea / ll


@numba.njit(cache=True)
def _segments(pc, ps, spans, feeds, damped, segt, segr, segk, sege):  # pragma: no cover
    """Writes every rope segment's tension [N], elastic rate [N/s], stiffness [N/m] and
    stretch [m] into segt, segr, segk, sege (3 n each, n = rope.nseg segments per section,
    segment j of section i at i n + j, from the drum to the harness; n = 1 without rope mass:
    a segment is a section) (docs/rope_model.md, "Sectioned rope", "Rope mass").

    A segment's path is its straight part (between the nodes, the section's ends) plus 1/n of
    the section's wrapped share; its unstretched length is L_i / n, and the segment at a
    pulley less the rope the pulley has passed on at its drum end, plus what it passed in at
    its harness end (r theta + slip), times 1 + eps_p with permanent elongation. Stretch
    e = path - unstretched; tension (EA_i / l) e (+ damping), never pushing while slack.
    Massless frictionless pulleys (no pulley inertia): the two segments on either side of a
    pulley carry one tension, their series stiffness times their summed stretch (n = 1: one
    tension along the whole rope, EA / sum(L_i) times the summed stretch).
    """
    n = pc.rope.nseg
    slack = pc.slack != 0.0
    # Rope damping b_l as a material property: b_i / k_i = b_l / k_l in every segment.
    tau_d = damped * pc.bl / pc.kl
    _segment_geometry(pc, ps, spans, feeds, 1.0, segr, segk, sege)
    m = 3 * n
    if pc.rope.pulleys == 0.0 and n == 1:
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
    if pc.rope.pulleys == 0.0:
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
    if pc.rope.pulleys == 0.0:
        segt[n - 1] = pt0
        segt[n] = pt0
        segr[n - 1] = pr0
        segr[n] = pr0
        segt[2 * n - 1] = pt1
        segt[2 * n] = pt1
        segr[2 * n - 1] = pr1
        segr[2 * n] = pr1


@numba.njit(cache=True)
def _all_segments(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, damped, segt, segr,
                  segk, sege):  # pragma: no cover
    """Writes every segment's tension, elastic rate, stiffness and stretch (:func:`_segments`)
    at the current state (:func:`_segments_now`)."""
    spans = np.empty(6)
    feeds = np.empty(4)
    _segments_now(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, damped, spans, feeds,
                  segt, segr, segk, sege)


@numba.njit(cache=True)
def _segments_now(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, damped, spans, feeds,
                  segt, segr, segk, sege):  # pragma: no cover
    """Writes every segment's tension, elastic rate, stiffness and stretch (:func:`_segments`)
    at the current state, and the ends it took into spans (6) and feeds (4). With rope mass
    the ends move at their rates over the step the nodes were last advanced by (rope.end_rates), the
    rates the nodes' own motion came from: MuJoCo's ``ten_velocity`` does not see the
    kinematic torso, and the period's z_p'(t) is not the rate of its path within the period
    (z0 -> z1 linearly), a mismatch that a segment's damping, n times stiffer than its
    section's, would multiply by n."""
    _ends(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, spans, feeds)
    if pc.rope.nseg > 1.0:
        for i in range(3):
            spans[3 + i] = ps.rope.end_rates[i]
        feeds[2] = ps.rope.feed_rates[0]
        feeds[3] = ps.rope.feed_rates[1]
    _segments(pc, ps, spans, feeds, damped, segt, segr, segk, sege)


@numba.njit(cache=True)
def _tensions(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, tens, rates,
              damped):  # pragma: no cover
    """Writes each rope section's tension [N] into tens (3) and its elastic rate [N/s] into
    rates (3), from the drum to the harness (docs/rope_model.md, "Sectioned rope"): the tension
    of its segment at the harness end (:func:`_segments`; without rope mass a section is
    one segment)."""
    m = 3 * pc.rope.nseg
    segt = np.empty(m)
    segr = np.empty(m)
    segk = np.empty(m)
    sege = np.empty(m)
    _all_segments(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, damped, segt, segr,
                  segk, sege)
    n = m // 3
    for i in range(3):
        tens[i] = segt[i * n + n - 1]
        rates[i] = segr[i * n + n - 1]


@numba.njit(cache=True)
def capstan_slip(pc, ps, work, qpos, qvel, ten_length, ten_velocity, zd):  # pragma: no cover
    """Lets the rope slip over each pulley whose tension ratio exceeds exp(mu theta).

    The rope on the pulley is massless: while T_b > E T_a (E = exp(mu theta), a the segment
    on the drum side, b on the harness side) it slides towards b until T_b = E T_a
    (Euler-Eytelwein, kinetic = static mu), and the other way for T_a > E T_b; a slack side
    grips nothing. Solved on the elastic tensions (k e, rope damping left out), a few sweeps
    over both pulleys (they share section 1). The slip is added to ps.slip (material
    moved from a to b [m]).
    """
    _capstan(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, work)


@numba.njit(cache=True)
def _capstan(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, work):  # pragma: no cover
    """:func:`capstan_slip` in the scratch ``work``."""
    n = pc.rope.nseg
    segt = work[W_SEGT]
    segr = work[W_SEGT + 1]
    segk = work[W_SEGT + 2]
    sege = work[W_SEGT + 3]
    spans = work[W_ENDS, :6]
    feeds = work[W_ENDS, 6:10]
    slack = pc.slack != 0.0
    for _sweep in range(4):
        moved = False
        fresh = False  # the segments are evaluated at the current slips
        for j in range(2):
            lim = pc.rope.capstan[j]
            if lim <= 0.0:
                continue
            # With rope mass the two pulleys' segments are apart (section 1 has n >= 2
            # segments): a slip at one leaves the other's tensions as they were. Without it
            # section 1 is one segment, on both pulleys: a slip at one changes it.
            a = j * n + n - 1
            b = a + 1
            if n == 1:
                if not fresh:
                    _segments_now(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, 0.0,
                                  spans, feeds, segt, segr, segk, sege)
                    fresh = True
                ta = segt[a]
                tb = segt[b]
            else:
                if not fresh:  # the stretches alone: the elastic tensions of a and b
                    _ends(pc, ps, qpos, qvel, ten_length, ten_velocity, zd, spans, feeds)
                    _segment_geometry(pc, ps, spans, feeds, 0.0, segr, segk, sege)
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
                ps.slip[j] += d
                moved = True
                if n == 1:
                    fresh = False
        if not moved:
            break


@numba.njit(cache=True)
def _unstretched_total(pc, ps, qpos):  # pragma: no cover
    """Returns the rope's unstretched length [m]: the sections' together (slip moves rope
    between them, permanent elongation adds to it; the pulleys' feed cancels out)."""
    total = 0.0
    for i in range(3):
        lc = pc.rope.lu[i]
        if pc.rope.pulleys != 0.0:
            sm = pc.rope.radius[0] * qpos[pc.adr.q_pulley[0]] + ps.slip[0]
            sf = pc.rope.radius[1] * qpos[pc.adr.q_pulley[1]] + ps.slip[1]
            if i == 0:
                lc -= sm
            elif i == 1:
                lc += sm - sf
            else:
                lc += sf
        if pc.rope.perm > 0.0:
            lc *= 1.0 + pc.rope.perm * ps.t_hist[i]
        total += lc
    return total
