"""bws stability: eigenvalues, sampled stability, minimum rate, Lyapunov functions, gain sets.

Writes DIR/stability.md, DIR/stability.json and PNG plots; prints a summary (or, with
--json, the JSON report to stdout). A DIR that holds an older output is refused unless
--overwrite; a second process writing the same DIR is refused (DIR.lock).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bws_mj.commands.common import (
    add_force_arg,
    control_rate_help,
    design_for_run,
    out_path,
    params_label,
    positive_float,
)
from bws_mj.errors import ScenarioError
from bws_mj.params import load_params
from bws_mj.stability import ANALYSABLE


def add_parser(sub) -> None:
    p = sub.add_parser("stability", help="stability of a gain set: continuous, sampled, Lyapunov",
                       description=__doc__)
    p.add_argument("--controller", choices=ANALYSABLE, default=None,
                   help="controller analysed (default: the first controller the gains were "
                        "designed for, [design] of --gainset or --params: model-based for Table 1; "
                        "adaptive: estimates frozen at a_hat(0))")
    p.add_argument("--params", type=Path, default=None, metavar="FILE", help="TOML parameter overrides")
    p.add_argument("--gainset", default=None, metavar="NAME",
                   help="a shipped gain set (bws_mj/gainsets/NAME.toml): its gains and [design] "
                        "(controller and rate); force-integral sets are analysed with their Lambda_i")
    p.add_argument("--control-rate", type=positive_float, default=None, metavar="HZ",
                   help=control_rate_help())
    p.add_argument("--lyapunov-duration", type=float, default=1.0, metavar="S",
                   help="simulated seconds per Lyapunov run, 0 to skip (default %(default)s)")
    p.add_argument("--gainsets", action="store_true", help="also evaluate every shipped gain set")
    p.add_argument("--adaptive-safety", action="store_true",
                   help="also run the a_hat_4 projection and initial-estimate studies (~1 min)")
    p.add_argument("--mujoco", action="store_true",
                   help="also run every gain set on the MuJoCo plant with each richer effect (~1 min)")
    p.add_argument("--no-plots", action="store_true", help="write no PNG files")
    p.add_argument("--json", action="store_true", help="print the JSON report to stdout")
    p.add_argument("--out", type=out_path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an --out that holds an older report whole (without it, a "
                        "non-empty --out is refused: no older file may stay beside the new ones)")
    add_force_arg(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    # Here, not at the top: bws --help imports this module (the analysis, the MCAP writer).
    from analysis.stability_report import build, summary_lines

    if args.lyapunov_duration < 0:
        raise ScenarioError(f"--lyapunov-duration must be >= 0 s, got {args.lyapunov_duration}")
    if args.params is not None and args.gainset is not None:  # one would be dropped
        raise ScenarioError(
            f"--params {str(args.params)!r} and --gainset {args.gainset!r} both name the gains "
            "and [design]; one would override the other; valid: give one of them (--params "
            "also takes a shipped gain set name, e.g. --params rate_2khz)")
    params = load_params(args.params)
    name = params_label(args.params)
    controller = args.controller
    spec = None
    if args.gainset is not None:
        # Here, not at the top: bws --help imports this module (the analysis).
        from analysis.gain_design import load_gainset

        gs = load_gainset(args.gainset)
        params = gs.params if args.params is None else params.replace(gs.overrides)
        name = params_label(args.gainset)
        if controller in (None, gs.controller):
            spec = gs.controller_spec()
    # Default: the first controller the gains were designed for (Table 1: model-based).
    controller = controller or (params.design.controllers or ("model-based",))[0]
    # The adaptive-safety study runs the adaptive law on these gains.
    design = design_for_run(
        params, (controller, "adaptive") if args.adaptive_safety else (controller,), name=name,
        control_rate_hz=args.control_rate, force=args.force, check_stable=False,
    )
    # Here, not at the top: bws --help imports this module (the MCAP writer, the run records).
    from bws_mj.results import study_root

    # no older report stays; a second process writing the same --out is refused
    with study_root(args.out, overwrite=args.overwrite, create=False):
        rep = build(params, controller, design.control_rate_hz, args.out, spec=spec,
                    lyapunov_duration_s=args.lyapunov_duration, gainsets=args.gainsets,
                    adaptive_safety=args.adaptive_safety, mujoco=args.mujoco,
                    plots=not args.no_plots, design=design.metrics())
    if args.json:
        # Here, not at the top: bws --help imports this module (the MCAP writer, the run records).
        from bws_mj.results import _clean

        print(json.dumps(_clean(rep), indent=2))
    else:
        for line in summary_lines(rep):
            print(line)
        print(f"-> {args.out}/stability.md", file=sys.stderr)
    return 0
