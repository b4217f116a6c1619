"""Returns a run saved with all its files (metrics, time series and, when built, MCAP)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from bws_mj.loop import RunResult, simulate
from bws_mj.params import ParamSet
from bws_mj.results import prepare_out_dir, save_run
from bws_mj.scenarios import Scenario


def run_and_save(
    params: ParamSet,
    scenario: Scenario,
    controller: str,
    *,
    plant: str = "lumped",
    control_rate_hz: float | None = None,
    log_rate_hz: float = 1000.0,
    out: Path,
    mcap: bool = True,
    plant_options: dict[str, Any] | None = None,
    seed: int = 0,
    argv: Sequence[str] | None = None,
    progress: bool | None = None,
) -> RunResult:
    """Runs the scenario and writes DIR/metrics.json, DIR/timeseries.csv (and DIR/run.mcap)."""
    out = prepare_out_dir(out)
    opts = dict(plant_options or {})
    if plant == "mujoco":
        opts.setdefault("seed", seed)
    logger = None
    if mcap:
        try:
            from bws_mj.mcap_log import RunLogger
        except ModuleNotFoundError:
            RunLogger = None  # type: ignore[assignment]
        if RunLogger is not None:
            logger = RunLogger(out / "run.mcap", params=params, scenario=scenario,
                               controller=controller, plant=plant, plant_options=opts,
                               argv=list(argv or []))
    if logger is None:
        result = simulate(params, scenario, controller, plant=plant, control_rate_hz=control_rate_hz,
                          log_rate_hz=log_rate_hz, plant_options=opts, progress=progress)
    else:
        with logger:
            result = simulate(params, scenario, controller, plant=plant,
                              control_rate_hz=control_rate_hz, log_rate_hz=log_rate_hz,
                              plant_options=opts, progress=progress, on_rows=logger.on_rows)
            logger.finish(result)
    save_run(result, out)
    return result
