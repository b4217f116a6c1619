"""Returns the ways a run meets SIGINT, SIGTERM and SIGHUP: the first one stops it, none cuts a file.

One rule, in one handler: **inside a run a signal never raises.** A run opens
:func:`stop_on_signals`; a signal there is only recorded, and the run asks
``stop.requested`` between chunks and ends "interrupted", its files written whole. Raising
KeyboardInterrupt from a handler cannot be made safe: it lands wherever the main thread is,
half-way through a write, or inside a C callback (numba's compiler calls back into Python
through ctypes, which prints such an exception as a traceback and drops it).

In the ``bws`` command (:func:`install`) the handler stays for the whole process:

- during start-up (imports, parsing; nothing written yet) a signal exits at once with its
  exit code and one line;
- inside a run it is recorded and the run stops after its chunk; once a run stopped, every
  further signal is dropped: the stopping command writes its files whole;
- between runs (a study's own code) the first signal raises KeyboardInterrupt there, and a
  study never starts a run after a signal: the next run's :func:`stop_on_signals` raises.

Outside the command (the library, a notebook) :func:`stop_on_signals` installs the handler
for the run only, and the run returns its interrupted result.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

#: The signals a run stops on.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
#: Exit code of a command stopped by each signal (128 + its number, as a shell reports it).
EXIT_CODES: dict[int, int] = {signal.SIGINT.value: 130, signal.SIGTERM.value: 143,
                              signal.SIGHUP.value: 129}
#: The signals this process received while it ran commands or runs, in order.
RECEIVED: list[int] = []


@dataclass
class StopRequest:
    """Returns the stop request of one run: ``signals`` received while it ran, in order."""

    signals: list[int] = field(default_factory=list)
    keep: bool = False

    @property
    def requested(self) -> bool:
        """Whether a signal asked the run to stop."""
        return bool(self.signals)


class _State:
    """The process's handler state (one per process; only the main thread touches it)."""

    def __init__(self) -> None:
        self.command = False  # install() was called: the bws command owns the handlers
        self.starting = False  # the command is still starting: nothing written yet
        self.runs: list[StopRequest] = []  # the open stop_on_signals blocks, outermost first


_STATE = _State()


def _handler(signum: int, frame: Any) -> None:
    if _STATE.runs:  # inside a run: record only, never raise
        RECEIVED.append(signum)
        for run in _STATE.runs:
            run.signals.append(signum)
        return
    if _STATE.command and _STATE.starting:
        os.write(2, b"bws: interrupted during start-up; nothing was written\n")
        os._exit(exit_code(signum))
    if RECEIVED:  # the command is already stopping: it writes its files whole
        RECEIVED.append(signum)
        return
    RECEIVED.append(signum)
    raise KeyboardInterrupt


def exit_code(signum: int | None = None) -> int:
    """Returns the exit code of a command stopped by ``signum`` (default: the first signal
    received): 130 SIGINT, 143 SIGTERM, 129 SIGHUP; 130 where none was recorded."""
    if signum is None:
        signum = RECEIVED[0] if RECEIVED else signal.SIGINT.value
    return EXIT_CODES.get(int(signum), 130)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def install() -> dict[signal.Signals, Any]:
    """Makes the handler the process's for SIGINT/SIGTERM/SIGHUP, in start-up mode (the
    ``bws`` command calls it first); returns the handlers it replaced, for :func:`uninstall`.
    Clears :data:`RECEIVED` (a new command)."""
    RECEIVED.clear()
    _STATE.command = True
    _STATE.starting = True
    old = {}
    if _main_thread():
        for sig in STOP_SIGNALS:
            old[sig] = signal.signal(sig, _handler)
    return old


def started() -> None:
    """Says the command has started (parsed, about to work): a signal no longer exits at once."""
    _STATE.starting = False


def uninstall(old: dict[signal.Signals, Any]) -> None:
    """Puts back the handlers :func:`install` replaced (for callers of ``cli.main`` in-process)."""
    _STATE.command = False
    _STATE.starting = False
    for sig, h in old.items():
        signal.signal(sig, signal.SIG_DFL if h is None else h)


def finished() -> None:
    """Says the command has done its work: from now on SIGINT/SIGTERM/SIGHUP are ignored.

    It also clears CPython's record of a KeyboardInterrupt that left a string ``exec`` or
    ``eval``: a signal's KeyboardInterrupt can land inside one (``dataclasses`` and
    ``namedtuple`` build their methods that way, at import), and although the command
    catches it, CPython remembers it and a ``python -m bws_mj.cli`` process then ends by
    SIGINT (exit -2) instead of with its own exit code. Every string exec clears that
    record before it runs (``run_eval_code_obj`` in CPython's pythonrun.c), so an empty one
    does. A CI run met it: SIGINT 0.62 s into a lumped ``bws simulate``.
    """
    if _main_thread():
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
    exec("")  # clears the record (see above); ignoring the signals first keeps it clear


@contextmanager
def stop_on_signals(*, keep: bool = False) -> Iterator[StopRequest]:
    """Runs the block with SIGINT/SIGTERM/SIGHUP recorded on the yielded :class:`StopRequest`
    instead of raising; the block polls ``requested`` and stops.

    In the ``bws`` command a block does not begin after the command took a signal
    (KeyboardInterrupt: a study starts no run once asked to stop), and the outermost block
    raises KeyboardInterrupt at its end when it was stopped, unless ``keep`` (the runner, which
    saves the interrupted run, asks for it). Outside the main thread it only yields
    (signals are delivered to the main thread).
    """
    # A run inside a run (the runner's around the loop's) sees what the outer one received.
    stop = StopRequest(signals=list(_STATE.runs[-1].signals) if _STATE.runs else [], keep=keep)
    if not _main_thread():
        yield stop
        return
    if _STATE.command and RECEIVED and not _STATE.runs:
        raise KeyboardInterrupt  # the command was asked to stop before this run began
    old: dict[signal.Signals, Any] = {}
    if not _STATE.runs and not _STATE.command:
        for sig in STOP_SIGNALS:
            old[sig] = signal.signal(sig, _handler)
    _STATE.runs.append(stop)
    try:
        yield stop
    finally:
        _STATE.runs.remove(stop)
        for sig, h in old.items():
            signal.signal(sig, signal.SIG_DFL if h is None else h)
    if _STATE.command and not _STATE.runs and stop.requested and not keep:
        raise KeyboardInterrupt  # the command stops here, after the run's own clean end


@contextmanager
def signals_held() -> Iterator[None]:
    """Holds SIGINT/SIGTERM/SIGHUP off while the block runs; they take effect when it ends.

    For writers used outside a run (a handler that raises could stop a write half-way):
    inside the block a recording handler stands in; afterwards the old handlers return and
    each signal caught is raised again. Inside :func:`stop_on_signals` no handler raises, so
    there it changes nothing.
    """
    if not _main_thread() or _STATE.runs:
        yield
        return
    caught: list[int] = []

    def hold(signum: int, frame: Any) -> None:
        caught.append(signum)

    old: dict[signal.Signals, Any] = {}
    try:
        for sig in STOP_SIGNALS:
            old[sig] = signal.signal(sig, hold)
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
        for signum in dict.fromkeys(caught):
            signal.raise_signal(signum)
