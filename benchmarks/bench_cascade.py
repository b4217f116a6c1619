"""Prints the MuJoCo closed-loop speed of the cascade kernel against the model-based one.

Both controllers run compiled inside MuJoCo's control callback on the same plant (tendon
rope, every physics substep of the plant's default), at the same rate (1 kHz), for the
same simulated time, constant 300 N, partial compensation: the cascade with its shipped
set cascade_1khz, the model-based law with rate_1khz_paper_structure (its 1 kHz set).
The two are run alternately, ``--repeats`` times each after one warm-up run each (the
callbacks compile once per process); the figure is the median of control periods per
second, by wall time and by process CPU time (on a shared machine the CPU time is the
better estimate of an unloaded core), and their ratio (target >= 0.95).

Usage: .venv/bin/python benchmarks/bench_cascade.py [--repeats 5] [--duration 4]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from bws_mj.loop import simulate
from bws_mj.params import load_params
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

CASES = {"cascade": "cascade_1khz", "model-based": "rate_1khz_paper_structure"}
RATE_HZ = 1000.0


def one_run(controller: str, duration_s: float) -> tuple[float, float]:
    """Returns control periods per second of one MuJoCo run (wall, CPU)."""
    params = load_params(CASES[controller])
    c0 = time.process_time()
    res = simulate(
        RunSpec.of(params, Scenario("constant", "partial", duration_s), controller, plant="mujoco",
                   control_rate_hz=RATE_HZ),
        progress=False, keep_data=False,
    )
    cpu = time.process_time() - c0
    m = res.metrics
    assert m["ended"] == "completed" and m["stable"], (controller, m["ended"])
    return m["control_steps"] / m["wall_time_s"], m["control_steps"] / cpu


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="runs per controller (median)")
    ap.add_argument("--duration", type=float, default=4.0, help="simulated seconds per run")
    args = ap.parse_args(argv)
    for c in CASES:  # warm-up: compile each callback once
        one_run(c, 0.1)
    wall: dict[str, list[float]] = {c: [] for c in CASES}
    cpu: dict[str, list[float]] = {c: [] for c in CASES}
    for _ in range(args.repeats):
        for c in CASES:
            w, p = one_run(c, args.duration)
            wall[c].append(w)
            cpu[c].append(p)
    print(f"load average {os.getloadavg()[0]:.2f}; {args.duration:g} s at {RATE_HZ:g} Hz, "
          f"median of {args.repeats}")
    for c, label in CASES.items():
        print(f"{c:12s} ({label}): {statistics.median(wall[c]):9.0f} periods/s wall, "
              f"{statistics.median(cpu[c]):9.0f} periods/s CPU")
    rw = statistics.median(wall["cascade"]) / statistics.median(wall["model-based"])
    rc = statistics.median(cpu["cascade"]) / statistics.median(cpu["model-based"])
    print(f"cascade / model-based: {rw:.3f} (wall), {rc:.3f} (CPU); target >= 0.95")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
