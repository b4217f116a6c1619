"""Returns the adaptive gain sets for 1, 2 and 5 kHz and the procedure that made them (issue 15).

The PD part comes from the practical sets of :mod:`analysis.gain_design` (their radius and
error targets are met by the frozen loop); this module designs what adapting adds:

1. **Excitation** (:func:`regressor_rms`): the rates of (A11) before the gains,
   rho_i = (Y^T s)_i, on the design scenario (lumped plant, partial compensation, constant
   300 N, torso motion (101)) with the estimates frozen at a_hat(0), from the very kernel the
   runs use (one step with gamma = 1 from the saved state, then the estimates put back).
   Their RMS over the evaluation window says how strongly the gait drives each estimate.
2. **Adaptation speed** (:func:`design_gammas`): gamma_i = |a_i - a_hat_i(0)| / (tau rho_i,rms),
   so that at the gait's excitation each estimate could cross its initial error in about
   tau seconds (``SETTLE_TAU_S``). A parameter the scenario does not excite
   (rho_i,rms = 0, e.g. a8 without z'') keeps the Table 1 gain; it does not move anyway.
3. **Margin over the box** (:func:`box_radius`): the sampled-loop spectral radius with the
   estimates frozen at every corner of the projection box (2^8 corners), at a_hat(0) and at
   a, with and without a one-period measurement delay for the delay-robust bases: the
   estimates may sit anywhere in the box, and the frozen loop must keep radius <= 0.98
   there. The box is the widest of ``BOX_CANDIDATES`` that keeps it.
4. **Law**: projection onto that box (docs/robust_adaptation.md), so the estimates never
   leave the region where step 3 holds.
5. **Verification** (:func:`evaluate`): the adaptive set on the design scenario; the max
   force error after 5 s, the settling time of each estimate (:func:`settling_time`: its
   gait-period mean within 1 % of its box width of the final one) and the share of time it
   rests on a bound of its box (:func:`at_bounds`).

Frozen-estimate margins are the usual two-time-scale argument: valid while adapting is slow
against the loop (tau = 5 s against loop poles of tens of ms); the simulations check it.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any, cast

import numpy as np

from analysis.gain_design import gainset_path
from bws_mj import stability as st
from bws_mj.loop import RunResult, simulate
from bws_mj.params import DEFAULTS, ParamSet, load_params
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from controllers import kernel, make_controller
from controllers.base import Controller
from controllers.paper import PaperController

#: Designed time [s] in which an estimate could cross its initial error at the gait's excitation.
SETTLE_TAU_S = 5.0
DESIGN_COMPENSATION = "partial"
DESIGN_DURATION_S = DEFAULTS.run.duration_s
#: Window [s] of the RMS of the excitation and of the error figures.
WINDOW_START_S = DEFAULTS.reference.constant_window_start_s
#: Ratios to a tried for each parameter's box, from a_hat(0) = a outwards (down, up).
BOX_GRID_LOW = (0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.25)
BOX_GRID_HIGH = (1.1, 1.25, 1.4, 1.6, 2.0, 2.5, 3.0, 4.0)
#: Exponents that shrink every range together until the corners of the box hold the margin.
BOX_SHRINK = (1.0, 0.85, 0.7, 0.55, 0.4, 0.3, 0.2, 0.1)
#: The practical sets start from the identified model (a_hat(0) = a): with these PD gains
#: the frozen loop at the paper's a_hat(0) = 0.5 a is unstable (a4 at half its value).
INITIAL_ESTIMATE_RATIO = 1.0
RADIUS_TARGET = DEFAULTS.design_targets.radius_target
#: The shipped adaptive sets: name -> (the practical set whose PD part they take, controller).
ADAPTIVE_SETS = {
    "adaptive_1khz": ("rate_1khz", "adaptive-force-integral"),
    "adaptive_2khz": ("rate_2khz_delay_robust", "adaptive-force-integral"),
    "adaptive_5khz": ("rate_5khz_force_integral", "adaptive-force-integral"),
}


class _Probe(Controller):
    """Returns the frozen adaptive controller that also records rho of (A11) each period."""

    adaptive = False

    def __init__(self, inner: PaperController, n: int):
        super().__init__(inner.params, inner.period_s)
        self.name = f"probe({inner.name})"
        self.inner = inner
        self.inner.cfg["gamma"] = 1.0
        self.inner.cfg["law"] = kernel.LAW_PAPER
        self.inner.cfg["projection"] = 0.0
        self.rho = np.zeros((n, 8))
        self.k = 0

    def reset(self) -> None:
        super().reset()
        self.inner.reset()
        self.k = 0

    def step(self, t: float, meas: np.ndarray, ref: np.ndarray) -> float:
        ahat = self.inner.state["a_hat"][0]
        before = ahat.copy()
        u = self.inner.step(t, meas, ref)
        if self.k < len(self.rho):
            self.rho[self.k] = (ahat - before) / self.period_s
        ahat[:] = before  # frozen at a_hat(0)
        self.out[:] = self.inner.out
        self.k += 1
        return u


def regressor_rms(params: ParamSet, controller: str, rate_hz: float, *,
                  duration_s: float = DESIGN_DURATION_S) -> np.ndarray:
    """Returns the RMS (8,) over t >= WINDOW_START_S of rho = Y^T s of (A11), estimates
    frozen at a_hat(0), on the design scenario at ``rate_hz``."""
    n = round(duration_s * rate_hz)
    probe = _Probe(cast(PaperController, make_controller(controller, params, 1.0 / rate_hz)), n)
    r = simulate(
        RunSpec.of(params, Scenario("constant", DESIGN_COMPENSATION, duration_s), probe,
                   control_rate_hz=rate_hz, log_rate_hz=10.0),
        progress=False,
    )
    if r.metrics["ended"] != "completed":
        raise RuntimeError(f"the frozen loop of {controller} at {rate_hz:g} Hz {r.metrics['ended']}")
    k0 = round(WINDOW_START_S * rate_hz)
    return np.sqrt(np.mean(probe.rho[k0:n] ** 2, axis=0))


def design_gammas(params: ParamSet, controller: str, rate_hz: float, box: tuple[np.ndarray, np.ndarray],
                  tau_s: float = SETTLE_TAU_S) -> np.ndarray:
    """Returns gamma (8,): the box's half-width d_i = max(hi_i - a_i, a_i - lo_i) over
    (tau rho_rms,i), so that at the gait's excitation an estimate could cross half its box in
    about tau; Table 1's gain where the scenario does not excite the parameter (rho_rms = 0)."""
    a = params.device.a_vector()
    lo, hi = box
    rms = regressor_rms(params, controller, rate_hz)
    table1 = ParamSet().adaptation.gamma()
    d = np.maximum(hi - a, a - lo)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = d / (tau_s * rms)
    return np.where(np.isfinite(g) & (rms > 0), g, table1)


def _radius(params: ParamSet, controller: str, rate_hz: float, est: np.ndarray, delay: bool) -> float:
    worst = 0.0
    for d in ((False, True) if delay else (False,)):
        J = st.sampled_map(params, controller, rate_hz, est, measurement_delay=d)
        worst = max(worst, float(np.max(np.abs(np.linalg.eigvals(J)))))
    return worst


def box_radius(params: ParamSet, controller: str, rate_hz: float,
               box: tuple[np.ndarray, np.ndarray], *, measurement_delay: bool = False) -> float:
    """Returns the largest sampled-loop spectral radius with the estimates frozen at any
    corner of the box (low, high: absolute, (8,) each), at a_hat(0) or at a."""
    a = params.device.a_vector()
    lo, hi = box
    points = [a * params.adaptation.initial_estimate_ratio, a]
    points += [np.where(np.array(c, bool), hi, lo) for c in itertools.product((0, 1), repeat=8)]
    return max(_radius(params, controller, rate_hz, e, measurement_delay) for e in points)


def design_box(params: ParamSet, controller: str, rate_hz: float, *,
               measurement_delay: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """Returns the projection box (low, high ratios to a, (8,) each) and its worst radius.

    Each parameter alone gets the widest [low, high] of BOX_GRID around 1 (its a_hat(0)) that
    keeps the frozen loop's radius <= RADIUS_TARGET with the others at a; then all the ranges
    shrink together (in log) until every corner of the box keeps it too.
    """
    a = params.device.a_vector()
    lo = np.ones(8)
    hi = np.ones(8)
    for i in range(8):
        for bound, grid in ((lo, BOX_GRID_LOW), (hi, BOX_GRID_HIGH)):
            for f in grid:  # outwards from 1 until the margin is lost
                e = a.copy()
                e[i] *= f
                if _radius(params, controller, rate_hz, e, measurement_delay) > RADIUS_TARGET:
                    break
                bound[i] = f
    for shrink in BOX_SHRINK:
        lo_s, hi_s = lo ** shrink, hi ** shrink
        r = box_radius(params, controller, rate_hz, (lo_s * a, hi_s * a),
                       measurement_delay=measurement_delay)
        if r <= RADIUS_TARGET:
            return lo_s, hi_s, r
    return np.ones(8), np.ones(8), float("nan")


def settling_time(result: RunResult, params: ParamSet, *, period_s: float = 1.0,
                  tol: float = 0.01) -> list[float]:
    """Returns, for each estimate, the time [s] after which its mean over each gait period
    (``period_s``; the torso motion (101) repeats every 1 s) stays within ``tol`` x its box
    width of the last period's mean (0: settled from the first period on); nan without
    estimates in the log."""
    names = [f"a_hat_{i}" for i in range(1, 9)]
    if names[0] not in result.columns:
        return [float("nan")] * 8
    t = result.column("t_s")
    a = params.device.a_vector()
    lo, hi = params.adaptation.box(a)
    n = int(t[-1] // period_s)
    out = []
    for i, c in enumerate(names):
        x = result.column(c)
        means = np.array([x[(t >= k * period_s) & (t < (k + 1) * period_s)].mean() for k in range(n)])
        width = hi[i] - lo[i]
        bad: Any = np.nonzero(np.abs(means - means[-1]) > tol * width)[0] if np.isfinite(width) and width > 0 else []
        out.append(float((bad[-1] + 1) * period_s) if len(bad) else 0.0)
    return out


def at_bounds(result: RunResult, params: ParamSet) -> list[float]:
    """Returns, for each estimate, the fraction of the logged rows it spends on its box's bound."""
    a = params.device.a_vector()
    lo, hi = params.adaptation.box(a)
    return [float(np.mean(np.isclose(result.column(f"a_hat_{i + 1}"), lo[i]) |
                          np.isclose(result.column(f"a_hat_{i + 1}"), hi[i]))) for i in range(8)]


def design(name: str, *, tau_s: float = SETTLE_TAU_S) -> dict[str, Any]:
    """Returns the design of one shipped adaptive set: box, gammas and the figures."""
    base_name, controller = ADAPTIVE_SETS[name]
    base = load_params(base_name)
    base = base.replace({"adaptation": {"initial_estimate_ratio": INITIAL_ESTIMATE_RATIO,
                                        "box_low_ratio": INITIAL_ESTIMATE_RATIO,
                                        "box_high_ratio": INITIAL_ESTIMATE_RATIO},
                         "design": base.to_dict()["design"]})
    rate = base.design.control_rate_hz
    delay = base.design.robust_to_delay
    lo, hi, radius = design_box(base, controller, rate, measurement_delay=delay)
    a = base.device.a_vector()
    gammas = design_gammas(base, controller, rate, (lo * a, hi * a), tau_s)
    return {"name": name, "base": base_name, "controller": controller, "rate_hz": rate,
            "robust_to_delay": delay, "gammas": gammas, "box_low": lo, "box_high": hi,
            "box_radius": radius}


def _floats(x: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in x) + "]"


def toml_text(d: dict[str, Any], base_text: str) -> str:
    """Returns the TOML of a designed set: the base's [gains], its own [design], [adaptation]."""
    gains = base_text[base_text.index("[gains]"):].strip()
    g = "\n".join(f"gamma_{i + 1} = {v:.4g}" for i, v in enumerate(d["gammas"]))
    return (
        f"# Adaptive gain set for {d['rate_hz'] / 1e3:g} kHz (issue 15), made by\n"
        f"# `python -m analysis.adaptive_design`: PD part of {d['base']}; projection box per\n"
        f"# parameter where the frozen sampled loop keeps radius <= 0.98 at every corner (worst\n"
        f"# {d['box_radius']:.4f}{', with and without a one-period delay' if d['robust_to_delay'] else ''});"
        f" gammas for {SETTLE_TAU_S:g} s to cross half\n"
        "# the box at the gait's excitation. Starts from the identified model (a_hat(0) = a).\n"
        "[design]\n"
        f"controller = [\"{d['controller']}\"]\n"
        f"control_rate_hz = {d['rate_hz']:.1f}\n"
        f"robust_to_delay = {'true' if d['robust_to_delay'] else 'false'}\n"
        f"{gains}\n"
        "[adaptation]\n"
        "law = \"projection\"\n"
        f"initial_estimate_ratio = {INITIAL_ESTIMATE_RATIO:g}\n"
        f"box_low_ratio = {_floats(d['box_low'])}\n"
        f"box_high_ratio = {_floats(d['box_high'])}\n"
        f"{g}\n"
    )


def write_all(directory: Path) -> list[dict[str, Any]]:
    """Designs every set of ADAPTIVE_SETS and writes DIRECTORY/NAME.toml; returns the designs."""
    out = []
    for name in ADAPTIVE_SETS:
        d = design(name)
        if not np.isfinite(d["box_radius"]):
            raise RuntimeError(f"{name}: no box keeps radius <= 0.98 at its corners")
        text = toml_text(d, gainset_path(d["base"]).read_text())
        (Path(directory) / f"{name}.toml").write_text(text)
        out.append(d)
    return out


def evaluate(name: str, *, duration_s: float = DESIGN_DURATION_S, plant: str = "lumped",
             plant_options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Returns the figures of a shipped adaptive set on the design scenario."""
    p = load_params(name)
    r = simulate(
        RunSpec.of(p, Scenario("constant", DESIGN_COMPENSATION, duration_s),
                   p.design.controllers[0], plant=plant, plant_options=plant_options),
        progress=False,
    )
    m = r.metrics
    return {"gainset": name, "plant": plant, "ended": m["ended"], "duration_s": duration_s,
            "max_force_error_after_5s_N": m["max_force_error_N"],
            "rms_force_error_after_5s_N": m["rms_force_error_N"],
            "max_abs_torque_after_5s_Nm": m["max_abs_torque_window_Nm"],
            "estimates_settle_s": settling_time(r, p), "fraction_at_bound": at_bounds(r, p),
            "estimates_end_over_a": list(np.array([r.column(f"a_hat_{i}")[-1] for i in range(1, 9)])
                                         / p.device.a_vector())}


if __name__ == "__main__":  # pragma: no cover - regenerates the shipped sets
    import sys

    for d in write_all(Path(sys.argv[1]) if len(sys.argv) > 1 else
                       Path(__file__).resolve().parents[1] / "bws_mj" / "gainsets"):
        print(d["name"], _floats(d["box_low"]), _floats(d["box_high"]), f"{d['box_radius']:.4f}",
              _floats(d["gammas"]))
