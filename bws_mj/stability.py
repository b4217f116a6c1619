"""Returns stability figures of the closed loop: continuous eigenvalues and the sampled map.

Continuous time (Section 5.1 made numeric): the model-based law (A6)-(A8) on the lumped
plant (1) is linear in x = [phi, x_w, phi', x_w', theta_ad] (theta_ad'' is the time
derivative of the set velocity (A7) along the plant, an analytic chain rule, so it is no
state). :func:`continuous_matrix` assembles A_cl from the plant matrices;
:func:`closed_loop_rhs` is an independent scalar implementation (task-coordinate plant
(A5), the control law written out, theta_ad'' by a directional difference) used to check
it by finite differences.

Sampled (as implemented): the exact ZOH plant and the controller's own discrete steps of
:mod:`controllers.kernel` are linear in z = [phi, x_w, phi', x_w', theta_ad,
theta_ad'(k-1), extra controller states] once the references and the torso motion are
zero. Its one-period map is assembled column by column from the very code the simulations
run (the figures describe the implementation); the adaptive law with its estimates frozen.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.linalg

from bws_mj.errors import ScenarioError
from bws_mj.loop.sampled_map import SampledMap, StateMap, at_rest, sampled_map as linearise
from bws_mj.params import DEFAULTS, ParamSet
from bws_mj.plants.lumped import Discretization, lumped_step, rhs, rhs_task, state_space
from bws_mj.scenarios import SV_MASK_Z, reference, torso
from controllers import Controller, kernel, make_controller
from controllers.paper import PaperController

#: Rates [Hz] searched for the minimum stable control rate.
RATE_SEARCH_HZ = (DEFAULTS.linearise.rate_search_low_hz, DEFAULTS.linearise.rate_search_high_hz)
#: Default rate = the smallest of 1, 2, 5 x 10^n Hz at or above this factor x the minimum.
DEFAULT_RATE_MARGIN = DEFAULTS.design_targets.rate_margin
N_Z = 6
#: Size of the state perturbations of the sampled map ([linearise]: its reason).
SAMPLED_PERTURBATION = DEFAULTS.linearise.lumped_perturbation
CONTINUOUS_LABELS = ("phi_rad", "x_w_m", "phi_dot_rad_per_s", "x_w_dot_m_per_s", "theta_ad_rad")
SAMPLED_LABELS = CONTINUOUS_LABELS + ("theta_ad_dot_prev_rad_per_s",)
#: Controllers this module can build by name (the paper's two and the force-integral one).
ANALYSABLE = ("model-based", "adaptive", "force-integral", "adaptive-force-integral")

#: What the analysis takes: a name of ANALYSABLE or a factory of a controller of the
#: paper's structure (the sampled map reads its kernel arrays cfg and state).
ControllerSpec = str | Callable[[ParamSet, float], PaperController]


def build_controller(controller: ControllerSpec, params: ParamSet, period_s: float) -> PaperController:
    """Returns a controller from a name of ANALYSABLE or a factory(params, period_s)."""
    ctrl: Controller
    if callable(controller):
        ctrl = controller(params, period_s)
    elif controller in ANALYSABLE:
        ctrl = make_controller(controller, params, period_s)
    else:
        raise ScenarioError(f"unknown controller {controller!r}; valid: {', '.join(ANALYSABLE)}")
    if not isinstance(ctrl, PaperController):
        raise ScenarioError(
            f"the sampled-loop analysis needs a controller of the paper's structure; got {ctrl.name}"
        )
    return ctrl


def _controller_a(params: ParamSet, controller: str, estimates: np.ndarray | None) -> np.ndarray:
    if estimates is not None:
        return np.asarray(estimates, float)
    a = params.device.a_vector()
    if controller == "adaptive":
        return a * params.adaptation.initial_estimate_ratio
    return a


# --------------------------------------------------------------------------- continuous


def continuous_matrix(
    params: ParamSet, controller: str = "model-based", estimates: np.ndarray | None = None
) -> np.ndarray:
    """Returns A_cl (5x5) of x' = A_cl x for x = CONTINUOUS_LABELS (references, torso zero).

    Implements the plant (1) with u of (A6), (A8), the set velocity (A7) and
    theta_ad'' = d/dt (A7) by the chain rule. The controller uses ``estimates`` (8,) for a
    (default: nominal a; a_hat(0) for "adaptive", frozen); "force-integral" is covered by
    the sampled analysis only.
    """
    if controller not in ("model-based", "adaptive"):
        raise ScenarioError(
            f"continuous eigenvalues are built for model-based and adaptive, not {controller!r}"
        )
    dev, g = params.device, params.gains
    a1, a2, a3, a4, a5, a6, a7, _a8 = _controller_a(params, controller, estimates)
    r, kl = dev.r_m_per_rad, dev.rope_stiffness_n_per_m
    la, lp, kda, kdp = g.lambda_a, g.lambda_p, g.k_da, g.k_dp
    A, Bu, _ = state_space(dev)
    n = 5
    E = np.eye(n)
    th_a, dth_a, th_ad = E[0], E[2], E[4]
    th_p, dth_p = 2 * kl * E[1], 2 * kl * E[3]
    ddth_p = np.zeros(n)
    ddth_p[:4] = 2 * kl * A[3]  # Bu[3] = 0: the force acceleration does not see u
    # (A2), (A4) with zero references: e_p = -theta_p.
    e_p, de_p, dde_p = -th_p, -dth_p, -ddth_p
    s_p, ds_p = de_p + lp * e_p, dde_p + lp * de_p
    dv_p, ddv_p = lp * de_p, lp * dde_p
    # (A7) and its derivative along the trajectory.
    c = 1.0 / (a4 * r)
    dth_ad = c * (0.5 * a2 * dv_p + 0.5 * a5 * dth_p - a6 * r * th_a
                  + (0.5 * a7 + 2.0) * th_p + kdp * s_p)
    ddth_ad = c * (0.5 * a2 * ddv_p + 0.5 * a5 * ddth_p - a6 * r * dth_a
                   + (0.5 * a7 + 2.0) * dth_p + kdp * ds_p)
    e_a, de_a = th_ad - th_a, dth_ad - dth_a
    s_a, dv_a = de_a + la * e_a, ddth_ad + la * de_a
    u = (kda * s_a + a1 * dv_a + a3 * dth_a + a4 * r * r * dth_a - 0.5 * a5 * r * dth_p
         + a6 * r * r * th_a - 0.5 * a7 * r * th_p)
    Acl = np.zeros((n, n))
    Acl[:4, :4] = A
    Acl[:4] += np.outer(Bu, u)
    Acl[4] = dth_ad
    return Acl


def closed_loop_rhs(
    t: float,
    x: np.ndarray,
    params: ParamSet,
    *,
    sv: np.ndarray | None = None,
    estimates: np.ndarray | None = None,
) -> np.ndarray:
    """Returns x' (5,) of the continuous model-based closed loop for x = CONTINUOUS_LABELS.

    An implementation independent of :func:`continuous_matrix`: the plant is
    :func:`bws_mj.plants.lumped.rhs` (Eq. (1)), the law is (A1)-(A8) written out on the task
    coordinates of (15), and theta_ad'' is the central difference of (A7) along the flow
    of (A5) (exact for this affine map up to the reference's curvature). ``sv`` is a
    scenario vector (references, torso motion and its mask); None: all zero.
    """
    dev, g = params.device, params.gains
    a = _controller_a(params, "model-based", estimates)
    r, kl = dev.r_m_per_rad, dev.rope_stiffness_n_per_m
    zp, ref = np.zeros(3), np.zeros(3)
    mask = np.zeros(3)
    if sv is not None:
        torso(t, sv, zp)
        reference(t, sv, ref)
        mask = sv[SV_MASK_Z : SV_MASK_Z + 3]

    def set_velocity(th_a: float, th_p: float, dth_p: float, tt: float) -> float:
        rf = np.zeros(3)
        zz = np.zeros(3)
        if sv is not None:
            reference(tt, sv, rf)
            torso(tt, sv, zz)
        zm = mask * zz
        e_p, de_p = rf[0] - th_p, rf[1] - dth_p
        s_p, dv_p = de_p + g.lambda_p * e_p, rf[2] + g.lambda_p * de_p
        return (0.5 * a[1] * dv_p + 0.5 * a[4] * dth_p - a[5] * r * th_a
                + (0.5 * a[6] + 2.0) * th_p + 0.5 * a[7] * zm[2] + 0.5 * a[3] * zm[1]
                + 0.5 * a[5] * zm[0] + g.k_dp * s_p) / (a[3] * r)

    xt = np.array([x[0], kl * (2 * x[1] - zp[0]), x[2], kl * (2 * x[3] - zp[1])])
    flow = rhs_task(t, xt, 0.0, (zp[0], zp[1], zp[2]), dev)  # theta_p'' does not depend on u
    h = 1e-7
    dth_ad = set_velocity(xt[0], xt[1], xt[3], t)
    ddth_ad = (
        set_velocity(xt[0] + h * flow[0], xt[1] + h * flow[1], xt[3] + h * flow[3], t + h)
        - set_velocity(xt[0] - h * flow[0], xt[1] - h * flow[1], xt[3] - h * flow[3], t - h)
    ) / (2 * h)
    zm = mask * zp
    e_a, de_a = x[4] - xt[0], dth_ad - xt[2]
    s_a, dv_a = de_a + g.lambda_a * e_a, ddth_ad + g.lambda_a * de_a
    u = (g.k_da * s_a + a[0] * dv_a + a[2] * xt[2] + a[3] * r * (r * xt[2] - 0.5 * zm[1])
         - 0.5 * a[4] * r * xt[3] + a[5] * r * (r * xt[0] - 0.5 * zm[0]) - 0.5 * a[6] * r * xt[1])
    out = np.empty(5)
    out[:4] = rhs(t, np.asarray(x[:4], float), u, zp[0], dev)
    out[4] = dth_ad
    return out


def finite_difference_jacobian(
    f: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, scales: np.ndarray
) -> np.ndarray:
    """Returns the central-difference Jacobian of f at x0 with steps ``scales`` per state."""
    n = len(x0)
    J = np.zeros((n, n))
    for i in range(n):
        d = np.zeros(n)
        d[i] = scales[i]
        J[:, i] = (f(x0 + d) - f(x0 - d)) / (2 * scales[i])
    return J


def modal_table(eigenvalues: np.ndarray) -> list[dict[str, float]]:
    """Returns one row per eigenvalue (1/s): real, imag, |lambda|, frequency [Hz], damping."""
    rows = []
    for lam in sorted(np.asarray(eigenvalues, complex), key=lambda v: (abs(v), v.imag)):
        wn = abs(lam)
        rows.append({
            "real_per_s": float(lam.real),
            "imag_rad_per_s": float(lam.imag),
            "natural_frequency_rad_per_s": float(wn),
            "frequency_hz": float(wn / (2 * math.pi)),
            "damped_frequency_hz": float(abs(lam.imag) / (2 * math.pi)),
            "damping_ratio": float(-lam.real / wn) if wn > 0 else 1.0,
        })
    return rows


def continuous_eigenvalues(
    params: ParamSet, controller: str = "model-based", estimates: np.ndarray | None = None
) -> np.ndarray:
    """Returns the eigenvalues [1/s] of A_cl (scipy.linalg.eigvals on continuous_matrix)."""
    return scipy.linalg.eigvals(continuous_matrix(params, controller, estimates))


def predicted_continuous_poles(params: ParamSet) -> dict[str, float]:
    """Returns the poles [1/s] the error dynamics predict for the exact-model law.

    With the model exact, the active error obeys a1 s_a' = -K_Da s_a (poles -K_Da/a1 and
    -Lambda_a); the passive one (a2/2) s_p' = -K_Dp s_p + a4 r (theta_ad' - theta_a')
    (poles -2 K_Dp/a2, -Lambda_p); the remaining zero dynamics is the spring-damper
    relaxation theta_a' = -(a6/a4) theta_a + ... (pole -k_s/b_s). The loop is triangular,
    so these are its eigenvalues.
    """
    a = params.device.a_vector()
    g = params.gains
    return {
        "active_velocity_-K_Da/a1": -g.k_da / a[0],
        "active_position_-Lambda_a": -g.lambda_a,
        "passive_rate_-2K_Dp/a2": -2.0 * g.k_dp / a[1],
        "passive_force_-Lambda_p": -g.lambda_p,
        "zero_dynamics_-k_s/b_s": -a[5] / a[3],
    }


# --------------------------------------------------------------------------- sampled


def _frozen_controller(controller: ControllerSpec, params: ParamSet, dt: float,
                       estimates: np.ndarray | None) -> tuple[Any, list[int]]:
    """Returns (controller, extra): the controller of a sampled map, its adaptation frozen at
    ``estimates`` (an adaptive one without them: at its initial estimates), and the indices
    of its state beyond the paper kernel's that the map carries (none for a force integral
    of zero gain, which acts on nothing: the paper's map)."""
    ctrl = build_controller(controller, params, dt)
    if estimates is not None:
        ctrl.cfg["adaptive"] = 0.0  # freeze: use the given estimates as nominal
        ctrl.cfg["a"][0] = estimates
    elif ctrl.adaptive:
        ctrl.cfg["adaptive"] = 0.0
        ctrl.cfg["a"][0] = ctrl.initial_estimates()
    names = tuple(ctrl.state.dtype.names or ())
    extra = [names.index(n) for n in names if n not in kernel.STATE.names]  # beyond the paper's
    if getattr(ctrl, "lambda_i_per_s2", None) == 0.0:
        extra = []
    return ctrl, extra


def _load_controller_state(ctrl: Any, extra: list[int], zc: np.ndarray) -> None:
    """Sets the controller's state of a sampled map from zc = [theta_ad, theta_ad' of the
    previous period, the extra entries]: the rest zero, initialised."""
    st = ctrl.state[0]
    ctrl.state[...] = 0
    st["theta_ad"] = zc[0]
    st["theta_ad_dot_prev"] = zc[1]
    st["initialised"] = 1.0
    for j, k in enumerate(extra):
        st[k] = zc[2 + j]


def _controller_state(ctrl: Any, extra: list[int]) -> np.ndarray:
    """Returns the controller's state of a sampled map, as :func:`_load_controller_state`
    takes it."""
    st = ctrl.state[0]
    return np.array([st["theta_ad"], st["theta_ad_dot_prev"], *(st[k] for k in extra)])


def sampled_map(
    params: ParamSet,
    controller: ControllerSpec,
    rate_hz: float,
    estimates: np.ndarray | None = None,
    *,
    measurement_delay: bool = False,
) -> np.ndarray:
    """Returns the one-period map of the sampled closed loop at ``rate_hz``.

    Shape (6, 6) for the paper's controllers, (6 + extra, 6 + extra) for a controller
    whose state has entries beyond the paper kernel's (e.g. the force integral), plus 4
    with ``measurement_delay`` (the controller sees the previous period's [theta_a,
    theta_a', F, F'], as the MuJoCo plant's measurement-delay effect does).
    """
    dt = 1.0 / rate_hz
    ctrl, extra = _frozen_controller(controller, params, dt, estimates)
    disc = Discretization.of(params.device, dt)
    kl = params.device.rope_stiffness_n_per_m
    n_c = N_Z + len(extra)
    n = n_c + (4 if measurement_delay else 0)
    ref = np.zeros(3)
    meas = np.zeros(7)
    J = np.zeros((n, n))
    # Columns from perturbations of SAMPLED_PERTURBATION (the map is linear, so J is exact
    # up to rounding), small enough that no torque bound of the controller is reached.
    eps = SAMPLED_PERTURBATION
    for i in range(n):
        z = np.zeros(n)
        z[i] = eps
        x = z[:4].copy()
        _load_controller_state(ctrl, extra, z[4:n_c])
        now = np.array([x[0], x[2], kl * 2.0 * x[1], kl * 2.0 * x[3]])
        meas[:4] = z[n_c:] if measurement_delay else now
        u = ctrl.step(0.0, meas, ref)  # the law is time-invariant
        lumped_step(disc.Phi, disc.Gu, disc.Gz, disc.Gs, x, u, 0.0, 0.0)
        J[:4, i] = x
        J[4:n_c, i] = _controller_state(ctrl, extra)
        if measurement_delay:
            J[n_c:, i] = now
    return J / eps


def sampled_eigenvalues(
    params: ParamSet, controller: ControllerSpec, rate_hz: float, *, measurement_delay: bool = False
) -> np.ndarray:
    """Returns the eigenvalues of :func:`sampled_map` (|z| < 1: stable)."""
    return np.linalg.eigvals(
        sampled_map(params, controller, rate_hz, measurement_delay=measurement_delay)
    )


def spectral_radius(
    params: ParamSet, controller: ControllerSpec, rate_hz: float, *, measurement_delay: bool = False
) -> float:
    """Returns the spectral radius of the sampled closed loop (< 1: stable)."""
    return float(np.max(np.abs(
        sampled_eigenvalues(params, controller, rate_hz, measurement_delay=measurement_delay)
    )))


def is_stable(params: ParamSet, controller: ControllerSpec, rate_hz: float) -> bool:
    """Returns True when the sampled closed loop at ``rate_hz`` is asymptotically stable."""
    return spectral_radius(params, controller, rate_hz) < 1.0


def stable_rate_bracket(
    params: ParamSet, controller: ControllerSpec = "model-based", *, rel_tol: float = 1e-3
) -> tuple[float, float]:
    """Returns (unstable_hz, stable_hz): a bracket of the minimum stable rate, ratio <= 1+rel_tol.

    Bisection in log(rate) between RATE_SEARCH_HZ, assuming one crossing (checked at both
    ends); unstable_hz is 0 when the loop is stable at the lowest searched rate.
    """
    lo, hi = RATE_SEARCH_HZ
    if not is_stable(params, controller, hi):
        raise ScenarioError(
            f"the sampled loop is unstable even at {hi:g} Hz for these gains; "
            "no control rate in the searched range stabilises it"
        )
    if is_stable(params, controller, lo):
        return 0.0, lo
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        if is_stable(params, controller, mid):
            hi = mid
        else:
            lo = mid
    return lo, hi


def minimum_stable_rate_hz(
    params: ParamSet, controller: ControllerSpec = "model-based", *, rel_tol: float = 1e-3
) -> float:
    """Returns the lowest control rate [Hz] above which the sampled loop is stable.

    The upper end of :func:`stable_rate_bracket` (a stable rate).
    """
    return stable_rate_bracket(params, controller, rel_tol=rel_tol)[1]


def rate_for_radius(
    params: ParamSet, controller: ControllerSpec, radius: float, *, rel_tol: float = 1e-3
) -> float:
    """Returns the lowest rate [Hz] (within rel_tol) whose spectral radius is <= ``radius``.

    Searches upward from the minimum stable rate; assumes the radius falls with the rate
    there (true for the gain sets of this project).
    """
    lo = minimum_stable_rate_hz(params, controller)
    hi = lo
    while spectral_radius(params, controller, hi) > radius:
        hi *= 2.0
        if hi > RATE_SEARCH_HZ[1]:
            raise ScenarioError(f"no rate up to {RATE_SEARCH_HZ[1]:g} Hz reaches radius {radius}")
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        if spectral_radius(params, controller, mid) <= radius:
            hi = mid
        else:
            lo = mid
    return hi


def _nice_at_or_above(x: float) -> float:
    e = math.floor(math.log10(x))
    for m in (1.0, 2.0, 5.0, 10.0):
        v = m * 10.0**e
        if v >= x * (1 - 1e-12):
            return v
    return 10.0 ** (e + 1)


_DEFAULT_CACHE: dict[tuple, float] = {}


def default_control_rate_hz(params: ParamSet, controller: str = "model-based") -> float:
    """Returns the default rate: a round rate >= DEFAULT_RATE_MARGIN x the minimum stable one.

    The minimum is taken over both controllers (the adaptive one linearised at a_hat(0)),
    so that one default serves every run of a gain set.
    """
    key = (repr(params.device), repr(params.gains), repr(params.adaptation))
    if key not in _DEFAULT_CACHE:
        fmin = max(minimum_stable_rate_hz(params, c) for c in ("model-based", "adaptive"))
        _DEFAULT_CACHE[key] = _nice_at_or_above(DEFAULT_RATE_MARGIN * fmin)
    return _DEFAULT_CACHE[key]


def equivalent_continuous(eigenvalues_z: np.ndarray, rate_hz: float) -> np.ndarray:
    """Returns log(z) * rate [1/s]: the continuous poles a sampled eigenvalue stands for."""
    z = np.asarray(eigenvalues_z, complex)
    with np.errstate(divide="ignore"):
        return np.log(z) * rate_hz


# ---- the MuJoCo plant's sampled loop (issue 16: gain sets on the sectioned rope) -----------
#: Base step of :func:`mujoco_map`'s central differences, in each state entry's own scale
#: (bws_mj.loop.sampled_map), around rest (the rope two-sided, the map linear; the solver
#: run to rounding). A torque bound that clips (1e-5 and beyond) ends the linear map.
MUJOCO_PERTURBATION = DEFAULTS.linearise.mujoco_perturbation


def mujoco_state_map(params: ParamSet, controller: ControllerSpec, rate_hz: float,
                     plant_options: dict | None = None, estimates: np.ndarray | None = None, *,
                     controller_params: ParamSet | None = None) -> StateMap:
    """Returns the one-period map (:class:`bws_mj.loop.sampled_map.StateMap`) of the MuJoCo
    plant with ``plant_options`` (the rope made two-sided, so that rest is a linear
    operating point) and the controller frozen (:func:`sampled_map`), at rest, between two
    periods: one period is the plant's own measure/advance and the controller's step.
    ``controller_params`` builds the controller from other parameters than the plant's
    (e.g. its k_l against a rope of another stiffness)."""
    # Here, not at the top: it loads mujoco, which importing this module does not.
    from bws_mj.plants.mujoco.plant import MujocoPlant

    dt = 1.0 / rate_hz
    plant = MujocoPlant(params, dt, **{**(plant_options or {}), "rope_slack": False})
    m = plant.model
    # The ball screw's equality is solved to rounding: a finite solver tolerance would
    # answer tiny perturbations with its own error (MUJOCO_PERTURBATION).
    m.opt.tolerance = 0.0
    m.opt.iterations = max(int(m.opt.iterations), 200)
    ctrl, extra = _frozen_controller(controller, controller_params or params, dt, estimates)
    _load_controller_state(ctrl, extra, np.zeros(2 + len(extra)))  # at rest, initialised
    return at_rest(plant, ctrl)


def mujoco_map(params: ParamSet, controller: ControllerSpec, rate_hz: float,
               plant_options: dict | None = None, estimates: np.ndarray | None = None, *,
               controller_params: ParamSet | None = None, perturbation: float | None = None,
               check: bool = True) -> SampledMap:
    """Returns the sampled closed loop's map of :func:`mujoco_state_map` on the state the
    snapshot holds (MuJoCo's joints, the plant's own state, the controller's), steps scaled
    to each entry, with its conditioning (``check``; :mod:`bws_mj.loop.sampled_map`).
    ``perturbation``: the base step (default MUJOCO_PERTURBATION)."""
    sm = mujoco_state_map(params, controller, rate_hz, plant_options, estimates,
                          controller_params=controller_params)
    eps = MUJOCO_PERTURBATION if perturbation is None else perturbation
    return linearise(sm, eps, check=check)


def sampled_map_mujoco(params: ParamSet, controller: ControllerSpec, rate_hz: float,
                       plant_options: dict | None = None, estimates: np.ndarray | None = None,
                       *, controller_params: ParamSet | None = None,
                       perturbation: float | None = None) -> tuple[np.ndarray, list[str]]:
    """Returns (J, labels) of :func:`mujoco_map` (without its conditioning check)."""
    sm = mujoco_map(params, controller, rate_hz, plant_options, estimates,
                    controller_params=controller_params, perturbation=perturbation, check=False)
    return sm.J, sm.labels


def spectral_radius_mujoco(params: ParamSet, controller: ControllerSpec, rate_hz: float,
                           plant_options: dict | None = None, *,
                           controller_params: ParamSet | None = None,
                           perturbation: float | None = None) -> float:
    """Returns the spectral radius of :func:`mujoco_map` (< 1: stable)."""
    return mujoco_map(params, controller, rate_hz, plant_options,
                      controller_params=controller_params, perturbation=perturbation,
                      check=False).radius
