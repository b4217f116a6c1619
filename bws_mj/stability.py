"""Returns stability figures of the sampled closed loop (model-based law on the lumped plant).

The closed loop as implemented (exact ZOH plant, the controller's own discrete steps of
:mod:`controllers.kernel`) is linear in z = [phi, x_w, phi', x_w', theta_ad,
theta_ad'(k-1)] once the references and the torso motion are set to zero. Its one-period
map is assembled column by column from the very code the simulations run, so the
figures here describe the implementation, not an idealisation of it. The adaptive law is
linearised with its estimates frozen (at a_hat(0) unless given).
"""

from __future__ import annotations

import math

import numpy as np

from bws_mj.lumped import Discretization, lumped_step
from bws_mj.params import ParamSet
from controllers import kernel
from controllers.base import make_controller

#: Rates [Hz] searched for the minimum stable control rate.
RATE_SEARCH_HZ = (10.0, 1.0e8)
#: Default rate = the smallest of 1, 2, 5 x 10^n Hz at or above this factor x the minimum.
DEFAULT_RATE_MARGIN = 2.0
N_Z = 6


def sampled_map(
    params: ParamSet, controller: str, rate_hz: float, estimates: np.ndarray | None = None
) -> np.ndarray:
    """Returns the 6x6 one-period map of the sampled closed loop at ``rate_hz``."""
    dt = 1.0 / rate_hz
    ctrl = make_controller(controller, params, dt)
    disc = Discretization.of(params.device, dt)
    kl = params.device.rope_stiffness_n_per_m
    if estimates is not None:
        if ctrl.adaptive:
            ctrl.cfg[kernel.C_ADAPTIVE] = 0.0  # freeze: use the given estimates as nominal
        ctrl.cfg[kernel.C_A : kernel.C_A + 8] = estimates
    elif ctrl.adaptive:
        ctrl.cfg[kernel.C_ADAPTIVE] = 0.0
        ctrl.cfg[kernel.C_A : kernel.C_A + 8] = ctrl.initial_estimates()
    ref = np.zeros(3)
    meas = np.zeros(7)
    J = np.zeros((N_Z, N_Z))
    for i in range(N_Z):
        z = np.zeros(N_Z)
        z[i] = 1.0
        x = z[:4].copy()
        ctrl.state[:] = 0.0
        ctrl.state[kernel.S_THAD] = z[4]
        ctrl.state[kernel.S_THAD_DOT_PREV] = z[5]
        ctrl.state[kernel.S_INIT] = 1.0
        meas[0], meas[1] = x[0], x[2]
        meas[2], meas[3] = kl * 2.0 * x[1], kl * 2.0 * x[3]
        u = kernel.control_step(ctrl.cfg, ctrl.state, meas, ref, ctrl.out)
        lumped_step(disc.Phi, disc.Gu, disc.Gz, disc.Gs, x, u, 0.0, 0.0)
        J[:4, i] = x
        J[4, i] = ctrl.state[kernel.S_THAD]
        J[5, i] = ctrl.state[kernel.S_THAD_DOT_PREV]
    return J


def spectral_radius(params: ParamSet, controller: str, rate_hz: float) -> float:
    """Returns the spectral radius of the sampled closed loop (< 1: stable)."""
    return float(np.max(np.abs(np.linalg.eigvals(sampled_map(params, controller, rate_hz)))))


def is_stable(params: ParamSet, controller: str, rate_hz: float) -> bool:
    """Returns True when the sampled closed loop at ``rate_hz`` is asymptotically stable."""
    return spectral_radius(params, controller, rate_hz) < 1.0


def minimum_stable_rate_hz(
    params: ParamSet, controller: str = "model-based", *, rel_tol: float = 1e-3
) -> float:
    """Returns the lowest control rate [Hz] above which the sampled loop is stable.

    Bisection in log(rate) between RATE_SEARCH_HZ, assuming one crossing (checked at both
    ends). Returns the upper end of the final bracket (a stable rate).
    """
    lo, hi = RATE_SEARCH_HZ
    if not is_stable(params, controller, hi):
        raise ValueError(f"the sampled loop is unstable even at {hi:g} Hz for these gains")
    if is_stable(params, controller, lo):
        return lo
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        if is_stable(params, controller, mid):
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
