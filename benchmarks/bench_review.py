"""Measures what repeating the 3D scene's geometry costs: once a second against once per
chunk (each batch of ``simulate`` is its own chunk: every 0.25 s of simulated time).

The logger alone (RunLogger with the scene, the events and the running metrics) on the
rows of one 20 s MuJoCo run (rate_1khz, force-integral, 1 kHz control and log, 3D scene at
60 Hz), alternating the two periods; medians of process CPU time and wall time, and the
file size.

    .venv/bin/python benchmarks/bench_review.py [--runs 5] [--duration 20]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from bws_mj.loop import simulate
from bws_mj.mcap import RunLogger
from bws_mj.params import load_params
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--duration", type=float, default=20.0, metavar="S")
    a = ap.parse_args(argv)
    base = load_params("rate_1khz")
    scenario = Scenario("constant", "full", a.duration)
    spec = RunSpec.of(base, scenario, "force-integral", plant="mujoco", control_rate_hz=1000.0,
                      log_rate_hz=1000.0)
    batches: list = []
    result = simulate(spec, on_rows=lambda rows: batches.append(rows.copy()), progress=False)
    periods = {"1 s": 1.0, "per chunk (0.25 s)": 0.25}
    cpu: dict[str, list[float]] = {k: [] for k in periods}
    wall: dict[str, list[float]] = {k: [] for k in periods}
    size: dict[str, int] = {}
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "r.mcap"
        for _ in range(a.runs):
            for name, period in periods.items():
                params = base.replace({"review": {"geometry_period_s": period}})
                w0, c0 = time.perf_counter(), time.process_time()
                with RunLogger(path, params=params, scenario=scenario, controller="force-integral",
                               plant="mujoco", argv=sys.argv, scene=True) as lg:
                    for rows in batches:
                        lg.on_rows(rows)
                    lg.finish(result)
                wall[name].append(time.perf_counter() - w0)
                cpu[name].append(time.process_time() - c0)
                size[name] = path.stat().st_size
    med = statistics.median
    print(f"geometry repeat: logger alone on a {a.duration:g} s MuJoCo run's rows, median of "
          f"{a.runs}; load average start {', '.join(f'{v:.2f}' for v in load0)}, end "
          f"{', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"{'period':20s} {'cpu s':>8s} {'wall s':>8s} {'MB':>8s}")
    for name in periods:
        print(f"{name:20s} {med(cpu[name]):8.3f} {med(wall[name]):8.3f} {size[name] / 1e6:8.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
