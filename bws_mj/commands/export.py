"""bws export: writes the time series of an MCAP file back out as CSV (and its metrics as JSON)."""

from __future__ import annotations

import argparse
from pathlib import Path

from bws_mj.commands.common import out_path
from bws_mj.errors import BwsError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "export", help="write the time series of a run.mcap as CSV", description=__doc__
    )
    p.add_argument("file", type=Path, metavar="FILE.mcap", help="an MCAP file, e.g. OUT/run.mcap")
    p.add_argument(
        "--csv",
        type=out_path,
        required=True,
        metavar="DIR",
        help="directory for timeseries.csv (the logged columns) and metrics.json",
    )
    p.add_argument(
        "--recover",
        action="store_true",
        help="read a truncated file (writer killed) as far as its complete chunks go",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    # Here, not at the top: bws --help imports this module (the MCAP writer, the run records).
    import numpy as np

    from bws_mj.mcap import read_timeseries
    from bws_mj.results import prepare_out_dir, write_json

    ts = read_timeseries(args.file, recover=args.recover)
    # A fresh or empty directory only: files of an older export (a metrics.json beside the
    # CSV of a recovered file that has none) would claim what this export does not hold.
    if args.csv.is_dir() and any(args.csv.iterdir()):
        raise BwsError(
            f"--csv {str(args.csv)!r} is not empty; valid: a new or empty directory (an export "
            "never mixes its files with others)"
        )
    out = prepare_out_dir(args.csv, option="--csv")
    csv_path = out / "timeseries.csv"
    # %.17g: every float64 comes back exactly (timeseries.csv of a run uses %.10g).
    np.savetxt(
        csv_path, ts.data, delimiter=",", header=",".join(ts.columns), comments="", fmt="%.17g"
    )
    written = [csv_path.name]
    if ts.metrics is not None:
        write_json(out / "metrics.json", ts.metrics)
        written.append("metrics.json")
    t = ts.column("t_s") if "t_s" in ts.columns and len(ts.data) else None
    span = "" if t is None else f", t = {t[0]:g} to {t[-1]:g} s"
    state = "" if ts.info.complete else " (recovered from a truncated file)"
    print(
        f"{len(ts.data)} rows x {len(ts.columns)} columns{span}{state} -> {out}/{{{','.join(written)}}}"
    )
    return 0
