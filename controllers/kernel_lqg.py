"""Returns the compiled step of the ``lqg`` controller (beyond the paper).

One period, from the measurement y[k] to the torque u[k] that acts N periods later:

1. torso filter (3 states z, z', z'' of z''' = white): w_upd = w_pred + Lw (z - w_pred[0]);
2. plant observer (Kalman, current form) on ym = [theta_a, theta_a', F + k_l z_hat]:
   x_upd = x_pred + Lx (ym - Cm x_pred);
3. u = Gv [w_upd; ref] - Kx [x_upd; d] - Kq q, clipped at +-u_max (u_max > 0);
4. the integral q += T (F_ref - F) unless the clip holds and the integral would push
   further (conditional integration);
5. x_pred = Phi x_upd + Gam (plant input) + Pw w_upd, w_pred = Sd w_upd; the delay line
   d takes the clipped torque (the observer sees the torque applied).

Records: ``cfg`` (1,) of :data:`CONFIG` (written by :func:`controllers.lqg.make_cfg`);
``state`` (1,) of :data:`STATE` (x_pred, the delay line, q, w_pred); ``meas``, ``ref``,
``out`` as in :mod:`controllers.kernel` (out[0] u, out[1] the feedback part, out[2] the
feedforward part, out[6] e_p, out[7] the integral).
"""

from __future__ import annotations

import numba

from bws_mj.record import Record, field

#: The longest delay line the records hold [periods].
MAX_DELAY = 8
_X = "x = [phi, x_w, phi', x_w'] (rad, m, rad/s, m/s)"
_W = "w = [z, z', z''] (m, m/s, m/s^2)"
#: The LQG law's configuration (one design, :class:`controllers.lqg.LqgDesign`).
CONFIG = Record("lqg controller configuration", (
    field("delay_periods", "periods", "N, the delay periods the design holds (<= MAX_DELAY)"),
    field("dt", "s", "control period T"),
    field("u_max", "N m", "torque bound with conditional integration (0: none)"),
    field("k_l", "N/m", "rope stiffness k_l (the force from x_w and z)"),
    field("phi", "-", f"Phi, the sampled plant x[k+1] = Phi x + ... on {_X}", (4, 4)),
    field("gam", "per N m", "Gam, the plant's input column of the torque", 4),
    field("pw", "-", f"Pw, the torso state {_W} into the plant", (4, 3)),
    field("sd", "-", "Sd, the torso model w[k+1] = Sd w", (3, 3)),
    field("lw", "-", "Lw, the torso filter's gain on the z innovation", 3),
    field("lx", "-", "Lx, the observer's gain on [theta_a, theta_a', F + k_l z_hat]", (4, 3)),
    field("kx", "N m per unit of x", "Kx, the LQR gain on x_pred", 4),
    field("kd", "-", "the LQR gain on the delay line d (N of MAX_DELAY used)", MAX_DELAY),
    field("kq", "N m/(N s)", "Kq, the LQR gain on the integral q"),
    field("gv", "N m per unit of [w; ref]", "Gv, the feedforward of [w; F_ref, F_ref', F_ref'']",
          6),
))
#: The LQG law's state between periods.
STATE = Record("lqg controller state", (
    field("x_pred", "rad, m, rad/s, m/s", f"the observer's prediction of {_X}", 4),
    field("delay", "N m", "the delay line d: the torques computed, newest first", MAX_DELAY),
    field("q", "N s", "q, the integral of the force error"),
    field("w_pred", "m, m/s, m/s^2", f"the torso filter's prediction of {_W}", 3),
))


@numba.njit(cache=True)
def lqg_step(cfg, state, t, meas, ref, out):  # pragma: no cover - compiled
    """Computes the torque [N m] of one period and advances the state (module docstring)."""
    c = cfg[0]
    s = state[0]
    n = int(c.delay_periods)
    dt = c.dt
    umax = c.u_max
    kl = c.k_l
    # 1. torso filter
    wp0, wp1, wp2 = s.w_pred[0], s.w_pred[1], s.w_pred[2]
    inn_z = meas[4] - wp0
    w0 = wp0 + c.lw[0] * inn_z
    w1 = wp1 + c.lw[1] * inn_z
    w2 = wp2 + c.lw[2] * inn_z
    # 2. plant observer
    xp0, xp1, xp2, xp3 = s.x_pred[0], s.x_pred[1], s.x_pred[2], s.x_pred[3]
    i0 = meas[0] - xp0
    i1 = meas[1] - xp2
    i2 = meas[2] + kl * w0 - 2.0 * kl * xp1
    lx = c.lx
    x0 = xp0 + lx[0, 0] * i0 + lx[0, 1] * i1 + lx[0, 2] * i2
    x1 = xp1 + lx[1, 0] * i0 + lx[1, 1] * i1 + lx[1, 2] * i2
    x2 = xp2 + lx[2, 0] * i0 + lx[2, 1] * i1 + lx[2, 2] * i2
    x3 = xp3 + lx[3, 0] * i0 + lx[3, 1] * i1 + lx[3, 2] * i2
    # 3. the law
    fb = (c.kx[0] * x0 + c.kx[1] * x1 + c.kx[2] * x2 + c.kx[3] * x3)
    d = s.delay
    for i in range(n):
        fb += c.kd[i] * d[i]
    q = s.q
    fb += c.kq * q
    gv = c.gv
    ff = (gv[0] * w0 + gv[1] * w1 + gv[2] * w2
          + gv[3] * ref[0] + gv[4] * ref[1] + gv[5] * ref[2])
    u_lin = ff - fb
    u = u_lin
    clipped = False
    if umax > 0.0 and abs(u) > umax:
        u = umax if u > 0.0 else -umax
        clipped = True
    # 4. conditional integration
    e_p = ref[0] - meas[2]
    dq = dt * e_p
    if not clipped or (-c.kq * dq) * u_lin < 0.0:
        s.q = q + dq
    # 5. predictions; the plant's input is the oldest held torque (or u without delay)
    u_act = d[n - 1] if n > 0 else u
    for i in range(n - 1, 0, -1):
        d[i] = d[i - 1]
    if n > 0:
        d[0] = u
    phi, pw, sd = c.phi, c.pw, c.sd
    for i in range(4):
        s.x_pred[i] = (phi[i, 0] * x0 + phi[i, 1] * x1 + phi[i, 2] * x2 + phi[i, 3] * x3
                       + c.gam[i] * u_act
                       + pw[i, 0] * w0 + pw[i, 1] * w1
                       + pw[i, 2] * w2)
    for i in range(3):
        s.w_pred[i] = sd[i, 0] * w0 + sd[i, 1] * w1 + sd[i, 2] * w2
    out[0] = u
    out[1] = -fb
    out[2] = ff
    out[3] = 0.0
    out[4] = 0.0
    out[5] = 0.0
    out[6] = e_p
    out[7] = s.q
    out[8] = x2
    out[9] = 0.0
    return u
