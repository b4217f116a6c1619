"""Returns designs for a drive (``bws design``): gains for a rate and a delay, judged by margins.

Every design is judged the same way (:func:`judge`): the controller as a linear discrete
system (:mod:`analysis.loop_margins`) against the sampled plant with its delay, the rope
``design.rope_scale_low`` .. ``rope_scale_high`` x as stiff as the controller assumes; the
targets are ``[design]``'s ``min_*`` fields. A design meets them at every rope scale or it
is not accepted.

Designers (:data:`DESIGNERS`: controller name -> function(params, spec) -> :class:`Design`):

- ``lqg``: a grid over the LQR's torque weight and integral weight (:func:`design_lqg`),
  the filters from the noise levels of the spec;
- ``model-based``, ``force-integral``, ``adaptive-force-integral``: the grid of
  ``analysis.gain_design.search`` (rate-scaled Lambda_a, K_Da, Lambda_p, K_Dp, Lambda_i),
  coarse, each judged by the margins (the adaptive law with its adaptation off: the PD law
  at a_hat(0) is linear);
- ``cascade``: ``analysis.cascade_design.design_cascade`` (loop shaping from the device's
  physics, one candidate), judged by the same margins.

Among the candidates that meet the margins the one with the smallest predicted force error
(torso bound + 3 x the noise RMS) is taken; with none, the one whose worst margin is the
least short of its target (:func:`shortfall`), reported as not met.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from analysis import loop_margins as lm
from bws_mj.errors import ParameterError
from bws_mj.loop import simulate as run_loop
from bws_mj.params import DEFAULTS, ParamSet
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from controllers import make_controller
from controllers.lqg import LqgController


@dataclass(frozen=True)
class DesignSpec:
    """Returns what a design is for: the rate [Hz], the delay [periods], the servo's torque
    limit [N m], the sensor noises (force [N RMS], torso z [m RMS]) and the targets."""

    control_rate_hz: float
    delay_periods: int
    torque_limit_nm: float
    force_noise_n: float
    torso_noise_m: float
    targets: lm.MarginTargets


@dataclass
class Design:
    """Returns one design: its parameters (``params``, [design] stated), the TOML sections
    that make it (``sections``), its linear map, margins per rope scale and predictions."""

    controller: str
    spec: DesignSpec
    params: ParamSet
    sections: dict[str, dict[str, Any]]
    linear: lm.LinearController
    margins: list[lm.Margins]
    failures: list[str]
    predicted: dict[str, float]
    candidates: int = 1
    simulated: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def met(self) -> bool:
        """Returns whether every target holds at every rope scale."""
        return not self.failures

    @property
    def worst(self) -> dict[str, float]:
        """Returns the least of each margin over the rope scales (largest radius)."""
        return lm.worst(self.margins)


def shortfall(ms: list[lm.Margins], t: lm.MarginTargets) -> float:
    """Returns the worst ratio margin / target over the rope scales (>= 1: met; an unstable
    loop scores below 0)."""
    w = lm.worst(ms)
    if w["radius"] >= 1.0:
        return -w["radius"]
    ratios = []
    gm = min(w["gain_margin_up_db"], w["gain_margin_down_db"])
    for v, tg in ((gm, t.gain_margin_db), (w["phase_margin_deg"], t.phase_margin_deg),
                  (w["delay_margin_periods"], t.delay_margin_periods),
                  (w["modulus_margin"], t.modulus_margin)):
        if tg > 0:
            ratios.append(v / tg)
    return min(ratios) if ratios else 1.0


def judge(params: ParamSet, linear: lm.LinearController, spec: DesignSpec,
          points: int = lm.GRID_POINTS, scales: int = 5) -> tuple[list[lm.Margins], list[str]]:
    """Returns the margins at ``scales`` rope scales (the ends and 1 included) and what
    misses the targets (with the scale). The search judges 3 scales on a coarser grid; the
    design taken is judged again on 5 and the full grid."""
    ms = lm.margins_over_rope(params, linear, spec.control_rate_hz, spec.delay_periods,
                              spec.targets, points=points, n=scales)
    fails = [f"rope {m.rope_scale:g}x: {f}" for m in ms for f in spec.targets.failures(m)]
    return ms, fails


def predict(params: ParamSet, linear: lm.LinearController, spec: DesignSpec) -> dict[str, float]:
    """Returns the predicted force errors [N] of the linear loop (nominal rope)."""
    r, n = spec.control_rate_hz, spec.delay_periods
    torso = lm.predicted_torso_error_n(params, linear, r, n)
    fn = lm.noise_error_rms(params, linear, r, n, 2, spec.force_noise_n)
    zn = lm.noise_error_rms(params, linear, r, n, 4, spec.torso_noise_m)
    return {"torso_bound_n": torso, "force_noise_rms_n": fn, "torso_noise_rms_n": zn,
            "max_estimate_n": torso + 3.0 * math.hypot(fn, zn)}


def _stated(params: ParamSet, controller: str, spec: DesignSpec, ms: list[lm.Margins],
            met: bool, sections: dict[str, dict[str, Any]]) -> tuple[ParamSet, dict]:
    """Returns the designed parameters with their [design] table and the sections to write."""
    w = lm.worst(ms)
    cap = 1000.0
    design = {
        "controllers": [controller], "control_rate_hz": float(spec.control_rate_hz),
        "delay_periods": float(spec.delay_periods), "robust_to_delay": spec.delay_periods > 0,
        "margins_met": bool(met),
        "min_gain_margin_db": spec.targets.gain_margin_db,
        "min_phase_margin_deg": spec.targets.phase_margin_deg,
        "min_delay_margin_periods": spec.targets.delay_margin_periods,
        "min_modulus_margin": spec.targets.modulus_margin,
        "rope_scale_low": spec.targets.rope_scale_low,
        "rope_scale_high": spec.targets.rope_scale_high,
        "gain_margin_db": min(cap, max(0.0, min(w["gain_margin_up_db"], w["gain_margin_down_db"]))),
        "phase_margin_deg": min(cap, max(0.0, w["phase_margin_deg"])),
        "delay_margin_periods": min(cap, max(0.0, w["delay_margin_periods"])),
        "modulus_margin": max(0.0, w["modulus_margin"]),
        "radius": w["radius"],
    }
    out = {**sections, "design": design}
    return params.replace(out), out


def _rank(ms: list[lm.Margins], fails: list[str], pred: dict[str, float], spec: DesignSpec,
          goal_n: float) -> tuple:
    """Returns the sort key of a candidate (smaller: better): met and within the error goal
    by robustness, then met by predicted error, then not met by shortfall."""
    err = pred["max_estimate_n"]
    if not fails and err <= goal_n:
        return (0, -shortfall(ms, spec.targets), err)
    if not fails:
        return (1, err, 0.0)
    return (2, -shortfall(ms, spec.targets), err)


# ----------------------------------------------------------------------------- lqg

#: The LQG grid: torque weights r [1/(N m)^2] and integral weights q_i [1/(N s)^2]
#: (the force weight is 1/N^2).
LQG_R = (1.0e2, 3.0e2, 1.0e3, 3.0e3, 1.0e4)
LQG_QI = (1.0e3, 1.0e4, 1.0e5)
#: Torso-filter jerk densities [m^2/s^5] searched when the torso sensor is noisy (a slower
#: filter passes less of its noise into the feedforward); without noise the [lqg] default.
LQG_PSD_NOISY = (0.3, 3.0, 10.0)
#: Floors of the filters' noise levels (a noiseless sensor would make them singular).
FORCE_NOISE_FLOOR_N = 0.5
TORSO_NOISE_FLOOR_M = 1.0e-5


def lqg_sections(params: ParamSet, spec: DesignSpec, r: float, qi: float,
                 psd: float | None = None) -> dict[str, Any]:
    """Returns the [lqg] table of one LQG candidate."""
    d = dataclasses.asdict(params.lqg)
    if psd is not None:
        d["torso_jerk_psd_m2_per_s5"] = float(psd)
    d.update(delay_periods=float(spec.delay_periods), r_torque_per_nm2=float(r),
             q_integral_per_n2s2=float(qi), torque_limit_nm=float(spec.torque_limit_nm),
             force_noise_n=max(spec.force_noise_n, FORCE_NOISE_FLOOR_N),
             torso_noise_m=max(spec.torso_noise_m, TORSO_NOISE_FLOOR_M))
    return {"lqg": d}


def lqg_linear(params: ParamSet, control_rate_hz: float) -> lm.LinearController:
    """Returns the lqg controller of ``params`` as a linear map, from its kernel."""
    c = LqgController(params, 1.0 / control_rate_hz, torque_limit_nm=0.0)
    return lm.linearise(c, c.dynamic_slots())


def design_lqg(params: ParamSet, spec: DesignSpec) -> Design:
    """Returns the best LQG of the grid LQG_R x LQG_QI (module docstring)."""
    if spec.delay_periods > 8:
        raise ParameterError(f"--delay-periods {spec.delay_periods}: lqg holds at most 8 periods")
    best: tuple | None = None
    n = 0
    psds: tuple[float | None, ...] = LQG_PSD_NOISY if spec.torso_noise_m > 0 else (None,)
    for r, qi, psd in itertools.product(LQG_R, LQG_QI, psds):
        sec = lqg_sections(params, spec, r, qi, psd)
        try:
            p = params.replace(sec)
            lin = lqg_linear(p, spec.control_rate_hz)
        except ParameterError:
            continue
        n += 1
        ms, fails = judge(p, lin, spec, points=2000, scales=3)
        key = _rank(ms, fails, predict(p, lin, spec), spec, params.design.error_goal_n)
        if best is None or key < best[0]:
            best = (key, sec, p, lin)
    if best is None:
        raise ParameterError("lqg: no weights of the grid give an LQR and Kalman filter")
    _, sec, p, lin = best
    return _finish("lqg", params, spec, sec, lin, n)


def _finish(controller: str, params: ParamSet, spec: DesignSpec, sec: dict[str, Any],
            lin: lm.LinearController, n: int) -> Design:
    p = params.replace(sec)
    ms, fails = judge(p, lin, spec)
    pred = predict(p, lin, spec)
    designed, sections = _stated(p, controller, spec, ms, not fails, sec)
    return Design(controller, spec, designed, sections, lin, ms, fails, pred, n)


# ----------------------------------------------------------------------------- paper's structure


def paper_gain_sections(la: float, kda: float, lp: float, kdp: float, li: float,
                        umax: float) -> dict[str, Any]:
    """Returns the [gains] table of one candidate of the paper's structure."""
    return {"gains": {"lambda_a": float(la), "k_da": float(kda), "lambda_p": float(lp),
                      "k_dp": float(kdp), "lambda_i_per_s2": float(li),
                      "torque_limit_nm": float(umax)}}


def design_paper(controller: str, n_grid: int = 4) -> Callable[[ParamSet, DesignSpec], Design]:
    """Returns the designer of a controller of the paper's structure: the grid of
    ``analysis.gain_design.search`` (n_grid values of Lambda_p and K_Dp), each candidate
    screened by its nominal closed-loop radius with the delay, then judged by the margins."""
    integral = controller in ("force-integral", "adaptive-force-integral")

    def run(params: ParamSet, spec: DesignSpec) -> Design:
        f = spec.control_rate_hz / 1000.0
        las, kdas = [25 * f, 50 * f, 100 * f], [0.005 * f, 0.01 * f, 0.02 * f]
        lps = np.geomspace(30 * f, 1500 * f, n_grid)
        kdps = np.geomspace(3e-4 * f, 8e-3 * f, n_grid)
        lis = np.geomspace(1e3, 1e5, 3) if integral else [0.0]
        umax = spec.torque_limit_nm if integral else 0.0
        best: tuple | None = None
        n = 0
        plant = lm.sampled_plant(params, spec.control_rate_hz, spec.delay_periods)
        for la, kda, lp, kdp, li in itertools.product(las, kdas, lps, kdps, lis):
            sec = paper_gain_sections(la, kda, lp, kdp, li, umax)
            p = params.replace(sec)
            lin = lm.paper_linear(p, controller, spec.control_rate_hz)
            n += 1
            rho = float(np.max(np.abs(np.linalg.eigvals(lm.closed_loop_matrix(plant, lin)))))
            if rho >= 1.0:
                key: tuple = (3, rho, 0.0)
            else:
                ms, fails = judge(p, lin, spec, points=1500, scales=3)
                key = _rank(ms, fails, predict(p, lin, spec), spec, params.design.error_goal_n)
            if best is None or key < best[0]:
                best = (key, sec, lin)
        assert best is not None
        return _finish(controller, params, spec, best[1], best[2], n)

    return run


def cascade_linear(params: ParamSet, control_rate_hz: float) -> lm.LinearController:
    """Returns the cascade controller of ``params`` (its ``[cascade]``) as a linear map
    (``analysis.cascade_design.cascade_linear``: six states, the reference paths out)."""
    # Here, not at the top: bws --help imports this module (the analysis, the loop).
    from analysis import cascade_design as cd

    Ac, Bc, Cc, Dc = cd.cascade_linear(params, None, control_rate_hz)
    return lm.LinearController(Ac, Bc, Cc, Dc, 1.0 / control_rate_hz)


def design_cascade(params: ParamSet, spec: DesignSpec) -> Design:
    """Returns the cascade design of ``analysis.cascade_design.design_cascade`` (loop shaping
    from the device's physics: one candidate, no search) judged by the margins.

    The torso sensor's noise is not a design input of the cascade: its z'-filter
    (``cascade_design.torso_filter_s``) is the same with and without it; the prediction
    states what the noise costs."""
    # Here, not at the top: bws --help imports this module (the analysis, the loop).
    from analysis import cascade_design as cd

    gains = cd.design_cascade(params, control_rate_hz=spec.control_rate_hz,
                              delay_periods=spec.delay_periods,
                              torque_limit_nm=spec.torque_limit_nm)
    sec = {"cascade": {k: float(v) for k, v in gains.items()}}
    p = params.replace(sec)
    return _finish("cascade", params, spec, sec, cascade_linear(p, spec.control_rate_hz), 1)


#: Controller name -> designer. A new controller: a function (params, spec) -> Design.
DESIGNERS: dict[str, Callable[[ParamSet, DesignSpec], Design]] = {
    "lqg": design_lqg,
    "cascade": design_cascade,
    "model-based": design_paper("model-based"),
    "force-integral": design_paper("force-integral"),
    "adaptive-force-integral": design_paper("adaptive-force-integral"),
}


def make_design(params: ParamSet, controller: str, spec: DesignSpec) -> Design:
    """Returns the design of ``controller`` for ``spec`` (DESIGNERS)."""
    if controller not in DESIGNERS:
        raise ParameterError(f"--controller {controller!r}: no designer; valid: "
                             f"{', '.join(DESIGNERS)}")
    return DESIGNERS[controller](params, spec)


#: Device fields varied by +-20 % in the robustness table of design.md (at the nominal rope).
OTHER_FIELDS = ("trolley2_mass_kg", "rotor_inertia_kgm2", "spring_stiffness_n_per_m",
                "spring_damping_ns_per_m", "motor_damping_nms")


def other_parameters(design: Design, spread: float = 0.2) -> list[tuple[str, float, lm.Margins]]:
    """Returns the margins with each of OTHER_FIELDS of the plant x (1 -+ spread), the
    controller nominal (reported beside the acceptance, which is the rope range)."""
    s = design.spec
    out = []
    for f in OTHER_FIELDS:
        for k in (1.0 - spread, 1.0 + spread):
            plant = lm.sampled_plant(design.params, s.control_rate_hz, s.delay_periods,
                                     scales={f: k})
            out.append((f, k, lm.margins(plant, design.linear)))
    return out


#: The MuJoCo plant with every effect (bws design --mujoco), on the tendon rope and on the
#: sectioned rope with the pulleys' inertia, bearing friction and rope damping.
MUJOCO_EFFECTS = {"friction": True, "force_noise": True, "force_quantization": True,
                  "torque_limit": True, "compliant": True}
MUJOCO_ROPES = {"tendon": {}, "sectioned": {"rope": "sectioned", "pulley_inertia": True,
                                            "bearing_friction": True, "rope_damping": True}}


def simulate_mujoco(design: Design, *, duration_s: float = DEFAULTS.run.duration_s, seed: int = 0
                    ) -> list[dict[str, Any]]:
    """Returns the design's runs on the MuJoCo plant with every effect (the measurement delay
    where the design has one: the plant holds one period), constant 300 N, partial
    compensation, one row per rope model."""
    # Here, not at the top: it loads mujoco, which importing this module does not.
    from bws_mj.plants.mujoco.plant import MujocoPlant

    s = design.spec
    rows = []
    for rope, opts in MUJOCO_ROPES.items():
        eff: dict[str, Any] = {**MUJOCO_EFFECTS, **opts,
                               "measurement_delay": s.delay_periods >= 1}
        plant = MujocoPlant(design.params, 1.0 / s.control_rate_hz, seed=seed, **eff)
        ctrl = make_controller(design.controller, design.params, 1.0 / s.control_rate_hz)
        r = run_loop(RunSpec.of(design.params, Scenario("constant", "partial", duration_s), ctrl,
                                plant=plant, control_rate_hz=s.control_rate_hz), progress=False)
        m = r.metrics
        rows.append({"rope": rope, "effects": eff, "ended": m["ended"],
                     "max_force_error_n": m.get("max_force_error_N"),
                     "rms_force_error_n": m.get("rms_force_error_N"),
                     "max_abs_torque_after_start_nm": m.get("max_abs_torque_window_Nm"),
                     "max_abs_torque_nm": m.get("max_abs_torque_Nm")})
    return rows


def simulate(design: Design, *, duration_s: float = DEFAULTS.run.duration_s, keep: bool = True,
             seed: int = 0) -> dict[str, Any]:
    """Returns the run of the design on the lumped plant with its delay, servo limit and
    the spec's sensor noises (analysis.drive_sim), constant 300 N, partial compensation."""
    # Here, not at the top: bws --help imports this module (the analysis).
    from analysis.drive_sim import simulate_drive

    s = design.spec
    ctrl = make_controller(design.controller, design.params, 1.0 / s.control_rate_hz)
    return simulate_drive(design.params, ctrl, s.control_rate_hz, delay_periods=s.delay_periods,
                          duration_s=duration_s, force_noise_n=s.force_noise_n,
                          torso_noise_m=s.torso_noise_m, torque_limit_nm=s.torque_limit_nm,
                          seed=seed, keep=keep)


def linear_of(params: ParamSet, controller: str, control_rate_hz: float) -> lm.LinearController:
    """Returns ``controller`` of ``params`` as a linear map at the rate (lqg, cascade, or the
    paper's structure with any adaptation off)."""
    if controller == "lqg":
        return lqg_linear(params, control_rate_hz)
    if controller == "cascade":
        return cascade_linear(params, control_rate_hz)
    return lm.paper_linear(params, controller, control_rate_hz)


def rejudge(params: ParamSet, *, controller: str | None = None,
            control_rate_hz: float | None = None, delay_periods: int | None = None
            ) -> tuple[list[lm.Margins], list[str]]:
    """Returns the margins over the rope range of a gain set as it loads (its [design]:
    controller, rate, delay, targets; each settable) and what misses the targets."""
    d = params.design
    c = controller or (d.controllers or ("model-based",))[0]
    rate = control_rate_hz or d.control_rate_hz
    n = int(d.delay_periods if delay_periods is None else delay_periods)
    lin = linear_of(params, c, rate)
    spec = DesignSpec(rate, n, 0.0, 0.0, 0.0, lm.MarginTargets.of(params))
    return judge(params, lin, spec)
