"""Returns a campaign run on Dask: its points as independent tasks, results streamed to disk.

The default cluster is an embedded :class:`distributed.LocalCluster`, one worker process
per core with one thread each (the compiled loops are single-threaded); ``scheduler`` runs
on an existing cluster instead (``dask scheduler`` / ``dask worker``, or any deployment
that gives a scheduler address; its workers need bws-mj installed). At most a few points
per worker are in flight: the client submits the next as one finishes
(:class:`distributed.as_completed`), appends each finished row to the journal and holds
nothing else, so its memory stays flat however long the campaign.

Points already in the journal (same key: the same run description, seed included) are
skipped, so the same command resumes a stopped campaign. A first SIGINT stops submitting
and waits for the points in flight (``cancel``: cancels them); a second cancels them. A
worker that dies is retried once by the client (a scheduler's own retries come first:
``distributed.scheduler.allowed-failures``, 0 on the local cluster), then its point is
recorded as failed.

The workers are spawned processes: a script that calls :func:`run_campaign` needs the
usual ``if __name__ == "__main__":`` guard (``bws sweep`` and the benchmark have it).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from bws_mj.errors import BwsError
from bws_mj.estimate import WALL_S_PER_PERIOD
from bws_mj.interrupts import stop_on_signals
from bws_mj.params import DEFAULTS
from bws_mj.progress import Progress
from bws_mj.sweep.point import run_point
from bws_mj.sweep.spec import Campaign, Point, column_of
from bws_mj.sweep.table import Journal, PeriodicTables, done_keys, open_campaign_dir, write_tables

#: Seconds within which an unreachable scheduler is reported.
CONNECT_TIMEOUT_S = 5.0
#: Seconds between looks at finished points and at signals.
POLL_S = 0.02
#: Points in flight per worker (one running, the next queued on it).
IN_FLIGHT_PER_WORKER = 2
#: Wall time [s] of a point beside its periods (parsing, parameters, the gains' design check,
#: the row), on the scale of bws_mj.estimate's 0.2 us per lumped period, for the progress
#: line's time left: studies/rates.toml on 2 workers at a load of 16 took 0.03-0.07 s for
#: points of 10 k periods, 0.5-0.6 s for 0.5 M and 2.6-5.3 s for 5 M (and 7-15 s for a
#: worker's first point of a controller: compiling its loop, which the estimate leaves out).
POINT_SETUP_S = 0.015
#: Weight (estimated wall time [s]) of an executor task that is no run (a whole study made
#: in one task, e.g. the open-loop study of `bws validate`), for the progress line's time left.
TASK_WEIGHT = 5.0
#: Dask settings of the embedded cluster, for the cores the points share with it: no
#: statistical profiler in the workers (a thread that samples the running point's stack
#: every 10 ms and folds it, under the GIL), and the system and memory monitors at 2 s and
#: 1 s instead of 0.5 s and 0.1 s. Measured on 32 MuJoCo points (benchmarks/bench_sweep.py
#: setting): the worker's CPU per point 3 % and the client's 8 % lower. A point never needs
#: them; the dashboard is off anyway.
LEAN_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}


class SchedulerError(BwsError):
    """The Dask scheduler cannot be reached or used (exit 2)."""


@dataclass
class SweepSummary:
    """Returns what a campaign run did: points in the campaign (after --limit), skipped as
    done before, run now, failed now (not stable, or raised), and whether it was
    interrupted."""

    total: int
    skipped: int
    ran: int = 0
    failed: int = 0
    #: Points that ran bounded but whose verdict is failed (bws_mj.loop.verdict).
    verdict_failed: int = 0
    interrupted: bool = False
    workers: int = 0
    wall_s: float = 0.0


def run_dir_of(out: Path, point: Point) -> Path:
    """Returns the folder of a point's files (``--keep``): DIR/runs/NNNNN_KEY."""
    return Path(out) / "runs" / f"{point.index:05d}_{point.key}"


class _Stop:
    """Returns the stop state of a campaign, from the signals the project's handler records
    (:func:`bws_mj.interrupts.stop_on_signals`: a signal never raises): after the first the
    campaign submits no new point and waits for those running; with ``cancel``, or after a
    second signal, it cancels them."""

    def __init__(self, request: Any, cancel: bool) -> None:
        self.request = request  # bws_mj.interrupts.StopRequest
        self.cancel = cancel
        self.finished_point_stopped = False  # a serial point took the signal
        self._told = False

    @property
    def requested(self) -> bool:
        if self.request.requested and not self._told:
            self._told = True
            if not self.cancel_now:
                print("\nbws sweep: stopping: no new points; waiting for the points running "
                      "(Ctrl-C again, or --cancel, to cancel them)", file=sys.stderr)
        return self.request.requested or self.finished_point_stopped

    @property
    def cancel_now(self) -> bool:
        return self.request.requested and (self.cancel or len(self.request.signals) > 1)


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Starts child processes that ignore SIGINT (a Ctrl-C at the terminal reaches the whole
    process group): the workers finish their points while the client stops."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


#: The largest first frame header [B] a Dask handshake may announce (a real one is a few
#: hundred bytes); more is an endpoint that is not Dask (an HTTP server's text read as a
#: length announced 3.07 EiB).
MAX_HANDSHAKE_BYTES = 1 << 24


def probe_scheduler(address: str, timeout_s: float) -> None:
    """Refuses (SchedulerError, exit 2) a ``tcp://HOST:PORT`` address where nothing listens
    within ``timeout_s``, or where what answers does not open with a Dask handshake (the
    first 8 bytes a Dask server sends are the little-endian length of its handshake's
    frames). Other schemes (tls://, ucx://) are left to Dask."""
    text = address if "://" in address else f"tcp://{address}"
    parts = urlsplit(text)
    if parts.scheme != "tcp":
        return
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or not port:
        raise SchedulerError(f"--scheduler {address!r} is not an address; valid: tcp://HOST:PORT "
                             "(the address `dask scheduler` prints, e.g. tcp://127.0.0.1:8786)")
    valid = ("valid: the address `dask scheduler` prints (e.g. tcp://127.0.0.1:8786) of a "
             "running scheduler, or leave out --scheduler for a local cluster")
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        try:
            sock = socket.create_connection((host, port), timeout=max(left, 0.01))
            break
        except OSError as exc:  # nothing listens (yet): tried again until the time is up
            if time.monotonic() + 0.1 >= deadline:
                raise SchedulerError(f"cannot reach the Dask scheduler at --scheduler {address} "
                                     f"within {timeout_s:g} s ({exc.strerror or exc}); "
                                     f"{valid}") from None
            time.sleep(0.1)
    head = b""
    try:
        sock.settimeout(max(deadline - time.monotonic(), 0.01))
        while len(head) < 8:
            got = sock.recv(8 - len(head))
            if not got:
                break
            head += got
    except OSError:
        pass
    finally:
        sock.close()
    if len(head) < 8:
        raise SchedulerError(f"--scheduler {address}: something listens there but sent no Dask "
                             f"handshake within {timeout_s:g} s (got {len(head)} bytes); {valid}")
    n = int.from_bytes(head, "little")
    if n == 0 or n > MAX_HANDSHAKE_BYTES:
        raise SchedulerError(f"--scheduler {address}: what answers there is not a Dask scheduler "
                             f"(its first bytes {head!r} are no Dask handshake); {valid}")


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """Returns a connected :class:`distributed.Client`: to ``scheduler``, or to an embedded
    LocalCluster of ``workers`` processes (default: one per core)."""
    # Here, not at the top: Dask: optional, slow to import, only for a cluster.
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        probe_scheduler(scheduler, CONNECT_TIMEOUT_S)
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError, TypeError, MemoryError) as exc:
            raise SchedulerError(
                f"cannot reach the Dask scheduler at --scheduler {scheduler} within "
                f"{CONNECT_TIMEOUT_S:g} s ({type(exc).__name__}: {exc}); valid: the address "
                "`dask scheduler` prints (e.g. tcp://127.0.0.1:8786) of a running scheduler, "
                "or leave out --scheduler for a local cluster"
            ) from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    # A worker that dies fails every task it held at once (allowed-failures 0: the point
    # that killed it and the one queued behind it alike); the client retries each once
    # (_run_on_dask), so only a point that kills two workers is recorded failed.
    with dask.config.set({"distributed.scheduler.allowed-failures": 0, **LEAN_CLUSTER_CONFIG}), \
            _sigint_ignored():
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster, set_as_default=False)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def _failed_row(point: Point, message: str) -> dict[str, Any]:
    return {"point": point.index, "key": point.key, "seed": point.seed,
            **{column_of(k): v for k, v in point.values.items()},
            "stable": False, "verdict": "failed", "reasons": f"error: {message}",
            "ended": "error", "error": message, "point_wall_s": None,
            "worker": None}


def run_campaign(campaign: Campaign, out: Path, *, scheduler: str | None = None,
                 workers: int | None = None, keep: str = "none", limit: int | None = None,
                 cancel: bool = False, serial: bool = False, mcap: bool = False,
                 progress: bool = True, tables_every_s: float = 30.0,
                 client: Any = None, viz_rate_hz: float | None = None) -> SweepSummary:
    """Runs the campaign's points not yet in ``out``'s journal; returns the summary.

    ``serial`` runs them in this process, one after another, without Dask (the reference
    the Dask runs are compared with). The tables are rewritten at the end, also after an
    interrupt. ``client``: a connected Dask client to use (the benchmark's warm cluster)
    instead of ``scheduler`` / ``workers``. ``viz_rate_hz``: rate of the 3D scene in each
    kept run.mcap (None: each point's own ``--viz-rate``, default 60 Hz).
    """
    out = Path(out)
    with contextlib.ExitStack() as stack:
        if scheduler and client is None and not serial:  # reached before DIR is written
            client = stack.enter_context(dask_client(scheduler, None))
        return _run_campaign(campaign, out, workers=workers, keep=keep, limit=limit,
                             cancel=cancel, serial=serial, mcap=mcap, progress=progress,
                             tables_every_s=tables_every_s, client=client,
                             viz_rate_hz=viz_rate_hz)


def _run_campaign(campaign: Campaign, out: Path, *, workers: int | None, keep: str,
                  limit: int | None, cancel: bool, serial: bool, mcap: bool, progress: bool,
                  tables_every_s: float, client: Any, viz_rate_hz: float | None) -> SweepSummary:
    scheduler = None
    open_campaign_dir(out, campaign)
    points = list(campaign.points[:limit] if limit is not None else campaign.points)
    done = done_keys(out)
    todo = [p for p in points if p.key not in done]
    summary = SweepSummary(total=len(points), skipped=len(points) - len(todo))
    t0 = time.perf_counter()
    tables = PeriodicTables(out, campaign.axis_columns, tables_every_s)
    try:
        with stop_on_signals(keep=True) as request:
            stop = _Stop(request, cancel)
            if todo:
                weights = {p.index: point_weight(p) for p in todo}
                by_index = {p.index: p for p in todo}

                def worked(row: dict[str, Any]) -> float | None:
                    """Returns the weight of what a point that ended early ran (None: all)."""
                    sim, p = row.get("simulated_s"), by_index.get(row["point"])
                    if row.get("ended") == "completed" or p is None or sim is None:
                        return None
                    return point_weight(p, duration_s=float(sim))

                with Journal(out) as journal, _progress(todo, progress) as bar:
                    def record(row: dict[str, Any]) -> None:
                        if row.get("ended") == "interrupted":  # a serial point took the signal:
                            stop.finished_point_stopped = True  # not finished: reruns on resume
                            return
                        journal.append(row)
                        summary.ran += 1
                        if not row["stable"]:
                            summary.failed += 1
                        elif row.get("verdict") == "failed":
                            summary.verdict_failed += 1
                        bar.update(1, weights.get(row["point"], 1.0),
                                   failed=0 if row["stable"] else 1,
                                   duration=row.get("point_wall_s"), worked=worked(row))
                        tables.maybe()

                    kw: dict[str, Any] = {"keep": keep, "mcap": mcap, "viz_rate_hz": viz_rate_hz}
                    if serial:  # a signal stops the point running too (it reruns on resume)
                        summary.workers = 1
                        for p in todo:
                            if stop.requested:
                                break
                            rd = str(run_dir_of(out, p)) if keep != "none" else None
                            record(run_point(p.to_dict(), run_dir=rd, **kw))
                    elif client is not None:
                        _run_on_dask(client, todo, out, kw, stop, record, summary, bar)
                    else:
                        with dask_client(scheduler, workers) as own:
                            _run_on_dask(own, todo, out, kw, stop, record, summary, bar)
            summary.interrupted = stop.requested
    finally:
        write_tables(out, campaign.axis_columns)
    summary.wall_s = time.perf_counter() - t0
    return summary


def _run_on_dask(client: Any, todo: list[Point], out: Path, kw: dict[str, Any], stop: _Stop,
                 record: Any, summary: SweepSummary, bar: Any = None) -> None:
    # Here, not at the top: Dask: optional, slow to import, only for a cluster.
    from distributed import as_completed

    n_workers = len(client.scheduler_info().get("workers", {}))
    summary.workers = n_workers
    max_in_flight = max(1, n_workers) * IN_FLIGHT_PER_WORKER
    queue = iter(todo)
    flight: dict[Any, Point] = {}
    run_tag = uuid.uuid4().hex[:8]

    #: Points whose worker died under them: each is run again once, alone, at the end (a
    #: worker that dies fails every task it held, the point beside the culprit too).
    suspects: list[Point] = []

    def submit_next(again: Point | None = None) -> Any:
        p = again or next(queue, None)
        if p is None:
            return None
        rd = str(run_dir_of(out, p)) if kw["keep"] != "none" else None
        key = f"bws-point-{p.key}-{run_tag}{'-retry' if again else ''}"
        fut = client.submit(run_point, p.to_dict(), run_dir=rd, key=key, **kw)
        flight[fut] = p
        return fut

    def outcome(fut: Any, p: Point, *, retry: bool) -> dict[str, Any] | None:
        """Returns the row of a finished future, None where it is to be retried or was
        cancelled."""
        if fut.status == "finished":
            return fut.result()
        if fut.status == "cancelled":
            return None
        exc = fut.exception()  # its worker died (KilledWorker), or it could not run
        if type(exc).__name__ == "KilledWorker" and not retry:
            suspects.append(p)
            return None
        return _failed_row(p, f"{type(exc).__name__}: {exc}")

    def finish(fut: Any, p: Point, *, retry: bool) -> None:
        row = outcome(fut, p, retry=retry)
        fut.release()
        if row is not None:
            record(row)

    if bar is not None:
        bar.restart(workers=n_workers)  # the workers are up: the work starts now
    first = [f for f in (submit_next() for _ in range(max_in_flight)) if f is not None]
    done = as_completed(first, loop=client.loop)
    # Polled, not iterated: a signal is only recorded (bws_mj.interrupts), and the loop
    # looks at it between batches.
    while flight:
        if stop.cancel_now:
            client.cancel(list(flight))
            return
        batch = done.next_batch(block=False)
        if not batch:
            if bar is not None:
                bar.maybe_line()  # off a terminal: a line every few seconds, also while waiting
            time.sleep(POLL_S)
            continue
        for fut in batch:
            finish(fut, flight.pop(fut), retry=False)
            if not stop.requested:
                nxt = submit_next()
                if nxt is not None:
                    done.add(nxt)
    for p in suspects:
        if stop.requested:
            return
        fut = submit_next(p)
        while not fut.done():
            if stop.cancel_now:
                client.cancel([fut])
                return
            time.sleep(POLL_S)
        finish(fut, flight.pop(fut), retry=True)


def _progress(todo: list[Point], enabled: bool) -> Any:
    bar = Progress("bws sweep", 0, "points", enabled=enabled)
    bar.add(len(todo), sum(point_weight(p) for p in todo))
    return bar


def point_weight(point: Point, duration_s: float | None = None) -> float:
    """Returns a point's estimated wall time [s] relative to others (the progress line's
    time left): its control periods (over ``duration_s``, default its duration) times the
    cost of one on its plant (bws_mj.estimate)."""
    o = point.options
    rate = o.get("control_rate") or 2000.0
    kind = "mujoco" if o.get("plant") == "mujoco" else "lumped"
    dur = float(o.get("duration") or DEFAULTS.run.duration_s) if duration_s is None else duration_s
    return POINT_SETUP_S + dur * float(rate) * WALL_S_PER_PERIOD[kind]

