"""Returns an executor of a study's independent tasks on Dask (:class:`TaskExecutor`), the
engine of ``bws sweep`` (:mod:`bws_mj.sweep.execute`) for the runs of ``bws validate`` and
the studies."""

from __future__ import annotations

import contextlib
import shutil
import sys
import time
import uuid
from pathlib import Path
from typing import Any, Literal, Self

from bws_mj.interrupts import stop_on_signals
from bws_mj.progress import Progress
from bws_mj.sweep.execute import POLL_S, TASK_WEIGHT, dask_client


class _Task:
    """Returns the handle of one task of a :class:`TaskExecutor` (``result()`` waits)."""

    def __init__(self, owner: TaskExecutor, fn: Any, args: tuple, kwargs: dict[str, Any],
                 out: Path | None) -> None:
        self._owner, self.fn, self.args, self.kwargs, self.out = owner, fn, args, kwargs, out
        self.done = False
        self.weight = TASK_WEIGHT
        self.value: Any = None
        self.error: BaseException | None = None

    def result(self) -> Any:
        """Returns the task's value (raises its exception); KeyboardInterrupt once a signal
        stopped the executor (after the tasks running have finished)."""
        self._owner.wait(self)
        if self.error is not None:
            raise self.error
        return self.value


class TaskExecutor:
    """Returns an executor of a study's independent tasks (``bws validate``'s runs) on Dask,
    the engine of ``bws sweep``: ``submit(fn, *args, **kwargs)`` queues a task here and gives
    its handle; one task per worker is on the cluster (none waits behind a long one), the
    next submitted as one finishes (while the study waits on a result), and a progress
    line counts them.

    Used as a context manager around the study: signals are only recorded
    (:func:`bws_mj.interrupts.stop_on_signals`); after the first no task is submitted, the
    tasks on the cluster finish (each run's folder written whole) and the next ``result()``
    raises KeyboardInterrupt; a second signal cancels them (the local workers are stopped
    and the temporary folders of their runs removed). Leaving the block waits for the tasks
    on the cluster.
    """

    def __init__(self, *, scheduler: str | None = None, workers: int | None = None,
                 client: Any = None, progress: bool = True, label: str = "runs") -> None:
        self._scheduler, self._workers, self._client = scheduler, workers, client
        self._progress, self._label = progress, label
        self._queue: list[_Task] = []
        self._flight: dict[Any, _Task] = {}
        self._tag = uuid.uuid4().hex[:8]
        self._n = 0
        self._done_count = 0
        self._stack = contextlib.ExitStack()
        self._own = client is None and not scheduler
        self.workers = 0
        self.cancelled = False

    def __enter__(self) -> Self:
        try:
            self._request = self._stack.enter_context(stop_on_signals(keep=True))
            if self._client is None:
                self._client = self._stack.enter_context(
                    dask_client(self._scheduler, self._workers))
            self.workers = max(1, len(self._client.scheduler_info().get("workers", {})))
            # Here, not at the top: Dask: optional, slow to import, only for a cluster.
            from distributed import as_completed

            self._done = as_completed([], loop=self._client.loop)
            self._bar = Progress(f"bws {self._label}", 0, "runs", enabled=self._progress,
                                 workers=self.workers)
            self._stack.callback(self._bar.close)
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> Literal[False]:
        try:
            self._queue.clear()  # nothing new starts
            while self._flight and not self._cancel_now():
                self._step()
            if self._flight:
                self._cancel()
        finally:
            self._stack.close()  # the cluster (its workers) goes here
            self._remove_partials()
        if self._request.requested and exc_type is None:
            raise KeyboardInterrupt
        return False

    @property
    def stopped(self) -> bool:
        """Whether a signal asked the study to stop."""
        return self._request.requested

    def _cancel_now(self) -> bool:
        return len(self._request.signals) > 1

    def submit(self, fn: Any, *args: Any, _weight: float | None = None, **kwargs: Any) -> _Task:
        """Returns the handle of ``fn(*args, **kwargs)``, run on a worker. ``_weight``: its
        estimated wall time [s] (default: a run's own, :meth:`bws_mj.runner.RunJob.weight`,
        else TASK_WEIGHT), for the progress line's time left."""
        job = args[0] if args else None
        task = _Task(self, fn, args, kwargs, getattr(job, "out", None))
        weigh = getattr(job, "weight", None)
        task.weight = (float(_weight) if _weight is not None
                       else float(weigh()) if callable(weigh) else TASK_WEIGHT)
        self._queue.append(task)
        self._bar.add(1, task.weight)
        self._fill()
        return task

    def _fill(self) -> None:
        if self.stopped:
            return
        # One task per worker: none waits on a worker behind a long one (the open loop).
        while self._queue and len(self._flight) < self.workers:
            t = self._queue.pop(0)
            self._n += 1
            fut = self._client.submit(t.fn, *t.args, key=f"bws-task-{self._n:05d}-{self._tag}",
                                      pure=False, **t.kwargs)
            self._flight[fut] = t
            self._bar.running(fut, t.weight)
            self._done.add(fut)

    def _step(self) -> None:
        if self.stopped and not self._told:
            self._told = True
            print(f"\nbws: stopping: no new {self._label}; waiting for those running (Ctrl-C "
                  "again to cancel them)", file=sys.stderr)
        batch = self._done.next_batch(block=False)
        if not batch:
            self._bar.maybe_line()  # off a terminal: a line every few seconds, also while waiting
            time.sleep(POLL_S)
            return
        for fut in batch:
            t = self._flight.pop(fut)
            self._done_count += 1
            if fut.status == "finished":
                t.value = fut.result()
            elif fut.status == "cancelled":
                t.error = KeyboardInterrupt()
            else:
                t.error = fut.exception()
            fut.release()
            t.done = True
            self._bar.update(1, t.weight, key=fut)
        self._fill()

    def wait(self, task: _Task) -> None:
        """Runs the executor until ``task`` is done (KeyboardInterrupt after a signal, once
        the tasks on the cluster have finished, or at once after a second signal)."""
        while not task.done and not self.stopped:
            self._step()
        if self.stopped:
            while self._flight and not self._cancel_now():
                self._step()
            if self._flight:
                self._cancel()
            raise KeyboardInterrupt

    _told = False
    #: submit() takes ``_weight`` (bws_mj.runner.RunStore.call passes it).
    takes_weight = True

    def _cancel(self) -> None:
        """Cancels the tasks on the cluster; the local workers stop with the cluster, and the
        temporary folders of their runs are removed when it has gone."""
        self.cancelled = True
        self._cancelled_outs = [t.out for t in self._flight.values() if t.out is not None]
        self._client.cancel(list(self._flight))
        self._flight.clear()

    def _remove_partials(self) -> None:
        if not self._own:  # a cluster's workers go on: their runs end whole there
            return
        for out in getattr(self, "_cancelled_outs", []):
            out.with_name(out.name + ".lock").unlink(missing_ok=True)
            for part in out.parent.glob(f"{out.name}.partial-*"):
                shutil.rmtree(part, ignore_errors=True)
