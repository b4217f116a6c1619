"""Returns a run saved with all its files: metrics.json, timeseries.csv and run.mcap."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any, Callable, Sequence

from bws_mj.loop import Plant, RunResult, simulate
from bws_mj.params import ParamSet
from bws_mj.results import prepare_out_dir, save_run
from bws_mj.scenarios import Scenario
from controllers.base import Controller


def run_and_save(
    params: ParamSet,
    scenario: Scenario,
    controller: str | Controller,
    *,
    plant: str | Plant = "lumped",
    control_rate_hz: float | None = None,
    log_rate_hz: float = 1000.0,
    out: Path,
    mcap: bool = True,
    plant_options: dict[str, Any] | None = None,
    seed: int = 0,
    argv: Sequence[str] | None = None,
    progress: bool | None = None,
    after_run: Callable[[RunResult, Any], None] | None = None,
) -> RunResult:
    """Runs the scenario and writes DIR/metrics.json, DIR/timeseries.csv and DIR/run.mcap.

    The MCAP file is written while the run goes (nothing is lost if it stops);
    ``after_run(result, logger)`` runs before the logger closes, so that a caller (the
    renderer) can add its own messages; ``logger`` is None with ``mcap=False``.
    """
    out = prepare_out_dir(out)
    opts = dict(plant_options or {})
    if plant == "mujoco":
        opts.setdefault("seed", seed)
    logger = None
    if mcap:
        from bws_mj.mcap_log import RunLogger

        logger = RunLogger(out / "run.mcap", params=params, scenario=scenario, controller=controller,
                           plant=plant, plant_options=opts, argv=list(argv or []))
    with logger if logger is not None else contextlib.nullcontext():
        result = simulate(params, scenario, controller, plant=plant, control_rate_hz=control_rate_hz,
                          log_rate_hz=log_rate_hz, plant_options=opts, progress=progress,
                          on_rows=logger.on_rows if logger is not None else None)
        if after_run is not None:
            after_run(result, logger)
        if logger is not None:
            logger.finish(result)
    save_run(result, out)
    return result
