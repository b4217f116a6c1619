"""bws study: studies that answer one design question each, written as a report.

``bws study adaptation --out DIR``: is adapting worth it on a rope the controller does not
know, and do the adaptive sets stay bounded (issue 15; analysis/adaptation_study.py).
Writes DIR/adaptation.md, DIR/adaptation.json and the figures.

``bws study controllers --out DIR``: every controller designed by ``bws design`` at 500 Hz,
1, 2 and 5 kHz, without and with one period of delay, run on the MuJoCo plant with every
effect (tendon and sectioned rope), the rope 0.5-2x, torso-sensor noise 0 and 0.1 mm RMS,
on the sweep executor (Dask; analysis/controllers_study.py). Writes DIR/controllers.md,
.json, .csv and a figure; ``--quick``: a handful of points.

``bws study rope --out DIR``: the shipped gain sets on each rope preset (ropes that exist),
on the sectioned rope with every rope effect, the pulleys at 0.5x and 1x the solid disc's
inertia (analysis/rope_study.py). Writes DIR/rope.md and DIR/rope.json.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
from typing import Any

from bws_mj.commands.common import int_at_least, out_path, positive_float
from bws_mj.errors import ParameterError, ScenarioError
from bws_mj.params import DEFAULTS, ROPE_PRESETS, load_params

STUDIES = ("adaptation", "controllers", "rope")
#: Simulated time [s] of each long run of ``--long`` (the default of --long-duration).
LONG_DURATION_S = DEFAULTS.design_targets.long_duration_s
#: Simulated time [s] of each run of the rope study (the default of --duration there).
ROPE_DURATION_S = DEFAULTS.design_targets.rope_duration_s
#: The rope study's target [N] (the default of --max-error).
ROPE_MAX_ERROR_N = DEFAULTS.design_targets.max_error_n
#: The options each study reads (beside --out and --overwrite); any other one given would be
#: ignored, so it is refused.
STUDY_OPTIONS = {
    "adaptation": ("mujoco", "long", "long_duration"),
    "controllers": ("quick", "controllers", "duration", "scheduler", "workers", "serial"),
    "rope": ("duration", "gainsets", "presets", "max_error", "scheduler", "workers", "serial"),
}
#: Each option's value when it is not given.
_UNSET = {"mujoco": False, "long": False, "quick": False, "serial": False}


def add_parser(sub) -> None:
    p = sub.add_parser("study", help="a design study written as a report (adaptation, "
                                     "controllers, rope)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("study", choices=STUDIES, help="which study")
    p.add_argument("--out", type=out_path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--mujoco", action="store_true",
                   help="also run the rope mismatch on the MuJoCo plant with every effect (~2 min)")
    p.add_argument("--long", action="store_true",
                   help="also the long runs: every adaptive set, variant and reference on both "
                        "plants (36 runs of --long-duration and Table 1 with projection; ~30 min "
                        "here at 600 s)")
    p.add_argument("--long-duration", type=positive_float, default=None, metavar="S",
                   help=f"with --long: simulated time of each long run [s] (default "
                        f"{LONG_DURATION_S:g}, at least 125)")
    p.add_argument("--quick", action="store_true",
                   help="controllers study: a handful of points (the cascade at 1 kHz with "
                        "delay, tendon and sectioned rope, both torso sensors, 6 s runs)")
    p.add_argument("--controllers", default=None, metavar="LIST",
                   help="controllers study: a comma-separated subset of model-based, "
                        "force-integral, adaptive-force-integral, lqg, cascade (default: all)")
    p.add_argument("--duration", type=positive_float, default=None, metavar="S",
                   help="controllers and rope studies: simulated time of each run [s] "
                        "(controllers: at least 6, default 20, the window is 5 s to the end; "
                        f"rope: default {ROPE_DURATION_S:g})")
    p.add_argument("--gainsets", default=None, metavar="NAME[,NAME...]",
                   help="rope: the gain sets (shipped names or params files) (default "
                        "rate_5khz_rope,adaptive_5khz)")
    p.add_argument("--presets", default=None, metavar="NAME[,NAME...]",
                   help="rope: the rope presets (default: every one)")
    p.add_argument("--max-error", type=positive_float, default=None, metavar="N",
                   help="rope: the largest max |F error| after 5 s a run may have to meet the "
                        f"target [N] (default {ROPE_MAX_ERROR_N:g}: 5 %% of the 300 N set force)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="controllers and rope studies: address of a running Dask "
                            "scheduler (tcp://HOST:8786); default: an embedded LocalCluster")
    where.add_argument("--workers", type=int_at_least(1), metavar="N",
                       help="controllers and rope studies: worker processes of the embedded "
                            "LocalCluster (default: one per core)")
    where.add_argument("--serial", action="store_true",
                       help="controllers and rope studies: the designs and runs in this process, "
                            "one after another, without Dask")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an --out that holds an older study whole (without it, a "
                        "non-empty --out is refused)")
    p.set_defaults(run=run)


def _run_rope(args: argparse.Namespace) -> int:
    # Here, not at the top: bws --help imports this module (the analysis, the MCAP writer).
    from analysis.rope_study import DEFAULT_GAINSETS, run_study
    from bws_mj.results import study_root

    gainsets = tuple(x.strip() for x in (args.gainsets or ",".join(DEFAULT_GAINSETS)).split(",")
                     if x.strip())
    presets = tuple(x.strip() for x in (args.presets or ",".join(ROPE_PRESETS)).split(",")
                    if x.strip())
    bad = [x for x in presets if x not in ROPE_PRESETS]
    if bad or not presets:
        raise ParameterError(f"--presets: unknown preset(s) {', '.join(bad) or '(none)'}; "
                             f"valid: {', '.join(ROPE_PRESETS)}")
    for gs in gainsets:
        load_params(gs)  # exit 2 naming the shipped sets for a name that is none

    def progress(row):
        err = row.get("max_force_error_N")
        print(f"{row['gainset']} on {row['preset']}, pulleys {row['pulley_inertia_of_disc']:g}x "
              f"disc: {row['ended']}" + (f", max |F error| {err:.3g} N" if err is not None else ""),
              flush=True)

    with study_root(args.out, overwrite=args.overwrite) as out:
        executor = _executor(args, "rope")
        with executor as ex:
            data = run_study(out, gainsets=gainsets, presets=presets,
                             duration_s=args.duration or ROPE_DURATION_S,
                             max_error_n=args.max_error or ROPE_MAX_ERROR_N, executor=ex,
                             progress=progress)
    flips = data["verdicts_that_depend_on_pulley_inertia"]
    print(f"{len(flips)} verdict(s) depend on the pulley inertia; report in {out}/rope.md")
    return 0


def _executor(args: argparse.Namespace, label: str) -> Any:
    """Returns the study's executor as a context manager: ``None`` inside with --serial, else
    the sweep engine's TaskExecutor (--scheduler, or an embedded LocalCluster of --workers)."""
    if args.serial:
        return contextlib.nullcontext(None)
    # Here, not at the top: it loads mujoco, which importing this module does not.
    from bws_mj.sweep.tasks import TaskExecutor

    return TaskExecutor(scheduler=args.scheduler, workers=args.workers, label=label)


def _refuse_ignored(args: argparse.Namespace) -> None:
    """Refuses (exit 2) an option that the chosen study does not read."""
    given = [name for names in STUDY_OPTIONS.values() for name in names
             if name not in STUDY_OPTIONS[args.study]
             and getattr(args, name) != _UNSET.get(name)]
    if given:
        opts = ", ".join("--" + n.replace("_", "-") for n in dict.fromkeys(given))
        valid = ", ".join("--" + n.replace("_", "-") for n in STUDY_OPTIONS[args.study])
        raise ScenarioError(f"bws study {args.study} does not read {opts} (it would be ignored); "
                            f"valid options of this study: {valid}")


def run(args: argparse.Namespace) -> int:
    _refuse_ignored(args)
    if args.study == "rope":
        return _run_rope(args)
    # Here, not at the top: bws --help imports this module (the MCAP writer, the run records).
    from bws_mj.results import study_root

    if args.study == "controllers":
        return _controllers(args)
    if args.long_duration is not None and not args.long:  # it would be ignored without a word
        raise ScenarioError("--long-duration sets the long runs' duration, which run only with "
                            "--long; valid: add --long, or drop --long-duration")
    if args.long_duration is None:
        args.long_duration = LONG_DURATION_S
    if args.long and args.long_duration < 125.0:
        raise ScenarioError(f"--long-duration must be >= 125 s (a first and a last minute after "
                            f"5 s of settling), got {args.long_duration:g}")
    # Here, not at the top: bws --help imports this module (the analysis, the MCAP writer).
    from analysis.adaptation_study import run_study

    def progress(row):
        print(f"{row['gainset']} {row['plant']} {row['compensation']}/{row['reference']}: "
              f"{row['ended']}, last minute {row['max_error_last_minute_N']:.2f} N", flush=True)

    # no older study stays; a second process writing the same --out is refused
    with study_root(args.out, overwrite=args.overwrite) as out:
        data = run_study(out, long=args.long, long_duration_s=args.long_duration,
                         plants=("lumped", "mujoco") if args.mujoco else ("lumped",),
                         progress=progress)
    for r in data["targets"]:
        print(f"{r['gainset']}: max |error| after 5 s {r['max_force_error_after_5s_N']:.2f} N "
              f"(target {r['target_N']:g} N) on the MuJoCo plant with every effect")
    print(f"report in {out}/adaptation.md")
    return 0


def _controllers(args: argparse.Namespace) -> int:
    # Here, not at the top: it loads scipy, which importing this module does not.
    from analysis.controllers_study import CONTROLLERS, QUICK, Grid, run_study as run_controllers
    from bws_mj.results import study_root

    grid = QUICK if args.quick else Grid()
    if args.controllers is not None:
        chosen = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
        bad = [c for c in chosen if c not in CONTROLLERS]
        if bad or not chosen:
            raise ScenarioError(f"--controllers {args.controllers!r}: unknown "
                                f"{', '.join(bad) or '(empty)'}; valid: {', '.join(CONTROLLERS)}")
        grid = dataclasses.replace(grid, controllers=chosen)
    if args.duration is not None:
        if args.duration < 6.0:
            raise ScenarioError(f"--duration must be >= 6 s (5 s of settling, then the "
                                f"window), got {args.duration:g}")
        grid = dataclasses.replace(grid, duration_s=args.duration)

    def progress(line: str) -> None:  # plain lines: readable in a log as on a terminal
        print(f"bws study controllers: {line}", file=sys.stderr, flush=True)

    with study_root(args.out, overwrite=args.overwrite) as out:
        executor = _executor(args, "controllers")
        with executor as ex:
            data = run_controllers(out, grid=grid, executor=ex, progress=progress)
    f = data["findings"].get("vs_force_integral", {})
    print(f"{len(data['runs'])} runs in {data['wall_s']:.0f} s; adaptive force-integral "
          f"against force-integral: better {f.get('better', 0)}, same {f.get('same', 0)}, "
          f"worse {f.get('worse', 0)}")
    print(f"report in {out}/controllers.md")
    return 0
