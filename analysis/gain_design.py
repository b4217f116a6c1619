"""Returns gain sets for practical control rates (1, 2, 5 kHz) and the procedure that made them.

Design procedure (issue 7, item 5), each step a function here:

1. **Structure** (:func:`bws_mj.stability.predicted_continuous_poles`): with the exact
   model the continuous loop is triangular; its poles are -K_Da/a1, -Lambda_a, -2K_Dp/a2,
   -Lambda_p and the zero dynamics -k_s/b_s = -322.7/s.
2. **What the force error is made of** (:func:`disturbance_harmonics`,
   :func:`predicted_max_error_n`): with partial compensation the controller lacks
   d = a8/2 z'' + a4/2 z' of the passive equation; for the torso motion (101) d has a
   1 Hz and a 2 Hz harmonic (7.7 N and 16.5 N). The passive error obeys
   (a2/2) s_p' + K_Dp s_p = d, so e_p = d / ((a2/2 s + K_Dp)(s + Lambda_p)) and the
   largest error after the transient is at most sum_k |d_k| / |den(j w_k)| (the sum of
   the harmonic amplitudes; the simulations agree with it within 1 %). With the
   force-integral structure the denominator is (a2/2 s + K_Dp)(s^2 + Lambda_p s + Lambda_i)/s.
3. **Margin** (:func:`bws_mj.stability.spectral_radius`): every eigenvalue of the
   sampled map (the implementation at the rate, 6 or 7 states) has |z| <= 0.98. The
   margin is measured on *all* eigenvalues, the slow ones included: a pole at -Lambda
   maps to exp(-Lambda T), so the margin needs Lambda_a, Lambda_p >= -ln(0.98) x rate
   (20.2/s at 1 kHz, 40.4/s at 2 kHz, 101/s at 5 kHz). Table 1's Lambda = 1/s can never
   have it (exp(-1/f) > 0.98 for any rate above 50 Hz).
4. **Search** (:func:`search`): a log-spaced grid over Lambda_a, K_Da, Lambda_p, K_Dp
   (and Lambda_i) scaled with the rate; keep the candidates with radius <= 0.98 and a
   predicted error <= half the 15 N target; take the one with the smallest radius.
5. **Verification** (:func:`evaluate`): lumped plant, partial compensation, constant
   300 N, torso motion (101): max |force error| over t >= 5 s <= 15 N and max |torque|
   over t >= 5 s <= 5 N m. The torque bound is stated after the start: the constant
   reference starts with a 300 N step error (rope at 0 N, Section 7), and the loop's
   response to that step is hundreds of N m for any gains that meet the error target;
   with the sigmoid tightening (102) the whole-run torque is also reported.

6. **Robustness** (:func:`search` with ``robust_to_delay``,
   :func:`analysis.gain_design_mujoco.evaluate_mujoco`): the sets above lose stability
   with one period of measurement delay (radius 1.2-1.35), so the ``*_delay_robust``
   sets keep radius <= 0.98 with and without it. The MuJoCo plant's torque limit makes
   theta_ad wind up during the 300 N start; the force-integral sets therefore bound the
   torque themselves at the servo's peak (multibody.servo_torque_limit_nm) with
   conditional-integration anti-windup, which holds |torque| <= 5 N m over the whole
   run, the start included.

7. **Sectioned rope** (:func:`analysis.gain_design_mujoco.search_on_rope`, issue 16): a
   pulley's inertia between stiff rope sections and the rope's own axial modes are not
   in the lumped map; the grid of step 4 is re-checked by the MuJoCo plant's sampled map
   with them (:func:`bws_mj.stability.spectral_radius_mujoco`), with the delay for the
   delay-robust sets, which makes the ``*_rope`` sets.

What limits the paper's structure (:func:`paper_structure_limit`): step 2 needs
K_Dp |j w + Lambda_p| ~ K_Dp Lambda_p >= sum |d_k| / 15 N ~ 1.6; the sampled loop bounds
that product (the two force poles -2K_Dp/a2 and -Lambda_p must both stay well inside the
sampling rate), about 1.5 at 1 kHz with the 0.98 margin, growing ~ rate^2. Hence at 1 kHz
the paper's structure reaches ~16 N at best, and the shipped 1 kHz set uses the
force-integral controller (:mod:`controllers.force_integral`), whose integral raises the
loop gain at the 1-2 Hz of the torso motion without raising the sampled poles.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bws_mj import stability as st
from bws_mj.errors import ParameterError
from bws_mj.loop import RunResult, simulate
from bws_mj.params import DEFAULTS, ParamSet, load_params, shipped_gainsets
from bws_mj.plants.lumped import LumpedPlant
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from controllers.force_integral import ForceIntegralController
from controllers.paper import PaperController

#: Targets of issue 7 for the practical gain sets.
RADIUS_TARGET = DEFAULTS.design_targets.radius_target
MAX_ERROR_TARGET_N = DEFAULTS.design_targets.max_error_n
MAX_TORQUE_TARGET_NM = DEFAULTS.design_targets.max_torque_nm
#: The evaluation scenario: partial compensation, constant 300 N, torso motion (101).
EVAL_COMPENSATION = "partial"
EVAL_DURATION_S = DEFAULTS.design_targets.eval_duration_s

@dataclass(frozen=True)
class GainSet:
    """Returns one shipped gain set: its parameters (with their [design]) and source file.

    Everything comes from the TOML file: the gains (Lambda_i and the torque bound of the
    force-integral sets included) and the [design] table (controllers, control rate,
    robust_to_delay). The set is evaluated with the first of its design controllers.
    """

    name: str
    params: ParamSet
    overrides: dict[str, Any]
    path: str

    @property
    def control_rate_hz(self) -> float:
        """Returns the rate [Hz] the set was designed for (design.control_rate_hz)."""
        return self.params.design.control_rate_hz

    @property
    def controller(self) -> str:
        """Returns the controller the set was designed for (the first of design.controllers)."""
        return self.params.design.controllers[0]

    @property
    def lambda_i_per_s2(self) -> float:
        """Returns the force-integral gain Lambda_i [1/s^2] (0 for the paper's structure)."""
        return self.params.gains.lambda_i_per_s2

    @property
    def torque_limit_nm(self) -> float:
        """Returns the force-integral controller's torque bound [N m] (0: none)."""
        return self.params.gains.torque_limit_nm

    @property
    def robust_to_delay(self) -> bool:
        """Returns whether the set was designed to hold the radius target with a delay too."""
        return self.params.design.robust_to_delay

    def controller_spec(self) -> st.ControllerSpec:
        """Returns what :func:`bws_mj.stability.sampled_map` and :func:`run` accept."""
        if self.controller == "force-integral":
            li, umax = self.lambda_i_per_s2, self.torque_limit_nm
            return lambda p, dt: _force_integral(p, dt, li, umax)
        return self.controller


def _force_integral(params: ParamSet, period_s: float, lambda_i: float,
                    torque_limit_nm: float = 0.0) -> PaperController:
    return ForceIntegralController(params, period_s, lambda_i, torque_limit_nm)


def gainset_names() -> list[str]:
    """Returns the names of the shipped gain sets (bws_mj/gainsets/*.toml) in report order.

    The plain sets (``rate_<N>khz``) first, then their variants, each group by design rate.
    """
    sets = shipped_gainsets()
    rates = {n: load_params(path).design.control_rate_hz for n, path in sets.items()}
    return sorted(sets, key=lambda n: ("_" in n.removeprefix("rate_"), rates[n], n))


def paper_structure_gainset_names() -> list[str]:
    """Returns :func:`gainset_names` whose design controller is of the paper's structure
    (the sets the radius analysis of ``bws_mj.stability`` reads; the others, e.g. ``lqg``,
    are judged by their margins: ``analysis.drive_design.rejudge``)."""
    return [n for n in gainset_names()
            if (load_params(shipped_gainsets()[n]).design.controllers or ("model-based",))[0]
            in st.ANALYSABLE]


def design_rates_hz() -> list[float]:
    """Returns the control rates [Hz] the shipped gain sets were designed for, ascending."""
    return sorted({load_params(path).design.control_rate_hz for path in shipped_gainsets().values()})


def gainset_path(name: str) -> Path:
    """Returns the path of the shipped TOML file of gain set ``name``."""
    sets = shipped_gainsets()
    if name not in sets:
        raise ParameterError(f"unknown gain set {name!r}; valid: {', '.join(gainset_names())}")
    return sets[name]


def load_gainset(name: str) -> GainSet:
    """Returns the shipped gain set ``name`` (one of :func:`gainset_names`) with its parameters."""
    path = gainset_path(name)
    params = load_params(path)
    if not params.design.controllers or params.design.control_rate_hz <= 0.0:
        raise ParameterError(
            f"gain set {name!r} ({path}) must state its [design]: controller = [...] and "
            f"control_rate_hz > 0"
        )
    return GainSet(
        name=name,
        params=params,
        overrides=tomllib.loads(path.read_text(encoding="utf-8")),
        path=str(path),
    )


# --------------------------------------------------------------------------- step 2


def disturbance_harmonics(params: ParamSet) -> list[dict[str, float]]:
    """Returns the harmonics of d = a8/2 z'' + a4/2 z' [N] for the torso motion (101).

    z = A (sin w t - sin 2 w t): the k-th harmonic (k = 1, 2) of d has amplitude
    A k w sqrt((a4/2)^2 + (a8/2 k w)^2) (with sign -1 for k = 2, irrelevant to |d_k|).
    """
    a = params.device.a_vector()
    amp = params.torso.amplitude_m
    w = 2.0 * math.pi * params.torso.stride_frequency_hz
    rows = []
    for k in (1, 2):
        wk = k * w
        rows.append({
            "harmonic": k,
            "omega_rad_per_s": wk,
            "amplitude_N": amp * wk * math.hypot(0.5 * a[3], 0.5 * a[7] * wk),
        })
    return rows


def error_transfer(params: ParamSet, omega: np.ndarray, lambda_i_per_s2: float = 0.0) -> np.ndarray:
    """Returns e_p / d at j omega for the passive error dynamics (complex, shape of omega)."""
    a = params.device.a_vector()
    g = params.gains
    s = 1j * np.asarray(omega, float)
    den = (0.5 * a[1] * s + g.k_dp) * (s * s + g.lambda_p * s + lambda_i_per_s2) / s
    return 1.0 / den


def predicted_max_error_n(params: ParamSet, lambda_i_per_s2: float = 0.0) -> float:
    """Returns the bound sum_k |d_k| |e_p/d (j w_k)| [N] on the steady force error (step 2)."""
    h = disturbance_harmonics(params)
    w = np.array([r["omega_rad_per_s"] for r in h])
    d = np.array([r["amplitude_N"] for r in h])
    return float(np.sum(d * np.abs(error_transfer(params, w, lambda_i_per_s2))))


# --------------------------------------------------------------------------- steps 3-4


def _with_gains(base: ParamSet, la: float, kda: float, lp: float, kdp: float) -> ParamSet:
    return base.replace({"gains": {"lambda_a": float(la), "k_da": float(kda),
                                   "lambda_p": float(lp), "k_dp": float(kdp)}})


def search(
    rate_hz: float,
    *,
    force_integral: bool = False,
    base: ParamSet | None = None,
    radius_target: float = RADIUS_TARGET,
    error_goal_n: float = 0.5 * MAX_ERROR_TARGET_N,
    n_grid: int = 10,
    robust_to_delay: bool = False,
) -> list[dict[str, Any]]:
    """Returns the candidates of the grid with radius <= radius_target, best first.

    Grid (scaled with f = rate / 1 kHz): Lambda_a in {25, 50, 100} f, K_Da in
    {0.005, 0.01, 0.02} f, Lambda_p in [30, 1500] f, K_Dp in [3e-4, 8e-3] f (log-spaced,
    n_grid each) and Lambda_i in [1e3, 1e5] (force-integral only). Order: candidates with
    a predicted error <= error_goal_n by increasing radius, then the rest by error.
    ``robust_to_delay``: the radius is the larger of the loop without and with a one-period
    measurement delay (:func:`bws_mj.stability.sampled_map`), so both must meet the target.
    """
    base = base or ParamSet()
    f = rate_hz / 1000.0
    las, kdas = [25 * f, 50 * f, 100 * f], [0.005 * f, 0.01 * f, 0.02 * f]
    lps = np.geomspace(30 * f, 1500 * f, n_grid)
    kdps = np.geomspace(3e-4 * f, 8e-3 * f, n_grid)
    lis = np.geomspace(1e3, 1e5, 5) if force_integral else [0.0]
    out = []
    for la, kda, lp, kdp, li in itertools.product(las, kdas, lps, kdps, lis):
        p = _with_gains(base, la, kda, lp, kdp)
        spec: st.ControllerSpec = (
            (lambda pp, dt, li=li: _force_integral(pp, dt, li)) if force_integral else "model-based"
        )
        rho = st.spectral_radius(p, spec, rate_hz)
        if robust_to_delay and rho <= radius_target:
            rho = max(rho, st.spectral_radius(p, spec, rate_hz, measurement_delay=True))
        if rho <= radius_target:
            out.append({"lambda_a": la, "k_da": kda, "lambda_p": float(lp), "k_dp": float(kdp),
                        "lambda_i_per_s2": float(li), "radius": rho,
                        "predicted_error_N": predicted_max_error_n(p, li)})
    good = sorted([c for c in out if c["predicted_error_N"] <= error_goal_n], key=lambda c: c["radius"])
    rest = sorted([c for c in out if c["predicted_error_N"] > error_goal_n],
                  key=lambda c: c["predicted_error_N"])
    return good + rest


def paper_structure_limit(rate_hz: float, *, base: ParamSet | None = None, n_grid: int = 14) -> dict[str, Any]:
    """Returns the best force-loop gain K_Dp Lambda_p of the paper's structure at radius <= 0.98.

    Also the predicted error of that candidate and of the best-error candidate, which is
    what limits the paper's structure at low rates (step 2 against step 3).
    """
    cands = search(rate_hz, base=base, n_grid=n_grid, error_goal_n=0.0)
    if not cands:
        return {"rate_hz": rate_hz, "candidates": 0}
    best_gain = max(cands, key=lambda c: c["k_dp"] * c["lambda_p"])
    best_err = min(cands, key=lambda c: c["predicted_error_N"])
    return {
        "rate_hz": rate_hz,
        "candidates": len(cands),
        "max_kdp_lambda_p": best_gain["k_dp"] * best_gain["lambda_p"],
        "at_max_gain": best_gain,
        "best_predicted_error_N": best_err["predicted_error_N"],
        "at_best_error": best_err,
        "needed_kdp_lambda_p_approx": sum(r["amplitude_N"] for r in disturbance_harmonics(base or ParamSet()))
        / MAX_ERROR_TARGET_N,
    }


# --------------------------------------------------------------------------- step 5


def run(
    params: ParamSet,
    scenario: Scenario,
    controller: st.ControllerSpec,
    rate_hz: float,
    *,
    log_rate_hz: float = DEFAULTS.run.log_rate_hz,
) -> RunResult:
    """Returns a lumped run of any controller spec (names or factories) at ``rate_hz``.

    Controllers whose step is not the paper kernel run through the lumped plant's Python
    interface (``bws_mj.loop`` calls the paper kernel directly on plant="lumped").
    """
    ctrl = st.build_controller(controller, params, 1.0 / rate_hz)
    plant: Any = "lumped"
    if getattr(ctrl, "compiled", True) is False or not isinstance(controller, str):
        plant = LumpedPlant(params.device, 1.0 / rate_hz)
    return simulate(
        RunSpec.of(params, scenario, ctrl, plant=plant, control_rate_hz=rate_hz,
                   log_rate_hz=log_rate_hz),
        progress=False,
    )


def evaluate(gs: GainSet, *, duration_s: float = EVAL_DURATION_S, sigmoid: bool = True) -> dict[str, Any]:
    """Returns the gain set's figures against the targets (radius, error, torque).

    Runs the evaluation scenario on the lumped plant; with ``sigmoid`` also the sigmoid
    reference (102) for 20 s to report the whole-run torque without the 300 N step.
    """
    spec = gs.controller_spec()
    ev = st.sampled_eigenvalues(gs.params, spec, gs.control_rate_hz)
    rho = float(np.max(np.abs(ev)))
    rho_delay = st.spectral_radius(gs.params, spec, gs.control_rate_hz, measurement_delay=True)
    res = run(gs.params, Scenario("constant", EVAL_COMPENSATION, duration_s), spec,
              gs.control_rate_hz, log_rate_hz=gs.control_rate_hz)
    m = res.metrics
    above = np.flatnonzero(np.abs(res["torque_Nm"]) > MAX_TORQUE_TARGET_NM)
    out: dict[str, Any] = {
        "name": gs.name,
        "controller": gs.controller,
        "control_rate_hz": gs.control_rate_hz,
        "gains": gs.overrides.get("gains", {}),
        "lambda_i_per_s2": gs.lambda_i_per_s2,
        "torque_limit_nm": gs.torque_limit_nm,
        "spectral_radius": rho,
        "spectral_radius_with_delay": rho_delay,
        "eigenvalues_z": [[float(z.real), float(z.imag)] for z in ev],
        "equivalent_continuous_per_s": [
            [float(v.real), float(v.imag)] for v in st.equivalent_continuous(ev, gs.control_rate_hz)
        ],
        "predicted_max_error_N": predicted_max_error_n(gs.params, gs.lambda_i_per_s2),
        "stable_run": bool(m["stable"]),
        "max_force_error_after_5s_N": m["max_force_error_N"],
        "rms_force_error_after_5s_N": m["rms_force_error_N"],
        "max_abs_torque_after_5s_Nm": m["max_abs_torque_window_Nm"],
        "max_abs_torque_whole_run_Nm": m["max_abs_torque_Nm"],
        # Every control period is logged here, so this is exact to one period.
        "torque_within_target_from_s": float(res["t_s"][above[-1] + 1]) if above.size else 0.0,
        "minimum_stable_rate_hz": st.minimum_stable_rate_hz(gs.params, spec),
    }
    if sigmoid:
        rs = run(gs.params, Scenario("sigmoid", EVAL_COMPENSATION, DEFAULTS.run.duration_s), spec, gs.control_rate_hz)
        out["sigmoid_max_abs_torque_whole_run_Nm"] = rs.metrics["max_abs_torque_Nm"]
        out["sigmoid_max_force_error_N"] = rs.metrics["max_force_error_N"]
    err = out["max_force_error_after_5s_N"]
    tq = out["max_abs_torque_after_5s_Nm"]
    out["meets_radius"] = rho <= RADIUS_TARGET
    out["meets_radius_with_delay"] = rho_delay <= RADIUS_TARGET
    out["meets_error"] = err is not None and err <= MAX_ERROR_TARGET_N
    out["meets_torque_after_5s"] = tq is not None and tq <= MAX_TORQUE_TARGET_NM
    out["meets_torque_whole_run"] = bool(m["stable"] and m["max_abs_torque_Nm"] <= MAX_TORQUE_TARGET_NM)
    out["meets_all"] = bool(out["meets_radius"] and out["meets_error"] and out["meets_torque_after_5s"])
    return out


def evaluate_all(names: Sequence[str] | None = None, **kw: Any) -> list[dict[str, Any]]:
    """Returns :func:`evaluate` of each shipped gain set (all by default)."""
    return [evaluate(load_gainset(n), **kw) for n in (names or paper_structure_gainset_names())]
