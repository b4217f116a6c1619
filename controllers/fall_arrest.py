"""Returns a fall-arrest supervisor around any controller (beyond the paper, Section 9).

The paper's controllers hold the set force whatever the torso does, so a patient whose
legs give way is lowered at (m g - F) / m until something else stops the fall (Fig. 17).
Clinical devices lock the rope after a set downward travel (Andago: 7 cm by default,
``safety.fall_threshold_m``). This supervisor must keep the whole drop below the gait path
within that travel, with the device's own measurements. It estimates the harness height
from the motor angle and the rope force,

    z_est = 2 r phi - F c,   c = 4 / k_s + 1 / k_l      (statics of Eq. (1): x_w = r phi - 2F/k_s),

and its speed v = dz_est/dt (difference over ``speed_window_s``). Until it trips, the inner
controller's torque passes through unchanged.

Why not a drop below a slow baseline (the first design): the drop is the sum of

1. the trip distance below the gait path. A baseline low-passed over seconds is the gait's
   mean height, so at a trough the harness is already ~1.76 a (2.7 cm at 1.2 m/s) below it,
   and a 7 cm trip leaves nothing for 2. and 3.;
2. the stopping distance: locked at speed v, the patient swings on the compliance c with
   amplitude v sqrt(m c) (m = 75 kg: 5.6 cm per m/s);
3. the stretch under the patient's weight: (m g - F) c = 1.8 cm from 300 N to 736 N, and,
   as a step load, twice that at the first swing;

and the gait path goes on rising after the lock (the patient hangs while the path of (101)
runs over its peak to peak, up to 5.5 cm at 1.2 m/s). So the trip must come within a few
millimetres of the gait's own envelope, and the lock must take 3. out.

**Detector** (armed ``arm_time_s`` after the start, once the set force is taken up; learnt
online from z_est, nothing of the gait is given to it): over the last ``gait_window_s``
(longer than one stride), ending ``learn_delay_s`` before now (longer than the legs take to
give way, so that a fall is not learnt as gait), it keeps the gait's
largest downward speed v_g and lowest height z_low. It trips on either of

- **speed**: -v > v_g (1 + ``speed_margin``) + ``speed_noise_m_per_s`` for
  ``trip_persistence_s``. A periodic gait never exceeds its own largest downward speed
  (3 a w for (101)); a fall adds up to (m g - F)/m = 5.8 m/s^2 to it (less as the inner
  controller raises the force) and crosses the margin within 0.08-0.25 s for most falls of
  the study (median 0.16 s; measured, see README).
  Until the first window is learnt, v_g is ``prior_downward_speed_m_per_s`` (3 a w of the
  fastest gait of the study).
- **sink**: z_est < z_low - ``sink_margin_m``, where z_low may follow a falling trough no
  faster than ``sink_rate_m_per_s``: a sink too slow for the speed criterion is caught
  1 cm below the gait's trough.

**Lock** (latched): the motor is held by a stiff PD at its angle at the trip plus a reel-in
of the stretch that the patient's weight will add, (m g - F_trip) c / (2 r) of motor angle
(m = ``patient_mass_kg``, never negative), ramped in over one period of the patient on the
rope, 2 pi sqrt(m c) = 0.35 s: a linear ramp over a whole natural period leaves no residual
swing from the reel-in itself, so it neither yanks the rope slack nor lets the step load
stretch it twice. What is left is the swing of the speed at the trip, v sqrt(m c).

Measured on studies/fall_arrest.toml (200 points, 2 kHz): no trip on the 100 normal gaits;
the 100 falls are locked 0.08-0.58 s after the legs begin to give way, never slack, and
drop 1.3-7.6 cm below the gait path (median 3.5 cm): within the 7 cm for 96, not for 4 falls
of 1.14-1.2 m/s gaits (7.0-7.6 cm). There the budget is short by the physics above: with
4.9-5.5 cm of gait peak to peak only 1.5-2.1 cm remain for the trip and the swing.

Feedback locks (holding z_est, or damping its speed through the motor) were tried first and
diverged within milliseconds: the motor acts through the springs on a force it also reads,
a non-collocated loop; the open-loop reel-in has no such loop.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from bws_mj.params import ParamSet
from controllers.base import Controller
from controllers.registry import make_controller


class FallArrestController(Controller):
    """Returns the inner controller's torque, or a motor hold once a fall is detected.

    ``tripped_at_s`` is the time of the lock (None while walking) and ``tripped_by`` the
    criterion ("speed" or "sink"). The logged parts: out[1] (PD part) holds the lock torque
    once locked.
    """

    def __init__(self, params: ParamSet, period_s: float, inner: str | Controller = "model-based"):
        self.inner = inner if isinstance(inner, Controller) else make_controller(inner, params, period_s)
        self.name = f"{self.inner.name}+fall-arrest"
        self.adaptive = self.inner.adaptive
        super().__init__(params, period_s)
        # Share the inner controller's arrays so that logs show its state and estimates.
        self.out = self.inner.out
        dev, sp = params.device, params.safety
        self._r = dev.r_m_per_rad
        self._compliance = 4.0 / dev.spring_stiffness_n_per_m + 1.0 / dev.rope_stiffness_n_per_m
        self._sp = sp
        self._weight_n = sp.patient_mass_kg * params.multibody.gravity_m_per_s2
        self.reel_in_time_s = 2.0 * math.pi * math.sqrt(sp.patient_mass_kg * self._compliance)
        self._kp, self._kd = sp.lock_kp_nm_per_rad, sp.lock_kd_nms_per_rad
        self.reset()

    #: Its memory between periods (bws_mj.loop.snapshot): the lock, the learnt gait.
    state_attributes = ("tripped_at_s", "tripped_by", "phi_lock", "reel_in_rad", "speed_m_per_s",
                        "gait_speed_m_per_s", "trough_m", "_recent", "_bins", "_t0", "_fast_s")

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Returns the inner controller's state arrays (``inner.`` before each name)."""
        return {f"inner.{n}": a for n, a in self.inner.state_arrays().items()}

    def estimate_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Returns the inner controller's estimate bounds."""
        return self.inner.estimate_bounds()

    def reset(self) -> None:
        """Resets the inner controller, forgets the learnt gait and unlatches the lock."""
        if hasattr(self, "inner"):
            self.inner.reset()
        self.tripped_at_s: float | None = None
        self.tripped_by: str | None = None
        self.phi_lock = 0.0
        self.reel_in_rad = 0.0
        self.speed_m_per_s = 0.0
        self.gait_speed_m_per_s = self._sp.prior_downward_speed_m_per_s
        self.trough_m: float | None = None
        self._recent: deque[tuple[float, float]] = deque()  # (t, z) over the speed window
        self._bins: deque[list[float]] = deque()  # [t start, largest downward speed, lowest z]
        self._t0: float | None = None
        self._fast_s = 0.0

    def harness_height_m(self, meas: np.ndarray) -> float:
        """Returns the harness height estimate z_est [m] from phi [rad] and F [N]."""
        return 2.0 * self._r * meas[0] - meas[2] * self._compliance

    def speed_threshold_m_per_s(self) -> float:
        """Returns the downward speed [m/s] beyond which the speed criterion counts."""
        sp = self._sp
        return self.gait_speed_m_per_s * (1.0 + sp.speed_margin) + sp.speed_noise_m_per_s

    def _learn(self, t: float, z: float, v: float) -> None:
        sp = self._sp
        if not self._bins or t - self._bins[-1][0] >= sp.gait_bin_s:
            self._bins.append([t, -v, z])
        else:
            b = self._bins[-1]
            b[1] = max(b[1], -v)
            b[2] = min(b[2], z)
        while self._bins[0][0] < t - sp.gait_window_s - sp.learn_delay_s:
            self._bins.popleft()
        if self._t0 is None or t - self._t0 < sp.gait_window_s + sp.learn_delay_s:
            return  # not one window yet: the prior speed, no trough
        old = [b for b in self._bins if b[0] + sp.gait_bin_s <= t - sp.learn_delay_s]
        if not old:  # a window shorter than one bin: keep the prior
            return
        self.gait_speed_m_per_s = max(b[1] for b in old)
        low = min(b[2] for b in old)
        if self.trough_m is None or low >= self.trough_m:
            self.trough_m = low
        else:  # follows a falling trough no faster than the sink rate
            self.trough_m = max(low, self.trough_m - sp.sink_rate_m_per_s * self.period_s)

    def _detect(self, t: float, z: float, v: float) -> str | None:
        sp = self._sp
        self._fast_s = self._fast_s + self.period_s if -v > self.speed_threshold_m_per_s() else 0.0
        if self._fast_s >= sp.trip_persistence_s - 1e-12:
            return "speed"
        if self.trough_m is not None and z < self.trough_m - sp.sink_margin_m:
            return "sink"
        return None

    def step(self, t: float, meas: np.ndarray, ref: np.ndarray) -> float:
        """Returns the torque [N m] at time t [s]: the inner controller's, or the motor hold
        once tripped."""
        u = self.inner.step(t, meas, ref)
        if self.tripped_at_s is None:
            z = self.harness_height_m(meas)
            if self._t0 is None:
                self._t0 = t + self._sp.arm_time_s  # learning and detection start here
            self._recent.append((t, z))
            while self._recent[0][0] < t - self._sp.speed_window_s - 1e-12:
                self._recent.popleft()
            t_old, z_old = self._recent[0]
            v = (z - z_old) / (t - t_old) if t > t_old else 0.0
            self.speed_m_per_s = v
            how = self._detect(t, z, v) if t >= self._t0 else None
            if how is None:
                if t >= self._t0:
                    self._learn(t, z, v)
            else:
                self.tripped_at_s, self.tripped_by = t, how
                self.phi_lock = float(meas[0])
                stretch_m = max(0.0, self._weight_n - float(meas[2])) * self._compliance
                self.reel_in_rad = stretch_m / (2.0 * self._r)
        if self.tripped_at_s is not None:
            ramp = min(1.0, (t - self.tripped_at_s) / self.reel_in_time_s)
            u = self._kp * (self.phi_lock + ramp * self.reel_in_rad - meas[0]) - self._kd * meas[1]
            self.out[0] = u
            self.out[1] = u
            self.out[2] = 0.0
        return float(u)

    def estimate_view(self) -> np.ndarray:
        """Returns the inner controller's live estimates."""
        return self.inner.estimate_view()

    @property
    def estimates(self) -> np.ndarray:
        """Returns the inner controller's current estimates."""
        return self.inner.estimates
