"""bws reproduce: the paper's Section 7 (2 controllers x 3 variants, constant set force, 20 s by default), figures and claims."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bws_mj.commands.common import (
    add_force_arg,
    add_output_args,
    control_rate_help,
    design_for_run,
    out_path,
    params_label,
    positive_float,
    record_design,
)
from bws_mj.params import DEFAULTS, load_params
from controllers import CONTROLLERS


def add_parser(sub) -> None:
    p = sub.add_parser("reproduce", help="reproduce the paper's simulations (Figs. 5-10)", description=__doc__)
    p.add_argument("--out", type=out_path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--params", type=Path, default=None, metavar="FILE", help="TOML parameter overrides")
    p.add_argument("--duration", type=positive_float, default=DEFAULTS.run.duration_s, metavar="S",
                   help="simulated time per run [s] (default %(default)s, as the paper)")
    p.add_argument("--control-rate", type=positive_float, default=None, metavar="HZ",
                   help=control_rate_help())
    p.add_argument("--no-mcap", action="store_true", help="do not write run.mcap per run")
    add_force_arg(p)
    add_output_args(p, what="study (its runs and report)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    # Here, not at the top: bws --help imports this module (the analysis, the MCAP writer).
    from analysis.reproduce import reproduce
    from bws_mj.results import study_root

    params = load_params(args.params)
    # Section 7 runs both of the paper's controllers on these gains.
    design = design_for_run(params, CONTROLLERS, name=params_label(args.params),
                            control_rate_hz=args.control_rate, force=args.force)
    # no older run stays; a second process writing the same --out is refused
    with study_root(args.out, overwrite=args.overwrite, create=False):
        summary = reproduce(
            params, args.out, duration_s=args.duration, control_rate_hz=design.control_rate_hz,
            mcap=not args.no_mcap, progress=lambda s: print(f"  running {s}", file=sys.stderr),
        )
        record_design(Path(args.out) / "summary.json", design)
    for c in summary["claims"]:
        print(f"{'HOLDS        ' if c['holds'] else 'DOES NOT HOLD'}  {c['claim']}")
    unstable = [r for r in summary["runs"] if not r["metrics"]["stable"]]
    failed = [r for r in summary["runs"] if r["metrics"].get("verdict") == "failed"]
    if failed:
        print(f"bws reproduce: {len(failed)} run(s) with verdict failed (see summary.md): "
              + ", ".join(f"{r['controller']}/{r['compensation']}" for r in failed),
              file=sys.stderr)
    print(f"wrote {args.out}/summary.md, summary.json and {len(summary['figures'])} figures")
    if unstable:
        print(f"bws reproduce: {len(unstable)} run(s) diverged: "
              + ", ".join(f"{r['controller']}/{r['compensation']}" for r in unstable), file=sys.stderr)
        return 3
    return 0
