"""Returns the options every scenario-running command shares (simulate, render, ...).

Also the one check of a gain set's design (:func:`check_design`): a run of a controller the
gains were not designed for is refused (exit 2) unless ``--force``; and the one choice of
the control rate with the reason for it (:func:`resolve_control_rate`).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bws_mj.errors import ParameterError, ScenarioError
from bws_mj.params import ParamSet, load_params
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
        import errno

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


def add_viz_rate_arg(p: argparse.ArgumentParser, *, default: float | None = 60.0,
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
    from bws_mj.params import ADAPTATION_LAWS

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
    p.add_argument("--duration", type=positive_float, default=20.0, metavar="S",
                   help="simulated time [s] (default %(default)s)")
    p.add_argument("--control-rate", type=positive_float, default=None, metavar="HZ",
                   help=control_rate_help())
    p.add_argument("--log-rate", type=positive_float, default=1000.0, metavar="HZ",
                   help="rate of the written time series [Hz] (default %(default)s)")
    add_viz_rate_arg(p)
    p.add_argument("--params", type=Path, default=None, metavar="FILE",
                   help="TOML parameter overrides, or a shipped gain set name (rate_1khz, "
                        "rate_2khz, ...)")
    p.add_argument("--seed", type=nonnegative_int, default=0, metavar="N",
                   help="seed of every random effect (sensor noise) (default %(default)s)")
    add_force_arg(p)
    from bws_mj.params import ROPE_PRESETS

    p.add_argument("--rope-preset", choices=ROPE_PRESETS, default=None, metavar="NAME",
                   help="the sectioned rope's make (with --plant mujoco --rope sectioned): "
                        f"{', '.join(ROPE_PRESETS)}; sets [rope] preset over --params "
                        "(docs/guide/ropes.md) (default: the preset of --params, table1)")
    try:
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
    params = load_params(args.params)
    if overrides:
        params = params.replace(overrides)
    law = getattr(args, "adaptation", None)
    if law is not None:
        check_adaptive(args.controller, "--adaptation")
    if law is not None:  # the design (gains, rate) stays: the law changes no frozen margin
        params = params.replace({"adaptation": {"law": law}, "design": params.to_dict()["design"]})
    preset = getattr(args, "rope_preset", None)
    if preset is not None:
        if args.plant != "mujoco" and preset != "table1":
            raise ScenarioError(
                f"--rope-preset {preset} applies to --plant mujoco --rope sectioned only; the "
                f"{args.plant} plant's rope is Table 1's k_l; valid: add --plant mujoco --rope "
                "sectioned, or drop it"
            )
        params = params.replace({"rope": {"preset": preset}})
    scenario = Scenario(args.reference, args.compensation, args.duration)
    args.run_design = design_for_run(
        params, (args.controller,), name=params_label(args.params),
        control_rate_hz=args.control_rate, force=args.force, force_rate=run_unstable,
    )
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


#: Why a run uses the rate it uses (metrics "control_rate_source").
RATE_FROM_OPTION = "given (--control-rate)"
RATE_FROM_DESIGN = "the design rate of {name} ([design] control_rate_hz)"
RATE_COMPUTED = (
    "computed from the gains ({name} states no design rate): a round rate >= 2x the minimum "
    "stable one (bws_mj.stability.default_control_rate_hz)"
)


@dataclass(frozen=True)
class RunDesign:
    """Returns the control rate [Hz] a command runs at, why, and whether --force overrode
    the gains' design (the controller is not one they were designed for)."""

    control_rate_hz: float
    control_rate_source: str
    design_overridden: bool = False

    def metrics(self) -> dict[str, Any]:
        """Returns the entries a run's metrics (or a report) records about its design."""
        return {"control_rate_source": self.control_rate_source,
                "design_overridden": self.design_overridden}


def add_force_arg(p: argparse.ArgumentParser) -> None:
    """Adds --force: run a controller the gains were not designed for."""
    p.add_argument("--force", action="store_true",
                   help="run even where --controller is not one the gains were designed for "
                        "([design] controller of --params); the run records "
                        "design_overridden: true")


def params_label(params_arg: str | Path | None) -> str:
    """Returns how messages name the parameters of --params (a gain set name or a file)."""
    return "the Table 1 parameters" if params_arg is None else f"gain set {str(params_arg)!r}"


def check_adaptive(controller: str, option: str) -> None:
    """Refuses (exit 2) ``option`` for a controller that does not adapt (it would be ignored,
    and the run would record a law it never ran)."""
    from controllers.registry import controller_class, names

    if controller_class(controller).adaptive:
        return
    adaptive = [n for n in names() if controller_class(n).adaptive]
    raise ScenarioError(
        f"{option} sets the law of an adaptive controller; --controller {controller} does not "
        f"adapt, so it would be ignored; valid: --controller {' or '.join(adaptive)}, or drop "
        f"{option}"
    )


def known_controllers() -> tuple[str, ...]:
    """Returns the names of the registered controllers (controllers.registry)."""
    from controllers.registry import names

    return tuple(names())


def check_design(params: ParamSet, controllers: Sequence[str], *, name: str,
                 force: bool = False) -> bool:
    """Returns True where ``force`` runs a controller the gains were not designed for.

    Raises ParameterError (exit 2) when design.controllers names an unknown controller, or,
    without ``force``, when one of ``controllers`` is not in it (an empty list allows any).
    The message names the parameters (``name``), their design controllers and rate, and
    --force.
    """
    design = params.design
    known = known_controllers()
    unknown = [c for c in design.controllers if c not in known]
    if unknown:
        raise ParameterError(
            f"{name}: [design] controller names {', '.join(unknown)}, not a controller; "
            f"valid: {', '.join(known)}"
        )
    outside = [c for c in controllers if not design.allows(c)]
    if not outside:
        return False
    if force:
        return True
    rate = (f"{design.control_rate_hz:g} Hz" if design.control_rate_hz > 0
            else "a rate computed from the gains")
    raise ParameterError(
        f"{name} was designed for --controller {' or '.join(design.controllers)} at {rate} "
        f"([design] of --params), not for {' or '.join(outside)}; use --controller "
        f"{design.controllers[0]}, or pass --force to run it anyway (the run records "
        f"design_overridden: true)"
    )


def resolve_control_rate(params: ParamSet, controller: str, control_rate_hz: float | None, *,
                         name: str) -> tuple[float, str]:
    """Returns the control rate [Hz] of a run and why: the given one, else the default of
    :func:`bws_mj.loop.default_rate_hz` (the design rate, or one computed from the gains)."""
    if control_rate_hz is not None:
        return float(control_rate_hz), RATE_FROM_OPTION
    from bws_mj.loop import default_rate_hz

    source = RATE_FROM_DESIGN if params.design.control_rate_hz > 0 else RATE_COMPUTED
    return float(default_rate_hz(params, controller)), source.format(name=name)


def design_for_run(params: ParamSet, controllers: Sequence[str], *, name: str,
                   control_rate_hz: float | None, force: bool = False,
                   check_stable: bool = True, force_rate: bool = False) -> RunDesign:
    """Returns the :class:`RunDesign` of a run of ``controllers`` (the first sets the
    computed rate) after :func:`check_design` and, for a rate given or the design's own,
    :func:`check_rate`
    (unless ``check_stable`` is False: ``bws stability`` reports unstable rates; ``force_rate``
    runs an unstable rate, recorded, without ``force`` for the design); errors exit 2."""
    overridden = check_design(params, controllers, name=name, force=force)
    if control_rate_hz is not None:
        params.limits.check_control_rate(control_rate_hz)
    elif params.design.control_rate_hz > 0:
        params.limits.check_control_rate(params.design.control_rate_hz,
                                         f"{name}: [design] control_rate_hz")
    rate, source = resolve_control_rate(params, controllers[0], control_rate_hz, name=name)
    # The design's own rate is checked too: a [design] table may name a rate (or a
    # controller) its gains are not stable at; a computed rate is stable by construction.
    # A campaign point (force_rate) runs the design rate whatever it is: not analysed there.
    at_design = params.design.control_rate_hz > 0 and not force_rate
    if check_stable and (control_rate_hz is not None or at_design):
        from bws_mj.interrupts import signals_held

        # Held off while the analysis runs: numba's compiler calls back into Python through
        # ctypes, where a KeyboardInterrupt would print as a traceback and be dropped.
        with signals_held():
            overridden = check_rate(params, controllers, rate, name=name,
                                    force=force or force_rate,
                                    what=("--control-rate" if control_rate_hz is not None
                                          else "[design] control_rate_hz")) or overridden
    return RunDesign(rate, source, overridden)


def check_rate(params: ParamSet, controllers: Sequence[str], rate_hz: float, *, name: str,
               force: bool = False, what: str = "--control-rate") -> bool:
    """Returns True where ``force`` runs a controller at a rate where its sampled loop is
    unstable (bws_mj.stability, the adaptive laws with their estimates frozen at a_hat(0));
    without ``force`` that is an error (exit 2) naming the minimum stable rate."""
    from bws_mj import stability as st

    for c in controllers:
        if c not in st.ANALYSABLE or st.spectral_radius(params, c, rate_hz) < 1.0:
            continue
        if force:
            return True
        try:
            need = f"at least {st.minimum_stable_rate_hz(params, c):.6g} Hz"
        except Exception:  # noqa: BLE001 - no stable rate in the searched range
            need = f"a rate in {st.RATE_SEARCH_HZ[0]:g}..{st.RATE_SEARCH_HZ[1]:g} Hz: none is stable"
        fix = ("" if what == "--control-rate" else
               "; the [design] table of the parameters does not hold for these gains: give "
               "a stable --control-rate or correct [design]")
        raise ParameterError(
            f"{name}: --controller {c} at {what} {rate_hz:g} Hz is unstable (sampled "
            f"loop, bws stability); it needs {need}{fix}; pass --force to run it anyway (the run "
            f"records design_overridden: true)"
        )
    return False


def record_design(json_path: Path, entries: RunDesign | dict[str, Any]) -> None:
    """Adds ``entries`` (a :class:`RunDesign`'s metrics, or a dict) to the JSON object in
    ``json_path`` (a run's metrics or a report that a command's library function wrote)."""
    import json

    from bws_mj.results import write_json

    extra = entries.metrics() if isinstance(entries, RunDesign) else dict(entries)
    data = json.loads(Path(json_path).read_text(encoding="utf-8"))
    data.update(extra)
    write_json(Path(json_path), data)
