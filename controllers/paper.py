"""Returns the law shared by the paper's controllers: Eqs. (A1)-(A11) on one compiled kernel."""

from __future__ import annotations

import numpy as np

from bws_mj.params import ADAPTATION_LAWS, ParamSet
from controllers import kernel
from controllers.base import Controller, ControllerKernel


class PaperController(Controller):
    """Returns a controller of the paper's structure, stepping :func:`kernel.control_step`.

    The records ``cfg`` (:data:`kernel.CONFIG`) and ``state`` (:data:`kernel.STATE`), arrays
    (1,), are what compiled loops pass to the kernel (:meth:`kernel`); subclasses choose the
    adaptive flag and the initial estimates.
    """

    def __init__(self, params: ParamSet, period_s: float):
        super().__init__(params, period_s)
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
            law=ADAPTATION_LAWS.index(ad.law),
            box=ad.box(dev.a_vector()),
            prior=self.initial_estimates(),
            sigma=ad.sigma_per_s,
            nu=ad.e_mod_s_per_n,
            dead_zone=ad.dead_zone_n,
        )
        self.state = kernel.STATE.new()
        self.reset()

    def initial_estimates(self) -> np.ndarray:
        """Returns a_hat(0), shape (8,)."""
        return self.params.device.a_vector() * self.params.adaptation.initial_estimate_ratio

    def reset(self) -> None:
        """Returns the controller to t = 0: theta_ad = 0 and a_hat = a_hat(0)."""
        super().reset()
        self.state[...] = 0
        self.state["a_hat"][0] = self.initial_estimates()

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Returns the live state: the record (1,) of theta_ad, theta_ad', the flag, a_hat."""
        return {"state": self.state}

    def kernel(self) -> ControllerKernel:
        """Returns the paper kernel on this controller's arrays."""
        return ControllerKernel(kernel.paper_step, (self.cfg, self.state))

    def step(self, t: float, meas: np.ndarray, ref: np.ndarray) -> float:
        """Returns the motor torque [N m] for one control period and advances the state."""
        k = self.kernel()
        cfg, state = k.args
        return float(k.step(cfg, state, float(t), np.asarray(meas, float), np.asarray(ref, float),
                            self.out))

    def estimate_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Returns the bounds the adaptation law keeps a_hat within (:func:`kernel.adapt`):
        the projection box with law = projection, the a_hat_4 floor with projection on;
        None for a law without any (or a controller that does not adapt)."""
        if not self.adaptive:
            return None
        lo, hi = np.full(8, -np.inf), np.full(8, np.inf)
        c = self.cfg[0]
        if int(c["law"]) == kernel.LAW_PROJECTION:
            lo = c["box_lo"].copy()
            hi = c["box_hi"].copy()
        if c["projection"] != 0.0:
            lo[3] = max(lo[3], c["a4_min"])
        if not (np.isfinite(lo).any() or np.isfinite(hi).any()):
            return None
        return lo, hi

    def estimate_view(self) -> np.ndarray:
        """Returns the live a_hat (8,) in the kernel state (a(0) for the model-based law)."""
        return self.state["a_hat"][0]

    @property
    def estimates(self) -> np.ndarray:
        """Returns the current a_hat (8,) (the nominal a for the model-based controller)."""
        if self.adaptive:
            return self.state["a_hat"][0].copy()
        return self.cfg["a"][0].copy()
