"""Returns the cascade controller (beyond the paper): a PI force loop around a proportional
motor-velocity loop, a notch at the device's resonance and a feedforward of z' from a
filtered difference of the z samples (what a fieldbus drive runs at 1 kHz with one period
of delay; see docs/guide/cascade.md and :mod:`controllers.kernel_cascade`).

The gains come from ``[cascade]`` (``bws_mj.params.cascade.CascadeGains``, designed by
``analysis.cascade_design``); the notch's centre is computed from ``[device]`` (the
fastest mode of Eq. (1)), so another device gets its own notch without a typed-in number.
"""

from __future__ import annotations

import math

import numpy as np

from bws_mj.errors import ParameterError
from bws_mj.params import ParamSet
from bws_mj.params.cascade import (
    check_notch_below_nyquist,
    device_resonance_rad_per_s,
    force_per_motor_angle,
)
from controllers import kernel_cascade as kc
from controllers.base import Controller, ControllerKernel
from controllers.registry import register


@register
class CascadeController(Controller):
    """Returns u of :mod:`controllers.kernel_cascade` with the gains of ``params.cascade``.

    ``torque_limit_nm`` [N m] overrides ``params.cascade.torque_limit_nm`` (0: no bound);
    the bound comes with conditional-integration anti-windup.
    """

    name = "cascade"
    adaptive = False

    def __init__(self, params: ParamSet, period_s: float, torque_limit_nm: float | None = None):
        super().__init__(params, period_s)
        g, dev = params.cascade, params.device
        umax = g.torque_limit_nm if torque_limit_nm is None else torque_limit_nm
        if not (isinstance(umax, (int, float)) and math.isfinite(umax) and umax >= 0.0):
            raise ParameterError(
                f"cascade.torque_limit_nm must be a finite number >= 0 [N m] (0: no bound), "
                f"got {umax!r}"
            )
        self.notch_rad_per_s = device_resonance_rad_per_s(dev)
        check_notch_below_nyquist(self.notch_rad_per_s, self.period_s)
        self.torque_limit_nm = float(umax)
        self.cfg = kc.make_cfg(
            dt=self.period_s,
            kv=g.velocity_gain_nms_per_rad,
            kp=g.force_gain_rad_per_ns,
            ki=g.force_integral_gain_rad_per_ns2,
            k_f=force_per_motor_angle(dev),
            r=dev.r_m_per_rad,
            filter_pole=math.exp(-self.period_s / g.torso_filter_s),
            notch=kc.notch_coefficients(self.notch_rad_per_s, g.notch_depth, g.notch_width,
                                        self.period_s),
            umax=self.torque_limit_nm,
            inertia=dev.rotor_inertia_kgm2,
            accel_pole=math.exp(-self.period_s / g.accel_filter_s),
        )
        self.state = kc.STATE.new()
        self._estimates = dev.a_vector()
        self.reset()

    def reset(self) -> None:
        """Returns the controller to t = 0: integral, filters and notch at rest."""
        super().reset()
        self.state[...] = 0

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Returns the live state: the record (1,) of the integral, the filters, the notch."""
        return {"state": self.state}

    def kernel(self) -> ControllerKernel:
        """Returns the cascade kernel on this controller's arrays."""
        return ControllerKernel(kc.cascade_step, (self.cfg, self.state))

    def step(self, t: float, meas: np.ndarray, ref: np.ndarray) -> float:
        """Returns the motor torque [N m] for one control period and advances the state."""
        return float(kc.cascade_step(self.cfg, self.state, float(t), np.asarray(meas, float),
                                     np.asarray(ref, float), self.out))

    def estimate_view(self) -> np.ndarray:
        """Returns the nominal a (8,): the cascade estimates nothing (logged as a_hat)."""
        return self._estimates
