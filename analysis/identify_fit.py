"""Returns the fit of named parameters to a logged run: an output-error fit by
:func:`scipy.optimize.least_squares` (trust-region reflective, box bounds, finite-difference
Jacobian) in parameters scaled by their start values, each residual channel weighted by
1 / sigma_c (sigma_c = max(the RMS of its residual after a first fit, its ``[identify]``
floor)) and refitted; and the covariance of the fitted values."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.optimize

from analysis.identify_log import CHANNELS, IdentifyError, Log, NotConvergedError
from analysis.identify_model import (
    FIT_PARAMS,
    INITIAL_STATE,
    _values,
    simulate,
    with_values,
)
from bws_mj.errors import ParameterError
from bws_mj.params import ParamSet


def parse_fit_names(text: str, fit_params: dict[str, Any] | None = None,
                    plant: str = "lumped") -> list[str]:
    """Returns the names of ``--fit NAME[,NAME...]`` (IdentifyError names the valid ones of
    the ``plant``'s table)."""
    table = FIT_PARAMS if fit_params is None else fit_params
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise IdentifyError(f"--fit names no parameter; valid: {', '.join(table)}")
    unknown = [n for n in names if n not in table]
    if unknown:
        raise IdentifyError(
            f"--fit: unknown parameter(s) {', '.join(unknown)} of the {plant} plant; valid: "
            f"{', '.join(table)}"
        )
    if len(set(names)) != len(names):
        raise IdentifyError(f"--fit names a parameter twice: {text}")
    return names


def parse_bounds(text: str | None, names: list[str]) -> dict[str, tuple[float, float]]:
    """Returns {name: (low, high)} of ``--bounds NAME=LOW:HIGH[,...]``."""
    out: dict[str, tuple[float, float]] = {}
    if not text:
        return out
    for item in text.split(","):
        name, sep, rng = item.partition("=")
        name = name.strip()
        lo_s, sep2, hi_s = rng.partition(":")
        if not sep or not sep2:
            raise IdentifyError(f"--bounds item {item!r} is not NAME=LOW:HIGH (e.g. k_l=1e5:1e7)")
        if name not in names:
            raise IdentifyError(
                f"--bounds names {name!r}, which is not fitted; valid: one of --fit "
                f"({', '.join(names)})"
            )
        try:
            lo, hi = float(lo_s), float(hi_s)
        except ValueError:
            raise IdentifyError(f"--bounds item {item!r}: LOW and HIGH must be numbers") from None
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise IdentifyError(f"--bounds item {item!r}: need finite LOW < HIGH")
        if lo < 0.0:
            raise IdentifyError(
                f"--bounds item {item!r}: {name} cannot be negative; valid: LOW >= 0")
        out[name] = (lo, hi)
    return out


@dataclass
class FitResult:
    """Returns what a fit found: values, intervals, correlations, the residuals and why it
    stopped."""

    names: list[str]
    start: np.ndarray
    value: np.ndarray
    low: np.ndarray
    high: np.ndarray
    std: np.ndarray
    corr: np.ndarray
    sigma: dict[str, float]
    rms: dict[str, float]
    channels: list[str]
    converged: bool
    message: str
    nfev: int
    wall_s: float
    simulated: np.ndarray
    params: ParamSet
    at_bound: list[str]
    weak: dict[str, str]
    #: The std the white-noise formula (J^T J)^-1 gives, for comparison with ``std``.
    std_white: np.ndarray | None = None
    #: The covariance's lag window [rows] and the residual's lag-1 autocorrelation.
    hac_lag: int = 0
    rho1: float = 0.0
    #: The fitted offsets of the initial state {name: (value, std, unit)}.
    initial_state: dict[str, tuple[float, float, str]] | None = None
    #: The model fitted ("lumped" or "mujoco"), its parameter table, its rollouts.
    plant: str = "lumped"
    table: dict[str, Any] = field(default_factory=lambda: dict(FIT_PARAMS))
    rollouts: int = 0

    def interval(self) -> tuple[np.ndarray, np.ndarray]:
        """Returns the 95 % interval (value -+ 1.96 std) of each fitted parameter."""
        return self.value - 1.96 * self.std, self.value + 1.96 * self.std


def parse_channels(text: str | None, log: Log) -> list[str]:
    """Returns the residual channels of ``--channels NAME[,...]`` (None: force and the angle
    channels the log has); IdentifyError names the valid ones and a missing column."""
    if text is None:
        return ["force"] + [c for c in ("angle", "speed") if CHANNELS[c][0] in log.columns]
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in CHANNELS]
    if unknown or not names:
        raise IdentifyError(
            f"--channels: unknown channel(s) {', '.join(unknown) or '(none given)'}; valid: "
            f"{', '.join(CHANNELS)}"
        )
    if "force" not in names:
        raise IdentifyError("--channels must hold force (the rope force is what the fit is of)")
    missing = [CHANNELS[n][0] for n in names if CHANNELS[n][0] not in log.columns]
    if missing:
        raise IdentifyError(f"--channels {text}: the log lacks column(s) {', '.join(missing)}")
    return [c for c in CHANNELS if c in names]

@dataclass
class Problem:
    """Returns what a fit is of: the named parameters' start values, scales and boxes, the
    nuisance parameters' names, units and scales (unbounded, starting at 0), and
    ``model(theta)`` -> (the simulated channels (C, N), the ParamSet of theta), theta the
    parameters over their scales and then the nuisance parameters over theirs."""

    names: list[str]
    start: np.ndarray
    scale: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    model: Callable[[np.ndarray], tuple[np.ndarray, ParamSet]]
    nuisance: tuple[tuple[str, str], ...] = ()
    nuisance_scale: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def full_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        k = len(self.nuisance)
        return (np.concatenate([self.lo / self.scale, np.full(k, -np.inf)]),
                np.concatenate([self.hi / self.scale, np.full(k, np.inf)]))

    def x_start(self) -> np.ndarray:
        return np.concatenate([np.ones(len(self.names)), np.zeros(len(self.nuisance))])


def boxes(params: ParamSet, names: list[str], bounds: dict[str, tuple[float, float]] | None,
          fit_params: dict[str, Any] | None = None,
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Returns (start, scale, low, high) of the named parameters: their values in ``params``,
    the scale each is fitted in, and their boxes (``bounds``, else the [identify] default).

    Raises IdentifyError for a box that excludes its start value or reaches 0 where 0 is not
    valid."""
    table = FIT_PARAMS if fit_params is None else fit_params
    idf = params.identify
    bounds = dict(bounds or {})
    start = _values(params, names, table)
    scale, lo, hi = np.empty(len(names)), np.empty(len(names)), np.empty(len(names))
    for i, n in enumerate(names):
        fp = table[n]
        s0 = start[i]
        scale[i] = s0 if s0 > 0 else fp.typical
        if n in bounds:
            lo[i], hi[i] = bounds[n]
        elif fp.may_be_zero:
            lo[i], hi[i] = 0.0, max(s0, fp.typical) * idf.bound_ratio
        else:
            lo[i], hi[i] = s0 / idf.bound_ratio, s0 * idf.bound_ratio
        if not lo[i] <= s0 <= hi[i]:
            raise IdentifyError(
                f"the bounds of {n} [{lo[i]:.6g}, {hi[i]:.6g}] {fp.unit} exclude its start value "
                f"{s0:.6g} {fp.unit} ({fp.section}.{fp.field} of --params); valid: bounds that "
                "hold the start value, or another start value in --params"
            )
        if not fp.may_be_zero and lo[i] <= 0.0:
            raise IdentifyError(f"the lower bound of {n} must be > 0 {fp.unit}, got {lo[i]:g}")
    return start, scale, lo, hi


def fit(params: ParamSet, log: Log, names: list[str],
        bounds: dict[str, tuple[float, float]] | None = None,
        channels: list[str] | None = None) -> FitResult:
    """Returns the fit of ``names`` to ``log`` from the values of ``params``, on the residual
    ``channels`` (default: :func:`parse_channels` of None), with the offsets of the initial
    state (:data:`~analysis.identify_model.INITIAL_STATE`) as nuisance parameters.

    Raises IdentifyError (exit 2) for a bound that excludes a start value or a start value
    the model cannot take, NotConvergedError (exit 3) for a fit that does not converge.
    """
    t0 = time.perf_counter()
    start, scale, lo, hi = boxes(params, names, bounds)
    channels = parse_channels(None, log) if channels is None else channels
    rows = [("force", "angle", "speed").index(c) for c in channels]
    idf = params.identify
    n = len(names)
    # The offsets fitted: the force's and its rate's always; the motor angle's and speed's
    # where their channel is fitted (which determines them) or the log lacks them (taken as
    # 0 then); else the logged value is taken as it is. Their scales: about one noise floor
    # of the first row's sensors.
    free = [0, 1] + [k for k, c in ((2, "angle"), (3, "speed"))
                     if c in channels or CHANNELS[c][0] not in log.columns]
    nscale = np.array([idf.force_sigma_n, idf.force_sigma_n / log.period_s,
                       idf.angle_sigma_rad, idf.speed_sigma_rad_per_s])[free]
    offset = np.zeros(4)

    def model(theta: np.ndarray) -> tuple[np.ndarray, ParamSet]:
        p = with_values(params, names, theta[:n] * scale)
        offset[free] = theta[n:] * nscale
        return simulate(p, log, offset)[rows], p

    problem = Problem(names=names, start=start, scale=scale, lo=lo, hi=hi, model=model,
                      nuisance=tuple(INITIAL_STATE[k] for k in free), nuisance_scale=nscale)
    return solve(problem, params, log, channels, t0)


def _least_squares(residual: Callable[[np.ndarray], np.ndarray], problem: Problem,
                   refit: Callable[[np.ndarray], None], nfev_max: int) -> tuple[Any, int]:
    """Returns (scipy's result, the evaluations): fit, re-weight each channel by its
    residual (``refit``), fit again."""
    lb, ub = problem.full_bounds()
    x, nfev = problem.x_start(), 0
    res: Any = None
    for _ in range(2):
        res = scipy.optimize.least_squares(
            residual, np.clip(x, lb, ub), bounds=(lb, ub), method="trf", x_scale=1.0,
            diff_step=1e-6, max_nfev=nfev_max, xtol=1e-10, ftol=1e-10, gtol=1e-10,
        )
        nfev += int(res.nfev)
        x = res.x
        refit(x)
        if res.status <= 0:
            break
    return res, nfev


def solve(problem: Problem, params: ParamSet, log: Log, channels: list[str],
          t0: float, fit_params: dict[str, Any] | None = None) -> FitResult:
    """Returns the weighted, refitted least-squares fit of ``problem`` to the log's
    ``channels`` (wall time counted from t0), with its covariance and warnings."""
    table = FIT_PARAMS if fit_params is None else fit_params
    idf = params.identify
    names, n = problem.names, len(problem.names)
    meas = np.vstack([log.columns[CHANNELS[c][0]] for c in channels])
    floors = np.array([getattr(idf, CHANNELS[c][1]) for c in channels])
    sigma = floors.copy()

    def residual(theta: np.ndarray) -> np.ndarray:
        sim, _ = problem.model(theta)
        r = ((sim - meas) / sigma[:, None]).ravel()
        if not np.all(np.isfinite(r)):
            return np.full(r.size, 1e10)  # an unstable model: a large, finite misfit
        return r

    def refit(x: np.ndarray) -> None:
        sim, _ = problem.model(x)
        sigma[:] = np.maximum(np.sqrt(np.mean((sim - meas) ** 2, axis=1)), floors)

    if np.all(residual(problem.x_start()) == 1e10):
        raise IdentifyError(
            "the model with the start values of --params is unstable on this log (its response "
            "grows without bound); valid: start values nearer the device's"
        )
    nfev_max = int(idf.max_evaluations) * (n + len(problem.nuisance) + 1)
    res, nfev = _least_squares(residual, problem, refit, nfev_max)
    x = res.x
    sim, p_fit = problem.model(x)
    value = x[:n] * problem.scale
    if res.status <= 0 or not np.all(np.isfinite(sim)):
        _not_converged(res, names, value, nfev_max, table)
    full_scale = np.concatenate([problem.scale, problem.nuisance_scale])
    cov = _covariance(residual, x, problem, len(channels))
    cov_hac = cov[0] * np.outer(full_scale, full_scale)
    cov_white = cov[1] * np.outer(full_scale, full_scale)
    # The larger of the two: the white-noise formula holds where a channel is weighted by
    # more than its residual (a sensor under its floor, whose residual is then the fit's own
    # error, not noise: the HAC estimate is too small there), HAC where the residuals are
    # coloured (model error, noise through the loop's filters).
    std_w = np.sqrt(np.clip(np.diag(cov_white), 0.0, np.inf))
    std_all = np.maximum(std_w, np.sqrt(np.clip(np.diag(cov_hac), 0.0, np.inf)))
    std = std_all[:n]
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov_white[:n, :n] / np.outer(std_w[:n], std_w[:n])
    corr[~np.isfinite(corr)] = np.nan
    lo, hi, scale = problem.lo, problem.hi, problem.scale
    at_bound = [nm for i, nm in enumerate(names)
                if np.isclose(value[i], lo[i], rtol=1e-6, atol=1e-12 * scale[i])
                or np.isclose(value[i], hi[i], rtol=1e-6)]
    return FitResult(
        names=names, start=problem.start, value=value, low=lo, high=hi, std=std, corr=corr,
        sigma={c: float(s) for c, s in zip(channels, sigma)},
        rms={c: float(r) for c, r in zip(channels, np.sqrt(np.mean((sim - meas) ** 2, axis=1)))},
        channels=channels, converged=True, message=str(res.message), nfev=nfev,
        wall_s=time.perf_counter() - t0, simulated=sim, params=p_fit, at_bound=at_bound,
        weak=_weak(names, value, std, idf, table), table=table,
        std_white=std_w[:n], hac_lag=int(cov[2]),
        rho1=float(cov[3]),
        initial_state={nm: (float(x[n + k] * problem.nuisance_scale[k]), float(std_all[n + k]),
                            unit) for k, (nm, unit) in enumerate(problem.nuisance)},
    )


def _covariance(residual: Callable[[np.ndarray], np.ndarray], x: np.ndarray,
                problem: Problem, n_channels: int) -> tuple[np.ndarray, np.ndarray, int, float]:
    """Returns (the HAC covariance, the white-noise covariance (J^T J)^-1, the lag window L
    [rows], the lag-1 autocorrelation of the scores) of theta at the optimum x.

    White noise: (J^T J)^-1 of the weighted Jacobian. That holds only where each channel's
    residual is white with the RMS it is weighted by. The HAC (heteroskedasticity and
    autocorrelation consistent, Newey-West) sandwich A^-1 M A^-1, A = J^T J, holds for
    coloured residuals too: M is the long-run covariance of the per-row scores s_t = J_t^T r_t
    (summed over the channels), with a Bartlett window of L rows from the scores' lag-1
    autocorrelation rho (Andrews' AR(1) rule, L = 1.1447 (alpha N)^(1/3), alpha =
    4 rho^2 / ((1 - rho)^2 (1 + rho)^2)), by overlapping blocks of L + 1 rows."""
    lb, ub = problem.full_bounds()
    J = _jacobian(residual, x, lb, ub)
    r = residual(x)
    norm = np.sqrt(np.sum(J * J, axis=0))
    norm[norm == 0] = 1.0  # (a column of zeros: _inverse marks it undetermined)
    Jn = J / norm  # columns of unit length: the inverse of a well-scaled matrix
    bread = _inverse(Jn.T @ Jn) / np.outer(norm, norm)
    rows = r.size // n_channels
    scores = (J * r[:, None]).reshape(n_channels, rows, -1).sum(axis=0)  # (N, P)
    lag, rho = _lag_window(scores)
    c = np.vstack([np.zeros((1, scores.shape[1])), np.cumsum(scores, axis=0)])
    blocks = c[lag + 1:] - c[:-lag - 1]  # the sums of rows t..t+L
    meat = blocks.T @ blocks / (lag + 1) * rows / blocks.shape[0]
    finite = np.isfinite(np.diag(bread))
    hac = np.full_like(bread, np.inf)
    b = bread[np.ix_(finite, finite)]
    hac[np.ix_(finite, finite)] = b @ meat[np.ix_(finite, finite)] @ b
    return hac, bread, lag, rho


def _lag_window(scores: np.ndarray) -> tuple[int, float]:
    """Returns (Andrews' Bartlett lag window [rows], the scores' mean lag-1 autocorrelation,
    weighted by their variances) of the (N, P) scores, capped at N / 5."""
    s = scores - scores.mean(axis=0)
    var = np.sum(s * s, axis=0)
    ok = var > 0
    rho_p = np.sum(s[1:] * s[:-1], axis=0)[ok] / var[ok]
    rho_p = np.clip(rho_p, -0.999, 0.999)
    w = (var[ok] / s.shape[0]) ** 2
    num = np.sum(w * 4 * rho_p ** 2 / ((1 - rho_p) ** 6 * (1 + rho_p) ** 2))
    den = np.sum(w / (1 - rho_p) ** 4)
    alpha = num / den if den > 0 else 0.0
    lag = math.ceil(1.1447 * (alpha * s.shape[0]) ** (1.0 / 3.0))
    rho = float(np.sum(w * rho_p) / np.sum(w)) if np.sum(w) > 0 else 0.0
    return max(0, min(lag, s.shape[0] // 5)), rho


def _not_converged(res: Any, names: list[str], value: np.ndarray, nfev_max: int,
                   table: dict[str, Any]) -> None:
    why = ("it spent its budget of model evaluations (identify.max_evaluations x (n + 1), n "
           f"the parameters and the initial state's offsets fitted: {nfev_max})"
           if res.status == 0 else f"scipy: {res.message}")
    best = ", ".join(f"{n} = {v:.6g} {table[n].unit}" for n, v in zip(names, value))
    raise NotConvergedError(
        f"the fit of {', '.join(names)} did not converge: {why}; the best point reached: "
        f"{best} (cost {res.cost:.6g}); no identified.toml was written; valid: fewer "
        "parameters, start values nearer the device's, a longer or richer log"
    )


def _weak(names: list[str], value: np.ndarray, std: np.ndarray, idf: Any,
          table: dict[str, Any]) -> dict[str, str]:
    """Returns {name: why} of each parameter the log does not identify well."""
    weak: dict[str, str] = {}
    for i, n in enumerate(names):
        half = 1.96 * std[i]
        fp = table[n]  # a friction, damping or delay term near 0: against its typical size
        ref = max(abs(value[i]), fp.typical) if fp.may_be_zero else abs(value[i])
        if not np.isfinite(half):
            weak[n] = "the log gives no information on it (its Jacobian column lies in the others')"
        elif half > idf.max_relative_interval * ref:
            of = "the value" if ref == abs(value[i]) else f"its typical size {ref:g} {fp.unit}"
            weak[n] = (f"its 95 % half-interval is {half / ref:.1%} of {of} (over "
                       f"{idf.max_relative_interval:.0%})")
    return weak



def _jacobian(fun, x: np.ndarray, lb: np.ndarray, ub: np.ndarray,
              rel: float = 1e-5) -> np.ndarray:
    """Returns the Jacobian of fun at x by central differences (one-sided at a bound)."""
    cols = []
    f0 = None
    for i in range(x.size):
        h = rel * max(abs(x[i]), 1.0)
        xp, xm = x.copy(), x.copy()
        if x[i] - h < lb[i]:
            f0 = fun(x) if f0 is None else f0
            xp[i] += h
            cols.append((fun(xp) - f0) / h)
            continue
        if x[i] + h > ub[i]:
            f0 = fun(x) if f0 is None else f0
            xm[i] -= h
            cols.append((f0 - fun(xm)) / h)
            continue
        xp[i] += h
        xm[i] -= h
        cols.append((fun(xp) - fun(xm)) / (2.0 * h))
    return np.column_stack(cols)


def _inverse(a: np.ndarray) -> np.ndarray:
    """Returns the inverse of the symmetric a, with inf on the diagonal of directions it does
    not determine (singular values below 1e-12 of the largest)."""
    u, s, vt = np.linalg.svd(a)
    keep = s > 1e-12 * s[0]
    inv = (vt.T[:, keep] / s[keep]) @ u[:, keep].T
    if not keep.all():
        null = vt[~keep]
        for i in range(a.shape[0]):
            if np.any(np.abs(null[:, i]) > 1e-6):
                inv[i, i] = np.inf
    return inv




def check_fit_params(params: ParamSet, names: list[str],
                     fit_params: dict[str, Any] | None = None) -> None:
    """Raises ParameterError where a start value the fit needs is not usable (a fitted
    stiffness, mass or inertia of 0)."""
    table = FIT_PARAMS if fit_params is None else fit_params
    for n in names:
        fp = table[n]
        v = getattr(getattr(params, fp.section), fp.field)
        if not fp.may_be_zero and v <= 0:
            raise ParameterError(f"{fp.section}.{fp.field} must be > 0 to start a fit of {n}")
