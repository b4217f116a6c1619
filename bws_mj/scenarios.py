"""Returns force references (100)/(102), the torso motion (101) and the compensation variants.

A scenario is packed into a small float array (``scenario_vector``) so that compiled
loops evaluate the same functions as Python code does: :func:`reference` and
:func:`torso` are numba functions callable from both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from bws_mj.errors import ScenarioError
from bws_mj.params import DEFAULTS, ParamSet

#: The paper's references (100) and (102): the ones the studies and the validation run.
REFERENCES = ("constant", "sigmoid")
#: The identification experiment's set-force profiles (beyond the paper, `bws identify`).
IDENT_REFERENCES = ("chirp", "prbs")
#: Every reference a run may use.
ALL_REFERENCES = REFERENCES + IDENT_REFERENCES
COMPENSATIONS = ("full", "partial", "none")


def compensation_text(compensation: str) -> str:
    """Returns the variant in words: "full compensation", "partial compensation", "no
    compensation" (not "none compensation")."""
    return "no compensation" if compensation == "none" else f"{compensation} compensation"

#: Which of z, z', z'' the controller sees in each variant of Table 2.
COMPENSATION_MASK = {
    "full": (1.0, 1.0, 1.0),  # Variant 1: z, z', z'' known
    "partial": (1.0, 0.0, 0.0),  # Variant 2: torso displacement only
    "none": (0.0, 0.0, 0.0),  # Variant 3: no knowledge of the torso
}

# Index of each entry of the scenario vector.
SV_REF_KIND, SV_F_CONST, SV_F0, SV_FD, SV_C, SV_T1, SV_T2, SV_AMP, SV_FREQ = range(9)
SV_MASK_Z, SV_MASK_ZD, SV_MASK_ZDD = 9, 10, 11
# The identification references': mean, amplitude, settle time, chirp f0, f1, period, the
# PRBS clock, then the PRBS bits (+1 / -1).
SV_ID_MEAN, SV_ID_AMP, SV_ID_SETTLE, SV_CH_F0, SV_CH_F1, SV_CH_T, SV_PRBS_CLK = range(12, 19)
SV_PRBS0 = 19
#: The bits of the maximum-length sequence of the prbs reference (x^10 + x^7 + 1).
PRBS_BITS = 10
PRBS_LENGTH = 2 ** PRBS_BITS - 1
SV_SIZE = SV_PRBS0 + PRBS_LENGTH


def prbs_sequence(bits: int = PRBS_BITS, taps: tuple[int, int] = (10, 7)) -> np.ndarray:
    """Returns one period (2^bits - 1) of the maximum-length sequence of the Fibonacci LFSR
    with feedback taps ``taps`` (x^10 + x^7 + 1), as +1 / -1, from the all-ones state."""
    state = [1] * bits
    out = np.empty(2 ** bits - 1)
    for k in range(out.size):
        out[k] = 1.0 if state[-1] else -1.0
        fb = state[taps[0] - 1] ^ state[taps[1] - 1]
        state = [fb] + state[:-1]
    return out

#: Fraction of Fd reached at the "end of tightening" (and left at the "start of release").
SIGMOID_SETTLED_FRACTION = 0.99


@dataclass(frozen=True)
class Scenario:
    """Returns one scenario: reference, compensation variant, duration and parameters."""

    reference: str = "constant"
    compensation: str = "full"
    duration_s: float = DEFAULTS.run.duration_s
    #: Overrides the start of the evaluation window [s] (short studies); None: the default.
    window_start_s: float | None = None

    def __post_init__(self) -> None:
        if self.reference not in ALL_REFERENCES:
            raise ScenarioError(
                f"unknown reference {self.reference!r}; valid: {', '.join(ALL_REFERENCES)}"
            )
        if self.compensation not in COMPENSATIONS:
            raise ScenarioError(
                f"unknown compensation {self.compensation!r}; valid: {', '.join(COMPENSATIONS)}"
            )
        d = self.duration_s
        if not isinstance(d, (int, float)) or not math.isfinite(d) or d <= 0:
            raise ScenarioError(f"duration must be a finite number of seconds > 0, got {d!r}")
        w = self.window_start_s
        if w is not None and not (isinstance(w, (int, float)) and math.isfinite(w) and 0 <= w < d):
            raise ScenarioError(f"window start must be in [0, duration) s, got {w!r}")

    def vector(self, params: ParamSet) -> np.ndarray:
        """Returns the scenario packed for compiled code, shape (SV_SIZE,)."""
        ref = params.reference
        sv = np.zeros(SV_SIZE)
        sv[SV_REF_KIND] = ALL_REFERENCES.index(self.reference)
        sv[SV_F_CONST] = ref.constant_force_n
        sv[SV_F0] = ref.sigmoid_f0_n
        sv[SV_FD] = ref.sigmoid_fd_n
        sv[SV_C] = ref.sigmoid_c_per_s
        sv[SV_T1] = ref.sigmoid_t1_s
        sv[SV_T2] = ref.sigmoid_t2_s
        sv[SV_AMP] = params.torso.amplitude_m
        sv[SV_FREQ] = params.torso.stride_frequency_hz
        sv[SV_MASK_Z : SV_MASK_ZDD + 1] = COMPENSATION_MASK[self.compensation]
        sv[SV_ID_MEAN] = ref.ident_mean_force_n
        sv[SV_ID_AMP] = ref.ident_amplitude_n
        sv[SV_ID_SETTLE] = ref.ident_settle_s
        sv[SV_CH_F0] = ref.chirp_f0_hz
        sv[SV_CH_F1] = ref.chirp_f1_hz
        sv[SV_CH_T] = ref.chirp_period_s
        sv[SV_PRBS_CLK] = ref.prbs_clock_hz
        sv[SV_PRBS0:] = _PRBS
        return sv

    def evaluation_window(self, params: ParamSet) -> tuple[float, float]:
        """Returns the (start, end) [s] over which force errors are scored.

        Constant reference: t >= reference.constant_window_start_s (5 s). Sigmoid: from the end
        of tightening (the sigmoid at 99 % of Fd) to the start of release (the release
        sigmoid at 1 %).
        """
        if self.window_start_s is not None:
            return float(self.window_start_s), float(self.duration_s)
        if self.reference == "constant":
            return params.reference.constant_window_start_s, float(self.duration_s)
        if self.reference in IDENT_REFERENCES:  # after the settling at the mean
            start = min(params.reference.ident_settle_s, 0.5 * self.duration_s)
            return start, float(self.duration_s)
        ref = params.reference
        settle = (math.log(SIGMOID_SETTLED_FRACTION / (1 - SIGMOID_SETTLED_FRACTION))
                  / ref.sigmoid_c_per_s)
        return ref.sigmoid_t1_s + settle, min(ref.sigmoid_t2_s - settle, float(self.duration_s))


@numba.njit(cache=True)
def reference(t: float, sv: np.ndarray, out: np.ndarray) -> None:
    """Writes the set force and its two derivatives [N, N/s, N/s^2] at time t into out[0:3].

    Implements Eq. (100) (constant) and Eq. (102) (sigmoid tightening and release), and the
    identification experiment's chirp (a logarithmic sweep) and PRBS about a mean.
    """
    if sv[SV_REF_KIND] == 0.0:
        out[0] = sv[SV_F_CONST]
        out[1] = 0.0
        out[2] = 0.0
        return
    if sv[SV_REF_KIND] >= 2.0:
        _ident_reference(t, sv, out)
        return
    c = sv[SV_C]
    fd = sv[SV_FD]
    f = sv[SV_F0]
    fdot = 0.0
    fddot = 0.0
    for tk, sign in ((sv[SV_T1], 1.0), (sv[SV_T2], -1.0)):
        x = -c * (t - tk)
        # sigma(y) = 1 / (1 + exp(x)); guard exp overflow far from the edge.
        if x > 700.0:
            sig = 0.0
        else:
            sig = 1.0 / (1.0 + math.exp(x))
        d1 = c * sig * (1.0 - sig)
        d2 = c * d1 * (1.0 - 2.0 * sig)
        f += sign * fd * sig
        fdot += sign * fd * d1
        fddot += sign * fd * d2
    out[0] = f
    out[1] = fdot
    out[2] = fddot


@numba.njit(cache=True)
def _ident_reference(t: float, sv: np.ndarray, out: np.ndarray) -> None:
    """Writes the chirp's or the PRBS's set force and derivatives at t into out[0:3]: the mean
    until the settle time, then mean + A sin(phase) with the logarithmic sweep's phase
    2 pi f0 T / ln(k) (k^(tau / T) - 1), k = f1 / f0 (repeated every T), or mean + A b_n with
    b_n the PRBS bit of the clock period tau lies in (its derivatives 0 between the steps)."""
    mean = sv[SV_ID_MEAN]
    a = sv[SV_ID_AMP]
    tau = t - sv[SV_ID_SETTLE]
    out[1] = 0.0
    out[2] = 0.0
    if tau < 0.0:
        out[0] = mean
        return
    if sv[SV_REF_KIND] == 2.0:  # chirp
        f0 = sv[SV_CH_F0]
        period = sv[SV_CH_T]
        lk = math.log(sv[SV_CH_F1] / f0)
        tau = tau - period * math.floor(tau / period)
        grow = math.exp(lk * tau / period)
        phase = 2.0 * math.pi * f0 * period / lk * (grow - 1.0)
        w = 2.0 * math.pi * f0 * grow  # instantaneous angular frequency
        dw = w * lk / period
        s = math.sin(phase)
        c = math.cos(phase)
        out[0] = mean + a * s
        out[1] = a * c * w
        out[2] = a * (c * dw - s * w * w)
        return
    n = math.floor(tau * sv[SV_PRBS_CLK]) % PRBS_LENGTH
    out[0] = mean + a * sv[SV_PRBS0 + n]


@numba.njit(cache=True)
def torso(t: float, sv: np.ndarray, out: np.ndarray) -> None:
    """Writes z_p, z_p', z_p'' [m, m/s, m/s^2] at time t into out[0:3]. Implements Eq. (101)."""
    a = sv[SV_AMP]
    w = 2.0 * math.pi * sv[SV_FREQ]
    out[0] = a * (math.sin(w * t) - math.sin(2.0 * w * t))
    out[1] = a * w * (math.cos(w * t) - 2.0 * math.cos(2.0 * w * t))
    out[2] = -a * w * w * (math.sin(w * t) - 4.0 * math.sin(2.0 * w * t))


#: Vertical trunk excursion in walking, peak to peak: about TRUNK_EXCURSION_S2_PER_M v^2 [m]
#: at gait speed v [m/s] (2.4 cm at 0.8 m/s, 5.5 cm at 1.2 m/s; docs/paper_notes.md,
#: "Reference figures from the field").
TRUNK_EXCURSION_S2_PER_M = 0.038
#: Peak to peak of (101) per metre of amplitude: sin x - sin 2x spans +-sin x0 (1 - 2 cos x0)
#: at cos x0 = (1 - sqrt 33) / 8, i.e. 3.5203 a.
TORSO_PEAK_TO_PEAK_PER_AMPLITUDE = 2.0 * math.sqrt(1.0 - ((1.0 - math.sqrt(33.0)) / 8.0) ** 2) * (
    1.0 - 2.0 * (1.0 - math.sqrt(33.0)) / 8.0)


_PRBS = prbs_sequence()


def torso_amplitude_for_gait_speed(speed_m_per_s: float) -> float:
    """Returns the amplitude a [m] of (101) whose peak to peak is the trunk excursion of
    walking at ``speed_m_per_s`` (TRUNK_EXCURSION_S2_PER_M v^2): 2.7 mm at 0.5 m/s, 15.5 mm
    at 1.2 m/s. The stride frequency is not tied to the speed here (the field figure gives
    a cadence of about 2 steps/s, a 1 Hz stride, without its change with speed)."""
    return TRUNK_EXCURSION_S2_PER_M * speed_m_per_s**2 / TORSO_PEAK_TO_PEAK_PER_AMPLITUDE


def _series(fn, t: np.ndarray, sv: np.ndarray) -> np.ndarray:
    out = np.empty((len(t), 3))
    buf = np.empty(3)
    for i, ti in enumerate(t):
        fn(float(ti), sv, buf)
        out[i] = buf
    return out


def reference_series(t: np.ndarray, sv: np.ndarray) -> np.ndarray:
    """Returns the reference at times t, shape (len(t), 3): force, rate, acceleration."""
    return _series(reference, t, sv)


def torso_series(t: np.ndarray, sv: np.ndarray) -> np.ndarray:
    """Returns the torso motion at times t, shape (len(t), 3): z, z', z''."""
    return _series(torso, t, sv)
