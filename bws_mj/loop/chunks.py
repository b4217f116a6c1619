"""Returns the two helpers of a run in chunks: the writer thread that hands each chunk's
rows on (:class:`RowWriter`) and the progress shown meanwhile (:class:`Progress`)."""

from __future__ import annotations

import sys
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np

from bws_mj.interrupts import signals_held
from bws_mj.progress import PROGRESS_LINE_S, TimeLeft, left_text


class RowWriter:
    """Hands each chunk's rows to ``on_rows`` in a writer thread, in order, one at a time.

    The next chunk is computed meanwhile (the compiled loops and mj_step release the GIL),
    so logging costs little wall time on a second core. ``submit`` waits for the previous
    batch first; ``close`` hands over any rows an interrupt kept from being handed over and
    waits for the last batch, even through an interrupt, so that every row the run keeps is
    written before the run returns (the MCAP then holds every row of the CSV).
    """

    def __init__(self, on_rows: Callable[[np.ndarray], None]):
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


class Progress:
    """Shows where the run is: a bar on a terminal; without one (a log file, CI), where
    ``progress`` is None, a line every PROGRESS_LINE_S of wall time."""

    def __init__(self, progress: bool | None, f: Any, duration_s: float, what: str):
        show = sys.stderr.isatty() if progress is None else progress
        self.lines = progress is None and not show
        self.next_line = PROGRESS_LINE_S
        self.f, self.duration_s, self.what = f, duration_s, what
        # The time left from the periods run since the first chunk (which pays the loop's
        # and the plant's first calls), not from the start: bws_mj.progress.TimeLeft.
        self.timer = TimeLeft(f.n_steps)
        self.bar: Any = None
        if show:
            # Here, not at the top: tqdm: only for a progress bar on a terminal.
            from tqdm import tqdm

            self.bar = tqdm(total=round(duration_s, 3), unit="sim s", file=sys.stderr,
                            leave=False)

    def update(self, k_end: int) -> None:
        dt = self.f.dt
        if self.bar is not None:
            self.bar.update(round(k_end * dt, 3) - self.bar.n)
        self.timer.update(k_end)
        if self.lines and self.timer.elapsed() >= self.next_line:
            el = self.timer.elapsed()
            print(f"bws: {self.what}: {k_end * dt:.6g} of {self.duration_s:g} s simulated "
                  f"({100 * k_end / self.f.n_steps:.0f} %), {el:.0f} s wall, "
                  f"{left_text(self.timer.left())}", file=sys.stderr, flush=True)
            self.next_line = el + PROGRESS_LINE_S

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
