"""Prints the speed of the MuJoCo plant: closed loop against raw mj_step, and 20 s scenarios.

1. Closed-loop steps per second with the controller updated at every physics step (the
   compiled callback of bws_mj.loop.mujoco_driver) against raw ``mj_step(m, d, nstep=N)`` steps
   per second of the same compiled model with a constant torque, measured alternately in
   one process; median of ``--repeats`` runs (target ratio >= 0.5).
2. Wall time of a 20 s scenario with the Table 1 gains at the project's default (stable)
   rate (target <= 20 s), and with the 2 kHz gain set (bws_mj/gainsets/rate_2khz.toml) at
   2 kHz (target <= 2 s).

Each figure is given by wall time and by process CPU time: on a shared machine the CPU
time is the better estimate of what an unloaded core does (the targets are wall time).

Usage: .venv/bin/python benchmarks/bench_mujoco.py [--repeats 3] [--long-repeats 1] [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import time
from importlib import resources

import mujoco
import numpy as np

from bws_mj.loop import simulate
from bws_mj.params import ParamSet, load_params
from bws_mj.plants.mujoco.plant import MujocoPlant
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from bws_mj.stability import default_control_rate_hz, minimum_stable_rate_hz


def closed_loop_rate(params: ParamSet, rate_hz: float, n: int, screw: str) -> tuple[float, float]:
    """Returns closed-loop control steps per second (one physics step per control step),
    by wall time and by process CPU time."""
    sc = Scenario("constant", "full", n / rate_hz)
    c0 = time.process_time()
    res = simulate(
        RunSpec.of(params, sc, "model-based", plant="mujoco", control_rate_hz=rate_hz,
                   plant_options={"screw": screw}),
        progress=False,
    )
    cpu = time.process_time() - c0
    assert res.metrics["ended"] == "completed", res.metrics
    steps = res.metrics["control_steps"]
    return steps / res.metrics["wall_time_s"], steps / cpu


def raw_rate(params: ParamSet, rate_hz: float, n: int, screw: str) -> tuple[float, float]:
    """Returns raw mj_step steps per second of the plant's own model under a constant
    torque (no controller, no callback), by wall time and by process CPU time."""
    plant = MujocoPlant(params, 1.0 / rate_hz, screw=screw)
    plant.reset(np.zeros(3))
    plant.data.ctrl[plant.model.actuator("servo").id] = 0.5
    t0, c0 = time.perf_counter(), time.process_time()
    mujoco.mj_step(plant.model, plant.data, nstep=n)
    return n / (time.perf_counter() - t0), n / (time.process_time() - c0)


def scenario_wall_s(params: ParamSet, rate_hz: float, screw: str, compensation: str,
                    controller: str = "model-based", duration_s: float = 20.0) -> tuple[float, dict]:
    """Returns (wall time [s], metrics with "cpu_time_s") of one run on the MuJoCo plant."""
    sc = Scenario("constant", compensation, duration_s)
    c0 = time.process_time()
    res = simulate(
        RunSpec.of(params, sc, controller, plant="mujoco", control_rate_hz=rate_hz,
                   plant_options={"screw": screw}),
        progress=False,
    )
    res.metrics["cpu_time_s"] = time.process_time() - c0
    return res.metrics["wall_time_s"], res.metrics


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="runs per short figure (median)")
    ap.add_argument("--long-repeats", type=int, default=1, help="runs of the 20 s Table 1 scenario")
    ap.add_argument("--steps", type=int, default=200_000, help="steps per side-by-side run")
    ap.add_argument("--quick", action="store_true", help="skip the 20 s Table 1 scenario")
    ap.add_argument("--screws", default="equality,gear", help="screw models to measure")
    args = ap.parse_args(argv)

    params = ParamSet()
    rate = default_control_rate_hz(params, "model-based")
    screws = args.screws.split(",")
    print(f"Table 1 gains: min stable {minimum_stable_rate_hz(params, 'model-based'):.0f} Hz, "
          f"default rate {rate:.0f} Hz (one physics step per control step)")
    for screw in screws:
        closed_loop_rate(params, rate, 2000, screw)  # warm up (numba cache loads, first model)
        cl, raw = [], []
        for _ in range(args.repeats):
            cl.append(closed_loop_rate(params, rate, args.steps, screw))
            raw.append(raw_rate(params, rate, args.steps, screw))
        for i, clock in enumerate(("wall", "cpu ")):
            c = statistics.median(x[i] for x in cl)
            r = statistics.median(x[i] for x in raw)
            print(f"[{screw:8s}] {clock}: closed loop {c / 1e3:7.1f} k steps/s | raw mj_step "
                  f"{r / 1e3:7.1f} k steps/s | ratio {c / r:.2f} (target >= 0.5) | median of "
                  f"{args.repeats} x {args.steps} steps | closed-loop runs "
                  f"{', '.join(f'{x[i] / 1e3:.0f}k' for x in cl)}")

    gains = load_params(str(resources.files("bws_mj") / "gainsets" / "rate_2khz.toml"))
    slow_rate = 2000.0
    print(f"2 kHz gain set: min stable {minimum_stable_rate_hz(gains, 'model-based'):.0f} Hz, run at "
          f"{slow_rate:.0f} Hz")
    for screw in screws:
        walls, cpus = [], []
        for _ in range(args.repeats):
            w, m = scenario_wall_s(gains, slow_rate, screw, "partial")
            walls.append(w)
            cpus.append(m["cpu_time_s"])
        print(f"[{screw:8s}] 20 s scenario, 2 kHz gains at 2 kHz ({MujocoPlant(gains, 1 / slow_rate).substeps}"
              f" substeps): wall {statistics.median(walls):.3f} s (target <= 2 s), cpu "
              f"{statistics.median(cpus):.3f} s, median of {args.repeats}; ended {m['ended']}, "
              f"max |F error| {m['max_force_error_N']:.2f} N")
    if not args.quick:
        for screw in screws:
            walls, cpus = [], []
            for _ in range(args.long_repeats):
                w, m = scenario_wall_s(params, rate, screw, "full")
                walls.append(w)
                cpus.append(m["cpu_time_s"])
            print(f"[{screw:8s}] 20 s scenario, Table 1 gains at {rate:.0f} Hz: wall "
                  f"{statistics.median(walls):.1f} s (target <= 20 s), cpu {statistics.median(cpus):.1f} s,"
                  f" median of {args.long_repeats} (wall {', '.join(f'{x:.1f}' for x in walls)});"
                  f" ended {m['ended']}, max |F error| {m['max_force_error_N']:.3f} N")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
