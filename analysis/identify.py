"""Returns the lumped plant's parameters fitted to a logged run (``bws identify``).

The model is the paper's lumped plant, Eq. (1), with the terms ``[identify]`` adds (Coulomb
friction on the rotor and on trolley 2, viscous friction on trolley 2, rope damping). It is
simulated open loop from the log's first row, driven by the logged torque (held over each
row's period, as the loop holds it) and torso height (linear between rows), and compared with
the logged rope force, motor angle and motor speed: an output-error fit by
:func:`scipy.optimize.least_squares` (trust-region reflective, box bounds, finite-difference
Jacobian) in parameters scaled by their start values.

Each channel is weighted by 1 / sigma_c, sigma_c = max(the RMS of its residual after a first
fit, its ``[identify]`` floor), and refitted, the offsets of the initial state fitted with
the parameters (the first row's measurements carry the sensors' noise). The std of each
fitted parameter is the larger of the white-noise (J^T J)^-1 and a HAC (Newey-West) sandwich
of that weighted Jacobian at the optimum; the 95 % intervals are +-1.96 std. They count the
residual's spread and colour, not the bias a model error gives the values.

``--plant mujoco`` (:mod:`analysis.identify_mujoco`) fits the log's MuJoCo plant itself,
rolled out by ``mujoco.rollout``; why not ``mujoco.sysid``: docs/guide/identify.md.

The parts: :mod:`analysis.identify_log` (reading the log, the errors),
:mod:`analysis.identify_model` (the model and the parameters it knows),
:mod:`analysis.identify_fit` (the fit and its covariance), :mod:`analysis.identify_report`
(identified.toml, identify.md, identify.json); this module gathers the public names of the
lumped path.
"""

from __future__ import annotations

from analysis.identify_fit import (
    FitResult,
    Problem,
    boxes,
    check_fit_params,
    fit,
    parse_bounds,
    parse_channels,
    parse_fit_names,
    solve,
)
from analysis.identify_log import (
    ANGLE_COLUMNS,
    CHANNELS,
    REQUIRED_COLUMNS,
    IdentifyError,
    Log,
    NotConvergedError,
    read_log,
)
from analysis.identify_model import (
    FIT_PARAMS,
    FitParam,
    discretize,
    expm_small,
    simulate,
    with_values,
)
from analysis.identify_report import identified_toml, write_report

__all__ = [
    "ANGLE_COLUMNS", "CHANNELS", "FIT_PARAMS", "REQUIRED_COLUMNS", "FitParam", "FitResult",
    "IdentifyError", "Log", "NotConvergedError", "Problem", "boxes", "check_fit_params",
    "discretize", "expm_small", "fit", "identified_toml", "parse_bounds", "parse_channels",
    "parse_fit_names", "read_log", "simulate", "solve", "with_values", "write_report",
]
