"""Returns the interface every controller offers to the loop (and nothing else).

A controller sees measurements and references, never a plant: the same object drives the
lumped model and the MuJoCo model. Concrete controllers live one per module beside this
one and register themselves by name in :mod:`controllers.registry`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from bws_mj.errors import ScenarioError
from bws_mj.params import ParamSet
from bws_mj.signals import CONTROL_OUT, ESTIMATES


class ControllerKernel(NamedTuple):
    """Returns a controller's compiled step: ``step(cfg, state, t, meas, ref, out) -> u``.

    ``step`` is a numba function; ``args`` = (cfg, state), the two records it reads and
    updates (its configuration and its state: numpy structured arrays (1,) of the kernel
    module's ``CONFIG`` and ``STATE`` :class:`bws_mj.record.Record`). Compiled loops call it
    without any Python per period; they take the two arrays out of ``args`` once per chunk,
    not per period (reference counting on every period would cost more than the law's
    arithmetic).
    """

    step: Any
    args: tuple


class Controller:
    """Returns a sampled controller: ``reset()`` then ``step(t, meas, ref)`` -> torque [N m].

    ``t`` [s] is the time of the control period (the loop owns time); ``meas`` (7,) and
    ``ref`` (3,) are laid out as :data:`bws_mj.signals.MEASUREMENT` and
    :data:`bws_mj.signals.REFERENCE`; ``out`` (10,) holds the last step's parts
    (:data:`bws_mj.signals.CONTROL_OUT`).
    """

    name = "base"
    #: True when the controller adapts estimates of a (Eq. (A11)); they are then logged.
    adaptive = False
    #: Python attributes of its state between periods (bws_mj.loop.snapshot); its arrays
    #: are :meth:`state_arrays`.
    state_attributes: tuple[str, ...] = ()

    def __init__(self, params: ParamSet, period_s: float):
        if not (isinstance(period_s, (int, float)) and np.isfinite(period_s) and period_s > 0):
            raise ScenarioError(
                f"control period must be a finite number of seconds > 0, got {period_s!r}"
            )
        self.params = params
        self.period_s = float(period_s)
        self.out = np.zeros(len(CONTROL_OUT))

    def reset(self) -> None:
        """Returns the controller to its state at t = 0."""
        self.out[:] = 0.0

    def step(self, t: float, meas: np.ndarray, ref: np.ndarray) -> float:
        """Returns the motor torque [N m] for the control period at time t [s]."""
        raise NotImplementedError(f"{type(self).__name__}.step")

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Returns name -> the live array (or record array) holding part of the controller's
        state between periods (not its configuration, not scratch): a snapshot copies each
        and restores it in place. The base controller holds none."""
        return {}

    def kernel(self) -> ControllerKernel | None:
        """Returns the compiled step that is exactly :meth:`step`, or None (Python only)."""
        return None

    def estimate_view(self) -> np.ndarray:
        """Returns the live array (8,) of the estimates that the log records each row."""
        return np.zeros(len(ESTIMATES))

    def estimate_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Returns the bounds (low, high), shape (8,) each (+-inf: none), that the law keeps
        the estimates within, or None where it keeps none (the verdict counts the time an
        estimate sits on its bound: ``bws_mj.loop.verdict``)."""
        return None

    @property
    def estimates(self) -> np.ndarray:
        """Returns a copy of the current estimates (8,) (:data:`bws_mj.signals.ESTIMATES`)."""
        return self.estimate_view().copy()
