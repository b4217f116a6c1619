"""Returns closed-loop runs: the one place that owns time, the control rate and the hold.

:func:`simulate` composes a plant and a controller: it makes them (by name, from the
registries of :mod:`bws_mj.plants` and :mod:`controllers`, or takes objects), resets them,
and runs the one control period of :mod:`bws_mj.loop.period` in chunks through the driver
that fits the pair (:mod:`bws_mj.loop.drivers`, :mod:`bws_mj.loop.mujoco_driver`). Runs go
in chunks so that progress is shown and an interrupted run keeps everything computed up to
then.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bws_mj import runlabel
from bws_mj.errors import ScenarioError
from bws_mj.interrupts import StopRequest, stop_on_signals
from bws_mj.loop.chunks import Progress, RowWriter
from bws_mj.loop.drivers import run_compiled_chunk, run_python_chunk
from bws_mj.loop.period import (
    GROUP_AT,
    MIN_FORCE_AFTER_S,
    N_COLS,
    N_STATE_COLS,
    new_signals,
)
from bws_mj.loop.verdict import judge, verdict_accumulator
from bws_mj.params import DEFAULTS, ParamSet
from bws_mj.plants import PLANTS, lumped, make_plant, plant_log_signals
from bws_mj.plants.base import Plant, StepKernels
from bws_mj.runspec import DEFAULT_LOG_RATE_HZ, RunSpec
from bws_mj.scenarios import Scenario, compensation_text, torso
from bws_mj.signals import AHAT_COLUMNS, BASE_COLUMNS, LOG_COLUMNS, log_columns, row_columns
from controllers import Controller, make_controller
from controllers.fall_arrest import FallArrestController

__all__ = ["AHAT_COLUMNS", "BASE_COLUMNS", "DEFAULT_LOG_RATE_HZ", "LOG_COLUMNS", "Plant",
           "RunPlan", "RunResult", "RunSpec", "initial_state", "simulate"]



@dataclass(frozen=True)
class RunPlan:
    """Returns what a run will do, known before its first period (for ``before_run``)."""

    plant: str
    controller: str
    duration_s: float
    control_rate_hz: float
    log_rate_hz: float  # the rate of the rows written
    n_steps: int
    n_rows: int
    columns: tuple[str, ...]  # of the result's rows (timeseries.csv)
    compiled: bool  # whether the controller has a kernel (the loop runs compiled)
    substeps: int | None  # physics steps per period (MuJoCo; None: the plant's default)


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
    #: How many rows the run logged (``len(data)`` where they are kept).
    n_rows: int = -1
    #: False where the rows were only streamed out (``simulate(keep_data=False)``): ``data``
    #: then holds none of them, and the files the rows went to hold them.
    data_kept: bool = True
    #: The description the run was made from (its JSON: ``spec.to_json()``).
    spec: RunSpec | None = None
    #: The controller object that ran (its state after the run: a supervisor's lock time).
    controller_obj: Any = None

    def __post_init__(self) -> None:
        if self.n_rows < 0:
            self.n_rows = int(self.data.shape[0])

    def column(self, name: str) -> np.ndarray:
        """Returns one logged column by name."""
        if not self.data_kept and self.n_rows:
            raise ScenarioError(
                f"the {self.n_rows} rows of this run were streamed to its files and not kept in "
                f"memory (keep_data=False); read column {name!r} from its timeseries.csv"
            )
        return self.data[:, self.columns.index(name)]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.column(name)


def _torso_at(t: float, sv: np.ndarray) -> np.ndarray:
    zp = np.zeros(3)
    torso(t, sv, zp)
    return zp


def initial_state(sv: np.ndarray) -> np.ndarray:
    """Returns the lumped state at t = 0 for scenario vector ``sv``
    (:func:`bws_mj.plants.lumped.initial_state` at the scenario's torso motion)."""
    return lumped.initial_state(_torso_at(0.0, sv))


def default_rate_hz(params: ParamSet, controller: str) -> float:
    """Returns the default control rate [Hz]: the gains' design rate (``[design]``), or where
    the parameters state none, the project's stable default for the gains (bws_mj.stability)."""
    if params.design.control_rate_hz > 0.0:
        return params.design.control_rate_hz
    # Here, not at the top: importing bws_mj.stability loads this module (an import cycle).
    from bws_mj.stability import default_control_rate_hz

    return default_control_rate_hz(params, controller)


def _driver(plant: Any, ctrl: Controller) -> Callable[..., int]:
    """Returns the chunk driver for this pair: compiled where both have kernels."""
    kernels = getattr(plant, "kernels", None)
    pk = kernels() if kernels is not None else None
    if pk is None or ctrl.kernel() is None:
        return lambda *a: run_python_chunk(plant, ctrl, *a)
    if isinstance(pk, StepKernels):
        return lambda *a: run_compiled_chunk(pk, ctrl, *a)
    # Here, not at the top: importing bws_mj.loop.mujoco_driver loads this module (an import cycle).
    from bws_mj.loop.mujoco_driver import run_mujoco_chunk

    return lambda *a: run_mujoco_chunk(pk, ctrl, *a)


def simulate(
    spec: RunSpec,
    *,
    progress: bool | None = None,
    on_rows: Callable[[np.ndarray], None] | None = None,
    on_data: Callable[[tuple[str, ...], np.ndarray], None] | None = None,
    keep_data: bool | None = True,
    before_run: Callable[[RunPlan], None] | None = None,
) -> RunResult:
    """Returns the run that ``spec`` describes (:class:`bws_mj.runspec.RunSpec`: its
    controller on its plant for its scenario; ``RunSpec.of(params, scenario, controller,
    plant=...)`` makes one).

    ``spec.control_rate_hz`` None takes the project's stable default for the gains. The log
    holds a row every 1/log_rate_hz (at most one per control period); its columns are
    ``log_columns(adaptive, plant.log_signals)`` (bws_mj.signals: the plant's own state
    only where the plant reports one). ``on_rows`` gets each chunk's new rows as they are
    computed (for streaming writers), in the columns ``row_columns(plant.log_signals)``. A run
    that diverges or is interrupted (SIGINT, SIGTERM) returns what it computed up to then,
    with ``metrics["ended"]`` saying how it ended. Signals never raise inside the run
    (:func:`bws_mj.interrupts.stop_on_signals`): the run stops after its chunk.

    ``on_data(columns, rows)`` gets the same rows in the result's columns
    (``RunResult.columns``, as ``data`` holds them), before ``on_rows``; both are called in
    one writer thread, in order. ``keep_data`` False keeps no rows: each chunk's rows go
    into a chunk-sized buffer, reused, and out to ``on_data``/``on_rows`` only, so that
    memory stays flat however long the run (``data`` then holds no row, ``n_rows`` says how
    many were logged, ``data_kept`` is False); None keeps them where they fit ``[limits]
    max_log_bytes``, which bounds only a log that is kept (True: refused beyond it).
    ``before_run(plan)`` is called with the run's :class:`RunPlan` before the plant is
    built and the first period runs (it may refuse the run by raising). These hooks are
    what this process does with the run, not part of its description.
    """
    if not isinstance(spec, RunSpec):
        raise TypeError(f"simulate takes a RunSpec (RunSpec.of(params, scenario, controller, "
                        f"plant=...)), got {type(spec).__name__}")
    with stop_on_signals() as stop:
        return _simulate(spec, _Hooks(progress, on_rows, on_data, keep_data, before_run), stop)


@dataclass
class _Hooks:
    """What the calling process does with the run (simulate's keyword arguments)."""

    progress: bool | None
    on_rows: Callable[[np.ndarray], None] | None
    on_data: Callable[[tuple[str, ...], np.ndarray], None] | None
    keep_data: bool | None
    before_run: Callable[[RunPlan], None] | None


@dataclass
class _Frame:
    """What a run's description fixes before its first period: periods, rows, columns."""

    control_rate_hz: float
    dt: float
    n_steps: int
    log_every: int
    log_rate_used_hz: float
    n_rows: int
    plant_cols: tuple[str, ...]
    width: int
    keep_data: bool

    def set_plant_cols(self, cols: tuple[str, ...], spec: RunSpec) -> None:
        """Takes the columns the plant made says it logs (the plant has the say)."""
        if cols != self.plant_cols:
            self.plant_cols = cols
            self.width = N_STATE_COLS if cols else N_COLS
            if self.keep_data:
                _check_log_size(spec.params, spec.scenario, self.n_rows, self.width,
                                self.log_rate_used_hz)


def _frame(spec: RunSpec, keep_data: bool | None) -> _Frame:
    """Returns the run's frame, its rates checked (ScenarioError, exit 2)."""
    params, scenario = spec.params, spec.scenario
    control_rate_hz = spec.control_rate_hz
    if control_rate_hz is None:
        control_rate_hz = default_rate_hz(params, spec.controller_name)
    if not (isinstance(control_rate_hz, (int, float)) and math.isfinite(control_rate_hz)
            and control_rate_hz > 0):
        raise ScenarioError(
            f"control rate must be a finite number of Hz > 0, got {control_rate_hz!r}")
    params.limits.check_control_rate(control_rate_hz, "control rate")
    log_rate_hz = spec.log_rate_hz
    if not (math.isfinite(log_rate_hz) and log_rate_hz > 0):
        raise ScenarioError(f"log rate must be a finite number of Hz > 0, got {log_rate_hz!r}")
    dt = 1.0 / control_rate_hz
    n_steps = round(scenario.duration_s * control_rate_hz)
    if n_steps < 1:
        raise ScenarioError(
            f"duration {scenario.duration_s} s is shorter than one control period ({dt} s)"
        )
    # Rows are written every log_every periods: the rate used is the control rate divided by
    # a whole number, the nearest to the one asked for (recorded as used, and as asked).
    log_every = max(1, round(control_rate_hz / log_rate_hz))
    log_rate_used_hz = control_rate_hz / log_every
    n_rows = (n_steps - 1) // log_every + 1
    plant = spec.plant
    try:  # which columns the plant adds (a bad plant or option is refused where it is made)
        plant_cols = (plant_log_signals(plant, spec.run_plant_options())
                      if not isinstance(plant, str) or plant in PLANTS else ())
    except ScenarioError:
        plant_cols = ()
    width = N_STATE_COLS if plant_cols else N_COLS
    if keep_data is None:  # kept where it fits the memory limit, else only streamed
        keep_data = float(n_rows) * N_STATE_COLS * 8 <= params.limits.max_log_bytes
    if keep_data:
        _check_log_size(params, scenario, n_rows, width, log_rate_used_hz)
    return _Frame(float(control_rate_hz), dt, n_steps, log_every, log_rate_used_hz, n_rows,
                  plant_cols, width, bool(keep_data))


def _controller(spec: RunSpec, dt: float) -> Controller:
    """Returns the run's controller (made from its name), inside its supervisor if any."""
    c = spec.controller
    if spec.supervisor == "fall-arrest":
        return FallArrestController(spec.params, dt, c)
    return c if isinstance(c, Controller) else make_controller(c, spec.params, dt)


def _run_plan(spec: RunSpec, f: _Frame, ctrl: Controller) -> RunPlan:
    subs = spec.plant_options.get("substeps") if spec.plant_name == "mujoco" else None
    return RunPlan(
        plant=spec.plant_name, controller=ctrl.name, duration_s=float(spec.scenario.duration_s),
        control_rate_hz=f.control_rate_hz, log_rate_hz=float(f.log_rate_used_hz),
        n_steps=f.n_steps, n_rows=f.n_rows, columns=log_columns(ctrl.adaptive, f.plant_cols),
        compiled=ctrl.kernel() is not None, substeps=subs)


def _start(spec: RunSpec, f: _Frame, ctrl: Controller, sv: np.ndarray,
           stop: StopRequest) -> tuple[str, Any, bool]:
    """Returns the plant's name, the chunk driver and whether the run starts: building the
    model and the compiled loop takes a while, and Ctrl-C there ends the run."""
    plant_name, run_chunk, started = spec.plant_name, None, False
    try:
        plant = spec.plant
        plant_obj = (make_plant(plant, spec.params, f.dt, **spec.run_plant_options())
                     if isinstance(plant, str) else plant)
        plant_obj.reset(_torso_at(0.0, sv))
        plant_name = plant_obj.name
        f.set_plant_cols(tuple(getattr(plant_obj, "log_signals", ())), spec)
        run_chunk = _driver(plant_obj, ctrl)
        started = not stop.requested  # a signal while the model or the loop compiled
    except KeyboardInterrupt:  # raised by a caller's own handler
        pass
    return plant_name, run_chunk, started


@dataclass
class _Outcome:
    """How the chunks ended: how, after how many periods and rows, in which buffer."""

    ended: str
    steps: int
    rows_done: int
    log: np.ndarray
    wall_s: float


def _run_chunks(spec: RunSpec, f: _Frame, hooks: _Hooks, stop: StopRequest, run_chunk: Any,
                started: bool, cols: tuple[str, ...], pick: Any, acc: np.ndarray,
                sv: np.ndarray, what: str) -> _Outcome:
    """Runs the periods in chunks of [run] chunk_s, rows handed on as they come."""
    sig = new_signals()
    win0, win1 = spec.scenario.evaluation_window(spec.params)
    chunk = max(1, round(DEFAULTS.run.chunk_s * f.control_rate_hz))
    if f.keep_data:  # the whole run's rows, log[r] = row r (sig[GROUP_AT.log_row0] = 0)
        bufs = [np.full((f.n_rows, f.width), np.nan)]
    else:  # two chunk-sized buffers, in turn: one is filled while the other is written out
        cap = min(f.n_rows, (chunk - 1) // f.log_every + 2)
        bufs = [np.full((cap, f.width), np.nan) for _ in range(2)]
    cur, log, row0, k, rows_done = 0, bufs[0], 0, 0, 0
    ended = "completed" if started else "interrupted"
    show = Progress(hooks.progress, f, float(spec.scenario.duration_s), what)
    wall0 = time.perf_counter()

    def hand_on(rows: np.ndarray) -> None:  # the writer thread: the CSV's rows, then the MCAP's
        if hooks.on_data is not None:
            hooks.on_data(cols, rows[:, pick])
        if hooks.on_rows is not None:
            hooks.on_rows(rows)

    writer = (RowWriter(hand_on) if hooks.on_data is not None or hooks.on_rows is not None
              else None)
    # A message from inside the run (MuJoCo's warnings) names it: bws_mj.runlabel.
    sc = spec.scenario
    label = runlabel.running(f"{what}, {sc.reference} reference, "
                             f"{compensation_text(sc.compensation)}, {sc.duration_s:g} s")
    label.__enter__()
    try:
        while started and k < f.n_steps:
            k1 = min(f.n_steps, k + chunk)
            if not f.keep_data:  # this chunk's rows from log[0]; the buffer not written out
                log, row0 = bufs[cur], rows_done
                sig[GROUP_AT.log_row0] = row0
            diverged_at = run_chunk(sv, sig, f.dt, k, k1, log, f.log_every, acc, win0, win1)
            k_end = k1 if diverged_at < 0 else diverged_at + 1
            new_rows = min(f.n_rows, (k_end - 1) // f.log_every + 1)
            # Progress is recorded before the rows are handed on, so that an interrupt inside
            # on_rows keeps the files in step (the MCAP never holds rows the CSV lacks).
            prev_rows, rows_done, k = rows_done, new_rows, k_end
            if writer is not None and new_rows > prev_rows:
                writer.submit(log, row0, prev_rows, new_rows)
                cur = (cur + 1) % len(bufs)
            show.update(k_end)
            if diverged_at >= 0:
                ended = "diverged"
                break
            if stop.requested:  # SIGINT, SIGTERM or SIGHUP: the run ends after its chunk
                ended = "interrupted"
                break
    except KeyboardInterrupt:  # raised by a caller's own handler (or outside the main thread)
        ended = "interrupted"
    finally:
        label.__exit__(None, None, None)
        if writer is not None:
            writer.close(log, row0, rows_done)
        show.close()
    return _Outcome(ended, k, rows_done, log, time.perf_counter() - wall0)


def _simulate(spec: RunSpec, hooks: _Hooks, stop: StopRequest) -> RunResult:
    params, scenario = spec.params, spec.scenario
    f = _frame(spec, hooks.keep_data)
    sv = scenario.vector(params)
    ctrl = _controller(spec, f.dt)
    ctrl.reset()
    acc = verdict_accumulator(params, ctrl)
    if hooks.before_run is not None:
        hooks.before_run(_run_plan(spec, f, ctrl))
    plant_name, run_chunk, started = _start(spec, f, ctrl, sv, stop)
    # The loop's rows: LOG_COLUMNS, and every PLANT_STATE signal for a plant that reports some.
    cols = log_columns(ctrl.adaptive, f.plant_cols)
    if f.plant_cols:
        rows_cols = row_columns(f.plant_cols)
        pick: Any = [rows_cols.index(c) for c in cols]
    else:
        pick = slice(0, len(cols))
    out = _run_chunks(spec, f, hooks, stop, run_chunk, started, cols, pick, acc, sv,
                      f"{ctrl.name} on {plant_name}")
    data = out.log[:out.rows_done] if f.keep_data else out.log[:0]
    return RunResult(
        columns=cols,
        data=data[:, pick],
        metrics=_metrics(spec, f, acc, out, ctrl, plant_name),
        params=params,
        scenario=scenario,
        controller=ctrl.name,
        plant=plant_name,
        options={"log_rate_hz": f.log_rate_used_hz, **_result_options(spec)},
        n_rows=out.rows_done,
        data_kept=f.keep_data,
        spec=spec,
        controller_obj=ctrl,
    )


def _result_options(spec: RunSpec) -> dict[str, Any]:
    """Returns the plant's options as the result records them (those it was made with)."""
    return spec.run_plant_options() if isinstance(spec.plant, str) else dict(spec.plant_options)


def _metrics(spec: RunSpec, f: _Frame, acc: np.ndarray, out: _Outcome, ctrl: Controller,
             plant_name: str) -> dict[str, Any]:
    """Returns the run's metrics and verdict (bws_mj.loop.verdict)."""
    params, scenario, ended = spec.params, spec.scenario, out.ended
    win0, win1 = scenario.evaluation_window(params)
    t_end = out.steps * f.dt
    run = acc[0]["run"]  # the figures accumulated (bws_mj.loop.period.FIGURES)
    window_n = run["n"]
    window_empty = window_n == 0
    metrics: dict[str, Any] = {
        "stable": bool(ended != "diverged"),
        "ended": ended,
        "control_rate_hz": f.control_rate_hz,
        "plant": plant_name,
        "controller": ctrl.name,
        "reference": scenario.reference,
        "compensation": scenario.compensation,
        "duration_s": float(scenario.duration_s),
        "simulated_s": float(t_end),
        "evaluation_window_s": [float(win0), float(min(win1, t_end))],
        "window_empty": bool(window_empty),
        "max_force_error_N": None if window_empty else float(run["max_err"]),
        "rms_force_error_N": None if window_empty else float(math.sqrt(run["sumsq"] / window_n)),
        "max_abs_torque_window_Nm": None if window_empty else float(run["max_u_window"]),
        "min_rope_force_N": (None if not math.isfinite(run["min_force"])
                             else float(run["min_force"])),
        "min_rope_force_after_s": MIN_FORCE_AFTER_S,
        "max_abs_torque_Nm": float(run["max_u"]),
        "control_steps": int(out.steps),
        "log_rate_hz": float(f.log_rate_used_hz),
        "wall_time_s": float(out.wall_s),
    }
    metrics.update(judge(params, scenario.reference, acc, f.dt, ended=ended, t_end=t_end,
                         window=(win0, win1), duration_s=float(scenario.duration_s),
                         has_bounds=bool(acc[0]["settings"]["has_bounds"]),
                         limit_modelled=_limits_torque(
                             spec.plant, spec.plant_options, ctrl)))
    if f.log_rate_used_hz != spec.log_rate_hz:
        metrics["log_rate_requested_hz"] = float(spec.log_rate_hz)
    if ctrl.adaptive:
        metrics["final_estimates"] = ctrl.estimates.tolist()
    if ended == "diverged":
        metrics["message"] = (
            f"the closed loop diverged at t = {t_end:.6f} s at a control rate of "
            f"{f.control_rate_hz:g} Hz: the sampled loop of these gains is unstable at this "
            "rate in this scenario (`bws stability` gives the rate the gains need; a scenario "
            "far outside the device's range, such as a huge torso motion, can also drive it "
            "there)"
        )
    elif ended == "interrupted":
        metrics["message"] = f"interrupted at t = {t_end:.6f} s; results up to then are kept"
    metrics.update(spec.notes)
    return metrics


def _check_log_size(params: ParamSet, scenario: Scenario, n_rows: int, width: int,
                    log_rate_used_hz: float) -> None:
    """Refuses a time series of n_rows x width floats over limits.max_log_bytes."""
    log_bytes = float(n_rows) * width * 8
    most = params.limits.max_log_bytes / (width * 8 * scenario.duration_s)
    if log_bytes > params.limits.max_log_bytes:
        raise ScenarioError(
            f"the time series of {scenario.duration_s:g} s logged at {log_rate_used_hz:g} Hz would "
            f"take {log_bytes / 1e9:.3g} GB of memory, over limits.max_log_bytes = "
            f"{params.limits.max_log_bytes / 1e9:.3g} GB; valid: a shorter --duration, a lower "
            f"--log-rate (at most {most:.3g} Hz here), or a higher [limits] max_log_bytes"
        )


def _limits_torque(plant: str | Plant, plant_options: Any, ctrl: Controller) -> bool:
    """Returns whether the run limits the servo torque: the plant's torque-limit effect, or a
    controller that bounds its own torque (``torque_limit_nm`` > 0)."""
    opts = plant_options if isinstance(plant, str) else getattr(plant, "options", None)
    if bool((opts or {}).get("torque_limit", False)):
        return True
    return float(getattr(ctrl, "torque_limit_nm", 0.0) or 0.0) > 0.0
