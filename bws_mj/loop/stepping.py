"""Returns a closed loop run in steps from Python, with snapshots of its whole state.

:class:`ClosedLoop` builds a run as :func:`bws_mj.loop.simulate` does (the plant and the
controller by name or as objects, reset at the scenario's torso motion, the metrics
accumulator with the verdict's settings) and runs it on the same drivers (compiled for the
lumped plant, inside ``mj_step`` for the MuJoCo plant, Python for a Python controller), a
stretch at a time: ``run(seconds)`` returns that stretch's log rows, ``snapshot()`` the
run's whole state (:class:`bws_mj.loop.snapshot.RunSnapshot`), ``restore(s)`` goes back to
it. The rows of one run are the rows of ``simulate`` for the same duration, however it is
cut into stretches (the drivers' periods do not depend on where a chunk starts).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from bws_mj.errors import ScenarioError
from bws_mj.loop.period import GROUP_AT, N_COLS, N_STATE_COLS, new_signals
from bws_mj.loop.simulate import DEFAULT_LOG_RATE_HZ, _controller, _driver, default_rate_hz
from bws_mj.loop.snapshot import RunSnapshot, restore_state, save_state
from bws_mj.loop.verdict import verdict_accumulator
from bws_mj.params import ParamSet
from bws_mj.plants import make_plant
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario, torso
from bws_mj.signals import log_columns, row_columns
from controllers import Controller, make_controller


class ClosedLoop:
    """Returns the closed loop of ``controller`` on ``plant`` for ``scenario``, at rest at
    t = 0, to be run in stretches (arguments as :func:`bws_mj.loop.simulate`'s).

    ``columns``: the names of the rows :meth:`run` returns; ``period``: the control period
    k the loop is at (t = k T); ``diverged_at``: the period it diverged in, or -1.
    """

    def __init__(self, params: ParamSet, scenario: Scenario, controller: str | Controller, *,
                 plant: Any = "lumped", control_rate_hz: float | None = None,
                 log_rate_hz: float = DEFAULT_LOG_RATE_HZ,
                 plant_options: dict[str, Any] | None = None):
        name = controller if isinstance(controller, str) else controller.name
        rate = default_rate_hz(params, name) if control_rate_hz is None else control_rate_hz
        if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
            raise ScenarioError(f"control rate must be a finite number of Hz > 0, got {rate!r}")
        if not (math.isfinite(log_rate_hz) and log_rate_hz > 0):
            raise ScenarioError(f"log rate must be a finite number of Hz > 0, got {log_rate_hz!r}")
        self.params, self.scenario = params, scenario
        self.control_rate_hz = float(rate)
        self.dt = 1.0 / self.control_rate_hz
        self.log_every = max(1, round(self.control_rate_hz / log_rate_hz))
        self.sv = scenario.vector(params)
        self.win0, self.win1 = scenario.evaluation_window(params)
        self.controller = (controller if isinstance(controller, Controller)
                           else make_controller(controller, params, self.dt))
        self.controller.reset()
        self.acc = verdict_accumulator(params, self.controller)
        self.plant = (make_plant(plant, params, self.dt, **(plant_options or {}))
                      if isinstance(plant, str) else plant)
        zp0 = np.zeros(3)
        torso(0.0, self.sv, zp0)
        self.plant.reset(zp0)
        self.sig = new_signals()
        self._chunk = _driver(self.plant, self.controller)
        plant_cols = tuple(getattr(self.plant, "log_signals", ()))
        self._width = N_STATE_COLS if plant_cols else N_COLS
        self.columns = log_columns(self.controller.adaptive, plant_cols)
        self._pick: Any = ([row_columns(plant_cols).index(c) for c in self.columns]
                           if plant_cols else slice(0, len(self.columns)))
        self.period = 0
        self.diverged_at = -1

    @classmethod
    def from_spec(cls, spec: RunSpec) -> ClosedLoop:
        """Returns the closed loop of a run description (:class:`bws_mj.runspec.RunSpec`:
        its parameters, scenario, controller with its supervisor, plant and options, seed,
        rates), built as :func:`bws_mj.loop.simulate` builds it."""
        name = spec.controller_name
        rate = (default_rate_hz(spec.params, name) if spec.control_rate_hz is None
                else spec.control_rate_hz)
        ctrl = _controller(spec, 1.0 / rate)
        return cls(spec.params, spec.scenario, ctrl, plant=spec.plant, control_rate_hz=rate,
                   log_rate_hz=spec.log_rate_hz, plant_options=spec.run_plant_options())

    @property
    def time_s(self) -> float:
        """Returns the time [s] of the period the loop is at, t = k T."""
        return self.period * self.dt

    def run(self, seconds: float) -> np.ndarray:
        """Runs the loop for ``seconds`` (rounded to whole periods) and returns the log rows
        of those periods (``columns``; a row every ``log_every`` periods of the run, as
        ``simulate`` logs them). A diverged loop runs no further (no rows)."""
        n = round(seconds * self.control_rate_hz)
        if n < 0:
            raise ScenarioError(f"cannot run a loop back in time ({seconds!r} s)")
        k0, k1 = self.period, self.period + n
        if self.diverged_at >= 0 or n == 0:
            return np.zeros((0, len(self.columns)))
        row0 = -(-k0 // self.log_every)  # the first row at or after k0
        rows = (k1 - 1) // self.log_every + 1 - row0
        log = np.full((max(rows, 0), self._width), np.nan)
        self.sig[GROUP_AT.log_row0] = row0
        div = self._chunk(self.sv, self.sig, self.dt, k0, k1, log, self.log_every, self.acc,
                          self.win0, self.win1)
        k_end = k1 if div < 0 else div + 1
        self.diverged_at = div
        self.period = k_end
        kept = (k_end - 1) // self.log_every + 1 - row0
        return log[:kept][:, self._pick]

    def snapshot(self) -> RunSnapshot:
        """Returns the run's whole state now (plant, controller, loop)."""
        loop = {"acc": self.acc.copy(), "sig": self.sig.copy(),
                "diverged_at": np.array([float(self.diverged_at)])}
        return RunSnapshot(self.period, self.dt, save_state(self.plant),
                           save_state(self.controller), loop)

    def restore(self, snap: RunSnapshot) -> None:
        """Puts the run back into the state of ``snap`` (from this loop or one built the same
        way: same parameters, scenario, plant options, controller and rate)."""
        if abs(snap.period_s - self.dt) > 1e-12 * self.dt:
            raise ScenarioError(f"the snapshot's control period {snap.period_s} s differs from "
                                f"this loop's {self.dt} s")
        restore_state(self.plant, snap.plant)
        restore_state(self.controller, snap.controller)
        self.acc[...] = snap.loop["acc"]
        self.sig[...] = snap.loop["sig"]
        self.diverged_at = int(snap.loop["diverged_at"][0])
        self.period = snap.period
