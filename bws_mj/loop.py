"""Returns closed-loop runs: the one place that owns time, the control rate and the hold.

Order of one control period k (t = k T):
  1. the torso motion z_p(t) and the reference theta_pd(t) are evaluated;
  2. the plant is measured (theta_a, theta_a', theta_p, theta_p'); the controller sees
     z, z', z'' only as far as the compensation variant (Table 2) allows;
  3. the controller computes the torque, which is held (zero-order hold) for T;
  4. bookkeeping: metrics at every period, a log row every ``log_every`` periods;
  5. the plant advances by T (the lumped plant exactly, see :class:`Discretization`).

The lumped plant runs in a compiled loop; any other plant (MuJoCo) runs the same steps
through :func:`run_plant_chunk` with the same compiled bookkeeping. Runs go in chunks so
that progress is shown and an interrupted run keeps everything computed up to then.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numba
import numpy as np

from bws_mj.errors import ScenarioError
from bws_mj.lumped import Discretization, LumpedPlant, lumped_step
from bws_mj.params import ParamSet
from bws_mj.scenarios import SV_MASK_Z, Scenario, reference, torso
from controllers import kernel
from controllers.base import Controller, make_controller

BASE_COLUMNS = (
    "t_s",
    "force_N",
    "force_ref_N",
    "force_error_N",
    "force_rate_N_per_s",
    "motor_angle_rad",
    "motor_angle_ref_rad",
    "motor_velocity_rad_per_s",
    "motor_velocity_ref_rad_per_s",
    "torque_Nm",
    "torque_pd_Nm",
    "torque_comp_Nm",
    "s_a_rad_per_s",
    "s_p_N_per_s",
    "torso_z_m",
    "torso_z_ref_m",
    "trolley1_x_m",
    "trolley2_x_m",
    "force_measured_N",
)
AHAT_COLUMNS = tuple(f"a_hat_{i}" for i in range(1, 9))
LOG_COLUMNS = BASE_COLUMNS + AHAT_COLUMNS
N_COLS = len(LOG_COLUMNS)

# Accumulator slots.
A_MAX_ERR, A_SUMSQ, A_N, A_MIN_F, A_MAX_U, A_MAX_U_WIN, A_MAX_ERR_ALL = range(7)
ACC_SIZE = 7

#: A run whose rope force or motor angle exceeds these is taken as diverged.
DIVERGE_FORCE_N = 1.0e5
DIVERGE_ANGLE_RAD = 1.0e6

MIN_FORCE_AFTER_S = 0.05
DEFAULT_LOG_RATE_HZ = 1000.0


class Plant(Protocol):
    """The small interface every plant offers to :func:`simulate`."""

    name: str

    def reset(self, zp0: np.ndarray) -> None:
        """Sets the state at t = 0 (see :func:`initial_state`) for torso motion zp0 (3,)."""
        ...

    def measure(self, zp: np.ndarray) -> np.ndarray:
        """Returns [theta_a, theta_a', theta_p, theta_p'] and may read the torso motion."""
        ...

    def advance(self, u: float, z0: float, z1: float) -> None: ...

    def extras(self) -> np.ndarray:
        """Returns [torso_z_m, trolley1_x_m, trolley2_x_m, true rope force N] as the plant has them."""
        ...


@numba.njit(cache=True)
def bookkeep(k, t, meas, ref, zp, extra, out, cstate, log, log_every, acc, win0, win1):  # pragma: no cover
    """Updates the metrics accumulator and writes log row k // log_every if due.

    ``extra`` = [torso_z_m, trolley1_x_m, trolley2_x_m, true rope force N]: metrics and the
    ``force_N`` column use the true force; ``force_measured_N`` is what the controller saw.
    Returns True if the run has diverged (non-finite or beyond the limits).
    """
    f = extra[3]
    u = out[0]
    err = f - ref[0]
    aerr = abs(err)
    au = abs(u)
    if t >= win0 and t <= win1:
        if aerr > acc[A_MAX_ERR]:
            acc[A_MAX_ERR] = aerr
        acc[A_SUMSQ] += err * err
        acc[A_N] += 1.0
        if au > acc[A_MAX_U_WIN]:
            acc[A_MAX_U_WIN] = au
    if t > MIN_FORCE_AFTER_S and f < acc[A_MIN_F]:
        acc[A_MIN_F] = f
    if au > acc[A_MAX_U]:
        acc[A_MAX_U] = au
    if aerr > acc[A_MAX_ERR_ALL]:
        acc[A_MAX_ERR_ALL] = aerr
    if k % log_every == 0:
        row = k // log_every
        if row < log.shape[0]:
            L = log[row]
            L[0] = t
            L[1] = f
            L[2] = ref[0]
            L[3] = err
            L[4] = meas[3]
            L[5] = meas[0]
            L[6] = out[7]
            L[7] = meas[1]
            L[8] = out[8]
            L[9] = u
            L[10] = out[1]
            L[11] = out[2]
            L[12] = out[3]
            L[13] = out[4]
            L[14] = extra[0]
            L[15] = zp[0]
            L[16] = extra[1]
            L[17] = extra[2]
            L[18] = meas[2]
            for i in range(8):
                L[19 + i] = cstate[kernel.S_AHAT + i]
    if not (math.isfinite(f) and math.isfinite(meas[2]) and math.isfinite(u) and math.isfinite(meas[0])):
        return True
    return abs(f) > DIVERGE_FORCE_N or abs(meas[0]) > DIVERGE_ANGLE_RAD


@numba.njit(cache=True, nogil=True)  # nogil: a writer thread logs the last chunk meanwhile
def run_lumped_chunk(
    Phi, Gu, Gz, Gs, kl, r, x, cfg, cstate, sv, dt, k0, k1, log, log_every, acc, win0, win1
):  # pragma: no cover - compiled
    """Runs periods k0..k1-1 of the lumped closed loop; returns the diverging k or -1."""
    meas = np.zeros(7)
    ref = np.zeros(3)
    zp = np.zeros(3)
    zp1 = np.zeros(3)
    out = np.zeros(kernel.OUT_SIZE)
    extra = np.zeros(4)
    mz = sv[SV_MASK_Z]
    mzd = sv[SV_MASK_Z + 1]
    mzdd = sv[SV_MASK_Z + 2]
    for k in range(k0, k1):
        t = k * dt
        torso(t, sv, zp)
        reference(t, sv, ref)
        meas[0] = x[0]
        meas[1] = x[2]
        meas[2] = kl * (2.0 * x[1] - zp[0])
        meas[3] = kl * (2.0 * x[3] - zp[1])
        meas[4] = mz * zp[0]
        meas[5] = mzd * zp[1]
        meas[6] = mzdd * zp[2]
        u = kernel.control_step(cfg, cstate, meas, ref, out)
        extra[0] = zp[0]
        extra[1] = r * x[0]
        extra[2] = x[1]
        extra[3] = meas[2]
        if bookkeep(k, t, meas, ref, zp, extra, out, cstate, log, log_every, acc, win0, win1):
            return k
        torso(t + dt, sv, zp1)
        lumped_step(Phi, Gu, Gz, Gs, x, u, zp[0], zp1[0])
    return -1


class _RowWriter:
    """Hands each chunk's rows to ``on_rows`` in a writer thread, in order, one at a time.

    The next chunk is computed meanwhile (the compiled loops and mj_step release the GIL),
    so logging costs little wall time on a second core. ``submit`` waits for the previous
    batch first; ``close`` waits for the last one, even through an interrupt, so that every
    row computed is written before the run returns.
    """

    def __init__(self, on_rows: Callable[[np.ndarray], None]):
        from concurrent.futures import ThreadPoolExecutor

        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="bws-log")
        self._on_rows = on_rows
        self._pending = None

    def submit(self, rows: np.ndarray) -> None:
        self._wait()
        self._pending = self._pool.submit(self._on_rows, rows)

    def _wait(self) -> None:
        if self._pending is not None:
            fut, self._pending = self._pending, None
            fut.result()

    def close(self) -> None:
        try:
            while True:
                try:
                    self._wait()
                    break
                except KeyboardInterrupt:  # the batch is still written; the run ends anyway
                    continue
        finally:
            self._pool.shutdown(wait=True)


def run_plant_chunk(
    plant: Plant, controller: Controller, sv: np.ndarray, dt: float, k0: int, k1: int,
    log: np.ndarray, log_every: int, acc: np.ndarray, win0: float, win1: float,
) -> int:
    """Runs periods k0..k1-1 of any plant through its Python interface; as run_lumped_chunk."""
    ref = np.zeros(3)
    zp = np.zeros(3)
    zp1 = np.zeros(3)
    meas = np.zeros(7)
    mask = sv[SV_MASK_Z : SV_MASK_Z + 3]
    for k in range(k0, k1):
        t = k * dt
        torso(t, sv, zp)
        reference(t, sv, ref)
        meas[:4] = plant.measure(zp)
        meas[4:7] = mask * zp
        u = controller.step(meas, ref)
        if bookkeep(k, t, meas, ref, zp, plant.extras(), controller.out, controller.state,
                    log, log_every, acc, win0, win1):
            return k
        torso(t + dt, sv, zp1)
        plant.advance(u, zp[0], zp1[0])
    return -1


@dataclass
class RunResult:
    """Returns the record of one closed-loop run: labelled time series, metrics, set-up."""

    columns: tuple[str, ...]
    data: np.ndarray  # (n_rows, len(columns))
    metrics: dict[str, Any]
    params: ParamSet
    scenario: Scenario
    controller: str
    plant: str
    options: dict[str, Any] = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        """Returns one logged column by name."""
        return self.data[:, self.columns.index(name)]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.column(name)


def _torso_at(t: float, sv: np.ndarray) -> np.ndarray:
    zp = np.zeros(3)
    torso(t, sv, zp)
    return zp


def initial_state(sv: np.ndarray) -> np.ndarray:
    """Returns the lumped state at t = 0: phi = 0, motor at rest, rope just taut.

    F_l(0) = 0 and F_l'(0) = 0: x_w = z_p(0)/2 and x_w' = z_p'(0)/2 (the paper gives no
    initial conditions; with trolley 2 at rest instead, the torso velocity of (101) at
    t = 0 would start the rope force at 50 kN/s).
    """
    zp = _torso_at(0.0, sv)
    return np.array([0.0, zp[0] / 2.0, 0.0, zp[1] / 2.0])


def stable_default_rate_hz(params: ParamSet, controller: str) -> float:
    """Returns the project's default control rate for these gains (see bws_mj.stability)."""
    from bws_mj.stability import default_control_rate_hz

    return default_control_rate_hz(params, controller)


def simulate(
    params: ParamSet,
    scenario: Scenario,
    controller: str | Controller,
    *,
    plant: str | Plant = "lumped",
    control_rate_hz: float | None = None,
    log_rate_hz: float = DEFAULT_LOG_RATE_HZ,
    progress: bool | None = None,
    on_rows: Callable[[np.ndarray], None] | None = None,
    plant_options: dict[str, Any] | None = None,
) -> RunResult:
    """Returns the run of ``controller`` on ``plant`` for ``scenario``.

    ``control_rate_hz`` None takes the project's stable default for the gains. The log
    holds a row every 1/log_rate_hz (at most one per control period). ``on_rows`` gets
    each chunk's new log rows as they are computed (for streaming writers). A run that
    diverges or is interrupted (SIGINT, SIGTERM) returns what it computed up to then,
    with ``metrics["ended"]`` saying how it ended.
    """
    ctrl_name = controller if isinstance(controller, str) else controller.name
    if control_rate_hz is None:
        control_rate_hz = stable_default_rate_hz(params, ctrl_name)
    if not (isinstance(control_rate_hz, (int, float)) and math.isfinite(control_rate_hz) and control_rate_hz > 0):
        raise ScenarioError(f"control rate must be a finite number of Hz > 0, got {control_rate_hz!r}")
    if not (math.isfinite(log_rate_hz) and log_rate_hz > 0):
        raise ScenarioError(f"log rate must be a finite number of Hz > 0, got {log_rate_hz!r}")
    dt = 1.0 / control_rate_hz
    n_steps = int(round(scenario.duration_s * control_rate_hz))
    if n_steps < 1:
        raise ScenarioError(
            f"duration {scenario.duration_s} s is shorter than one control period ({dt} s)"
        )
    log_every = max(1, int(round(control_rate_hz / log_rate_hz)))
    n_rows = (n_steps - 1) // log_every + 1
    log = np.full((n_rows, N_COLS), np.nan)
    acc = np.zeros(ACC_SIZE)
    acc[A_MIN_F] = np.inf
    win0, win1 = scenario.evaluation_window(params)
    sv = scenario.vector(params)

    ctrl = controller if isinstance(controller, Controller) else make_controller(controller, params, dt)
    ctrl.reset()
    plant_obj: Plant | None
    if isinstance(plant, str):
        if plant == "lumped" and ctrl.compiled:
            plant_obj = None  # the compiled loop runs the paper kernel itself
            disc = Discretization.of(params.device, dt)
            x = initial_state(sv)
        elif plant == "lumped":
            plant_obj = LumpedPlant(params.device, dt)
        elif plant == "mujoco":
            from bws_mj.mujoco_plant import MujocoPlant

            plant_obj = MujocoPlant(params, dt, **(plant_options or {}))
        else:
            raise ScenarioError(f"unknown plant {plant!r}; valid: lumped, mujoco")
    else:
        plant_obj = plant
    if plant_obj is not None:
        plant_obj.reset(_torso_at(0.0, sv))
    plant_name = "lumped" if plant_obj is None else plant_obj.name

    chunk = max(1, int(round(0.25 * control_rate_hz)))
    show = sys.stderr.isatty() if progress is None else progress
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=round(scenario.duration_s, 3), unit="sim s", file=sys.stderr, leave=False)

    ended = "completed"
    diverged_at = -1
    k = 0
    wall0 = time.perf_counter()
    rows_done = 0
    stop_flag = {"sig": None}

    def _on_term(signum, frame):  # SIGTERM ends the run like SIGINT, keeping what was computed
        stop_flag["sig"] = signum
        raise KeyboardInterrupt

    old_term = None
    writer = _RowWriter(on_rows) if on_rows is not None else None
    try:
        old_term = signal.signal(signal.SIGTERM, _on_term)
    except ValueError:  # not in the main thread
        old_term = None
    try:
        while k < n_steps:
            k1 = min(n_steps, k + chunk)
            if plant_obj is None:
                d = disc
                diverged_at = run_lumped_chunk(
                    d.Phi, d.Gu, d.Gz, d.Gs, params.device.rope_stiffness_n_per_m,
                    params.device.r_m_per_rad, x, ctrl.cfg, ctrl.state, sv, dt, k, k1,
                    log, log_every, acc, win0, win1,
                )
            elif hasattr(plant_obj, "run_chunk") and ctrl.compiled:  # a plant's compiled fast path
                diverged_at = plant_obj.run_chunk(
                    ctrl, sv, dt, k, k1, log, log_every, acc, win0, win1
                )
            else:
                diverged_at = run_plant_chunk(
                    plant_obj, ctrl, sv, dt, k, k1, log, log_every, acc, win0, win1
                )
            k_end = k1 if diverged_at < 0 else diverged_at + 1
            new_rows = min(n_rows, (k_end - 1) // log_every + 1)
            # Progress is recorded before the rows are handed on, so that an interrupt inside
            # on_rows keeps the files in step (the MCAP never holds rows the CSV lacks).
            prev_rows, rows_done, k = rows_done, new_rows, k_end
            if writer is not None and new_rows > prev_rows:
                writer.submit(log[prev_rows:new_rows])
            if bar is not None:
                bar.update(round(k_end * dt, 3) - bar.n)
            if diverged_at >= 0:
                ended = "diverged"
                break
    except KeyboardInterrupt:
        ended = "interrupted"
    finally:
        if writer is not None:
            writer.close()
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - wall0

    data = log[:rows_done]
    cols = LOG_COLUMNS if ctrl.adaptive else BASE_COLUMNS
    data = data[:, : len(cols)]
    steps = k
    t_end = steps * dt
    stable = ended != "diverged"
    window_n = acc[A_N]
    window_empty = window_n == 0
    metrics: dict[str, Any] = {
        "stable": bool(stable),
        "ended": ended,
        "control_rate_hz": float(control_rate_hz),
        "plant": plant_name,
        "controller": ctrl.name,
        "reference": scenario.reference,
        "compensation": scenario.compensation,
        "duration_s": float(scenario.duration_s),
        "simulated_s": float(t_end),
        "evaluation_window_s": [float(win0), float(min(win1, t_end))],
        "window_empty": bool(window_empty),
        "max_force_error_N": None if window_empty else float(acc[A_MAX_ERR]),
        "rms_force_error_N": None if window_empty else float(math.sqrt(acc[A_SUMSQ] / window_n)),
        "max_abs_torque_window_Nm": None if window_empty else float(acc[A_MAX_U_WIN]),
        "min_rope_force_N": None if not math.isfinite(acc[A_MIN_F]) else float(acc[A_MIN_F]),
        "min_rope_force_after_s": MIN_FORCE_AFTER_S,
        "max_abs_torque_Nm": float(acc[A_MAX_U]),
        "control_steps": int(steps),
        "wall_time_s": float(wall),
    }
    if ctrl.adaptive:
        metrics["final_estimates"] = ctrl.estimates.tolist()
    if ended == "diverged":
        metrics["message"] = (
            f"the closed loop diverged at t = {t_end:.6f} s at a control rate of "
            f"{control_rate_hz:g} Hz; these gains need a faster rate (see `bws stability`)"
        )
    elif ended == "interrupted":
        metrics["message"] = f"interrupted at t = {t_end:.6f} s; results up to then are kept"
    return RunResult(
        columns=cols,
        data=data,
        metrics=metrics,
        params=params,
        scenario=scenario,
        controller=ctrl.name,
        plant=plant_name,
        options={"log_rate_hz": log_rate_hz, **(plant_options or {})},
    )
