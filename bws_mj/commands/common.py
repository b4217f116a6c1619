"""Returns the options every scenario-running command shares (simulate, render, ...).

Also the one check of a gain set's design (:func:`check_design`): a run of a controller the
gains were not designed for is refused (exit 2) unless ``--force``; and the one choice of
the control rate with the reason for it (:func:`resolve_control_rate`).
"""

from __future__ import annotations

import argparse
import errno
import json
import math
from pathlib import Path
from typing import Any

from bws_mj.errors import ScenarioError
from bws_mj.params import ADAPTATION_LAWS, DEFAULTS, ROPE_PRESETS, ParamSet
from bws_mj.rundesign import (  # noqa: F401 - the design checks, as the commands import them
    RATE_COMPUTED,
    RATE_FROM_DESIGN,
    RATE_FROM_OPTION,
    RunDesign,
    check_adaptive,
    check_design,
    check_rate,
    design_for_run,
    known_controllers,
    params_label,
    resolve_control_rate,
    resolve_run,
)
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import ALL_REFERENCES, COMPENSATIONS, Scenario
from controllers import ALL_CONTROLLERS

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


def out_path(text: str) -> Path:
    """Returns text as an output path (argparse type); an empty one is refused, since it
    would write into the working directory."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a path, got an empty one")
    path = Path(text)
    try:  # a loop of symbolic links (or a link to nothing) would fail only after the run
        if path.is_symlink():
            return path.resolve(strict=True)
        path.parent.resolve()
    except (RuntimeError, OSError) as exc:
        loop = isinstance(exc, RuntimeError) or getattr(exc, "errno", None) == errno.ELOOP
        why = "a loop of symbolic links" if loop else "a symbolic link to nothing"
        raise argparse.ArgumentTypeError(
            f"{text!r} is {why} ({exc}); valid: a directory path, or a link to an existing "
            "directory") from None
    return path


def add_output_args(p: argparse.ArgumentParser, *, what: str = "run") -> None:
    """Adds --overwrite and --deterministic, the options of every command that writes runs."""
    p.add_argument("--overwrite", action="store_true",
                   help=f"replace an --out that holds an older {what} whole (without it, a "
                        "non-empty --out is refused: no older file may stay beside the new ones)")
    p.add_argument("--deterministic", action="store_true",
                   help="byte-identical reruns: the creation time recorded is SOURCE_DATE_EPOCH "
                        "where set, else 0 (1970-01-01T00:00:00Z), wall times are left out of "
                        "metrics.json and run.mcap and the run id is a hash of the command line "
                        "(as with SOURCE_DATE_EPOCH set)")


def int_at_least(low: int):
    """Returns an argparse type: text as an int >= ``low``, else a message saying so."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}")
        return v

    return parse


#: Returns text as an int >= 0 (argparse type).
nonnegative_int = int_at_least(0)


def add_viz_rate_arg(p: argparse.ArgumentParser, *,
                     default: float | None = DEFAULTS.run.viz_rate_hz,
                     what: str = "run.mcap", default_text: str = "%(default)s") -> None:
    """Adds --viz-rate HZ: the rate of the 3D scene (body transforms, rope and springs) in
    each MCAP file a run writes; a finite number > 0 (else exit 2, as simulate's)."""
    p.add_argument("--viz-rate", type=positive_float, default=default, metavar="HZ",
                   help=f"rate of the 3D scene in {what} (body transforms, rope and springs) "
                        f"[Hz] (default {default_text})")


def add_scenario_args(p: argparse.ArgumentParser, *, default_plant: str = "lumped") -> None:
    """Adds --plant --controller --compensation --reference --duration --control-rate
    --log-rate --params --seed --force and the MuJoCo plant's effect switches."""
    p.add_argument("--plant", choices=PLANTS, default=default_plant,
                   help="plant model (default %(default)s)")
    p.add_argument("--controller", choices=ALL_CONTROLLERS, default="model-based",
                   help="the paper's model-based (A6)-(A8) or adaptive (A9)-(A11); beyond the "
                        "paper: force-integral and adaptive-force-integral (its law plus a force "
                        "integral), lqg (discrete LQR with a Kalman filter) and cascade (PI force "
                        "loop around a motor-velocity loop, notch at the device's mode), the last "
                        "two for a drive with delay (bws design) (default %(default)s)")
    p.add_argument("--adaptation", choices=ADAPTATION_LAWS, default=None,
                   help="adaptation law of the adaptive controllers: paper (A11) or a robust one "
                        "(docs/robust_adaptation.md); its constants come from [adaptation] of "
                        "--params (default: the law of --params, paper for Table 1)")
    p.add_argument("--compensation", choices=COMPENSATIONS, default="full",
                   help="Table 2 variant: full (z, z', z''), partial (z), none "
                        "(default %(default)s)")
    p.add_argument("--reference", choices=ALL_REFERENCES, default="constant",
                   help="force reference: constant (100) or sigmoid (102), or the identification "
                        "experiment's chirp or prbs about a mean ([reference] ident_*, chirp_*, "
                        "prbs_*; docs/guide/identify.md) (default %(default)s)")
    p.add_argument("--duration", type=positive_float, default=DEFAULTS.run.duration_s, metavar="S",
                   help="simulated time [s] (default %(default)s)")
    p.add_argument("--control-rate", type=positive_float, default=None, metavar="HZ",
                   help=control_rate_help())
    p.add_argument("--log-rate", type=positive_float, default=DEFAULTS.run.log_rate_hz, metavar="HZ",
                   help="rate of the written time series [Hz] (default %(default)s)")
    add_viz_rate_arg(p)
    p.add_argument("--params", type=Path, default=None, metavar="FILE",
                   help="TOML parameter overrides, or a shipped gain set name (rate_1khz, "
                        "rate_2khz, ...)")
    p.add_argument("--seed", type=nonnegative_int, default=0, metavar="N",
                   help="seed of every random effect (sensor noise) (default %(default)s)")
    add_force_arg(p)
    p.add_argument("--rope-preset", choices=ROPE_PRESETS, default=None, metavar="NAME",
                   help="the sectioned rope's make (with --plant mujoco --rope sectioned): "
                        f"{', '.join(ROPE_PRESETS)}; sets [rope] preset over --params "
                        "(docs/guide/ropes.md) (default: the preset of --params, table1)")
    try:
        # Here, not at the top: it loads mujoco, which importing this module does not.
        from bws_mj.commands.effect_flags import add_effect_args
    except ModuleNotFoundError:
        return
    add_effect_args(p)


def scenario_from_args(args: argparse.Namespace, *,
                       overrides: dict[str, dict[str, Any]] | None = None,
                       run_unstable: bool = False) -> tuple[ParamSet, Scenario]:
    """Returns the parameters and scenario the options name (errors exit 2).

    ``overrides`` ({section: {field: value}}, a campaign point's) apply on top of
    ``--params`` as :meth:`ParamSet.replace` applies them, before the design is checked.
    ``run_unstable`` runs a ``--control-rate`` where the sampled loop is unstable (a
    campaign over rates asks where the loop diverges), recorded as design_overridden.

    Checks the gains' design against ``--controller`` (:func:`check_design`) and resolves
    the control rate: ``args.control_rate`` becomes the rate the run uses, and
    ``args.run_design`` (a :class:`RunDesign`) says why, for the run's metrics.
    """
    params, scenario, args.run_design = resolve_run(
        args.params, controller=args.controller, plant=args.plant,
        reference=args.reference, compensation=args.compensation, duration_s=args.duration,
        control_rate_hz=args.control_rate, force=args.force,
        adaptation=getattr(args, "adaptation", None),
        rope_preset=getattr(args, "rope_preset", None), overrides=overrides,
        run_unstable=run_unstable)
    args.control_rate = args.run_design.control_rate_hz
    return params, scenario


def spec_from_args(args: argparse.Namespace, *, mcap: bool = True,
                   overrides: dict[str, dict[str, Any]] | None = None) -> RunSpec:
    """Returns the run description the scenario options name (errors exit 2): the
    parameters and scenario of :func:`scenario_from_args` (the gains' design checked, the
    control rate resolved and why recorded in its notes), the plant and its effect options,
    the rates, the seed; ``mcap`` whether the run writes run.mcap."""
    params, scenario = scenario_from_args(args, overrides=overrides)
    return RunSpec(params=params, scenario=scenario, controller=args.controller,
                   plant=args.plant, plant_options=plant_options_from_args(args),
                   control_rate_hz=args.control_rate, log_rate_hz=args.log_rate,
                   viz_rate_hz=getattr(args, "viz_rate", None), seed=args.seed, mcap=mcap,
                   params_source=None if args.params is None else str(args.params),
                   notes=args.run_design.metrics())


def plant_options_from_args(args: argparse.Namespace) -> dict:
    """Returns the keyword options of the MuJoCo plant named on the command line.

    Effect switches with another plant are refused: the lumped plant is the paper's model
    and has none of them (they would be ignored without a word).
    """
    try:
        # Here, not at the top: it loads mujoco, which importing this module does not.
        from bws_mj.commands.effect_flags import effect_options, flags_given
    except ModuleNotFoundError:
        return {}
    if args.plant != "mujoco":
        given = flags_given(args)
        if given:
            raise ScenarioError(
                f"{', '.join(given)} apply to --plant mujoco only; the {args.plant} plant is the "
                "paper's model and has none of these effects; valid: add --plant mujoco, or "
                "drop them"
            )
        return {}
    return effect_options(args)


def control_rate_help() -> str:
    """Returns the help of --control-rate: which rate a run uses when it is not given, and why."""
    table1 = ParamSet().design.control_rate_hz
    return (
        "control rate [Hz]; default: the rate the gains were designed for ([design] "
        f"control_rate_hz of --params, e.g. {table1:g} Hz for Table 1 and 2 kHz for rate_2khz; "
        "see `bws params`), else, where the parameters state none, the project's stable rate "
        "computed from the gains (a round rate >= 2x the minimum stable one); the metrics "
        "record which and why (control_rate_source)"
    )


def add_force_arg(p: argparse.ArgumentParser) -> None:
    """Adds --force: run a controller the gains were not designed for."""
    p.add_argument("--force", action="store_true",
                   help="run even where --controller is not one the gains were designed for "
                        "([design] controller of --params); the run records "
                        "design_overridden: true")


def record_design(json_path: Path, entries: RunDesign | dict[str, Any]) -> None:
    """Adds ``entries`` (a :class:`RunDesign`'s metrics, or a dict) to the JSON object in
    ``json_path`` (a run's metrics or a report that a command's library function wrote)."""
    # Here, not at the top: bws --help imports this module (the MCAP writer, the run records).
    from bws_mj.results import write_json

    extra = entries.metrics() if isinstance(entries, RunDesign) else dict(entries)
    data = json.loads(Path(json_path).read_text(encoding="utf-8"))
    data.update(extra)
    write_json(Path(json_path), data)
