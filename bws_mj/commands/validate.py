"""bws validate: the lumped model against the MuJoCo multibody model, with numbers.

Writes DIR/report.md, DIR/report.json (every check with name, metric, value, tolerance,
passed and scenario) and overlay plots. Exit code 0 only when every check passes (1 when one
fails), 130 when stopped by Ctrl-C.

The independent runs (the open-loop study, the closed-loop grid, the effects table, the
envelopes) run in parallel on Dask, as `bws sweep` runs its points: an embedded
LocalCluster of one worker per core (--workers N), or --scheduler ADDRESS; --serial runs
them here, one after another. The report, its numbers and DIR/runs/ are the same either
way. Ctrl-C: no new run starts, those running finish whole (again: cancelled).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from typing import Any

from bws_mj.commands.common import (
    add_force_arg,
    add_output_args,
    add_viz_rate_arg,
    check_design,
    int_at_least,
    nonnegative_int,
    out_path,
    params_label,
    record_design,
)
from bws_mj.params import load_params
from controllers import CONTROLLERS


def add_parser(sub) -> None:
    p = sub.add_parser("validate", help="lumped model vs MuJoCo model: checks and report",
                       description=__doc__)
    p.add_argument("--out", type=out_path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--quick", action="store_true",
                   help="short horizons: 68 runs, 2-4 minutes on 2 busy cores (measured "
                        "131-257 s at load averages of 11-18)")
    p.add_argument("--params", type=Path, default=None, metavar="FILE",
                   help="TOML parameter overrides")
    p.add_argument("--seed", type=nonnegative_int, default=0, metavar="N",
                   help="seed of the sensor noise")
    p.add_argument("--no-mcap", action="store_true",
                   help="do not write run.mcap for each run under DIR/runs/")
    add_viz_rate_arg(p, what="each run.mcap under DIR/runs/")
    p.add_argument("--rope-effects", action="store_true",
                   help="add the sectioned rope's effects (pulley inertia, bearing friction, "
                        "capstan slip, length stiffness, fibre law, permanent elongation, rope "
                        "mass, all together) to the effects table, every shipped gain set "
                        "re-checked on the sectioned rope and the rope-stiffness-mismatch axis "
                        "(docs/rope_model.md, "
                        "'Sectioned rope', 'Rope mass')")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", help="address of a running Dask scheduler "
                       "(tcp://HOST:8786); default: an embedded LocalCluster")
    where.add_argument("--workers", type=int_at_least(1), metavar="N",
                       help="worker processes of the embedded LocalCluster (default: one per core)")
    where.add_argument("--serial", action="store_true", help="make the runs in this process, one "
                       "after another, without Dask")
    add_force_arg(p)
    add_output_args(p, what="validation (its runs and report)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    # Here, not at the top: bws --help imports this module (the analysis, the MCAP writer).
    from analysis.validate import run_validation
    from bws_mj.results import study_root

    params = load_params(args.params)
    # The closed-loop study runs both of the paper's controllers on these gains.
    overridden = check_design(params, CONTROLLERS, name=params_label(args.params), force=args.force)
    # no older run stays; a second process writing the same --out is refused
    with study_root(args.out, overwrite=args.overwrite, create=False):
        executor: contextlib.AbstractContextManager[Any]
        if args.serial:
            executor = contextlib.nullcontext(None)
        else:
            # Here, not at the top: it loads mujoco, which importing this module does not.
            from bws_mj.sweep.tasks import TaskExecutor

            executor = TaskExecutor(scheduler=args.scheduler, workers=args.workers,
                                    label="validate")
        with executor as ex:
            report = run_validation(args.out, quick=args.quick, params=params, seed=args.seed,
                                    mcap=not args.no_mcap,
                                    progress=lambda s: print(f"  {s}", file=sys.stderr),
                                    rope_effects=args.rope_effects, executor=ex,
                                    viz_rate_hz=args.viz_rate)
        if overridden:
            record_design(Path(args.out) / "report.json", {"design_overridden": True})
    for c in report["checks"]:
        if not c["passed"]:
            v = "n/a" if c["value"] is None else f"{c['value']:.4g}"
            print(f"FAILED  {c['name']}: {c['metric']} = {v} > {c['tolerance']:g}")
    for row in report["diverged_rows"]:  # no checks (but the closed loop's): said apart
        print(f"DIVERGED  {row}")
    for flag in report["flags"]:
        print(f"FLAGGED  {flag}")
    print(f"{report['n_checks'] - report['n_failed']} of {report['n_checks']} checks pass; "
          f"{len(report['diverged_rows'])} table row(s) diverged; report in {args.out}/report.md")
    return 0 if report["passed"] else 1
