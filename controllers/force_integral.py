"""Returns the force-integral controller: the model-based law plus one force-error integral.

Beyond the paper (issue 7): it exists because at 1 kHz no gains of the paper's structure
keep the force error <= 15 N with partial compensation and a spectral-radius margin of
0.98 (see ``analysis.gain_design``). The paper's controllers stay as published.
"""

from __future__ import annotations

import numpy as np

from bws_mj.errors import ParameterError
from bws_mj.params import ParamSet
from controllers import kernel, kernel_force_integral
from controllers.base import ControllerKernel
from controllers.paper import PaperController
from controllers.registry import register


@register
class ForceIntegralController(PaperController):
    """Returns u of (A6)-(A8) with s_p = e_p' + Lambda_p e_p + Lambda_i int(e_p) dt.

    ``lambda_i_per_s2`` [1/s^2] is the integral gain (0 gives the model-based law exactly);
    None reads ``params.gains.lambda_i_per_s2`` if that field exists, else 0.
    ``torque_limit_nm`` [N m] bounds the torque with conditional-integration anti-windup
    (see :mod:`controllers.kernel_force_integral`); None or 0: no bound.
    """

    name = "force-integral"
    adaptive = False

    def __init__(self, params: ParamSet, period_s: float, lambda_i_per_s2: float | None = None,
                 torque_limit_nm: float | None = None):
        if lambda_i_per_s2 is None:
            lambda_i_per_s2 = float(getattr(params.gains, "lambda_i_per_s2", 0.0))
        if not (np.isfinite(lambda_i_per_s2) and lambda_i_per_s2 >= 0.0):
            raise ParameterError(
                f"force_integral.lambda_i_per_s2 must be a finite number >= 0 [1/s^2], "
                f"got {lambda_i_per_s2!r}"
            )
        if torque_limit_nm is None:
            torque_limit_nm = float(getattr(params.gains, "torque_limit_nm", 0.0))
        umax = float(torque_limit_nm)
        if not (np.isfinite(umax) and umax >= 0.0):
            raise ParameterError(
                f"force_integral.torque_limit_nm must be a finite number >= 0 [N m] (0: no bound), "
                f"got {torque_limit_nm!r}"
            )
        self.lambda_i_per_s2 = float(lambda_i_per_s2)
        self.torque_limit_nm = umax
        super().__init__(params, period_s)
        paper_cfg = self.cfg
        self.cfg = kernel_force_integral.CONFIG.new()
        for name in kernel.CONFIG.names:
            self.cfg[name] = paper_cfg[name]
        self.cfg["lambda_i"] = self.lambda_i_per_s2
        self.cfg["u_max"] = umax
        self.state = kernel_force_integral.STATE.new()
        self.reset()

    def initial_estimates(self) -> np.ndarray:
        """Returns the nominal a (the law is model-based)."""
        return self.params.device.a_vector()

    def kernel(self) -> ControllerKernel:
        """Returns the force-integral kernel on this controller's arrays."""
        return ControllerKernel(kernel_force_integral.force_integral_step, (self.cfg, self.state))


@register
class AdaptiveForceIntegralController(ForceIntegralController):
    """Returns the force-integral law with the paper's adaptation: a_hat from (A11) (or the
    robust law of ``adaptation.law``) in place of the nominal a.

    Beyond the paper (issue 15): the force integral only shifts the passive reference
    (theta_pd + Lambda_i/Lambda_p int e_p), so the regressor Y_a and the rates of (A11) are
    the paper's with that reference, and the boundedness argument of
    docs/robust_adaptation.md carries over with s_p the force-integral composite error.
    While the torque bound clips u the estimates hold with theta_ad and the integral.
    """

    name = "adaptive-force-integral"
    adaptive = True

    def initial_estimates(self) -> np.ndarray:
        """Returns a_hat(0) = adaptation.initial_estimate_ratio * a."""
        return PaperController.initial_estimates(self)
