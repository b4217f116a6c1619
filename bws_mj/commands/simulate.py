"""bws simulate: one closed-loop run; writes DIR/metrics.json, DIR/timeseries.csv, DIR/run.mcap
and DIR/manifest.json (the directory whole: see bws_mj.rundir). Exit 0 where the run's verdict
is ok or degraded, 3 where it failed or diverged (the reasons in one line on stderr; see
docs/guide/verdicts.md).

`--spec FILE` reruns a run from its description (the JSON of a RunSpec, or a run's
metrics.json, which records it): bit-identical to the run that wrote it."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bws_mj.commands.common import add_output_args, add_scenario_args, out_path, spec_from_args
from bws_mj.errors import ScenarioError
from bws_mj.loop.verdict import verdict_line
from bws_mj.runspec import RunSpec, load_spec

#: The options that describe the run (a --spec describes it whole): (dest, default, flag).
_DESCRIBING: list[tuple[str, object, str]] = []


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="run one closed-loop scenario", description=__doc__)
    before = len(p._actions)
    add_scenario_args(p)
    p.add_argument("--no-mcap", action="store_true", help="do not write DIR/run.mcap")
    _DESCRIBING[:] = [(a.dest, a.default, a.option_strings[0]) for a in p._actions[before:]]
    p.add_argument("--spec", type=Path, default=None, metavar="FILE",
                   help="rerun the run this description holds (a RunSpec's JSON, or a run's "
                        "metrics.json), bit-identical; the options that describe a run cannot "
                        "be given with it (docs/guide/run_spec.md)")
    p.add_argument("--out", type=out_path, required=True, metavar="DIR", help="output directory")
    add_output_args(p)
    p.set_defaults(run=run)


def spec_of(args: argparse.Namespace) -> RunSpec:
    """Returns the run's description: --spec's, or the one the options name (exit 2)."""
    if args.spec is None:
        return spec_from_args(args, mcap=not args.no_mcap)
    given = [flag for dest, default, flag in _DESCRIBING
             if getattr(args, dest, default) != default]
    if given:
        raise ScenarioError(
            f"--spec {str(args.spec)!r} describes the run whole; {', '.join(given)} would "
            "change it; valid: --spec alone (with --out), or the options without --spec")
    return load_spec(args.spec)


def run(args: argparse.Namespace) -> int:
    # The loop and the writers load when a run is made, not for every `bws` command's parser.
    from bws_mj.runner import run_and_save

    spec = spec_of(args)
    result = run_and_save(
        spec, out=args.out, argv=args.argv, overwrite=args.overwrite,
        keep_data=False,  # the rows go to the files only: flat memory however long the run
    )
    m = result.metrics
    w0, w1 = m["evaluation_window_s"]
    if m["window_empty"]:
        errors = f"evaluation window (t >= {w0:g} s) not reached"
    else:
        errors = (f"max |F error| {m['max_force_error_N']:.3f} N, rms "
                  f"{m['rms_force_error_N']:.3f} N over t = {w0:g}-{w1:g} s")
    print(
        f"{m['ended']}, verdict {m['verdict']}: {m['controller']} on {m['plant']}, "
        f"{m['reference']}/{m['compensation']}, {m['simulated_s']:.3f} s at "
        f"{m['control_rate_hz']:g} Hz; {errors}; wall {m['wall_time_s']:.2f} s -> {args.out}"
    )
    if "log_rate_requested_hz" in m:
        every = round(m["control_rate_hz"] / m["log_rate_hz"])
        print(f"bws simulate: --log-rate {m['log_rate_requested_hz']:g} Hz is not the control rate "
              f"{m['control_rate_hz']:g} Hz divided by a whole number: rows every {every} periods, "
              f"{m['log_rate_hz']:.6g} Hz (recorded as log_rate_hz)", file=sys.stderr)
    if m.get("design_overridden"):
        print(f"bws simulate: --force: {spec.controller_name} on gains not designed for it "
              f"(design_overridden: true in the metrics)", file=sys.stderr)
    if m["verdict"] != "ok":  # the reasons, in one line
        print(f"bws simulate: {verdict_line(m)}", file=sys.stderr)
    if not m["stable"]:
        print(f"bws simulate: {m['message']}", file=sys.stderr)
        return 3
    if m["ended"] == "interrupted":
        return 130
    return 3 if m["verdict"] == "failed" else 0
