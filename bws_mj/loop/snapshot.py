"""Returns one snapshot of a closed-loop run's whole state, and restores a run from it.

What a run carries from one control period to the next, and so what a snapshot copies:

- MuJoCo's state, for a plant with ``model``/``data`` (``mujoco.mj_getState`` with
  :func:`bws_mj.state.mj_state_spec`: the full physics, time, positions, speeds, actuator
  states, the solver's warm start, the mocap bodies, and the inputs held, ``ctrl`` and the
  applied forces); after ``mj_setState`` an ``mj_forward`` recomputes what MuJoCo derives from it
  (it writes nothing of the state);
- the plant's own state: its ``state_arrays()`` (name -> the live array: the lumped
  plant's state record; the MuJoCo plant's state record (delay buffer, rope nodes,
  slip, mean and highest tensions)) and the Python
  attributes it names in ``state_attributes`` (the MuJoCo plant's period index). The
  force noise needs nothing more: it is counter-based, drawn from (seed, period k);
- the controller's: its ``state_arrays()`` (theta_ad, integrals, estimates, observer,
  filters) and ``state_attributes`` (the fall-arrest supervisor's memory);
- the loop's: the period index, the metrics accumulator and the period's signals.

A snapshot copies each array (``a.copy()``) and attribute (``copy.deepcopy``); restoring
writes them back into the live arrays (``live[...] = saved``), so that compiled kernels
holding those arrays see the restored state. A snapshot restores into the run it came from
or into any run built the same way (same parameters, plant options, controller, rate).
:class:`bws_mj.loop.stepping.ClosedLoop` runs a loop in steps from Python with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bws_mj.state import (
    StateCopy,
    from_vector,
    get_mujoco_state,
    mj_state_spec,
    restore_state,
    save_state,
    set_mujoco_state,
    state_vector,
)

__all__ = ["RunSnapshot", "StateCopy", "from_vector", "get_mujoco_state", "mj_state_spec",
           "restore_state", "save_state", "set_mujoco_state", "state_vector"]


@dataclass(frozen=True)
class RunSnapshot:
    """Returns the whole state of a closed-loop run at the start of control period
    ``period``: the plant's, the controller's and the loop's (accumulator, signals)."""

    period: int
    period_s: float
    plant: StateCopy
    controller: StateCopy
    loop: dict[str, np.ndarray]

    @property
    def time_s(self) -> float:
        """Returns the time [s] the run resumes at, t = k T."""
        return self.period * self.period_s

    def fields(self) -> dict[str, np.ndarray]:
        """Returns every array of the snapshot by a dotted name (``plant.mujoco``,
        ``plant.state``, ``controller.state``, ``loop.acc``, ...)."""
        out = {f"plant.{n}": a for n, a in self.plant.fields().items()}
        out.update({f"controller.{n}": a for n, a in self.controller.fields().items()})
        out.update({f"loop.{n}": a for n, a in self.loop.items()})
        return out
