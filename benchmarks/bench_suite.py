"""Benchmark: a 20 s hold_force episode of the dm_control environment at 2 kHz with a Python
policy, side by side with the compiled loop (`bws simulate --plant mujoco`) in one run.

Prints figures (no pass/fail): wall time of the episode with the paper's model-based
controller as policy (``controllers.as_policy``: a Python call per step into its compiled
kernel) and with a zero-torque policy (the environment alone), environment steps per second,
and the compiled loop's periods per second on the same physics (the MuJoCo driver: the
controller inside MuJoCo's control callback), and whether both give the same rope force.
Median of ``--repeats`` runs; the first call of each path also compiles (not counted).

    .venv/bin/python benchmarks/bench_suite.py [--repeats 3] [--duration 20]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from bws_mj import suite
from bws_mj.loop import simulate
from bws_mj.params import load_params
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

RATE_HZ = 2000.0


def episode(env, policy) -> tuple[float, int, np.ndarray]:
    """Returns (wall time [s], steps, rope force [N] at every period) of one episode."""
    t0 = time.perf_counter()
    ts = env.reset()
    forces = [env.physics.rope_force()]
    n = 0
    while True:
        ts = env.step(policy(ts))
        n += 1
        if ts.last():
            break
        forces.append(env.physics.rope_force())
    return time.perf_counter() - t0, n, np.array(forces)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=20.0, help="episode length [s]")
    args = ap.parse_args(argv)
    params = load_params("rate_2khz")
    # Unbounded action: the same run as plain `bws simulate --plant mujoco` (no torque limit).
    env = suite.load("hold_force", params=params, control_rate_hz=RATE_HZ,
                     time_limit=args.duration, effects={"torque_limit": False})
    policy = suite.controller_policy(env, "model-based")
    zero = np.zeros(1)

    def run_loop():
        return simulate(
            RunSpec.of(params, Scenario("constant", "full", args.duration), "model-based",
                       plant="mujoco", control_rate_hz=RATE_HZ, log_rate_hz=RATE_HZ),
            progress=False,
        )

    episode(suite.load("hold_force", params=params, time_limit=0.01), policy)  # compile
    run = run_loop()  # compile the callback
    env_walls, zero_walls, loop_walls = [], [], []
    forces = None
    for _ in range(args.repeats):
        w, n, forces = episode(env, policy)
        env_walls.append(w)
        zero_walls.append(episode(env, lambda ts: zero)[0])
        t0 = time.perf_counter()
        run = run_loop()
        loop_walls.append(time.perf_counter() - t0)
    w_env, w_zero, w_loop = (statistics.median(x) for x in (env_walls, zero_walls, loop_walls))
    same = forces is not None and np.array_equal(forces, run["force_N"])
    diff = float(np.max(np.abs(forces - run["force_N"]))) if forces is not None else float("nan")
    print(f"hold_force, rate_2khz gains, {RATE_HZ:g} Hz control, {env.physics.plant.substeps} "
          f"physics steps per period, {args.duration:g} s episode ({n} steps), "
          f"median of {args.repeats}:")
    print(f"  environment + model-based policy (Python) : {w_env:7.2f} s wall, "
          f"{n / w_env:9.0f} env steps/s, {args.duration / w_env:6.2f} x real time")
    print(f"  environment + zero-torque policy          : {w_zero:7.2f} s wall, "
          f"{n / w_zero:9.0f} env steps/s")
    print(f"  compiled loop (bws simulate --plant mujoco): {w_loop:7.2f} s wall, "
          f"{n / w_loop:9.0f} periods/s, {args.duration / w_loop:6.2f} x real time")
    print(f"  environment / compiled loop               : {w_env / w_loop:7.2f} x the wall time")
    print(f"  rope force, environment vs loop           : bit-equal {same}, "
          f"max |diff| {diff:.3g} N")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
