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
import sys
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bws_mj import runlabel
from bws_mj.errors import ScenarioError
from bws_mj.interrupts import StopRequest, signals_held, stop_on_signals
from bws_mj.loop.drivers import run_compiled_chunk, run_python_chunk
from bws_mj.loop.period import (
    GROUP_AT,
    MIN_FORCE_AFTER_S,
    N_COLS,
    N_STATE_COLS,
    new_signals,
)
from bws_mj.loop.verdict import judge, verdict_accumulator
from bws_mj.params import ParamSet
from bws_mj.plants import PLANTS, lumped, make_plant, plant_log_signals
from bws_mj.plants.base import Plant, StepKernels
from bws_mj.progress import PROGRESS_LINE_S, TimeLeft, left_text
from bws_mj.scenarios import Scenario, compensation_text, torso
from bws_mj.signals import AHAT_COLUMNS, BASE_COLUMNS, LOG_COLUMNS, log_columns, row_columns
from controllers import Controller, make_controller

__all__ = ["AHAT_COLUMNS", "BASE_COLUMNS", "DEFAULT_LOG_RATE_HZ", "LOG_COLUMNS", "Plant",
           "RunPlan", "RunResult", "initial_state", "simulate"]

DEFAULT_LOG_RATE_HZ = 1000.0
#: Simulated time of one chunk [s]: progress and streamed rows come once per chunk.
CHUNK_S = 0.25


class _RowWriter:
    """Hands each chunk's rows to ``on_rows`` in a writer thread, in order, one at a time.

    The next chunk is computed meanwhile (the compiled loops and mj_step release the GIL),
    so logging costs little wall time on a second core. ``submit`` waits for the previous
    batch first; ``close`` hands over any rows an interrupt kept from being handed over and
    waits for the last batch, even through an interrupt, so that every row the run keeps is
    written before the run returns (the MCAP then holds every row of the CSV).
    """

    def __init__(self, on_rows: Callable[[np.ndarray], None]):
        from concurrent.futures import ThreadPoolExecutor

        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="bws-log")
        self._on_rows = on_rows
        self._pending: Future[None] | None = None
        #: Rows log[:handed] have been handed to the writer thread.
        self.handed = 0

    def submit(self, log: np.ndarray, row0: int, start: int, stop: int) -> None:
        """Hands the run's rows start:stop over (``log[0]`` holds the run's row ``row0``),
        after the previous batch is written."""
        self._wait()
        with signals_held():  # handed over and counted together: never lost, never twice
            self._pending = self._pool.submit(self._on_rows, log[start - row0 : stop - row0])
            self.handed = stop

    def _wait(self) -> None:
        if self._pending is not None:
            fut, self._pending = self._pending, None
            fut.result()

    def close(self, log: np.ndarray, row0: int, upto: int) -> None:
        """Hands over the run's rows handed:upto (in ``log`` from row ``row0``) if an
        interrupt kept them back, and waits for all."""
        try:
            while True:
                try:
                    if self.handed < upto:
                        self.submit(log, row0, self.handed, upto)
                    self._wait()
                    break
                except KeyboardInterrupt:  # the batch is still written; the run ends anyway
                    continue
        finally:
            self._pool.shutdown(wait=True)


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
    from bws_mj.loop.mujoco_driver import run_mujoco_chunk

    return lambda *a: run_mujoco_chunk(pk, ctrl, *a)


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
    on_data: Callable[[tuple[str, ...], np.ndarray], None] | None = None,
    keep_data: bool | None = True,
    before_run: Callable[[RunPlan], None] | None = None,
) -> RunResult:
    """Returns the run of ``controller`` on ``plant`` for ``scenario``.

    ``control_rate_hz`` None takes the project's stable default for the gains. The log
    holds a row every 1/log_rate_hz (at most one per control period); its columns are
    ``log_columns(adaptive, plant.log_signals)`` (bws_mj.signals: the plant's own state
    only where the plant reports one). ``on_rows`` gets each chunk's new rows as they are
    computed (for streaming writers), in the columns ``row_columns(plant.log_signals)``. A run that
    diverges or is interrupted (SIGINT, SIGTERM) returns what it computed up to then,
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
    built and the first period runs (it may refuse the run by raising).
    """
    with stop_on_signals() as stop:
        return _simulate(params, scenario, controller, plant=plant, control_rate_hz=control_rate_hz,
                         log_rate_hz=log_rate_hz, progress=progress, on_rows=on_rows,
                         plant_options=plant_options, stop=stop, on_data=on_data,
                         keep_data=keep_data, before_run=before_run)


def _check_log_size(params: ParamSet, scenario: Scenario, n_rows: int, width: int,
                    log_rate_used_hz: float) -> None:
    """Refuses a time series of n_rows x width floats over limits.max_log_bytes."""
    log_bytes = float(n_rows) * width * 8
    if log_bytes > params.limits.max_log_bytes:
        raise ScenarioError(
            f"the time series of {scenario.duration_s:g} s logged at {log_rate_used_hz:g} Hz would "
            f"take {log_bytes / 1e9:.3g} GB of memory, over limits.max_log_bytes = "
            f"{params.limits.max_log_bytes / 1e9:.3g} GB; valid: a shorter --duration, a lower "
            f"--log-rate (at most {params.limits.max_log_bytes / (width * 8 * scenario.duration_s):.3g} Hz "
            "here), or a higher [limits] max_log_bytes"
        )


def _limits_torque(plant: str | Plant, plant_options: dict[str, Any] | None,
                   ctrl: Controller) -> bool:
    """Returns whether the run limits the servo torque: the plant's torque-limit effect, or a
    controller that bounds its own torque (``torque_limit_nm`` > 0)."""
    opts = plant_options if isinstance(plant, str) else getattr(plant, "options", None)
    if bool((opts or {}).get("torque_limit", False)):
        return True
    return float(getattr(ctrl, "torque_limit_nm", 0.0) or 0.0) > 0.0


def _simulate(
    params: ParamSet,
    scenario: Scenario,
    controller: str | Controller,
    *,
    plant: str | Plant,
    control_rate_hz: float | None,
    log_rate_hz: float,
    progress: bool | None,
    on_rows: Callable[[np.ndarray], None] | None,
    plant_options: dict[str, Any] | None,
    stop: StopRequest,
    on_data: Callable[[tuple[str, ...], np.ndarray], None] | None = None,
    keep_data: bool | None = True,
    before_run: Callable[[RunPlan], None] | None = None,
) -> RunResult:
    ctrl_name = controller if isinstance(controller, str) else controller.name
    if control_rate_hz is None:
        control_rate_hz = default_rate_hz(params, ctrl_name)
    if not (isinstance(control_rate_hz, (int, float)) and math.isfinite(control_rate_hz) and control_rate_hz > 0):
        raise ScenarioError(f"control rate must be a finite number of Hz > 0, got {control_rate_hz!r}")
    params.limits.check_control_rate(control_rate_hz, "control rate")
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
    try:  # which columns the plant adds (a bad plant or option is refused where it is made)
        plant_cols = plant_log_signals(plant, plant_options) if not isinstance(plant, str) or plant in PLANTS else ()
    except ScenarioError:
        plant_cols = ()
    width = N_STATE_COLS if plant_cols else N_COLS
    if keep_data is None:  # kept where it fits the memory limit, else only streamed
        keep_data = float(n_rows) * N_STATE_COLS * 8 <= params.limits.max_log_bytes
    if keep_data:
        _check_log_size(params, scenario, n_rows, width, log_rate_used_hz)
    sig = new_signals()
    win0, win1 = scenario.evaluation_window(params)
    sv = scenario.vector(params)

    ctrl = controller if isinstance(controller, Controller) else make_controller(controller, params, dt)
    ctrl.reset()
    acc = verdict_accumulator(params, ctrl)
    plant_name = plant if isinstance(plant, str) else plant.name
    if before_run is not None:
        subs = (plant_options or {}).get("substeps") if plant_name == "mujoco" else None
        before_run(RunPlan(
            plant=plant_name, controller=ctrl.name, duration_s=float(scenario.duration_s),
            control_rate_hz=float(control_rate_hz), log_rate_hz=float(log_rate_used_hz),
            n_steps=n_steps, n_rows=n_rows, columns=log_columns(ctrl.adaptive, plant_cols),
            compiled=ctrl.kernel() is not None, substeps=subs))
    started = False
    try:  # building the model and the compiled loop takes a while: Ctrl-C there ends the run
        plant_obj = make_plant(plant, params, dt, **(plant_options or {})) if isinstance(plant, str) else plant
        plant_obj.reset(_torso_at(0.0, sv))
        plant_name = plant_obj.name
        if tuple(getattr(plant_obj, "log_signals", ())) != plant_cols:  # the plant has the say
            plant_cols = tuple(getattr(plant_obj, "log_signals", ()))
            width = N_STATE_COLS if plant_cols else N_COLS
            if keep_data:
                _check_log_size(params, scenario, n_rows, width, log_rate_used_hz)
        run_chunk = _driver(plant_obj, ctrl)
        started = not stop.requested  # a signal while the model or the loop compiled
    except KeyboardInterrupt:  # raised by a caller's own handler
        pass

    # The loop's rows: LOG_COLUMNS, and every PLANT_STATE signal for a plant that reports some.
    chunk = max(1, round(CHUNK_S * control_rate_hz))
    cols = log_columns(ctrl.adaptive, plant_cols)
    if plant_cols:
        rows_cols = row_columns(plant_cols)
        pick: Any = [rows_cols.index(c) for c in cols]
    else:
        pick = slice(0, len(cols))
    if keep_data:  # the whole run's rows, log[r] = row r (sig[GROUP_AT.log_row0] = 0)
        bufs = [np.full((n_rows, width), np.nan)]
    else:  # two chunk-sized buffers, in turn: one is filled while the other is written out
        cap = min(n_rows, (chunk - 1) // log_every + 2)
        bufs = [np.full((cap, width), np.nan) for _ in range(2)]
    cur = 0
    log = bufs[0]
    row0 = 0
    show = sys.stderr.isatty() if progress is None else progress
    # Without a terminal (a log file, CI), a long run still says where it is: a line every
    # PROGRESS_LINE_S of wall time, from the first such interval on.
    lines = progress is None and not show
    next_line = PROGRESS_LINE_S
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=round(scenario.duration_s, 3), unit="sim s", file=sys.stderr, leave=False)

    ended = "completed" if started else "interrupted"
    diverged_at = -1
    k = 0
    wall0 = time.perf_counter()
    # The time left from the periods run since the first chunk (which pays the loop's and
    # the plant's first calls), not from the start: bws_mj.progress.TimeLeft.
    timer = TimeLeft(n_steps)
    rows_done = 0

    def hand_on(rows: np.ndarray) -> None:  # the writer thread: the CSV's rows, then the MCAP's
        if on_data is not None:
            on_data(cols, rows[:, pick])
        if on_rows is not None:
            on_rows(rows)

    writer = _RowWriter(hand_on) if on_data is not None or on_rows is not None else None
    # A message from inside the run (MuJoCo's warnings) names it: bws_mj.runlabel.
    label = runlabel.running(f"{ctrl.name} on {plant_name}, {scenario.reference} reference, "
                             f"{compensation_text(scenario.compensation)}, "
                             f"{scenario.duration_s:g} s")
    label.__enter__()
    try:
        while started and k < n_steps:
            k1 = min(n_steps, k + chunk)
            if not keep_data:  # this chunk's rows from log[0]; the buffer not being written out
                log, row0 = bufs[cur], rows_done
                sig[GROUP_AT.log_row0] = row0
            diverged_at = run_chunk(sv, sig, dt, k, k1, log, log_every, acc, win0, win1)
            k_end = k1 if diverged_at < 0 else diverged_at + 1
            new_rows = min(n_rows, (k_end - 1) // log_every + 1)
            # Progress is recorded before the rows are handed on, so that an interrupt inside
            # on_rows keeps the files in step (the MCAP never holds rows the CSV lacks).
            prev_rows, rows_done, k = rows_done, new_rows, k_end
            if writer is not None and new_rows > prev_rows:
                writer.submit(log, row0, prev_rows, new_rows)
                cur = (cur + 1) % len(bufs)
            if bar is not None:
                bar.update(round(k_end * dt, 3) - bar.n)
            timer.update(k_end)
            if lines and timer.elapsed() >= next_line:
                el = timer.elapsed()
                print(f"bws: {ctrl.name} on {plant_name}: {k_end * dt:.6g} of "
                      f"{scenario.duration_s:g} s simulated ({100 * k_end / n_steps:.0f} %), "
                      f"{el:.0f} s wall, {left_text(timer.left())}", file=sys.stderr,
                      flush=True)
                next_line = el + PROGRESS_LINE_S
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
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - wall0

    data = log[:rows_done] if keep_data else log[:0]
    data = data[:, pick]
    steps = k
    t_end = steps * dt
    stable = ended != "diverged"
    run = acc[0]["run"]  # the figures accumulated (bws_mj.loop.period.FIGURES)
    window_n = run["n"]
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
        "max_force_error_N": None if window_empty else float(run["max_err"]),
        "rms_force_error_N": None if window_empty else float(math.sqrt(run["sumsq"] / window_n)),
        "max_abs_torque_window_Nm": None if window_empty else float(run["max_u_window"]),
        "min_rope_force_N": (None if not math.isfinite(run["min_force"])
                             else float(run["min_force"])),
        "min_rope_force_after_s": MIN_FORCE_AFTER_S,
        "max_abs_torque_Nm": float(run["max_u"]),
        "control_steps": int(steps),
        "log_rate_hz": float(log_rate_used_hz),
        "wall_time_s": float(wall),
    }
    metrics.update(judge(params, scenario.reference, acc, dt, ended=ended, t_end=t_end,
                         window=(win0, win1), duration_s=float(scenario.duration_s),
                         has_bounds=bool(acc[0]["settings"]["has_bounds"]), limit_modelled=_limits_torque(
                             plant, plant_options, ctrl)))
    if log_rate_used_hz != log_rate_hz:
        metrics["log_rate_requested_hz"] = float(log_rate_hz)
    if ctrl.adaptive:
        metrics["final_estimates"] = ctrl.estimates.tolist()
    if ended == "diverged":
        metrics["message"] = (
            f"the closed loop diverged at t = {t_end:.6f} s at a control rate of "
            f"{control_rate_hz:g} Hz: the sampled loop of these gains is unstable at this rate in "
            "this scenario (`bws stability` gives the rate the gains need; a scenario far outside "
            "the device's range, such as a huge torso motion, can also drive it there)"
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
        options={"log_rate_hz": log_rate_used_hz, **(plant_options or {})},
        n_rows=rows_done,
        data_kept=keep_data,
    )
