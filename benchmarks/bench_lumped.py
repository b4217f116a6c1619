"""Benchmark: the 20 s paper scenario on the lumped plant, and scipy solve_ivp on the same loop.

Prints figures (no pass/fail): median wall time of the compiled loop over several runs,
and the speed ratio against solve_ivp integrating the same sampled closed loop (the same
controller kernel, torque held over each period, torso linear within a period) over a
short horizon, with the accuracy at which both agree.

    .venv/bin/python benchmarks/bench_lumped.py [--repeats 5] [--ivp-horizon 0.01]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
from scipy.integrate import solve_ivp

from bws_mj.loop import initial_state, simulate
from bws_mj.params import ParamSet
from bws_mj.plants import lumped
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario, reference, torso
from bws_mj.stability import default_control_rate_hz
from controllers import make_controller


def solve_ivp_loop(params, scenario, rate_hz, horizon_s, rtol, atol):
    """Returns (t, force) of the sampled closed loop integrated period by period with RK45."""
    dev = params.device
    dt = 1.0 / rate_hz
    sv = scenario.vector(params)
    A, Bu, Bz = lumped.state_space(dev)
    ctrl = make_controller("model-based", params, dt)
    x = initial_state(sv)
    zp, zp1, ref, meas = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(7)
    kl = dev.rope_stiffness_n_per_m
    n = round(horizon_s * rate_hz)
    ts, fs = np.empty(n), np.empty(n)
    for k in range(n):
        t = k * dt
        torso(t, sv, zp)
        reference(t, sv, ref)
        meas[:] = (x[0], x[2], kl * (2 * x[1] - zp[0]), kl * (2 * x[3] - zp[1]), *(zp * sv[9:12]))
        u = ctrl.step(t, meas, ref)
        ts[k], fs[k] = t, meas[2]
        torso(t + dt, sv, zp1)
        z0, slope = zp[0], (zp1[0] - zp[0]) / dt
        sol = solve_ivp(lambda s, xx, u=u, z0=z0, slope=slope: A @ xx + Bu * u + Bz * (z0 + slope * s), (0.0, dt), x,
                        method="RK45", rtol=rtol, atol=atol)
        x = sol.y[:, -1]
    return ts, fs


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ivp-horizon", type=float, default=0.01, help="simulated seconds for solve_ivp")
    args = ap.parse_args(argv)
    params = ParamSet()
    rate = default_control_rate_hz(params)
    sc = Scenario("constant", "full", 20.0)
    simulate(
        RunSpec.of(params, Scenario("constant", "full", 0.01), "model-based", control_rate_hz=rate),
        progress=False,
    )  # compile
    walls, cpus = [], []
    for _ in range(args.repeats):
        t0, c0 = time.perf_counter(), time.thread_time()
        simulate(RunSpec.of(params, sc, "model-based", control_rate_hz=rate), progress=False)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.thread_time() - c0)
    med = statistics.median(walls)
    cpu = statistics.median(cpus)
    n = 20 * rate
    print(f"scenario: paper Section 7, model-based, full compensation, constant 300 N, 20 s, {rate:g} Hz "
          f"({int(n)} control periods)")
    print(f"compiled loop: wall {med:.2f} s median of {args.repeats} ({', '.join(f'{w:.2f}' for w in walls)}); "
          f"{med / n * 1e9:.0f} ns per control period; its thread's CPU {cpu:.2f} s "
          f"({cpu / n * 1e9:.0f} ns a period); target <= 1 s; load average "
          f"{os.getloadavg()[0]:.2f}")

    h = args.ivp_horizon
    short = Scenario("constant", "full", h)
    ours = simulate(
        RunSpec.of(params, short, "model-based", control_rate_hz=rate, log_rate_hz=rate),
        progress=False,
    )
    t0 = time.perf_counter()
    ours = simulate(
        RunSpec.of(params, short, "model-based", control_rate_hz=rate, log_rate_hz=rate),
        progress=False,
    )
    t_ours = time.perf_counter() - t0
    for rtol, atol in ((1e-6, 1e-9), (1e-9, 1e-12)):
        t0 = time.perf_counter()
        _ts, fs = solve_ivp_loop(params, short, rate, h, rtol, atol)
        t_ivp = time.perf_counter() - t0
        n = min(len(fs), len(ours.data))
        err = float(np.max(np.abs(fs[:n] - ours["force_N"][:n])))
        per_s_ivp = t_ivp / h
        print(f"solve_ivp RK45 rtol={rtol:g} atol={atol:g}: {t_ivp:.2f} s for {h:g} s simulated "
              f"(-> {per_s_ivp * 20:.0f} s for 20 s); max |F difference| vs exact ZOH loop {err:.2e} N over "
              f"t = 0-{h:g} s; compiled loop is {per_s_ivp / (med / 20):.0f}x faster per simulated second "
              f"(target >= 20x)")
    print(f"(compiled loop on the {h:g} s horizon itself: {t_ours * 1e3:.1f} ms incl. set-up)")


if __name__ == "__main__":
    main()
