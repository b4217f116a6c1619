"""Returns the compiled control step shared by both controllers of the paper.

One numba function implements Eqs. (A1)-(A11) so that the same arithmetic runs from
Python (:meth:`controllers.base.Controller.step`), inside the compiled lumped loop, and
inside a MuJoCo control callback. Its inputs:

``cfg`` (1,) of :data:`CONFIG` (the configuration: gains, nominal a, the adaptation law and
    its settings; written by :func:`make_cfg`, read-only to the kernel).
``state`` (1,) of :data:`STATE` (theta_ad, theta_ad' of the previous step, the initialised
    flag, a_hat; the controller's whole state between periods).
``meas`` (7,): theta_a [rad], theta_a' [rad/s], theta_p [N], theta_p' [N/s],
    z [m], z' [m/s], z'' [m/s^2] (zeros where the variant does not know them).
``ref`` (3,): theta_pd [N], theta_pd' [N/s], theta_pd'' [N/s^2].
``out`` (OUT_SIZE,): see OUT_LABELS.

Discrete choices (the paper gives the continuous laws only):
- theta_ad is integrated by forward Euler: theta_ad[k+1] = theta_ad[k] + dt theta_ad'[k].
- theta_ad'' is the backward difference (theta_ad'[k] - theta_ad'[k-1]) / dt, taken as 0
  at the first step (otherwise the initial 300 N error gives an infinite spike).
- a_hat is integrated by forward Euler from the rates of (A11), modified by the chosen
  robust law (:func:`adapt`; docs/robust_adaptation.md).
"""

from __future__ import annotations

import numba
import numpy as np

from bws_mj.params import ADAPTATION_LAWS
from bws_mj.record import Record, field
from bws_mj.signals import CONTROL_OUT

#: Codes of the adaptation laws (CONFIG ``law``): their places in ADAPTATION_LAWS, by name.
LAW_PAPER = ADAPTATION_LAWS.index("paper")
LAW_PROJECTION = ADAPTATION_LAWS.index("projection")
LAW_SIGMA = ADAPTATION_LAWS.index("sigma")
LAW_EMOD = ADAPTATION_LAWS.index("e-mod")
LAW_DEADZONE = ADAPTATION_LAWS.index("dead-zone")
_A = "the units of a_i, Eq. (33)"

#: The configuration of :func:`control_step` (:func:`make_cfg` writes it).
CONFIG_FIELDS = (
    field("r", "m/rad", "pulley radius r (device.r_m_per_rad)"),
    field("a", _A, "nominal parameters a of Eq. (33) (the model-based law's)", 8),
    field("lambda_a", "1/s", "Lambda_a of (A3), gains.lambda_a"),
    field("lambda_p", "1/s", "Lambda_p of (A4), gains.lambda_p"),
    field("k_da", "N m s/rad", "K_Da of (A6), gains.k_da"),
    field("k_dp", "s", "K_Dp of (A7), gains.k_dp"),
    field("dt", "s", "control period T"),
    field("gamma", "-", "adaptation gains gamma_1..gamma_8 of (A11), Table 1", 8),
    field("adaptive", "flag", "1: a_hat from (A11) in place of the nominal a"),
    field("projection", "flag", "1: a_hat_4 kept >= a4_min"),
    field("a4_min", "N s/m", "floor of a_hat_4 (A9 divides by it)"),
    field("law", "code", "adaptation law, LAW_* (bws_mj.params.ADAPTATION_LAWS)"),
    field("box_lo", _A, "projection box low (law projection)", 8),
    field("box_hi", _A, "projection box high (law projection)", 8),
    field("prior", _A, "a_hat(0), the prior the leakage laws pull towards", 8),
    field("sigma", "1/s", "sigma-modification leakage (law sigma)"),
    field("nu", "s/N", "e-modification gain (law e-mod)"),
    field("dead_zone", "N", "no adaptation while |e_p| < dead_zone (law dead-zone)"),
)
CONFIG = Record("paper controller configuration", CONFIG_FIELDS)
#: The state of :func:`control_step` between periods.
STATE_FIELDS = (
    field("theta_ad", "rad", "motor-angle reference theta_ad (forward Euler of theta_ad')"),
    field("theta_ad_dot_prev", "rad/s", "theta_ad' of the previous period (for theta_ad'')"),
    field("initialised", "flag", "1 after the first period"),
    field("a_hat", _A, "estimates a_hat of (A11) (the adaptive law's)", 8),
)
STATE = Record("paper controller state", STATE_FIELDS)

OUT_LABELS = CONTROL_OUT  # the names of out's slots, in bws_mj.signals
OUT_SIZE = len(OUT_LABELS)


@numba.njit(cache=True)
def increments(g, dt, r, s_a, s_p, dv_a, dv_p, th_a, dth_a, th_p, dth_p, z, dz,
               ddz):  # pragma: no cover - compiled
    """Returns the 8 forward-Euler steps dt gamma_i rho_i of (A11) as a tuple, where rho is
    the regressor of (A8)/(A10) times the composite errors s_a, s_p (with g = 1, dt = 1:
    rho). The products are taken in the order the published law was first coded (bit for
    bit); a tuple, not an array, so that no period allocates memory."""
    w = r * s_a - s_p
    return (
        dt * g[0] * dv_a * s_a,
        dt * g[1] * 0.5 * dv_p * s_p,
        dt * g[2] * dth_a * s_a,
        dt * g[3] * w * (r * dth_a - 0.5 * dz),
        dt * g[4] * (-w) * 0.5 * dth_p,
        dt * g[5] * w * (r * th_a - 0.5 * z),
        dt * g[6] * (-w) * 0.5 * th_p,
        dt * g[7] * 0.5 * ddz * s_p,
    )


@numba.njit(inline="always")  # inlined: typed for the record of each caller (no subtyping)
def adapt(c, s, r, dt, s_a, s_p, e_p, dv_a, dv_p, th_a, dth_a, th_p, dth_p, z, dz,
          ddz):  # pragma: no cover - compiled
    """Advances s.a_hat one period by the adaptation law c.law (forward Euler); ``c``, ``s``:
    records of :data:`CONFIG` and :data:`STATE` (or of a record with their fields).

    paper: a_hat' = Gamma rho, (A11) exactly. projection: the same step, then each a_hat_i
    clipped into its box [lo_i, hi_i] (for a diagonal Gamma the Gamma^-1-weighted projection
    onto a box is this clip). sigma: a_hat' = Gamma rho - sigma (a_hat - a_hat(0)).
    e-mod: a_hat' = Gamma rho - nu |s_p| (a_hat - a_hat(0)). dead-zone: no step while
    |e_p| < d0. The floor a_hat_4 >= a4_min (c.projection) applies to every law.
    """
    law = int(c.law)
    if law == LAW_DEADZONE and abs(e_p) < c.dead_zone:
        return
    inc = increments(c.gamma, dt, r, s_a, s_p, dv_a, dv_p, th_a, dth_a, th_p, dth_p, z, dz, ddz)
    ah = s.a_hat
    if law == LAW_PAPER or law == LAW_DEADZONE:  # straight-line: the published law's cost
        ah[0] += inc[0]
        ah[1] += inc[1]
        ah[2] += inc[2]
        ah[3] += inc[3]
        ah[4] += inc[4]
        ah[5] += inc[5]
        ah[6] += inc[6]
        ah[7] += inc[7]
        if c.projection != 0.0 and ah[3] < c.a4_min:
            ah[3] = c.a4_min
        return
    leak = 0.0
    if law == LAW_SIGMA:
        leak = c.sigma
    elif law == LAW_EMOD:
        leak = c.nu * abs(s_p)
    for i in range(8):
        step = inc[i]
        if leak != 0.0:
            step -= dt * leak * (ah[i] - c.prior[i])
        ah[i] += step
        if law == LAW_PROJECTION:
            ah[i] = min(max(ah[i], c.box_lo[i]), c.box_hi[i])
    if c.projection != 0.0 and ah[3] < c.a4_min:
        ah[3] = c.a4_min


@numba.njit(inline="always")
def _set_velocity(a, r, kdp, dv_p, th_a, th_p, dth_p, z, dz, ddz, s_p):  # pragma: no cover
    """Returns theta_ad' of (A7) / (A9) for the parameters a (8,)."""
    return (
        0.5 * a[1] * dv_p
        + 0.5 * a[4] * dth_p
        - a[5] * r * th_a
        + (0.5 * a[6] + 2.0) * th_p
        + 0.5 * a[7] * ddz
        + 0.5 * a[3] * dz
        + 0.5 * a[5] * z
        + kdp * s_p
    ) / (a[3] * r)


@numba.njit(inline="always")
def _compensation(a, r, dv_a, th_a, dth_a, th_p, dth_p, z, dz):  # pragma: no cover - compiled
    """Returns the compensation u_comp of (A8)/(A10) for the parameters a (8,)."""
    return (
        a[0] * dv_a
        + a[2] * dth_a
        + a[3] * r * (r * dth_a - 0.5 * dz)
        - 0.5 * a[4] * r * dth_p
        + a[5] * r * (r * th_a - 0.5 * z)
        - 0.5 * a[6] * r * th_p
    )


@numba.njit(inline="always")
def _write_out(out, u, u_pd, u_comp, s_a, s_p, e_a, e_p, th_ad, dth_ad,
               ddth_ad):  # pragma: no cover - compiled
    """Writes the parts of one period into ``out`` (OUT_LABELS)."""
    out[0] = u
    out[1] = u_pd
    out[2] = u_comp
    out[3] = s_a
    out[4] = s_p
    out[5] = e_a
    out[6] = e_p
    out[7] = th_ad
    out[8] = dth_ad
    out[9] = ddth_ad


@numba.njit(inline="always")  # inlined: typed for the record of each caller (no subtyping)
def paper_law(c, s, meas, ref, out):  # pragma: no cover - compiled
    """Computes the motor torque of Eqs. (A1)-(A10) on the records ``c`` (configuration) and
    ``s`` (state, updated), writes out. Model-based (c.adaptive == 0) uses the nominal a;
    adaptive uses a_hat and integrates (A11) (a_hat_4 clipped at the floor when projection
    is on)."""
    r = c.r
    dt = c.dt
    adaptive = c.adaptive != 0.0
    a = s.a_hat if adaptive else c.a
    th_a, dth_a, th_p, dth_p = meas[0], meas[1], meas[2], meas[3]
    z, dz, ddz = meas[4], meas[5], meas[6]

    # Passive part: (A2), (A4) with v_p = theta_pd' + Lambda_p e_p
    # (docs/paper_notes.md: A4 misprint).
    e_p = ref[0] - th_p
    de_p = ref[1] - dth_p
    s_p = de_p + c.lambda_p * e_p
    dv_p = ref[2] + c.lambda_p * de_p

    # Set velocity of the active part: (A7) / (A9).
    dth_ad = _set_velocity(a, r, c.k_dp, dv_p, th_a, th_p, dth_p, z, dz, ddz, s_p)
    if s.initialised == 0.0:
        s.theta_ad_dot_prev = dth_ad
        s.initialised = 1.0
    ddth_ad = (dth_ad - s.theta_ad_dot_prev) / dt
    th_ad = s.theta_ad

    # Active part: (A1), (A3) with v_a = theta_ad' + Lambda_a e_a.
    e_a = th_ad - th_a
    de_a = dth_ad - dth_a
    s_a = de_a + c.lambda_a * e_a
    dv_a = ddth_ad + c.lambda_a * de_a

    # (A6) PD and (A8)/(A10) compensation.
    u_pd = c.k_da * s_a
    u_comp = _compensation(a, r, dv_a, th_a, dth_a, th_p, dth_p, z, dz)
    u = u_pd + u_comp

    if adaptive:
        adapt(c, s, r, dt, s_a, s_p, e_p, dv_a, dv_p, th_a, dth_a, th_p, dth_p, z, dz, ddz)

    s.theta_ad = th_ad + dt * dth_ad
    s.theta_ad_dot_prev = dth_ad
    _write_out(out, u, u_pd, u_comp, s_a, s_p, e_a, e_p, th_ad, dth_ad, ddth_ad)
    return u


@numba.njit(cache=True)
def control_step(cfg, state, t, meas, ref, out):  # pragma: no cover - compiled
    """Computes the motor torque of Eqs. (A1)-(A10) (:func:`paper_law`) on ``cfg[0]`` and
    ``state[0]`` (arrays (1,) of :data:`CONFIG` and :data:`STATE`), updates the state,
    writes out. t [s] is the time of the period (the controller-kernel signature; the
    paper's law is time-invariant and does not read it)."""
    return paper_law(cfg[0], state[0], meas, ref, out)


#: The controller-kernel name of the paper's law (:class:`controllers.base.ControllerKernel`).
paper_step = control_step


def make_cfg(
    *,
    r: float,
    a: np.ndarray,
    lambda_a: float,
    lambda_p: float,
    k_da: float,
    k_dp: float,
    dt: float,
    gamma: np.ndarray,
    adaptive: bool,
    projection: bool,
    a4_min: float,
    law: int = LAW_PAPER,
    box: tuple[np.ndarray, np.ndarray] | None = None,
    prior: np.ndarray | None = None,
    sigma: float = 0.0,
    nu: float = 0.0,
    dead_zone: float = 0.0,
) -> np.ndarray:
    """Returns the configuration record (1,) of :data:`CONFIG` for :func:`control_step`
    (``box`` (low, high) and ``prior`` a_hat(0), shape (8,) each, for the robust laws of
    :func:`adapt`)."""
    cfg = CONFIG.new()
    c = cfg[0]
    c["r"] = r
    c["a"] = a
    c["lambda_a"], c["lambda_p"], c["k_da"], c["k_dp"], c["dt"] = lambda_a, lambda_p, k_da, k_dp, dt
    c["gamma"] = gamma
    c["adaptive"] = 1.0 if adaptive else 0.0
    c["projection"] = 1.0 if projection else 0.0
    c["a4_min"] = a4_min
    c["law"] = law
    lo, hi = box if box is not None else (np.full(8, -np.inf), np.full(8, np.inf))
    c["box_lo"] = lo
    c["box_hi"] = hi
    c["prior"] = a if prior is None else prior
    c["sigma"], c["nu"], c["dead_zone"] = sigma, nu, dead_zone
    return cfg
