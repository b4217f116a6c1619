"""Returns the compiled step of the force-integral controller (beyond the paper, issue 7).

The paper's force loop is proportional: with partial compensation the unknown torso terms
d = a8/2 z'' + a4/2 z' of the passive equation (row 2 of Eq. (26)) leave a force error of
about |d| / (K_Dp |j w + Lambda_p|), and a sampled loop bounds K_Dp Lambda_p (see
``analysis.gain_design``). The smallest change that removes this limit adds one integral
of the force error to the generalized error of the passive part:

    s_p = e_p' + Lambda_p e_p + Lambda_i integral(e_p) dt,
    v_p' = theta_pd'' + Lambda_p e_p' + Lambda_i e_p,

everything else being (A1)-(A10) unchanged. It is implemented by running the paper's own
kernel :func:`controllers.kernel.control_step` on a shifted reference,
theta_pd -> theta_pd + (Lambda_i / Lambda_p) I and theta_pd'' -> theta_pd'' + Lambda_i e_p,
which yields exactly the s_p and v_p' above. With Lambda_i = 0 it is the paper's
model-based (or adaptive) law bit for bit.

Optional torque bound (u_max > 0): the torque is clipped at +-u_max and, while it is,
neither theta_ad nor the force integral is advanced (conditional-integration
anti-windup). Without it a clipped servo lets theta_ad run away from theta_a during the
300 N start and the loop never recovers (MuJoCo plant, torque-limit effect).

Records: ``cfg`` (1,) of :data:`CONFIG`, the paper kernel's configuration fields
(:data:`controllers.kernel.CONFIG`) and ``lambda_i`` [1/s^2], ``u_max`` [N m] (0: no bound);
``state`` (1,) of :data:`STATE`, the paper kernel's state fields and ``force_integral``
I [N s]; ``meas``, ``ref`` and ``out`` as in :mod:`controllers.kernel` (``out[6]`` is the
true force error e_p, not the shifted one). The paper's law runs on these records by field
name (:func:`controllers.kernel.paper_law`).
"""

from __future__ import annotations

import numba
import numpy as np

from bws_mj.record import Record, field
from controllers import kernel

#: The force-integral law's configuration: the paper kernel's, then its own fields.
CONFIG = Record("force-integral controller configuration", kernel.CONFIG_FIELDS + (
    field("lambda_i", "1/s^2", "integral gain Lambda_i of the force error"),
    field("u_max", "N m", "torque bound with conditional integration (0: none)"),
))
#: The force-integral law's state: the paper kernel's, then the integral.
STATE = Record("force-integral controller state", kernel.STATE_FIELDS + (
    field("force_integral", "N s", "I, the integral of the force error e_p"),
))


@numba.njit(cache=True)
def control_step_fi(cfg, state, t, meas, ref, out):  # pragma: no cover - compiled
    """Computes the motor torque [N m] of the force-integral law and advances its state.

    The integral is advanced by forward Euler, I[k+1] = I[k] + dt e_p[k], like theta_ad;
    with the torque bound active (|u| > u_max) u is clipped and theta_ad and I hold (and
    so do the estimates of the adaptive variant: no adaptation on a torque not applied).
    """
    c = cfg[0]
    s = state[0]
    li = c.lambda_i
    lp = c.lambda_p
    dt = c.dt
    integral = s.force_integral
    th_ad = s.theta_ad
    e_p = ref[0] - meas[2]
    shifted = np.empty(3)
    shifted[0] = ref[0] + (li / lp) * integral
    shifted[1] = ref[1]
    shifted[2] = ref[2] + li * e_p
    adaptive = c.adaptive != 0.0
    if adaptive:  # kept, so that the estimates too hold while the torque is clipped
        a_hat = s.a_hat.copy()
    u = kernel.paper_law(c, s, meas, shifted, out)
    out[6] = e_p
    umax = c.u_max
    if umax > 0.0 and abs(u) > umax:
        u = umax if u > 0.0 else -umax
        out[0] = u
        s.theta_ad = th_ad
        if adaptive:
            s.a_hat[:] = a_hat
        return u
    s.force_integral = integral + dt * e_p
    return u


#: The controller-kernel name of the force-integral law.
force_integral_step = control_step_fi
