"""Returns the controller interface shared by both controllers."""

from __future__ import annotations

import numpy as np

from bws_mj.errors import ScenarioError
from bws_mj.params import ParamSet
from controllers import kernel

CONTROLLERS = ("model-based", "adaptive")
#: Every controller `make_controller` builds: the paper's two and the force-integral one of
#: issue 7 (beyond the paper; the paper's reproductions use CONTROLLERS only).
ALL_CONTROLLERS = CONTROLLERS + ("force-integral",)


class Controller:
    """Returns a sampled controller: ``reset()`` then ``step(meas, ref)`` -> torque [N m].

    ``meas`` (7,): theta_a [rad], theta_a' [rad/s], theta_p [N], theta_p' [N/s], z [m],
    z' [m/s], z'' [m/s^2]; ``ref`` (3,): set force [N] and its two derivatives.
    The arrays ``cfg`` and ``state`` are what compiled loops pass to
    :func:`controllers.kernel.control_step`; ``out`` holds the last step's parts.
    """

    name = "base"
    adaptive = False
    #: True when step() is exactly kernel.control_step on (cfg, state): compiled loops may
    #: then call the kernel directly. Python-only controllers set it False.
    compiled = True

    def __init__(self, params: ParamSet, period_s: float):
        if not (period_s > 0 and np.isfinite(period_s)):
            raise ScenarioError(f"control period must be a finite number of seconds > 0, got {period_s!r}")
        self.params = params
        self.period_s = float(period_s)
        g, ad, dev = params.gains, params.adaptation, params.device
        self.cfg = kernel.make_cfg(
            r=dev.r_m_per_rad,
            a=dev.a_vector(),
            lambda_a=g.lambda_a,
            lambda_p=g.lambda_p,
            k_da=g.k_da,
            k_dp=g.k_dp,
            dt=self.period_s,
            gamma=ad.gamma(),
            adaptive=self.adaptive,
            projection=ad.projection,
            a4_min=ad.a4_min_ns_per_m,
        )
        self.state = np.zeros(kernel.ST_SIZE)
        self.out = np.zeros(kernel.OUT_SIZE)
        self.reset()

    def initial_estimates(self) -> np.ndarray:
        """Returns a_hat(0), shape (8,)."""
        return self.params.device.a_vector() * self.params.adaptation.initial_estimate_ratio

    def reset(self) -> None:
        """Returns the controller to t = 0: theta_ad = 0 and a_hat = a_hat(0)."""
        self.state[:] = 0.0
        self.state[kernel.S_AHAT : kernel.S_AHAT + 8] = self.initial_estimates()
        self.out[:] = 0.0

    def step(self, meas: np.ndarray, ref: np.ndarray) -> float:
        """Returns the motor torque [N m] for one control period and advances the state."""
        return float(
            kernel.control_step(
                self.cfg, self.state, np.asarray(meas, float), np.asarray(ref, float), self.out
            )
        )

    @property
    def estimates(self) -> np.ndarray:
        """Returns the current a_hat (8,) (the nominal a for the model-based controller)."""
        if self.adaptive:
            return self.state[kernel.S_AHAT : kernel.S_AHAT + 8].copy()
        return self.cfg[kernel.C_A : kernel.C_A + 8].copy()


def make_controller(name: str, params: ParamSet, period_s: float) -> Controller:
    """Returns the controller called ``name`` ("model-based" or "adaptive")."""
    from controllers.adaptive import AdaptiveController
    from controllers.model_based import ModelBasedController

    if name == "model-based":
        return ModelBasedController(params, period_s)
    if name == "adaptive":
        return AdaptiveController(params, period_s)
    if name == "force-integral":
        from controllers.force_integral import ForceIntegralController

        return ForceIntegralController(params, period_s)
    raise ScenarioError(f"unknown controller {name!r}; valid: {', '.join(ALL_CONTROLLERS)}")
