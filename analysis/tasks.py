"""Returns a study's tasks run on an executor, or in this process where there is none.

The studies that run on the sweep executor (``bws study controllers``, ``bws study rope``)
submit each task through :func:`submit`: ``executor`` is the command layer's
``bws_mj.sweep.tasks.TaskExecutor`` (this floor cannot import the sweep), or None for
``--serial``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


class Done:
    """Returns a value already computed (the serial executor's handle)."""

    def __init__(self, value: Any) -> None:
        self.value = value

    def result(self) -> Any:
        return self.value


def submit(executor: Any, fn: Callable[..., Any], *args: Any) -> Any:
    """Returns a handle whose ``result()`` is ``fn(*args)``: run now where ``executor`` is
    None, else submitted to it."""
    return Done(fn(*args)) if executor is None else executor.submit(fn, *args)
