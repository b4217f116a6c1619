"""Returns the compiled step of the cascade controller (beyond the paper).

One control period k at period T, from the measurement (theta_a, theta_a', F, F', z, ...)
and the reference (F_d, F_d', F_d''):

    F_n       = N(q) F                                          (notch, a biquad)
    e_F       = F_d - F_n
    z'_hat    = a z'_hat[k-1] + (1 - a) (z[k] - z[k-1]) / T,    a = exp(-T / tau)
    z''_hat   = b z''_hat[k-1] + (1 - b) (z'_hat[k] - z'_hat[k-1]) / T,  b = exp(-T / tau_a)
    w_ff      = F_d' / k_F + z'_hat / (2 r)
    w_ref     = K_p e_F + K_i I + w_ff
    u         = K_v (w_ref - theta_a') + I_Z (F_d'' / k_F + z''_hat / (2 r)) + 2 r F_d
    I[k+1]    = I[k] + T e_F                                    (conditional, see below)

The notch sits on the force measurement: the force loop does not excite the device's
resonance, and the velocity loop keeps its phase. The torque feedforward I_Z w_ff' is what
the rotor needs to follow w_ff without a velocity error (its torso part from z'_hat through
a second, slower filter tau_a: a difference of a difference amplifies the torso sensor's
noise); 2 r F_d is the static torque of the set force. F' and z', z'' of the measurement
are not used: the velocity loop damps the force loop, and the torso speed comes from the z
samples alone (partial compensation measures z only; with z = 0, compensation none, the
feedforward is 0). At the first period
z[k-1] is taken as z[k] (no speed from a start) and the notch starts at rest at F[0].

Anti-windup (u_max > 0): u is clipped at +-u_max and, while it is, the integral advances
only where e_F drives u back inside (conditional integration).

Records: ``cfg`` (1,) of :data:`CONFIG`, ``state`` (1,) of :data:`STATE`; ``meas``, ``ref``
and ``out`` as in :mod:`controllers.kernel`. ``out``: [0] u, [1] u_fb, [2] u_ff,
[3] w_ref - theta_a' (rad/s), [6] e_F, [8] w_ref; the rest 0 (the cascade has no s_p, e_a,
motor-angle or acceleration reference; its integral is the state's ``integral``).
"""

from __future__ import annotations

import numba
import numpy as np

from bws_mj.record import Record, field

#: The cascade's configuration (:func:`make_cfg` writes it).
CONFIG = Record("cascade controller configuration", (
    field("dt", "s", "control period T"),
    field("kv", "N m s/rad", "K_v, the velocity loop's gain"),
    field("kp", "rad/(N s)", "K_p, the force loop's proportional gain"),
    field("ki", "rad/(N s^2)", "K_i, the force loop's integral gain"),
    field("inv_kf", "rad/N", "1 / k_F, the motor angle per newton of rope force"),
    field("inv_2r", "rad/m", "1 / (2 r)"),
    field("two_r", "m/rad", "2 r, the static torque per newton of set force"),
    field("filter_pole", "-", "a = exp(-T / tau), the z' filter's pole"),
    field("notch_b", "-", "the notch's numerator b0, b1, b2", 3),
    field("notch_a", "-", "the notch's denominator a1, a2 (a0 = 1)", 2),
    field("u_max", "N m", "torque bound with conditional integration (0: none)"),
    field("inertia", "kg m^2", "I_Z, the rotor inertia of the torque feedforward"),
    field("accel_pole", "-", "b = exp(-T / tau_a), the z'' filter's pole"),
))
#: The cascade's state between periods.
STATE = Record("cascade controller state", (
    field("integral", "N s", "I, the integral of the force error e_F"),
    field("z_prev", "m", "z of the previous period"),
    field("z_dot", "m/s", "z'_hat, the filtered difference of z"),
    field("notch_mem", "N", "the notch biquad's two memories (transposed direct form II)", 2),
    field("initialised", "flag", "1 after the first period"),
    field("z_ddot", "m/s^2", "z''_hat, the filtered difference of z'_hat"),
))


def make_cfg(*, dt: float, kv: float, kp: float, ki: float, k_f: float, r: float,
             filter_pole: float, notch: tuple[float, float, float, float, float],
             umax: float, inertia: float, accel_pole: float) -> np.ndarray:
    """Returns the kernel's configuration record (1,) of :data:`CONFIG`."""
    cfg = CONFIG.new()
    c = cfg[0]
    c["dt"], c["kv"], c["kp"], c["ki"] = dt, kv, kp, ki
    c["inv_kf"], c["inv_2r"], c["two_r"] = 1.0 / k_f, 1.0 / (2.0 * r), 2.0 * r
    c["filter_pole"] = filter_pole
    c["notch_b"] = notch[:3]
    c["notch_a"] = notch[3:]
    c["u_max"] = umax
    c["inertia"] = inertia
    c["accel_pole"] = accel_pole
    return cfg


@numba.njit(cache=True)
def cascade_step(cfg, state, t, meas, ref, out):  # pragma: no cover - compiled
    """Computes the motor torque [N m] of the cascade and advances its state."""
    c = cfg[0]
    s = state[0]
    dt = c.dt
    f = meas[2]
    z = meas[4]
    nb, na, mem = c.notch_b, c.notch_a, s.notch_mem
    b0 = nb[0]
    if s.initialised == 0.0:  # start at rest at the first samples
        s.z_prev = z
        mem[0] = (1.0 - b0) * f
        mem[1] = (nb[2] - na[1]) * f
        s.initialised = 1.0
    f_n = b0 * f + mem[0]
    mem[0] = nb[1] * f - na[0] * f_n + mem[1]
    mem[1] = nb[2] * f - na[1] * f_n
    e = ref[0] - f_n
    a = c.filter_pole
    vf = a * s.z_dot + (1.0 - a) * (z - s.z_prev) / dt
    aa = c.accel_pole
    acc = aa * s.z_ddot + (1.0 - aa) * (vf - s.z_dot) / dt
    s.z_prev = z
    s.z_dot = vf
    s.z_ddot = acc
    w_ff = c.inv_kf * ref[1] + c.inv_2r * vf
    integral = c.ki * s.integral
    w_ref = c.kp * e + integral + w_ff
    u_fb = c.kv * (w_ref - meas[1])
    u_ff = c.two_r * ref[0] + c.inertia * (c.inv_kf * ref[2] + c.inv_2r * acc)
    u = u_fb + u_ff
    umax = c.u_max
    integrate = True
    if umax > 0.0 and abs(u) > umax:
        if u > 0.0:
            integrate = e < 0.0
            u = umax
        else:
            integrate = e > 0.0
            u = -umax
    if integrate:
        s.integral += dt * e
    out[0] = u
    out[1] = u_fb
    out[2] = u_ff
    out[3] = w_ref - meas[1]
    out[4] = 0.0
    out[5] = 0.0
    out[6] = e
    out[7] = 0.0
    out[8] = w_ref
    out[9] = 0.0
    return u


def notch_coefficients(omega: float, depth: float, width: float, dt: float) -> tuple[
        float, float, float, float, float]:
    """Returns (b0, b1, b2, a1, a2) of the discrete notch N(q) = (b0 + b1 q^-1 + b2 q^-2) /
    (1 + a1 q^-1 + a2 q^-2): the Tustin transform, prewarped at ``omega`` [rad/s], of
    (s^2 + 2 depth omega s + omega^2) / (s^2 + 2 width omega s + omega^2). Its gain is 1 at
    0 and at Nyquist, depth / width at omega exactly (the prewarp keeps the centre)."""
    c = omega / np.tan(0.5 * omega * dt)

    def quad(zeta: float) -> tuple[float, float, float]:
        return (c * c + 2.0 * zeta * omega * c + omega * omega, 2.0 * (omega * omega - c * c),
                c * c - 2.0 * zeta * omega * c + omega * omega)

    n0, n1, n2 = quad(depth)
    d0, d1, d2 = quad(width)
    return n0 / d0, n1 / d0, n2 / d0, d1 / d0, d2 / d0
