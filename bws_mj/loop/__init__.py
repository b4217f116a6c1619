"""The closed loop: one control period (``period``), the drivers that run it on each kind of
plant (``drivers``, ``mujoco_driver``) and :func:`simulate`, which owns time."""

from bws_mj.loop.period import DIVERGE_ANGLE_RAD, DIVERGE_FORCE_N, MIN_FORCE_AFTER_S, N_COLS
from bws_mj.loop.simulate import (
    AHAT_COLUMNS,
    BASE_COLUMNS,
    DEFAULT_LOG_RATE_HZ,
    LOG_COLUMNS,
    Plant,
    RunPlan,
    RunResult,
    RunSpec,
    default_rate_hz,
    initial_state,
    simulate,
)

__all__ = [
    "AHAT_COLUMNS", "BASE_COLUMNS", "DEFAULT_LOG_RATE_HZ", "DIVERGE_ANGLE_RAD", "DIVERGE_FORCE_N",
    "LOG_COLUMNS", "MIN_FORCE_AFTER_S", "N_COLS", "Plant", "RunPlan", "RunResult", "RunSpec",
    "default_rate_hz", "initial_state", "simulate",
]
