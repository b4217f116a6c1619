"""Measures the cost of MCAP logging: a run with and without RunLogger, side by side.

Targets: logging a 20 s scenario at 1 kHz adds <= 25 % to the run time (issue 6, the
lumped plant); on the MuJoCo plant (a 20 s run at 1 kHz control and log rate: the shipped
gain set rate_1khz, force-integral controller) logging with the 3D scene at 60 Hz adds
<= 15 % wall (issue 12). ``--plant mujoco`` times three runs side by side: plain, logged
without the scene, logged with it. Runs
alternate (plain, logged, plain, logged, ...) so that load on a shared machine hits both
alike; the medians of wall-clock and of process CPU time are reported (CPU time is the
steadier figure where other jobs share the cores). The logged run includes opening the
file, the metadata (two `git` calls), every message, the metrics and the summary. A third
figure, "logger cpu", times the logger alone on the rows of the same run: the work the
logging adds, without the noise of the difference of two run times. With ``--plant
mujoco`` a last table gives the simulation thread's own CPU time and its waits on the
writer thread: the logging moves to simulate's writer thread (and the scene's build to a
thread of its own), so where a second core is free the wall time a run gains is about what
that thread gains; on a machine whose cores are busy with other jobs the wall time follows
the process's CPU time instead.

    .venv/bin/python benchmarks/bench_mcap.py [--runs 5] [--duration 20] [--controller adaptive]
    .venv/bin/python benchmarks/bench_mcap.py --plant mujoco [--runs 5] [--viz-rate 60]

With PYTHONPATH pointing at an older source tree, the same script times that tree's writer
(one without the scene times only "plain" and "logged").
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from bws_mj.loop import simulate
from bws_mj.mcap import RunLogger
from bws_mj.params import ParamSet
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from controllers import CONTROLLERS


def _timed(fn) -> tuple[float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w0, time.process_time() - c0


class _SimThread:
    """Times what the simulation's (the calling) thread spends of a run: its CPU time and
    the wall time it waits on simulate's writer thread (``_RowWriter._wait``: the previous
    batch not yet written). On a machine with a core free for the writer, the wall time
    logging adds is about the added CPU time of this thread plus its waits."""

    def __init__(self) -> None:
        self.blocked_s = 0.0
        try:  # the writer thread's class: bws_mj.loop.chunks (older trees: loop.simulate)
            from bws_mj.loop.chunks import RowWriter

            self._cls = RowWriter
        except ImportError:
            try:
                import importlib

                self._cls = importlib.import_module("bws_mj.loop.simulate")._RowWriter
            except (ImportError, AttributeError):  # an older tree without the writer thread
                self._cls = None
        if self._cls is not None:
            orig = self._cls._wait

            def wait(writer, _orig=orig, _self=self):
                w0 = time.perf_counter()
                try:
                    return _orig(writer)
                finally:
                    _self.blocked_s += time.perf_counter() - w0

            self._cls._wait = wait

    def timed(self, fn) -> tuple[float, float, float, float]:
        """Returns (wall, process CPU, this thread's CPU, its wait on the writer) [s] of fn()."""
        b0 = self.blocked_s
        w0, c0, t0 = time.perf_counter(), time.process_time(), time.thread_time()
        fn()
        return (time.perf_counter() - w0, time.process_time() - c0, time.thread_time() - t0,
                self.blocked_s - b0)


def bench(controller: str, *, runs: int, duration_s: float, log_rate_hz: float, out: Path) -> dict:
    """Returns medians of plain and logged run times [s], overhead [%] and file size."""
    params = ParamSet()
    scenario = Scenario("constant", "full", duration_s)
    # compile / load caches
    simulate(RunSpec.of(params, Scenario("constant", "full", 0.01), controller))
    path = out / f"bench_{controller}.mcap"

    def plain() -> None:
        simulate(RunSpec.of(params, scenario, controller, log_rate_hz=log_rate_hz), progress=False)

    def logged() -> None:
        with RunLogger(
            path,
            params=params,
            scenario=scenario,
            controller=controller,
            plant="lumped",
            argv=sys.argv,
        ) as logger:
            r = simulate(
                RunSpec.of(params, scenario, controller, log_rate_hz=log_rate_hz),
                progress=False, on_rows=logger.on_rows,
            )
            logger.finish(r)

    batches: list = []
    result = simulate(
        RunSpec.of(params, scenario, controller, log_rate_hz=log_rate_hz),
        progress=False, on_rows=lambda rows: batches.append(rows.copy()),
    )

    def logger_only() -> None:  # the same rows and metrics, without the simulation
        with RunLogger(
            path,
            params=params,
            scenario=scenario,
            controller=controller,
            plant="lumped",
            argv=sys.argv,
        ) as logger:
            for rows in batches:
                logger.on_rows(rows)
            logger.finish(result)

    p_wall, p_cpu, l_wall, l_cpu, o_cpu = [], [], [], [], []
    for _ in range(runs):
        w, c = _timed(plain)
        p_wall.append(w)
        p_cpu.append(c)
        w, c = _timed(logged)
        l_wall.append(w)
        l_cpu.append(c)
        o_cpu.append(_timed(logger_only)[1])
    med = statistics.median
    size = path.stat().st_size
    res = {
        "controller": controller,
        "duration_s": duration_s,
        "log_rate_hz": log_rate_hz,
        "runs": runs,
        "plain_wall_s": med(p_wall),
        "logged_wall_s": med(l_wall),
        "overhead_wall_pct": 100.0 * (med(l_wall) - med(p_wall)) / med(p_wall),
        "plain_cpu_s": med(p_cpu),
        "logged_cpu_s": med(l_cpu),
        "overhead_cpu_pct": 100.0 * (med(l_cpu) - med(p_cpu)) / med(p_cpu),
        "logger_only_cpu_s": med(o_cpu),
        "logger_only_pct_of_plain_cpu": 100.0 * med(o_cpu) / med(p_cpu),
        "file_bytes": size,
        "bytes_per_sim_s": size / duration_s,
        "all_plain_wall_s": p_wall,
        "all_logged_wall_s": l_wall,
        "all_plain_cpu_s": p_cpu,
        "all_logged_cpu_s": l_cpu,
        "all_logger_only_cpu_s": o_cpu,
    }
    return res


def bench_mujoco(*, runs: int, duration_s: float, viz_rate_hz: float, out: Path) -> dict:
    """Returns medians [s] of a 20 s MuJoCo run plain, logged, and logged with the 3D scene."""
    from bws_mj.params import load_params

    params = load_params("rate_1khz")
    scenario = Scenario("constant", "full", duration_s)
    kw = {"plant": "mujoco", "control_rate_hz": 1000.0, "log_rate_hz": 1000.0}
    ctl = "force-integral"
    spec = RunSpec.of(params, scenario, ctl, **kw)
    simulate(RunSpec.of(params, Scenario("constant", "full", 0.05), ctl, **kw),
             progress=False)  # compile the callback
    has_scene = "scene" in inspect.signature(RunLogger).parameters
    path = out / "bench_mujoco.mcap"

    def logger(scene: bool) -> RunLogger:
        extra = {"scene": scene, "viz_rate_hz": viz_rate_hz} if has_scene else {}
        return RunLogger(path, params=params, scenario=scenario, controller=ctl, plant="mujoco",
                         argv=sys.argv, **extra)

    def plain() -> None:
        simulate(spec, progress=False)

    def logged(scene: bool) -> int:
        with logger(scene) as lg:
            r = simulate(spec, on_rows=lg.on_rows, progress=False)
            lg.finish(r)
        return path.stat().st_size

    batches: list = []
    result = simulate(spec, on_rows=lambda rows: batches.append(rows.copy()), progress=False)

    def logger_only(scene: bool) -> None:
        with logger(scene) as lg:
            for rows in batches:
                lg.on_rows(rows)
            lg.finish(result)

    load0 = os.getloadavg()
    modes = ["plain", "logged"] + (["logged+scene"] if has_scene else [])
    wall: dict[str, list[float]] = {m: [] for m in modes}
    cpu: dict[str, list[float]] = {m: [] for m in modes}
    main_cpu: dict[str, list[float]] = {m: [] for m in modes}
    blocked: dict[str, list[float]] = {m: [] for m in modes}
    sim_thread = _SimThread()
    only: dict[str, list[float]] = {m: [] for m in modes[1:]}
    only_cpu: dict[str, list[float]] = {m: [] for m in modes[1:]}
    size: dict[str, int] = {}
    for _ in range(runs):  # interleaved, so that load on a shared machine hits all alike
        for m in modes:
            if m == "plain":
                w, c, tc, tb = sim_thread.timed(plain)
            else:
                w, c, tc, tb = sim_thread.timed(
                    lambda m=m: size.__setitem__(m, logged(m == "logged+scene")))
                ow, oc = _timed(lambda m=m: logger_only(m == "logged+scene"))
                only[m].append(ow)
                only_cpu[m].append(oc)
            wall[m].append(w)
            cpu[m].append(c)
            main_cpu[m].append(tc)
            blocked[m].append(tb)
    med = statistics.median
    p = med(wall["plain"])
    pc = med(cpu["plain"])
    return {
        "load_average_1_5_15": {"start": load0, "end": os.getloadavg()},
        "overhead_cpu_pct": {m: 100.0 * (med(cpu[m]) - pc) / pc for m in modes[1:]},
        "logger_only_cpu_s": {m: med(v) for m, v in only_cpu.items()},
        "plant": "mujoco",
        "scenario": f"constant/full {duration_s:g} s, force-integral, rate_1khz, 1 kHz control and log",
        "viz_rate_hz": viz_rate_hz,
        "runs": runs,
        "wall_s": {m: med(v) for m, v in wall.items()},
        "cpu_s": {m: med(v) for m, v in cpu.items()},
        "sim_thread_cpu_s": {m: med(v) for m, v in main_cpu.items()},
        "sim_thread_waits_s": {m: med(v) for m, v in blocked.items()},
        "sim_thread_overhead_pct": {
            m: 100.0 * (med(main_cpu[m]) + med(blocked[m]) - med(main_cpu["plain"]))
            / med(main_cpu["plain"]) for m in modes[1:]},
        "overhead_wall_pct": {m: 100.0 * (med(wall[m]) - p) / p for m in modes[1:]},
        "logger_only_wall_s": {m: med(v) for m, v in only.items()},
        "logger_only_pct_of_plain_wall": {m: 100.0 * med(v) / p for m, v in only.items()},
        "file_bytes": size,
        "bytes_per_sim_s": {m: b / duration_s for m, b in size.items()},
        "all_wall_s": wall,
    }


def _print_mujoco(r: dict) -> None:
    print(f"MuJoCo: {r['scenario']}; 3D scene at {r['viz_rate_hz']:g} Hz; median of {r['runs']} runs")
    la = r["load_average_1_5_15"]
    print("load average (1, 5, 15 min): start " + ", ".join(f"{v:.2f}" for v in la["start"])
          + "; end " + ", ".join(f"{v:.2f}" for v in la["end"]))
    print(f"{'mode':14s} {'wall s':>8s} {'overhead':>9s} {'cpu s':>8s} {'overhead':>9s} "
          f"{'logger s':>9s} {'(% plain)':>9s} {'logger cpu':>10s} {'MB':>6s} {'kB/sim s':>9s}")
    for m, w in r["wall_s"].items():
        ov = r["overhead_wall_pct"].get(m)
        lo = r["logger_only_wall_s"].get(m)
        pct = r["logger_only_pct_of_plain_wall"].get(m)
        b = r["file_bytes"].get(m)
        bps = r["bytes_per_sim_s"].get(m)
        oc = r["overhead_cpu_pct"].get(m)
        lc = r["logger_only_cpu_s"].get(m)
        print(f"{m:14s} {w:8.3f} {'' if ov is None else f'{ov:8.1f}%':>9s} {r['cpu_s'][m]:8.3f} "
              f"{'' if oc is None else f'{oc:8.1f}%':>9s} "
              f"{'' if lo is None else f'{lo:9.3f}':>9s} {'' if pct is None else f'{pct:8.1f}%':>9s} "
              f"{'' if lc is None else f'{lc:10.3f}':>10s} "
              f"{'' if b is None else f'{b / 1e6:6.2f}':>6s} "
              f"{'' if bps is None else f'{bps / 1e3:9.1f}':>9s}")
    print("cpu s: process CPU time (both threads); logger s / logger cpu: the logger alone on "
          "the same rows (open, messages, scene, metrics, close), wall / CPU")
    print(f"{'mode':14s} {'sim thread cpu s':>16s} {'waits s':>8s} {'overhead':>9s}")
    for m, v in r["sim_thread_cpu_s"].items():
        ov = r["sim_thread_overhead_pct"].get(m)
        print(f"{m:14s} {v:16.3f} {r['sim_thread_waits_s'][m]:8.3f} "
              f"{'' if ov is None else f'{ov:8.1f}%':>9s}")
    print("sim thread: CPU time of the simulation's thread and its waits on the writer thread "
          "(the previous batch not yet written); their sum over plain's CPU is about the wall "
          "overhead where a core is free for the writer")


def main(argv: list[str] | None = None) -> int:
    """Runs the benchmark and prints a table (and JSON with --json)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--duration", type=float, default=20.0, metavar="S")
    ap.add_argument("--log-rate", type=float, default=1000.0, metavar="HZ")
    ap.add_argument("--controller", choices=CONTROLLERS + ("both",), default="both")
    ap.add_argument(
        "--json", type=Path, default=None, metavar="FILE", help="also write results here"
    )
    ap.add_argument("--plant", choices=("lumped", "mujoco"), default="lumped")
    ap.add_argument("--viz-rate", type=float, default=60.0, metavar="HZ")
    args = ap.parse_args(argv)
    if args.plant == "mujoco":
        with tempfile.TemporaryDirectory() as tmp:
            r = bench_mujoco(runs=args.runs, duration_s=args.duration, viz_rate_hz=args.viz_rate,
                             out=Path(tmp))
        _print_mujoco(r)
        if args.json is not None:
            args.json.write_text(json.dumps(r, indent=2) + "\n", encoding="utf-8")
        return 0
    ctrls = CONTROLLERS if args.controller == "both" else (args.controller,)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for c in ctrls:
            results.append(
                bench(
                    c,
                    runs=args.runs,
                    duration_s=args.duration,
                    log_rate_hz=args.log_rate,
                    out=Path(tmp),
                )
            )
    print(
        f"{args.duration:g} s scenario logged at {args.log_rate:g} Hz, median of {args.runs} runs each"
    )
    print(
        f"{'controller':12s} {'plain s':>8s} {'logged s':>9s} {'overhead':>9s} "
        f"{'plain cpu':>10s} {'logged cpu':>11s} {'overhead':>9s} {'logger cpu':>11s} "
        f"{'MB':>6s} {'kB/sim s':>9s}"
    )
    for r in results:
        print(
            f"{r['controller']:12s} {r['plain_wall_s']:8.3f} {r['logged_wall_s']:9.3f} "
            f"{r['overhead_wall_pct']:8.1f}% {r['plain_cpu_s']:10.3f} {r['logged_cpu_s']:11.3f} "
            f"{r['overhead_cpu_pct']:8.1f}% {r['logger_only_cpu_s']:6.3f} ({r['logger_only_pct_of_plain_cpu']:.0f}%)"
            f" {r['file_bytes'] / 1e6:6.2f} {r['bytes_per_sim_s'] / 1e3:9.1f}"
        )
    print(
        "logger cpu: the logger alone on the same rows (open, messages, metrics, close), "
        "and its share of the plain run's CPU time"
    )
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
