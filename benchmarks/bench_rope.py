"""Prints the speed of the sectioned rope (issue 16) beside the tendon rope, in one run.

1. Physics steps per second, closed loop (the compiled MuJoCo callback, controller every
   period) against raw ``mj_step(m, d, nstep=N)`` of the same compiled model with constant
   inputs, for the tendon rope, the sectioned rope with every rope effect off, with every
   rope effect on, and with every rope effect and the rope's mass on (whose nodes move in
   the callback, which raw mj_step does not run); measured alternately, median of
   ``--repeats`` (target ratio >= 0.5).
2. Wall time of the 20 s paper scenario (constant force, partial compensation) with a 2 kHz
   gain set at 2 kHz (10 physics substeps of 50 us), tendon rope against the sectioned rope
   with every rope effect on, without and with rope mass (target <= 10 s).

Each figure is given by wall time and by process CPU time (on a shared machine the CPU
time is the better estimate of an unloaded core; the targets are wall time).

Usage: .venv/bin/python benchmarks/bench_rope.py [--repeats 3] [--gains rate_2khz_delay_robust]
"""

from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

from bws_mj.loop import simulate
from bws_mj.params import ParamSet, load_params
from bws_mj.plants.mujoco.plant import MujocoPlant
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

#: Every rope effect of the sectioned rope (issue 16) that is built.
ALL_ROPE = {"rope": "sectioned", "bearing_friction": True, "capstan_slip": True,
            "length_stiffness": True, "rope_law": "fibre", "permanent_elongation": True,
            "rope_damping": True}
#: ... and the rope's mass (rope.mass_segments segments per section, nodes in substeps).
ALL_ROPE_MASS = {**ALL_ROPE, "rope_mass": True}
VARIANTS = {"tendon": {}, "sectioned (effects off)": {"rope": "sectioned"}, "sectioned (all on)": ALL_ROPE,
            "all on + rope mass": ALL_ROPE_MASS}


def closed_loop(params: ParamSet, controller: str, rate_hz: float, duration_s: float,
                opts: dict) -> tuple[float, float, dict]:
    """Returns (physics steps/s by wall, by CPU, metrics) of one closed-loop run."""
    c0 = time.process_time()
    res = simulate(
        RunSpec.of(params, Scenario("constant", "partial", duration_s), controller, plant="mujoco",
                   control_rate_hz=rate_hz, plant_options=dict(opts) or None),
        progress=False,
    )
    cpu = time.process_time() - c0
    steps = res.metrics["control_steps"] * MujocoPlant(params, 1.0 / rate_hz, **opts).substeps
    return steps / res.metrics["wall_time_s"], steps / cpu, res.metrics


def raw(params: ParamSet, rate_hz: float, n: int, opts: dict) -> tuple[float, float]:
    """Returns raw mj_step steps/s (wall, CPU) of the plant's compiled model, constant inputs."""
    plant = MujocoPlant(params, 1.0 / rate_hz, **opts)
    plant.reset(np.zeros(3))
    plant.data.ctrl[plant.model.actuator("servo").id] = 0.5
    t0, c0 = time.perf_counter(), time.process_time()
    mujoco.mj_step(plant.model, plant.data, nstep=n)
    return n / (time.perf_counter() - t0), n / (time.process_time() - c0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="runs per figure (median)")
    ap.add_argument("--gains", default="rate_2khz_delay_robust",
                    help="2 kHz gain set (force-integral; stable on the sectioned rope with every "
                         "effect and rope damping: docs/rope_model.md, 'Sectioned rope')")
    ap.add_argument("--controller", default="force-integral", help="the gain set's design controller")
    ap.add_argument("--duration", type=float, default=20.0, help="scenario length [s]")
    args = ap.parse_args(argv)
    gains = load_params(args.gains)
    rate = 2000.0
    for opts in VARIANTS.values():  # warm up: numba cache loads, first models
        closed_loop(gains, args.controller, rate, 0.05, opts)
    print(f"{args.gains} ({args.controller}) at {rate:.0f} Hz, "
          f"{MujocoPlant(gains, 1 / rate).substeps} physics substeps per period")
    for name, opts in VARIANTS.items():
        cl, rw = [], []
        for _ in range(args.repeats):
            cl.append(closed_loop(gains, args.controller, rate, 2.0, opts)[:2])
            rw.append(raw(gains, rate, 40_000, opts))
        for i, clock in enumerate(("wall", "cpu ")):
            c = statistics.median(x[i] for x in cl)
            r = statistics.median(x[i] for x in rw)
            print(f"[{name:24s}] {clock}: closed loop {c / 1e3:7.1f} k steps/s | raw mj_step "
                  f"{r / 1e3:7.1f} k steps/s | ratio {c / r:.2f} (target >= 0.5)")
    for name in ("tendon", "sectioned (all on)", "all on + rope mass"):
        walls, cpus = [], []
        for _ in range(args.repeats):
            c0 = time.process_time()
            _, _, m = closed_loop(gains, args.controller, rate, args.duration, VARIANTS[name])
            walls.append(m["wall_time_s"])
            cpus.append(time.process_time() - c0)
        print(f"[{name:24s}] {args.duration:g} s paper scenario: wall {statistics.median(walls):.2f} s "
              f"(target <= 10 s), cpu {statistics.median(cpus):.2f} s, median of {args.repeats}; "
              f"ended {m['ended']}, max |F error| {m['max_force_error_N']:.2f} N")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
