"""Returns the sampled plant a drive controls and the margins of a loop broken at its torque.

The plant (:func:`sampled_plant`) is the lumped model of Eq. (1) (``bws_mj.plants.lumped``)
sampled exactly with a zero-order hold at the control period, with ``delay_periods``
states of pure delay in front of it: the torque computed from y[k] acts over
[k + N, k + N + 1). Its input is that torque, its output the measurement vector of
:data:`bws_mj.signals.MEASUREMENT` (7 entries; the torso entries are 0 here, the torso
is not driven by the torque). The rope stiffness of the plant can be scaled (the
controller keeps its own, nominal, one).

A controller is any linear discrete system (Ac, Bc, Cc, Dc) from the 7 measurements to
the torque at the same period, the delay excluded (:class:`LinearController`);
:func:`linearise` makes one from any controller whose compiled step is linear around
rest (the paper's PD law with adaptation off, the force-integral law, ``lqg``), from its
own kernel, by perturbing its state and its inputs.

The loop is broken at the plant's torque input: L(z) = -K(z) P(z), and the closed loop
is stable when 1 + L has its zeros inside the unit circle (checked by the eigenvalues of
the closed-loop matrix, :attr:`Margins.radius`). The margins come from the frequency
response of L on a dense grid of z = exp(j w T), 0 < w T <= pi, every crossing refined
by root finding on the exact response (:func:`margins`):

- gain margin up / down [dB]: the nearest real gains k > 1 and 0 < k < 1 in front of L
  for which 1 + k L has a zero on the unit circle (k = -1/L where L is real and negative);
- phase margin [deg]: the least |180 - |angle L|| over the crossings |L| = 1;
- delay margin [s]: the least extra pure delay tau that puts a crossing on -1
  (tau = (angle L + 180 deg, mod 360) / w), also given in control periods;
- modulus margin: min |1 + L| over the grid (refined), the inverse peak of |S|.

python-control's ``stability_margins`` (0.10.2) finds crossings from the polynomial
numerator and denominator of L; on this stiff sampled loop (poles at |z| = 0.986, a
force of 10^5 N per metre) it reports wrong crossings: tests/test_loop_margins.py compares.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
import scipy.optimize

from bws_mj.params import DeviceParams, ParamSet
from bws_mj.plants.lumped import Discretization, state_space
from bws_mj.record import flat
from bws_mj.signals import MEASUREMENT
from controllers import kernel, make_controller
from controllers.lqg import with_delay

N_MEAS = len(MEASUREMENT)
#: Points of the frequency grid (log-spaced from GRID_LOW x Nyquist, plus linear).
GRID_POINTS = 6000
GRID_LOW = 1e-6


@dataclass(frozen=True)
class LinearController:
    """Returns a linear discrete controller u[k] = Cc xc[k] + Dc y[k], xc[k+1] = Ac xc + Bc y.

    ``y`` is the 7-vector of :data:`bws_mj.signals.MEASUREMENT`, ``u`` the torque [N m]
    computed at k (the delay is the plant's); ``period_s`` its period.
    """

    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray
    period_s: float

    def __post_init__(self) -> None:
        n = np.atleast_2d(self.Ac).shape[0] if np.size(self.Ac) else 0
        object.__setattr__(self, "Ac", np.asarray(self.Ac, float).reshape(n, n))
        object.__setattr__(self, "Bc", np.asarray(self.Bc, float).reshape(n, N_MEAS))
        object.__setattr__(self, "Cc", np.asarray(self.Cc, float).reshape(1, n))
        object.__setattr__(self, "Dc", np.asarray(self.Dc, float).reshape(1, N_MEAS))


@dataclass(frozen=True)
class SampledPlant:
    """Returns the sampled plant x[k+1] = A x + B u, y = C x (7 measurements), with the
    delay states last; ``rope_scale`` the plant's rope stiffness over the nominal."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    period_s: float
    delay_periods: int
    rope_scale: float


def plant_device(params: ParamSet, rope_scale: float = 1.0,
                 scales: dict[str, float] | None = None) -> DeviceParams:
    """Returns the device of ``params`` with its rope stiffness x ``rope_scale`` and any
    other field x its factor in ``scales`` ({field name: factor})."""
    d = params.device
    over = {k: getattr(d, k) * float(v) for k, v in (scales or {}).items()}
    over["rope_stiffness_n_per_m"] = d.rope_stiffness_n_per_m * float(rope_scale)
    return dataclasses.replace(d, **over)


_ZOH_CACHE: dict[tuple[str, float], tuple[np.ndarray, np.ndarray]] = {}


def _zoh(dev: DeviceParams, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Returns (Phi, Gamma) of the ZOH sampling of Eq. (1) (kept per device and period)."""
    key = (repr(dev), T)
    if key not in _ZOH_CACHE:
        if len(_ZOH_CACHE) > 256:
            _ZOH_CACHE.clear()
        A, Bu, _ = state_space(dev)
        big = np.zeros((5, 5))
        big[:4, :4] = A
        big[:4, 4] = Bu
        E = scipy.linalg.expm(big * T)
        _ZOH_CACHE[key] = (E[:4, :4].copy(), E[:4, 4].copy())
    Phi, Gam = _ZOH_CACHE[key]
    return Phi.copy(), Gam.copy()


def sampled_plant(params: ParamSet, control_rate_hz: float, delay_periods: int = 1, *,
                  rope_scale: float = 1.0, scales: dict[str, float] | None = None) -> SampledPlant:
    """Returns the exact ZOH sampling of the lumped plant at ``control_rate_hz`` with
    ``delay_periods`` delay states (torque from y[k] acts at k + delay_periods)."""
    dev = plant_device(params, rope_scale, scales)
    T = 1.0 / float(control_rate_hz)
    Phi, Gam = _zoh(dev, T)
    N = int(delay_periods)
    n = 4 + N
    Ad, Bd = with_delay(Phi, Gam, N)
    kl = dev.rope_stiffness_n_per_m
    C = np.zeros((N_MEAS, n))
    C[0, 0] = 1.0  # theta_a
    C[1, 2] = 1.0  # theta_a'
    C[2, 1] = 2.0 * kl  # F = k_l (2 x_w - z), z = 0
    C[3, 3] = 2.0 * kl  # F'
    return SampledPlant(Ad, Bd, C, T, N, float(rope_scale))


def open_loop(plant: SampledPlant, ctrl: LinearController) -> tuple[np.ndarray, ...]:
    """Returns (A, B, C) of u_out = K P u_in (the loop broken at the torque input)."""
    n_p, n_c = plant.A.shape[0], ctrl.Ac.shape[0]
    A = np.zeros((n_p + n_c, n_p + n_c))
    A[:n_p, :n_p] = plant.A
    A[n_p:, :n_p] = ctrl.Bc @ plant.C
    A[n_p:, n_p:] = ctrl.Ac
    B = np.vstack([plant.B, np.zeros((n_c, 1))])
    C = np.hstack([ctrl.Dc @ plant.C, ctrl.Cc])
    return A, B, C


def closed_loop_matrix(plant: SampledPlant, ctrl: LinearController,
                       gain: float = 1.0) -> np.ndarray:
    """Returns the one-period map of the closed loop u_in = gain x u_out."""
    A, B, C = open_loop(plant, ctrl)
    return A + gain * (B @ C)


def response_function(plant: SampledPlant, ctrl: LinearController
                      ) -> Callable[[np.ndarray], np.ndarray]:
    """Returns wT -> L(exp(j wT)) = -K P for this loop (the open loop reduced once)."""
    A, B, C = open_loop(plant, ctrl)
    # Hessenberg form: one complex solve per frequency on an upper Hessenberg matrix.
    H, Q = scipy.linalg.hessenberg(A, calc_q=True)
    Bh, Ch = Q.T @ B, C @ Q
    n = A.shape[0]
    eye = np.eye(n)

    def L(wT: np.ndarray) -> np.ndarray:
        z = np.exp(1j * np.atleast_1d(np.asarray(wT, float)))
        M = z[:, None, None] * eye[None] - H[None]
        x = np.linalg.solve(M, np.broadcast_to(Bh, (len(z), n, 1)))
        return -(Ch @ x)[:, 0, 0]

    return L


def loop_response(plant: SampledPlant, ctrl: LinearController, wT: np.ndarray) -> np.ndarray:
    """Returns L(exp(j wT)) = -K P at the normalised frequencies wT [rad/sample]."""
    return response_function(plant, ctrl)(wT)


def frequency_grid(points: int = GRID_POINTS) -> np.ndarray:
    """Returns the normalised frequencies wT in (0, pi] of the margin search."""
    log = np.pi * np.logspace(math.log10(GRID_LOW), 0.0, points // 2)
    lin = np.linspace(0.0, np.pi, points // 2 + 1)[1:]
    return np.unique(np.concatenate([log, lin]))


@dataclass
class Margins:
    """Returns the margins of one loop (see the module docstring); inf where no crossing."""

    gain_margin_up_db: float
    gain_margin_down_db: float
    phase_margin_deg: float
    delay_margin_s: float
    delay_margin_periods: float
    modulus_margin: float
    radius: float
    crossover_hz: float
    period_s: float
    rope_scale: float = 1.0
    gain_crossovers_hz: list[float] = field(default_factory=list)

    @property
    def stable(self) -> bool:
        """Returns whether every closed-loop eigenvalue is inside the unit circle."""
        return bool(self.radius < 1.0)

    def as_dict(self) -> dict[str, Any]:
        """Returns the margins as a JSON-ready dict."""
        return {k: (float(v) if isinstance(v, (float, np.floating)) else v)
                for k, v in asdict(self).items()}


def _refine(f: Callable[[float], float], a: float, b: float) -> float:
    try:
        return float(scipy.optimize.brentq(f, a, b, xtol=1e-14, rtol=1e-13, maxiter=200))
    except ValueError:
        return 0.5 * (a + b)


def margins(plant: SampledPlant, ctrl: LinearController, *, points: int = GRID_POINTS) -> Margins:
    """Returns the margins of the loop of ``ctrl`` on ``plant`` from its frequency response."""
    T = plant.period_s
    if abs(ctrl.period_s - T) > 1e-12 * T:
        raise ValueError(f"controller period {ctrl.period_s} s is not the plant's {T} s")
    radius = float(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(plant, ctrl)))))
    w = frequency_grid(points)
    Lf = response_function(plant, ctrl)
    L = Lf(w)

    def Lat(x: float) -> complex:
        return complex(Lf(np.array([x]))[0])

    # gain margins: L real and negative (phase crossovers), the Nyquist point included
    ks = []
    im = L.imag
    for i in np.nonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0)[0]:
        x = _refine(lambda v: Lat(v).imag, w[i], w[i + 1])
        lr = Lat(x).real
        if lr < 0.0:
            ks.append(-1.0 / lr)
    if L[-1].real < 0.0 and abs(L[-1].imag) <= 1e-9 * abs(L[-1]):
        ks.append(-1.0 / L[-1].real)
    up = [k for k in ks if k > 1.0]
    down = [k for k in ks if k < 1.0]
    gm_up = 20 * math.log10(min(up)) if up else math.inf
    gm_down = -20 * math.log10(max(down)) if down else math.inf
    # phase and delay margins: |L| = 1
    lg = np.log(np.abs(L))
    pm, dm, wc, crossings = math.inf, math.inf, math.nan, []
    for i in np.nonzero(np.sign(lg[:-1]) * np.sign(lg[1:]) < 0)[0]:
        x = _refine(lambda v: math.log(abs(Lat(v))), w[i], w[i + 1])
        ph = math.degrees(np.angle(Lat(x)))
        crossings.append(x / (2 * math.pi * T))
        p = 180.0 - abs(ph)
        if p < pm:
            pm, wc = p, x
        lag = (ph + 180.0) % 360.0  # extra lag that brings this crossing onto -1
        d = math.radians(lag) / x * T
        dm = min(dm, d)
    # modulus margin
    s = np.abs(1.0 + L)
    im_ = int(np.argmin(s))
    lo, hi = float(w[max(im_ - 1, 0)]), float(w[min(im_ + 1, len(w) - 1)])
    res = scipy.optimize.minimize_scalar(lambda v: abs(1.0 + Lat(v)), bounds=(lo, hi),
                                         method="bounded", options={"xatol": 1e-12})
    mm = float(min(s[im_], res.fun))
    return Margins(
        gain_margin_up_db=gm_up, gain_margin_down_db=gm_down, phase_margin_deg=pm,
        delay_margin_s=dm, delay_margin_periods=dm / T if math.isfinite(dm) else math.inf,
        modulus_margin=mm, radius=radius,
        crossover_hz=wc / (2 * math.pi * T) if math.isfinite(wc) else math.nan,
        period_s=T, rope_scale=plant.rope_scale, gain_crossovers_hz=crossings,
    )


# ----------------------------------------------------------------------------- acceptance


@dataclass(frozen=True)
class MarginTargets:
    """Returns the acceptance targets of a design (ParamSet ``[design]`` fields)."""

    gain_margin_db: float = 6.0
    phase_margin_deg: float = 30.0
    delay_margin_periods: float = 1.0
    modulus_margin: float = 0.4
    rope_scale_low: float = 0.5
    rope_scale_high: float = 2.0

    @classmethod
    def of(cls, params: ParamSet) -> MarginTargets:
        """Returns the targets stated in ``params.design``."""
        d = params.design
        return cls(d.min_gain_margin_db, d.min_phase_margin_deg, d.min_delay_margin_periods,
                   d.min_modulus_margin, d.rope_scale_low, d.rope_scale_high)

    def rope_scales(self, n: int = 5) -> list[float]:
        """Returns n rope scales log-spaced over [low, high], 1 included when inside."""
        s = set(np.geomspace(self.rope_scale_low, self.rope_scale_high, n).round(6).tolist())
        if self.rope_scale_low <= 1.0 <= self.rope_scale_high:
            s.add(1.0)
        return sorted(s)

    def failures(self, m: Margins) -> list[str]:
        """Returns what ``m`` misses of the targets (empty: met)."""
        out = []
        if not m.stable:
            out.append(f"closed loop unstable (radius {m.radius:.5f} >= 1)")
        if min(m.gain_margin_up_db, m.gain_margin_down_db) < self.gain_margin_db:
            out.append(f"gain margin {min(m.gain_margin_up_db, m.gain_margin_down_db):.2f} dB "
                       f"< {self.gain_margin_db:g} dB")
        if m.phase_margin_deg < self.phase_margin_deg:
            out.append(f"phase margin {m.phase_margin_deg:.1f} deg < {self.phase_margin_deg:g} deg")
        if m.delay_margin_periods < self.delay_margin_periods:
            out.append(f"delay margin {m.delay_margin_periods:.2f} periods < "
                       f"{self.delay_margin_periods:g}")
        if m.modulus_margin < self.modulus_margin:
            out.append(f"modulus margin {m.modulus_margin:.3f} < {self.modulus_margin:g}")
        return out


def margins_over_rope(params: ParamSet, ctrl: LinearController, control_rate_hz: float,
                      delay_periods: int, targets: MarginTargets, *, n: int = 5,
                      points: int = GRID_POINTS) -> list[Margins]:
    """Returns the margins at each rope scale of ``targets.rope_scales(n)``."""
    return [margins(sampled_plant(params, control_rate_hz, delay_periods, rope_scale=s), ctrl,
                    points=points) for s in targets.rope_scales(n)]


def worst(ms: list[Margins]) -> dict[str, float]:
    """Returns the least of each margin over ``ms`` and the largest radius."""
    return {
        "gain_margin_up_db": min(m.gain_margin_up_db for m in ms),
        "gain_margin_down_db": min(m.gain_margin_down_db for m in ms),
        "phase_margin_deg": min(m.phase_margin_deg for m in ms),
        "delay_margin_periods": min(m.delay_margin_periods for m in ms),
        "delay_margin_s": min(m.delay_margin_s for m in ms),
        "modulus_margin": min(m.modulus_margin for m in ms),
        "radius": max(m.radius for m in ms),
    }


# ----------------------------------------------------------------------------- linearise


def linearise(ctrl: Any, state_slots: list[int] | None = None, *, prepare: Callable[[Any], None]
              | None = None, eps: float = 1e-9) -> LinearController:
    """Returns the linear map of a controller's own step around rest (references zero).

    ``ctrl`` offers ``state`` (its kernel's state record, (1,)), ``reset()`` and
    ``step(t, meas, ref)``; ``state_slots`` the slots of its float view
    (:func:`bws_mj.record.flat`) that are dynamic (all by default); ``prepare(ctrl)`` sets
    the rest of the state after ``reset`` (flags). Each
    column is one step of the kernel from a perturbed state or measurement: the very code a
    run executes. Central differences of size ``eps`` (exact for a linear step; a torque
    bound must not be reached).
    """
    slots = list(range(flat(ctrl.state).size)) if state_slots is None else list(state_slots)
    ns = len(slots)
    ref = np.zeros(3)

    def one(xs: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
        ctrl.reset()
        if prepare is not None:
            prepare(ctrl)
        x = flat(ctrl.state)
        for j, s in enumerate(slots):
            x[s] = xs[j]
        u = ctrl.step(0.0, y, ref)
        return np.array([x[s] for s in slots]), u

    Ac, Cc = np.zeros((ns, ns)), np.zeros((1, ns))
    Bc, Dc = np.zeros((ns, N_MEAS)), np.zeros((1, N_MEAS))
    for j in range(ns):
        e = np.zeros(ns)
        e[j] = eps
        xp, up = one(e, np.zeros(N_MEAS))
        xm, um = one(-e, np.zeros(N_MEAS))
        Ac[:, j], Cc[0, j] = (xp - xm) / (2 * eps), (up - um) / (2 * eps)
    for j in range(N_MEAS):
        e = np.zeros(N_MEAS)
        e[j] = eps
        xp, up = one(np.zeros(ns), e)
        xm, um = one(np.zeros(ns), -e)
        Bc[:, j], Dc[0, j] = (xp - xm) / (2 * eps), (up - um) / (2 * eps)
    ctrl.reset()
    return LinearController(Ac, Bc, Cc, Dc, float(ctrl.period_s))


def paper_linear(params: ParamSet, controller: str, control_rate_hz: float) -> LinearController:
    """Returns the linear map of a controller of the paper's structure (model-based,
    force-integral; the adaptive ones with their estimates frozen at a_hat(0)) at the rate,
    from its kernel (:func:`linearise`)."""
    c: Any = make_controller(controller, params, 1.0 / control_rate_hz)  # a paper-structure one
    if c.adaptive:  # adaptation off: the law at its initial estimates is linear
        c.cfg["a"][0] = c.initial_estimates()
        c.cfg["adaptive"] = 0.0
    rec = kernel.STATE
    slots = [*rec.slots("theta_ad"), *rec.slots("theta_ad_dot_prev"),
             *range(rec.size, flat(c.state).size)]  # and the fields beyond the paper's

    def prepare(ctrl: Any) -> None:
        ctrl.state["initialised"] = 1.0

    return linearise(c, slots, prepare=prepare)


# ----------------------------------------------------------------------------- prediction


def _closed_loop_with_inputs(params: ParamSet, ctrl: LinearController, control_rate_hz: float,
                             delay_periods: int, rope_scale: float = 1.0) -> tuple[Any, ...]:
    plant = sampled_plant(params, control_rate_hz, delay_periods, rope_scale=rope_scale)
    Ap, Bp, Cp = plant.A, plant.B, plant.C
    n_p, n_c = Ap.shape[0], ctrl.Ac.shape[0]
    A = np.zeros((n_p + n_c, n_p + n_c))
    A[:n_p, :n_p] = Ap + Bp @ ctrl.Dc @ Cp
    A[:n_p, n_p:] = Bp @ ctrl.Cc
    A[n_p:, :n_p] = ctrl.Bc @ Cp
    A[n_p:, n_p:] = ctrl.Ac
    return plant, A, n_p


def torso_error_response(params: ParamSet, ctrl: LinearController, control_rate_hz: float,
                         delay_periods: int, omega: np.ndarray, *, mask: tuple[float, ...] =
                         (1.0, 0.0, 0.0), rope_scale: float = 1.0) -> np.ndarray:
    """Returns E/Z at ``omega`` [rad/s]: the force error (F_ref - F) per metre of torso
    motion z = Z exp(j w t), the controller seeing z, z', z'' through ``mask`` (partial
    compensation: z only). The plant's torso input is sampled as ``bws_mj.plants.lumped``
    samples it (first-order hold)."""
    plant, A, n_p = _closed_loop_with_inputs(params, ctrl, control_rate_hz, delay_periods,
                                             rope_scale)
    dev = plant_device(params, rope_scale)
    disc = Discretization.of(dev, plant.period_s)
    kl = dev.rope_stiffness_n_per_m
    out = np.empty(len(omega), complex)
    n = A.shape[0]
    for i, w in enumerate(np.asarray(omega, float)):
        zq = np.exp(1j * w * plant.period_s)
        Ep = np.zeros(n_p, complex)
        Ep[:4] = disc.Gz + disc.Gs * (zq - 1.0)
        Dz = np.zeros(N_MEAS, complex)
        Dz[2], Dz[3] = -kl, -kl * 1j * w
        Dz[4], Dz[5], Dz[6] = mask[0], mask[1] * 1j * w, mask[2] * (1j * w) ** 2
        Bz = np.concatenate([Ep + plant.B[:, 0] * (ctrl.Dc @ Dz)[0], ctrl.Bc @ Dz])
        X = np.linalg.solve(zq * np.eye(n) - A, Bz)
        out[i] = -(plant.C[2] @ X[:n_p]) + kl
    return out


def predicted_torso_error_n(params: ParamSet, ctrl: LinearController, control_rate_hz: float,
                            delay_periods: int, *, rope_scale: float = 1.0) -> float:
    """Returns the bound A (|E(w)| + |E(2w)|) [N] on the force error of the torso motion
    (101), z = A (sin w t - sin 2 w t), with partial compensation."""
    a = params.torso.amplitude_m
    w = 2 * math.pi * params.torso.stride_frequency_hz
    e = torso_error_response(params, ctrl, control_rate_hz, delay_periods, np.array([w, 2 * w]),
                             rope_scale=rope_scale)
    return float(a * np.sum(np.abs(e)))


def noise_error_rms(params: ParamSet, ctrl: LinearController, control_rate_hz: float,
                    delay_periods: int, channel: int, std: float, *,
                    rope_scale: float = 1.0) -> float:
    """Returns the RMS force error [N] that white noise of ``std`` on measurement
    ``channel`` (2: force [N], 4: torso z [m]) makes in the closed loop (discrete Lyapunov)."""
    plant, A, n_p = _closed_loop_with_inputs(params, ctrl, control_rate_hz, delay_periods,
                                             rope_scale)
    if std <= 0.0:
        return 0.0
    if np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
        return math.inf
    Bn = np.concatenate([plant.B[:, 0] * ctrl.Dc[0, channel], ctrl.Bc[:, channel]])
    W = scipy.linalg.solve_discrete_lyapunov(A, np.outer(Bn, Bn), method="bilinear")
    c = np.zeros(A.shape[0])
    c[:n_p] = -plant.C[2]
    return float(std * math.sqrt(max(c @ W @ c, 0.0)))
