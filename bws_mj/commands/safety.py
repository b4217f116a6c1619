"""bws safety: a patient whose legs give way, with the paper's controller alone and with fall arrest.

Runs the MuJoCo plant with the compliant patient; the legs give way at multibody.fall_at_s.
Writes DIR/safety.md, DIR/safety.json, DIR/safety.png and both runs' files.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bws_mj.commands.common import (
    add_force_arg,
    add_output_args,
    add_viz_rate_arg,
    control_rate_help,
    design_for_run,
    out_path,
    params_label,
    positive_float,
    record_design,
)
from bws_mj.errors import ScenarioError
from bws_mj.params import load_params

#: The gain set the fall study runs by default (the MuJoCo plant at its design rate).
DEFAULT_GAINSET = "rate_2khz"


def add_parser(sub) -> None:
    p = sub.add_parser("safety", help="fall study: paper controller vs fall arrest", description=__doc__)
    p.add_argument("--out", type=out_path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--params", type=Path, default=Path(DEFAULT_GAINSET), metavar="FILE",
                   help="TOML overrides or a shipped gain set (default %(default)s)")
    p.add_argument("--controller", choices=("model-based", "adaptive", "force-integral"), default="model-based")
    p.add_argument("--control-rate", type=positive_float, default=None, metavar="HZ",
                   help=control_rate_help())
    p.add_argument("--duration", type=positive_float, default=8.0, metavar="S", help="(default %(default)s)")
    p.add_argument("--no-mcap", action="store_true", help="do not write run.mcap")
    add_viz_rate_arg(p, what="both runs' run.mcap")
    add_force_arg(p)
    add_output_args(p, what="study (its runs and report)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    # Here, not at the top: bws --help imports this module (the analysis, the MCAP writer).
    from analysis.safety import run_study
    from bws_mj.results import study_root

    params = load_params(args.params)
    if args.duration <= params.multibody.fall_at_s:
        raise ScenarioError(f"--duration ({args.duration} s) must be longer than multibody.fall_at_s "
                            f"({params.multibody.fall_at_s} s)")
    design = design_for_run(params, (args.controller,), name=params_label(args.params),
                            control_rate_hz=args.control_rate, force=args.force)
    # no older run stays; a second process writing the same --out is refused
    with study_root(args.out, overwrite=args.overwrite, create=False):
        s = run_study(params, args.out, controller=args.controller, rate_hz=design.control_rate_hz,
                      duration_s=args.duration, mcap=not args.no_mcap, viz_rate_hz=args.viz_rate)
        record_design(Path(args.out) / "safety.json", design)
    for name, r in s["runs"].items():
        drop = r["max_drop_below_gait_m"]
        print(f"{name}: verdict {r['verdict']}, max drop {100 * drop:.1f} cm below the gait "
              f"path, max rope force "
              f"{r['max_rope_force_N']:.0f} N, slack {r['slack_time_s']:.2f} s"
              + (f", locked at {r['locked_at_s']:.3f} s" if r.get("locked_at_s") else ""))
    print(f"report in {args.out}/safety.md")
    return 0
