"""Returns the options every scenario-running command shares (simulate, render, ...)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from bws_mj.errors import ScenarioError
from bws_mj.params import ParamSet, load_params
from bws_mj.scenarios import COMPENSATIONS, REFERENCES, Scenario
from controllers.base import ALL_CONTROLLERS

PLANTS = ("lumped", "mujoco")


def positive_float(text: str) -> float:
    """Returns text as a finite float > 0 (argparse type)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return v


def nonnegative_int(text: str) -> int:
    """Returns text as an int >= 0 (argparse type)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return v


def add_scenario_args(p: argparse.ArgumentParser, *, default_plant: str = "lumped") -> None:
    """Adds --plant --controller --compensation --reference --duration --control-rate
    --params --seed and the MuJoCo plant's effect switches."""
    p.add_argument("--plant", choices=PLANTS, default=default_plant, help="plant model (default %(default)s)")
    p.add_argument("--controller", choices=ALL_CONTROLLERS, default="model-based",
                   help="the paper's model-based (A6)-(A8) or adaptive (A9)-(A11), or force-integral "
                        "(beyond the paper, for 1 kHz; see bws stability) (default %(default)s)")
    p.add_argument("--compensation", choices=COMPENSATIONS, default="full",
                   help="Table 2 variant: full (z, z', z''), partial (z), none (default %(default)s)")
    p.add_argument("--reference", choices=REFERENCES, default="constant",
                   help="force reference: constant (100) or sigmoid (102) (default %(default)s)")
    p.add_argument("--duration", type=positive_float, default=20.0, metavar="S",
                   help="simulated time [s] (default %(default)s)")
    p.add_argument("--control-rate", type=positive_float, default=None, metavar="HZ",
                   help="control rate [Hz]; default: the project's stable rate for the gains")
    p.add_argument("--log-rate", type=positive_float, default=1000.0, metavar="HZ",
                   help="rate of the written time series [Hz] (default %(default)s)")
    p.add_argument("--params", type=Path, default=None, metavar="FILE",
                   help="TOML parameter overrides, or a shipped gain set name (rate_1khz, rate_2khz, ...)")
    p.add_argument("--seed", type=nonnegative_int, default=0, metavar="N",
                   help="seed of every random effect (sensor noise) (default %(default)s)")
    try:
        from bws_mj.mujoco_plant import add_effect_args
    except ModuleNotFoundError:
        return
    add_effect_args(p)


def scenario_from_args(args: argparse.Namespace) -> tuple[ParamSet, Scenario]:
    """Returns the parameters and scenario the options name (errors exit 2)."""
    params = load_params(args.params)
    try:
        scenario = Scenario(args.reference, args.compensation, args.duration)
    except ScenarioError:
        raise
    return params, scenario


def plant_options_from_args(args: argparse.Namespace) -> dict:
    """Returns the keyword options of the MuJoCo plant named on the command line."""
    if args.plant != "mujoco":
        return {}
    try:
        from bws_mj.mujoco_plant import effect_options
    except ModuleNotFoundError:
        return {}
    return effect_options(args)
