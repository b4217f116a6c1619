"""bws stability: eigenvalues, sampled stability, minimum rate, Lyapunov functions, gain sets.

Writes DIR/stability.md, DIR/stability.json and PNG plots; prints a summary (or, with
--json, the JSON report to stdout).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bws_mj.commands.common import positive_float


def add_parser(sub) -> None:
    p = sub.add_parser("stability", help="stability of a gain set: continuous, sampled, Lyapunov",
                       description=__doc__)
    from bws_mj.stability import ANALYSABLE

    p.add_argument("--controller", choices=ANALYSABLE, default="model-based",
                   help="controller analysed (default %(default)s; adaptive: estimates frozen at a_hat(0))")
    p.add_argument("--params", type=Path, default=None, metavar="FILE", help="TOML parameter overrides")
    p.add_argument("--gainset", default=None, metavar="NAME",
                   help="a shipped gain set (see analysis.gain_design.GAINSETS): its gains and rate; "
                        "force-integral sets are analysed with their Lambda_i")
    p.add_argument("--control-rate", type=positive_float, default=None, metavar="HZ",
                   help="control rate [Hz]; default: the project's stable rate for the gains")
    p.add_argument("--lyapunov-duration", type=float, default=1.0, metavar="S",
                   help="simulated seconds per Lyapunov run, 0 to skip (default %(default)s)")
    p.add_argument("--gainsets", action="store_true", help="also evaluate every shipped gain set")
    p.add_argument("--adaptive-safety", action="store_true",
                   help="also run the a_hat_4 projection and initial-estimate studies (~1 min)")
    p.add_argument("--mujoco", action="store_true",
                   help="also run every gain set on the MuJoCo plant with each richer effect (~1 min)")
    p.add_argument("--no-plots", action="store_true", help="write no PNG files")
    p.add_argument("--json", action="store_true", help="print the JSON report to stdout")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from analysis.stability_report import build, summary_lines
    from bws_mj.errors import ScenarioError
    from bws_mj.params import load_params

    if args.lyapunov_duration < 0:
        raise ScenarioError(f"--lyapunov-duration must be >= 0 s, got {args.lyapunov_duration}")
    params = load_params(args.params)
    controller = args.controller
    rate = args.control_rate
    spec = None
    if args.gainset is not None:
        from analysis.gain_design import load_gainset

        gs = load_gainset(args.gainset)
        params = gs.params if args.params is None else params.replace(gs.overrides)
        controller = gs.controller
        spec = gs.controller_spec()
        rate = rate or gs.control_rate_hz
    rep = build(params, controller, rate, args.out, spec=spec,
                lyapunov_duration_s=args.lyapunov_duration, gainsets=args.gainsets,
                adaptive_safety=args.adaptive_safety, mujoco=args.mujoco, plots=not args.no_plots)
    if args.json:
        from bws_mj.results import _clean

        print(json.dumps(_clean(rep), indent=2))
    else:
        for line in summary_lines(rep):
            print(line)
        print(f"-> {args.out}/stability.md", file=sys.stderr)
    return 0
