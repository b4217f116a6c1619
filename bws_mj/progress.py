"""Returns the progress of a long command on stderr: a tqdm bar on a terminal, and off one
(a log file, CI) a line every :data:`PROGRESS_LINE_S` of wall time, as ``bws simulate``
prints them.

The time left leaves out what the first pieces paid for the start (compiling the loops,
starting a worker, building the model), which the rest do not repeat: a rate that counted
it would overstate what is left many times over early on. :class:`TimeLeft` (one piece
after another: a run's chunks) takes the rate from the work after the first piece;
:class:`Progress` (runs or points, on one or several workers) takes the wall time per unit
of weight from the pieces done but each worker's first, and gives the time left as the
weight not done, less what the pieces running have had, spread over the workers.
"""

from __future__ import annotations

import sys
import time
from typing import Any, Self

#: Wall time [s] between progress lines when stderr is not a terminal.
PROGRESS_LINE_S = 5.0


class TimeLeft:
    """Returns the estimate of the wall time left of a job of ``total`` units of work done
    one piece after another.

    ``update(done)`` records the work done so far (the wall clock read here); ``left()``
    returns the seconds left, None until some work has finished after the first piece (the
    start's cost is not a rate)."""

    def __init__(self, total: float, *, clock: Any = time.perf_counter) -> None:
        self.total = float(total)
        self._clock = clock
        self.t0 = clock()
        self._first: tuple[float, float] | None = None  # (wall, done) when the first piece ended
        self._last: tuple[float, float] = (self.t0, 0.0)

    def update(self, done: float) -> None:
        now = self._clock()
        if self._first is None and done > 0:
            self._first = (now, float(done))
        self._last = (now, float(done))

    def elapsed(self) -> float:
        return self._clock() - self.t0

    def left(self) -> float | None:
        if self._first is None:
            return None
        (t1, d1), (t, d) = self._first, self._last
        if d <= d1 or t <= t1:
            return None
        rate = (d - d1) / (t - t1)
        return max(self.total - d, 0.0) / rate


def left_text(left: float | None) -> str:
    """Returns "about N s left" (or "estimating the time left" while there is no rate)."""
    if left is None:
        return "estimating the time left"
    return f"about {left:.0f} s left"


class Progress:
    """Returns the progress of ``total`` pieces of work (``unit``): a tqdm bar when stderr
    is a terminal, else a line every ``every_s`` (default :data:`PROGRESS_LINE_S`) of wall
    time, ``label: 3 of 12 runs (25 %), 14 s wall, about 40 s left``. Off with ``enabled``
    False.

    Pieces may weigh differently (``weight`` of :meth:`add` and :meth:`update`: an estimate
    of their wall time, in any unit); ``workers`` run them at once. A piece's wall time is
    what :meth:`update` is told (``duration``), else the time since :meth:`running` named
    it, else (one after another) since the last update.
    """

    def __init__(self, label: str, total: int = 0, unit: str = "runs", *, enabled: bool = True,
                 every_s: float | None = None, stream: Any = None, tty: bool | None = None,
                 workers: int = 1, clock: Any = time.perf_counter) -> None:
        self.label, self.unit = label, unit
        self.every_s = PROGRESS_LINE_S if every_s is None else every_s
        self.stream = stream if stream is not None else sys.stderr
        is_tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else tty
        self.n, self.total = 0, int(total)
        self.weight_done, self.weight_total = 0.0, float(total)
        self.failed = 0
        self.workers = max(1, int(workers))
        self.lines = enabled and not is_tty
        self._clock = clock
        self.t0 = self._last = clock()
        self._done: list[tuple[float, float]] = []  # (weight, wall time [s]) of each piece
        self._running: dict[Any, tuple[float, float]] = {}  # key -> (start, weight)
        self._bar = None
        if enabled and is_tty:
            # Here, not at the top: tqdm: only for a progress bar on a terminal.
            from tqdm import tqdm  # type: ignore[import-untyped]

            self._bar = tqdm(total=self.total, desc=label, unit=unit.rstrip("s") or unit,
                             file=self.stream, dynamic_ncols=True, mininterval=0.5)
        self._next = self.every_s

    def add(self, n: int = 1, weight: float | None = None) -> None:
        """Adds ``n`` pieces to the total (of ``weight`` in all; default 1 each)."""
        self.total += n
        self.weight_total += float(n if weight is None else weight)
        if self._bar is not None:
            self._bar.total = self.total
            self._bar.refresh()

    def restart(self, workers: int | None = None) -> None:
        """Starts the clock again: the work starts now, on ``workers`` (what came before,
        e.g. starting the workers, was set-up)."""
        self.t0 = self._last = self._clock()
        self._next = self.every_s
        if workers is not None:
            self.workers = max(1, int(workers))

    def running(self, key: Any, weight: float = 1.0) -> None:
        """Records that the piece ``key`` (of ``weight``) started running now."""
        self._running[key] = (self._clock(), float(weight))

    def update(self, n: int = 1, weight: float | None = None, *, failed: int = 0,
               key: Any = None, duration: float | None = None,
               worked: float | None = None) -> None:
        """Records ``n`` pieces done (of ``weight`` in all; default 1 each): the one
        :meth:`running` named ``key``, or one that took ``duration`` [s] of wall time.
        ``worked``: the weight of the work it did, where less than ``weight`` (a run that
        diverged early: its wall time measures that much work)."""
        now = self._clock()
        w = float(n if weight is None else weight)
        started = self._running.pop(key, None) if key is not None else None
        if duration is None:
            duration = now - (started[0] if started is not None else self._last)
        self._done.append((w if worked is None else float(worked), max(float(duration), 0.0)))
        self._last = now
        self.n += n
        self.failed += failed
        self.weight_done += w
        if self._bar is not None:
            self._bar.update(n)
            if self.failed:
                self._bar.set_postfix(failed=self.failed, refresh=False)
        self.maybe_line()

    def left(self) -> float | None:
        """Returns the estimated wall time left [s]; None until a piece has finished beyond
        each worker's first (those carry the start)."""
        steady = [(w, d) for w, d in self._done[self.workers:] if w > 0]
        if not steady:
            return None
        # Wall time per unit of weight on a worker, over the pieces done, less those that
        # took over 3x the median per unit (a piece that also compiled a controller's loop
        # or loaded a model the first time on its worker: a cost the rest do not repeat).
        ratios = sorted(d / w for w, d in steady)
        cap = 3.0 * ratios[len(ratios) // 2]
        kept = [(w, d) for w, d in steady if d / w <= cap]
        per_unit = sum(d for _, d in kept) / sum(w for w, _ in kept)
        now = self._clock()
        running = sum(w for _, w in self._running.values())
        # A piece running has per_unit x weight in all; what it has had is spent (a tenth of
        # it at least is left: it has not ended).
        left_running = sum(max(per_unit * w - (now - t), 0.1 * per_unit * w)
                           for t, w in self._running.values())
        waiting = max(self.weight_total - self.weight_done - running, 0.0)
        return (waiting * per_unit + left_running) / self.workers

    def line(self) -> str:
        """Returns the progress line as it is printed off a terminal."""
        pct = 100.0 * self.weight_done / self.weight_total if self.weight_total else 0.0
        failed = f", {self.failed} not stable" if self.failed else ""
        return (f"{self.label}: {self.n} of {self.total} {self.unit} ({pct:.0f} %){failed}, "
                f"{self._clock() - self.t0:.0f} s wall, {left_text(self.left())}")

    def maybe_line(self) -> None:
        """Prints the progress line when ``every_s`` has passed since the last one (off a
        terminal); call it while waiting, too, so that a long piece still shows progress."""
        if not self.lines:
            return
        el = self._clock() - self.t0
        if el >= self._next:
            print(self.line(), file=self.stream, flush=True)
            self._next = el + self.every_s

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
