"""The design criteria of the practical gain sets and the studies that check them
(``[design_targets]``): the tools read them as their defaults; their own options set them."""

from __future__ import annotations

from dataclasses import dataclass

from bws_mj.errors import ParameterError
from bws_mj.params.fields import _f, _validate

#: Why a parameter file may not set a design target.
_TOOL = "a criterion of the design tools and studies, not of a run (their options set it)"


@dataclass(frozen=True)
class DesignTargets:
    """Returns the targets of the practical gain sets (issues 7 and 15) and the simulated
    times of the studies that check them."""

    radius_target: float = _f(
        0.98, "-",
        "issue 7: the sampled closed loop's spectral radius of a practical gain set is at most "
        "this (a margin of 0.02 from instability; analysis.gain_design, analysis.adaptive_design)",
        fixed=_TOOL,
    )
    max_error_n: float = _f(
        15.0, "N",
        "issue 7: the largest |force error| after settling of a practical gain set on MuJoCo "
        "with every effect, 5 % of the 300 N set force (the rope study's --max-error default)",
        fixed=_TOOL,
    )
    max_torque_nm: float = _f(
        5.0, "N m",
        "issue 7: the largest commanded torque of a practical gain set (analysis.gain_design, "
        "the adaptation study's long runs)",
        fixed=_TOOL,
    )
    eval_duration_s: float = _f(
        8.0, "s",
        "issue 7: simulated time of the evaluation of a candidate gain set (partial "
        "compensation, constant 300 N, torso motion (101))",
        fixed=_TOOL,
    )
    mujoco_substeps: float = _f(
        10.0, "-",
        "numerical choice: physics substeps per control period of the design tools' MuJoCo "
        "runs (the 99 Hz rope mode and the rope's stiffness need a step well below 1 ms)",
        fixed=_TOOL,
    )
    rate_margin: float = _f(
        2.0, "-",
        "the default control rate of a parameter set without a stated design: the smallest of "
        "1, 2, 5 x 10^n Hz at or above this factor x the minimum stable rate (bws_mj.stability)",
        fixed=_TOOL,
    )
    rope_duration_s: float = _f(
        10.0, "s", "simulated time of each run of the rope study (the default of --duration there)",
        fixed=_TOOL,
    )
    long_duration_s: float = _f(
        600.0, "s",
        "simulated time of each long run of the adaptation study (the default of "
        "--long-duration): ten minutes, beyond the estimates' settling",
        fixed=_TOOL,
    )

    def __post_init__(self) -> None:
        _validate(self, "design_targets")
        n = self.mujoco_substeps
        if n != int(n):
            raise ParameterError(
                f"design_targets.mujoco_substeps must be a whole number >= 1, got {n!r}")
