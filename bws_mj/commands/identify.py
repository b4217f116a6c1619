"""bws identify: fit named parameters of the lumped or the MuJoCo plant to a logged run.

Reads LOG (a run directory, its timeseries.csv or its run.mcap), simulates the lumped plant
(Eq. (1) with the [identify] friction and damping terms) from the log's first row, or with
--plant mujoco rolls out the log's MuJoCo plant (mujoco.rollout) from the run's start, under
the logged torque and torso height, and fits the --fit parameters to the logged rope force,
motor angle and speed (scipy least_squares, box bounds). Writes DIR/identified.toml (a params file:
each fitted value with its 95 % interval, the run id as its source), DIR/identify.md with the
fit plots, the correlations and a warning naming each parameter the log does not excite, and
DIR/identify.json. Exit 2: bad input; exit 3: the fit did not converge (nothing that looks
like a converged fit is written).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from bws_mj.commands.common import out_path
from bws_mj.params import load_params


def add_parser(sub) -> None:
    p = sub.add_parser("identify", help="fit the lumped plant's parameters to a logged run",
                       description=__doc__)
    p.add_argument("log", type=Path, metavar="LOG",
                   help="a run directory of bws simulate, a timeseries.csv or a run.mcap")
    p.add_argument("--params", type=Path, default=None, metavar="FILE",
                   help="start values and every parameter not fitted: a TOML file or a shipped "
                        "gain set (default: Table 1)")
    p.add_argument("--plant", choices=("lumped", "mujoco"), default="lumped",
                   help="the model fitted: the lumped plant (default), or the log's MuJoCo plant "
                        "(a log of bws simulate --plant mujoco with the tendon rope)")
    p.add_argument("--fit", required=True, metavar="NAME[,NAME...]",
                   help="the parameters to fit: k_l, k_s, b_s, I_Z, b_Z, m_w (Table 1's), tau_c, "
                        "F_c, b_w, b_l, delay ([identify]'s friction, damping and delay); with "
                        "--plant mujoco: k_l, k_s, b_s, I_Z, b_Z, m_w, m_1, F_rail, tau_screw")
    p.add_argument("--bounds", default=None, metavar="NAME=LOW:HIGH[,...]",
                   help="boxes of fitted parameters (default: [start / r, start x r], r = "
                        "identify.bound_ratio; friction and damping [0, r x their typical size])")
    p.add_argument("--channels", default=None, metavar="NAME[,NAME...]",
                   help="the logged signals the model is fitted to: force (always), angle, speed "
                        "(default: force and those of angle, speed the log has)")
    p.add_argument("--start", type=float, default=0.0, metavar="S",
                   help="fit the rows from this time on [s] (default %(default)s)")
    p.add_argument("--end", type=float, default=None, metavar="S",
                   help="... up to this time [s] (default: the log's end)")
    p.add_argument("--no-plots", action="store_true", help="write no PNG files")
    p.add_argument("--out", type=out_path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an --out that holds an older identification whole")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    # Here, not at the top: it loads scipy, which importing this module does not.
    from analysis import identify as idf
    from bws_mj.results import study_root

    for opt, v in (("--start", args.start), ("--end", args.end)):
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise idf.IdentifyError(f"{opt} must be a finite time >= 0 s, got {v}")
    if args.end is not None and args.end <= args.start:
        raise idf.IdentifyError(f"--end ({args.end:g} s) must be later than --start "
                                f"({args.start:g} s)")
    table = idf.FIT_PARAMS
    if args.plant == "mujoco":
        # Here, not at the top: it loads mujoco and scipy, which importing this module does not.
        from analysis import identify_mujoco

        table = identify_mujoco.MUJOCO_FIT_PARAMS
    names = idf.parse_fit_names(args.fit, table, args.plant)
    bounds = idf.parse_bounds(args.bounds, names)
    params = load_params(args.params)
    idf.check_fit_params(params, names, table)
    # Before --out is touched: a fit that does not converge (exit 3) writes nothing.
    if args.plant == "mujoco":
        result, log = identify_mujoco.fit_mujoco(params, args.log, names, bounds, args.channels,
                                                 start_s=args.start, end_s=args.end)
    else:
        log = idf.read_log(args.log, start_s=args.start, end_s=args.end)
        channels = idf.parse_channels(args.channels, log)
        result = idf.fit(params, log, names, bounds, channels)
    label = "Table 1" if args.params is None else f"--params {str(args.params)!r}"
    with study_root(args.out, overwrite=args.overwrite) as out:
        rep = idf.write_report(result, log, out, params_label=label, plots=not args.no_plots)
    lo, hi = result.interval()
    print(f"identified from run {log.run_id} ({log.t.size} rows, {result.nfev} evaluations, "
          f"{result.wall_s:.2f} s): force RMS residual {result.rms['force']:.4g} N")
    for i, n in enumerate(names):
        fp = table[n]
        flag = "  NOT IDENTIFIED WELL" if n in result.weak else ""
        print(f"  {n} = {result.value[i]:.6g} {fp.unit}  (95 %: {lo[i]:.6g} .. {hi[i]:.6g})"
              f"{flag}")
    for n, why in result.weak.items():
        print(f"bws identify: warning: {n} is not excited enough by this log to identify it: "
              f"{why}", file=sys.stderr)
    if rep.get("model_mismatch"):
        print(f"bws identify: warning: {rep['model_mismatch']}", file=sys.stderr)
    if rep.get("friction_warning"):
        print(f"bws identify: warning: {rep['friction_warning']}", file=sys.stderr)
    print(f"-> {args.out}/identified.toml, {args.out}/identify.md", file=sys.stderr)
    return 0
