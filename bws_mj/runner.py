"""Returns runs saved with all their files: metrics.json, timeseries.csv, run.mcap and
manifest.json, each run's folder written whole (bws_mj.rundir).

:func:`run_and_save` saves one run in a folder; :class:`RunStore` numbers the runs of a
study and saves each in its own folder (or, without a root, saves nothing).

A study may also hand its runs out to be run elsewhere: :meth:`RunStore.submit` numbers
the run at once (so the folders are those of the serial order) and gives it, as a
:class:`RunJob` whose controller and plant are built where it runs, to the store's
executor (an object with ``submit(fn, *args) -> handle`` and ``handle.result()``; the
command floor hands in one on Dask, :mod:`bws_mj.sweep.execute`); without one the run is
made at once, exactly as :meth:`RunStore.run` makes it.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from bws_mj import estimate, runlabel
from bws_mj.errors import BwsError
from bws_mj.estimate import STUDY_RUN_WALL_S
from bws_mj.interrupts import stop_on_signals
from bws_mj.loop import RunResult, simulate
from bws_mj.loop.verdict import failed_verdict
from bws_mj.mcap import VIZ_RATE_HZ, RunLogger, provenance
from bws_mj.mcap.provenance import recorded_argv, reproducible, source_date_epoch
from bws_mj.results import StreamedCsv, save_run, write_json
from bws_mj.rundir import DiskFullError, RunDir, disk_full_errno, new_run_id
from bws_mj.runspec import RunSpec, RunSpecError
from controllers.registry import controller_class


def run_and_save(
    spec: RunSpec,
    *,
    out: Path,
    argv: Sequence[str] | None = None,
    progress: bool | None = None,
    after_run: Callable[[RunResult, Any], None] | None = None,
    hold_rows: bool = False,
    overwrite: bool = False,
    keep_data: bool | None = None,
) -> RunResult:
    """Runs the run ``spec`` describes and writes DIR/metrics.json, DIR/timeseries.csv,
    DIR/run.mcap (where ``spec.mcap``) and DIR/manifest.json, the directory whole
    (:class:`bws_mj.rundir.RunDir`); metrics.json and run.mcap record the description
    (``spec`` and the ``bws.spec`` metadata), from which ``bws simulate --spec`` reruns it.

    The files go into a fresh temporary directory beside ``out``, renamed into place when
    the run ends: completed, interrupted or diverged (metrics.json says which), or failed:
    an exception after the run began leaves ``out`` with metrics.json saying ``ended:
    error`` (``disk-full`` where a write found no room: :class:`bws_mj.rundir.DiskFullError`,
    exit 4) and the message, and is raised again; one before its first row (bad input,
    BwsError) leaves nothing. manifest.json, written last, lists every file with its size
    and sha256, and the run's id (also in metrics.json and run.mcap). An ``out`` that holds
    files is refused (exit 2) unless ``overwrite`` (it is then replaced whole); a second
    process writing the same ``out`` is refused (exit 2).

    The MCAP file is written while the run goes and carries the device in 3D at
    ``spec.viz_rate_hz`` (None: ``bws_mj.mcap.VIZ_RATE_HZ``); ``after_run(result, logger)``
    runs before the logger closes, so that a caller (the renderer) can add its own messages
    (with ``hold_rows``, the rows wait for them, so that the file stays in log-time order);
    ``logger`` is None without an MCAP file. ``argv`` is the command line recorded.

    The rows stream to disk as the run goes (timeseries.csv as ``timeseries.csv.tmp`` until
    the run ends, and run.mcap); ``keep_data``: whether the result also holds them
    (``simulate(keep_data=...)``). Before the run begins its files are estimated
    (:func:`bws_mj.estimate.check_output`): one that would not fit the free disk of ``out``
    or ``[limits] max_output_bytes`` is refused (exit 2); a long one says what it writes.
    """
    # Signals are only recorded from here to the end (bws_mj.interrupts): the run stops after
    # its chunk and its files are written whole, however many signals follow; one that lands
    # before the loop begins leaves a complete run directory of an "interrupted" run.
    with stop_on_signals(keep=True), RunDir(out, overwrite=overwrite) as rundir:
        run_id = _run_id(spec, argv)
        began = [False]  # a row was handed on: the run has begun, its files are kept
        logger = None
        result: RunResult | None = None
        csv = StreamedCsv(rundir.path / "timeseries.csv")
        try:
            logger = _logger(spec, rundir.path, argv, hold_rows, run_id)

            def before_run(plan: Any) -> None:  # refused (exit 2) before anything is written
                estimate.check_output(plan, spec.params, Path(out), mcap=spec.mcap,
                             viz_rate_hz=spec.viz_rate_hz, say=progress is not False)

            def on_data(columns: tuple[str, ...], rows: Any) -> None:
                began[0] = True
                csv.write(columns, rows)

            with logger if logger is not None else contextlib.nullcontext():
                result = simulate(spec, progress=progress,
                                  on_rows=logger.on_rows if logger is not None else None,
                                  on_data=on_data, keep_data=keep_data, before_run=before_run)
                began[0] = True
                result.metrics["run_id"] = run_id
                if after_run is not None:
                    after_run(result, logger)
                if logger is not None:
                    logger.finish(result)
                    logger.close()
                save_run(result, rundir.path, csv=csv)
        except BaseException as exc:
            csv.abandon()  # its .tmp is removed below: a CSV cut short never looks whole
            if not began[0] and isinstance(exc, BwsError):
                rundir.discard()  # refused before the run began: nothing is written
                raise
            _save_failed(rundir, exc, run_id=run_id, result=result, logger=logger, spec=spec,
                         out=Path(out))
            raise
        rundir.commit(run_id=run_id, ended=str(result.metrics["ended"]))
    return result


def _run_id(spec: RunSpec, argv: Sequence[str] | None) -> str:
    """Returns the run's id: a hash of its command line and description under
    SOURCE_DATE_EPOCH (not --out, nor its name: a reproducible run's id, like its files, is
    the same wherever it is written), else a fresh one."""
    epoch = source_date_epoch()
    sc = spec.scenario
    return new_run_id(json.dumps([recorded_argv(argv or []), spec.controller_name,
                                  spec.plant_name, sc.reference, sc.compensation, sc.duration_s,
                                  spec.seed, epoch], default=str),
                      deterministic=epoch is not None)


def _logger(spec: RunSpec, folder: Path, argv: Sequence[str] | None, hold_rows: bool,
            run_id: str) -> Any:
    """Returns the run's MCAP logger (None where the description writes no MCAP file)."""
    if not spec.mcap:
        return None
    controller: Any = spec.controller
    if spec.supervisor is not None and isinstance(controller, str):
        # named as the supervised controller names itself (controllers.fall_arrest)
        controller = SimpleNamespace(name=f"{controller}+{spec.supervisor}",
                                     adaptive=controller_class(controller).adaptive)
    logger = RunLogger(folder / "run.mcap", params=spec.params, scenario=spec.scenario,
                       controller=controller, plant=spec.plant,
                       plant_options=spec.run_plant_options(), argv=list(argv or []),
                       scene=True,
                       viz_rate_hz=VIZ_RATE_HZ if spec.viz_rate_hz is None else spec.viz_rate_hz,
                       hold_rows=hold_rows, run_id=run_id)
    text = spec_json(spec)
    if text is not None:
        logger.extra_metadata["bws.spec"] = {"json": text}
    return logger


def spec_json(spec: RunSpec) -> str | None:
    """Returns the description's JSON, one line; None where it has none (an object for a
    controller or plant)."""
    try:
        return spec.to_json(indent=None)
    except RunSpecError:
        return None


def _save_failed(rundir: Any, exc: BaseException, *, run_id: str, result: RunResult | None,
                 logger: Any, spec: RunSpec, out: Path) -> None:
    """Moves the directory of a run that raised into place, metrics.json saying how it ended;
    raises DiskFullError (exit 4) where a write found no room. Where even that cannot be
    written, the temporary directory stays as it is and the error says where."""
    full = disk_full_errno(exc)
    if full is not None:
        ended = "disk-full"
        where = f" writing {full.filename!r}" if full.filename else ""
        message = (f"no room on the disk (or over a file-size limit or quota){where}: "
                   f"{full.strerror or full}")
    elif isinstance(exc, KeyboardInterrupt):
        ended, message = "interrupted", "interrupted while its files were written"
    else:
        ended, message = "error", f"{type(exc).__name__}: {exc}"
    tmp = rundir.path
    for part in tmp.glob("*.tmp"):  # a write cut short: never left to look whole
        part.unlink(missing_ok=True)
    csv = tmp / "timeseries.csv"
    sc = spec.scenario
    if result is not None:
        metrics = dict(result.metrics)
    else:
        metrics = {"controller": spec.controller_name, "plant": spec.plant_name,
                   "reference": sc.reference, "compensation": sc.compensation,
                   "duration_s": sc.duration_s,
                   "simulated_s": logger.last_t_s if logger is not None else None,
                   "rows_logged": logger.rows_logged if logger is not None else None}
    metrics.update({"ended": ended, "stable": None, "message": message, "run_id": run_id,
                    "parameters": spec.params.to_dict(),
                    "plant_options": spec.run_plant_options()})
    text = spec_json(spec)
    if text is not None:
        metrics["spec"] = json.loads(text)
    metrics.update(failed_verdict(metrics, f"{ended}: {message}"))
    if not csv.exists():
        metrics["files_missing"] = ["timeseries.csv"]
    try:
        (tmp / "metrics.json").unlink(missing_ok=True)
        write_json(tmp / "metrics.json", reproducible(metrics))
        rundir.commit(run_id=run_id, ended=ended)
        kept = f"its files so far are in {str(out)!r}, metrics.json saying ended: {ended}"
    except OSError:
        (tmp / "metrics.json").unlink(missing_ok=True)
        kept = (f"not even metrics.json could be written: the files so far are left in "
                f"{str(tmp)!r} (bws inspect --recover reads its run.mcap)")
    if full is not None:
        raise DiskFullError(
            f"{message}; {kept}; valid: free space, or write --out elsewhere") from None
    if isinstance(exc, BwsError):
        exc.args = (f"{exc}; {kept}",)


def safe_name(name: str) -> str:
    """Returns ``name`` fit for a folder: each character but letters, digits, ``-_.`` -> ``_``."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)


@dataclass
class RunJob:
    """Returns one run to make where it runs: ``spec``, its controller and plant built there
    by ``make_controller()`` and ``make_plant()`` where given (picklable callables; None:
    the spec's own), then run as :meth:`RunStore.run` runs it; saved in ``out`` where given.

    ``epoch`` is the client's :func:`bws_mj.mcap.provenance.source_date_epoch` (None: not
    reproducible), so a worker writes the same files as this process would."""

    spec: RunSpec
    make_controller: Callable[[], Any] | str | None
    make_plant: Callable[[], Any] | str | None
    out: Path | None
    epoch: int | None
    keep_data: bool | None = None

    def weight(self) -> float:
        """Returns the run's estimated wall time [s] relative to others (the progress line's
        time left): its start and control periods at the costs of its loop
        (bws_mj.estimate.STUDY_RUN_WALL_S)."""
        maker = getattr(self.make_plant, "func", self.make_plant)
        if maker is None:
            maker = self.spec.plant_name
        name = maker if isinstance(maker, str) else getattr(maker, "__name__", "")
        kind = ("mujoco" if "mujoco" in name.lower() else
                "python" if "euler" in name.lower() else "lumped")
        periods = float(self.spec.scenario.duration_s) * float(self.spec.control_rate_hz or 1000.0)
        start, per_period = STUDY_RUN_WALL_S[kind]
        return start + periods * per_period

    def built_spec(self) -> RunSpec:
        """Returns the description with the controller and plant built here."""
        return _built(self.spec, self.make_controller, self.make_plant)


def _built(spec: RunSpec, make_controller: Any, make_plant: Any) -> RunSpec:
    changes: dict[str, Any] = {}
    if make_controller is not None:
        changes["controller"] = (make_controller if isinstance(make_controller, str)
                                 else make_controller())
    if make_plant is not None:
        changes["plant"] = make_plant if isinstance(make_plant, str) else make_plant()
    return spec.with_(**changes) if changes else spec


@contextlib.contextmanager
def _epoch(epoch: int | None):
    """Runs the block with this process's outputs as reproducible as ``epoch`` says."""
    old_env, old_flag = os.environ.get("SOURCE_DATE_EPOCH"), provenance._deterministic
    if epoch is None:
        os.environ.pop("SOURCE_DATE_EPOCH", None)
    else:
        os.environ["SOURCE_DATE_EPOCH"] = str(epoch)
    provenance.set_deterministic(False)
    try:
        yield
    finally:
        if old_env is None:
            os.environ.pop("SOURCE_DATE_EPOCH", None)
        else:
            os.environ["SOURCE_DATE_EPOCH"] = old_env
        provenance.set_deterministic(old_flag)


def execute_job(job: RunJob) -> RunResult:
    """Returns the run of ``job`` (the task an executor's worker runs); its files are written
    whole into ``job.out`` where given (:func:`run_and_save`)."""
    name = job.out.name if job.out is not None else "(not saved)"
    # runlabel.running through its module: tests replace it there
    with _epoch(job.epoch), runlabel.running(name):
        spec = job.built_spec()
        if job.out is None:
            return simulate(spec, progress=False,
                            keep_data=True if job.keep_data is None else job.keep_data)
        return run_and_save(spec, out=job.out, progress=False, keep_data=job.keep_data)


class Done:
    """Returns the handle of a call made at once (its exception, if any, raised at once: the
    study stops there, as it always did)."""

    def __init__(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
        self._value = fn(*args, **kwargs)

    def result(self) -> Any:
        """Returns the value."""
        return self._value


def interrupted_check(result: RunResult) -> RunResult:
    """Returns the run; raises KeyboardInterrupt where a signal cut it off (no study result
    is computed from a cut-off run)."""
    if result.metrics["ended"] == "interrupted":
        raise KeyboardInterrupt
    return result


class _Checked:
    def __init__(self, handle: Any) -> None:
        self._h = handle

    def result(self) -> RunResult:
        return interrupted_check(self._h.result())


class RunStore:
    """Returns the store of a study's runs: each named run saved under ``root/NNN_name/``.

    NNN counts the saved runs from 001 in the order they are run; ``name`` is made fit for
    a folder (:func:`safe_name`). With ``root`` None nothing is saved: runs are only
    simulated. ``mcap`` False leaves run.mcap out of each folder; ``viz_rate_hz`` is the
    rate of the 3D scene in each run.mcap (None: ``bws_mj.mcap.VIZ_RATE_HZ``).

    Each saved run streams its rows to its files as it goes (:func:`run_and_save`);
    ``keep_data`` says whether its result also holds them (None, the default: where they fit
    ``[limits] max_log_bytes``, so that a study reads the series of its runs and a long run
    still runs in flat memory; False: never, for a study that reads only the metrics).
    """

    def __init__(self, root: Path | None, *, mcap: bool = True, executor: Any = None,
                 keep_data: bool | None = None, viz_rate_hz: float | None = None) -> None:
        self.root = None if root is None else Path(root)
        self.mcap = mcap
        self.keep_data = keep_data
        self.viz_rate_hz = viz_rate_hz
        #: Where :meth:`submit` sends its runs (None: made at once, in this process).
        self.executor = executor
        #: How many runs the store has saved.
        self.count = 0

    def _saved(self, spec: RunSpec) -> RunSpec:
        """Returns the description with the store's outputs (its MCAP file, scene rate)."""
        return spec.with_(mcap=self.mcap, viz_rate_hz=self.viz_rate_hz)

    def run(self, spec: RunSpec, *, name: str | None = None,
            progress: bool | None = False) -> RunResult:
        """Returns the run of ``spec``; saved as the store's next run where it has a root and
        a ``name``.

        A run that a signal interrupted ends the study (KeyboardInterrupt, after its files
        are saved): no study result is computed from a cut-off run."""
        if self.root is None or name is None:
            result = simulate(spec, progress=progress,
                              keep_data=True if self.keep_data is None else self.keep_data)
        else:
            self.count += 1
            out = self.root / f"{self.count:03d}_{safe_name(name)}"
            result = run_and_save(self._saved(spec), out=out, progress=progress,
                                  keep_data=self.keep_data)
        return interrupted_check(result)

    def submit(self, spec: RunSpec, *, make_controller: Callable[[], Any] | str | None = None,
               make_plant: Callable[[], Any] | str | None = None,
               name: str | None = None) -> Any:
        """Returns the handle of the run of ``spec`` (``.result()``: the :class:`RunResult`,
        as :meth:`run` returns it); numbered now, as :meth:`run` numbers it.

        ``make_controller()`` and ``make_plant()`` (where given) build the controller and the
        plant in place of the spec's: here without an executor (the run is made at once),
        where it runs with one."""
        if self.executor is None:
            return Done(self.run, _built(spec, make_controller, make_plant), name=name)
        out = None
        if self.root is not None and name is not None:
            self.count += 1
            # absolute: a worker of another process (or host) writes the same folder
            out = (self.root / f"{self.count:03d}_{safe_name(name)}").absolute()
        job = RunJob(self._saved(spec), make_controller, make_plant, out, source_date_epoch(),
                     keep_data=self.keep_data)
        return _Checked(self.executor.submit(execute_job, job))

    def call(self, fn: Callable[..., Any], *args: Any, weight: float | None = None,
             **kwargs: Any) -> Any:
        """Returns the handle of ``fn(*args, **kwargs)``, a task of the study that saves
        nothing (made at once without an executor). ``weight``: its estimated wall time [s]
        beside the runs' (:meth:`RunJob.weight`), for the progress line's time left."""
        if self.executor is None:
            return Done(fn, *args, **kwargs)
        if weight is not None and getattr(self.executor, "takes_weight", False):
            kwargs["_weight"] = weight  # bws_mj.sweep.tasks.TaskExecutor's own keyword
        return self.executor.submit(fn, *args, **kwargs)
