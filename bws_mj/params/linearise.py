"""The numerical choices of the sampled closed loop's linearisation (``[linearise]``):
the perturbation sizes of its maps and the search range of the minimum stable rate
(bws_mj.stability, bws_mj.loop.sampled_map, which read them once, as module constants).
Numerical choices, not physics: a parameter file may not change them (each map reports its
conditioning, so that a reader sees whether its steps hold; `perturbation=` arguments set
another step where a caller needs one)."""

from __future__ import annotations

from dataclasses import dataclass

from bws_mj.errors import ParameterError
from bws_mj.params.fields import _f, _validate

#: Why a parameter file may not set them.
_CHOICE = "a numerical choice of the linearisation, read once by the modules that use it"


@dataclass(frozen=True)
class LineariseParams:
    """Returns the step sizes and ranges of the linearisations."""

    lumped_perturbation: float = _f(
        1e-12, "-",
        "numerical choice: size of the state perturbations of the lumped plant's sampled map "
        "(the map is linear, so any size works while a controller's torque bound stays "
        "inactive)",
        fixed=_CHOICE,
    )
    mujoco_perturbation: float = _f(
        1e-7, "-",
        "numerical choice: base step of the MuJoCo plant's map, in each state entry's own "
        "scale, around rest (the rope two-sided, the solver run to rounding); a torque bound "
        "that clips (1e-5 and beyond) ends the linear map",
        fixed=_CHOICE,
    )
    balance_step: float = _f(
        1e-7, "-",
        "numerical choice: the one step of every entry of the first map, which finds the "
        "entries that are state and the balancing (steps of one size read the tendon rope's "
        "radius the same from 1e-9 to 1e-6 and leave no entry below rounding at 1e-7)",
        fixed=_CHOICE,
    )
    check_ratio: float = _f(
        10.0 / 3.0, "-",
        "numerical choice: the second map of the conditioning check takes steps this many "
        "times smaller (1e-7 against 3e-8, the pair of the gain-set table)",
        fixed=_CHOICE,
    )
    inert_tolerance: float = _f(
        1e-9, "-",
        "numerical choice: relative size below which a row of the map is taken as one period "
        "leaving the entry as it was (rounding of the central difference of an unchanged "
        "entry)",
        fixed=_CHOICE,
    )
    rate_search_low_hz: float = _f(
        10.0, "Hz", "numerical choice: lowest rate searched for the minimum stable control rate",
        fixed=_CHOICE,
    )
    rate_search_high_hz: float = _f(
        1.0e8, "Hz", "numerical choice: highest rate searched for the minimum stable control rate",
        fixed=_CHOICE,
    )

    def __post_init__(self) -> None:
        _validate(self, "linearise")
        if not self.rate_search_low_hz < self.rate_search_high_hz:
            raise ParameterError(
                f"linearise.rate_search_low_hz ({self.rate_search_low_hz:g} Hz) must be below "
                f"linearise.rate_search_high_hz ({self.rate_search_high_hz:g} Hz)")
