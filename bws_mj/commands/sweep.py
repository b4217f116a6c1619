"""bws sweep: a campaign of `bws simulate` runs over axes of parameters, on Dask.

    bws sweep SPEC.toml --out DIR [--scheduler ADDRESS | --workers N | --serial]
              [--keep {none,failed,all}] [--limit N] [--cancel]
    bws sweep report DIR [--metric NAME]

Writes DIR/results.parquet and DIR/results.csv (one row per point: its parameters, seed,
stable, verdict and reasons, ended, error, wall time and metrics), DIR/results.jsonl (the
journal the tables are made from) and DIR/report/ (plots). The same command again resumes:
points already in the table are skipped. Exit 0 when the campaign ran to its end (points
that diverged or raised are rows with stable false and their message; every row has its
verdict), 2 for a bad spec or --metric, an unreachable scheduler or a DIR holding another
campaign, 2 (4: a full disk) when every point failed, with their reason, 130 when stopped
by Ctrl-C.
"""

from __future__ import annotations

import argparse
import sys

from bws_mj.commands.common import add_viz_rate_arg, int_at_least, out_path
from bws_mj.errors import ScenarioError

_positive_int = int_at_least(1)


def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="run a campaign over parameters on Dask (or `sweep report DIR`)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", metavar="SPEC.toml", help="campaign spec (see studies/), or `report`")
    p.add_argument("report_dir", nargs="?", metavar="DIR", type=out_path,
                   help="with `report`: the campaign directory to plot")
    p.add_argument("--out", type=out_path, metavar="DIR", help="campaign directory (new, empty, or "
                   "this campaign's own to resume it)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", help="address of a running Dask scheduler "
                       "(tcp://HOST:8786); default: an embedded LocalCluster")
    where.add_argument("--workers", type=_positive_int, metavar="N",
                       help="worker processes of the embedded LocalCluster (default: one per core)")
    where.add_argument("--serial", action="store_true", help="run the points in this process, one "
                       "after another, without Dask")
    p.add_argument("--keep", choices=("none", "failed", "all"), default="none",
                   help="per-point files (metrics.json, timeseries.csv) under DIR/runs/: none, "
                        "failed points only, or all (default %(default)s)")
    p.add_argument("--mcap", action="store_true", help="with --keep: also each kept point's run.mcap")
    add_viz_rate_arg(p, default=None, what="each kept run.mcap",
                     default_text="each point's viz_rate option, else 60")
    p.add_argument("--limit", type=_positive_int, metavar="N", help="run only the first N points")
    p.add_argument("--cancel", action="store_true", help="on Ctrl-C cancel the running points "
                   "instead of waiting for them")
    p.add_argument("--metric", default=None, help="metric the report maps (default: the spec's "
                   "campaign.metric, else rms_force_error_N)")
    p.add_argument("--no-report", action="store_true", help="do not write DIR/report/ at the end")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.spec == "report":
        if args.report_dir is None:
            raise ScenarioError("`bws sweep report DIR` needs the campaign directory DIR")
        return _report(args.report_dir, args.metric)
    if args.report_dir is not None:
        raise ScenarioError(f"unexpected argument {str(args.report_dir)!r}; valid: "
                            "`bws sweep SPEC.toml --out DIR` or `bws sweep report DIR`")
    if args.out is None:
        raise ScenarioError("`bws sweep SPEC.toml` needs --out DIR (the campaign directory)")
    # Here, not at the top: it loads mujoco, which importing this module does not.
    from bws_mj.results import study_root
    from bws_mj.sweep.execute import run_campaign
    from bws_mj.sweep.point import check_metric
    from bws_mj.sweep.spec import load_spec

    campaign = load_spec(args.spec)
    if args.metric is not None:  # the report's metric, checked before the first point runs
        check_metric(args.metric, campaign)
    elif getattr(campaign, "metric", "rms_force_error_N") != "rms_force_error_N":
        check_metric(campaign.metric, campaign, option="campaign.metric")
    # a campaign resumes in its own directory; a second process writing it is refused
    with study_root(args.out, fresh=False, create=False):
        s = run_campaign(campaign, args.out, scheduler=args.scheduler, workers=args.workers,
                         keep=args.keep, limit=args.limit, cancel=args.cancel, serial=args.serial,
                         mcap=args.mcap, progress=not args.quiet, viz_rate_hz=args.viz_rate)
    how = "serial" if args.serial else f"{s.workers} Dask worker(s)"
    rate = f", {s.ran / s.wall_s:.2f} points/s" if s.ran and s.wall_s > 0 else ""
    print(f"bws sweep {campaign.name}: {s.total} points, {s.skipped} already done, {s.ran} run "
          f"now ({s.failed} not stable, {s.verdict_failed} more with verdict failed) on {how} "
          f"in {s.wall_s:.1f} s{rate} -> "
          f"{args.out}/results.parquet")
    if s.interrupted:
        print("bws sweep: interrupted; the table holds every finished point; run the same "
              "command again to resume", file=sys.stderr)
        return 130
    # Here, not at the top: it loads mujoco, which importing this module does not.
    from bws_mj.sweep.table import load_table

    table = load_table(args.out)
    ended = table.column("ended").to_pylist() if table.num_rows else []
    if ended and all(e in ("error", "disk-full") for e in ended):  # no point has a metric
        errors = list(dict.fromkeys(str(e) for e in table.column("error").to_pylist()))
        code = 4 if "disk-full" in ended else 2
        print(f"bws sweep: all {len(ended)} points failed, none has a metric to report; "
              f"{'the disk is full: ' if code == 4 else ''}"
              f"{'; '.join(errors[:3])}{' ...' if len(errors) > 3 else ''}", file=sys.stderr)
        return code
    if not args.no_report:
        _report(args.out, args.metric)
    unstable = table.num_rows - sum(bool(v) for v in table.column("stable").to_pylist())
    verdicts = (table.column("verdict").to_pylist() if "verdict" in table.column_names
                else [])
    failed = sum(v == "failed" for v in verdicts)
    if unstable or failed:
        print(f"bws sweep: {unstable} of {table.num_rows} points not stable, {failed} with "
              f"verdict failed (see the verdict, reasons and error columns)", file=sys.stderr)
    return 0


def _report(out, metric) -> int:
    # Here, not at the top: it loads mujoco, which importing this module does not.
    from bws_mj.sweep.report import write_report

    written = write_report(out, metric=metric)
    print(f"bws sweep report: {len(written)} files -> {out}/report/")
    return 0
