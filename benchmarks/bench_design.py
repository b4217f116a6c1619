"""Prints the figures of ``bws design`` and the lqg controller.

1. Wall and CPU time of ``bws design --controller lqg`` and ``--controller cascade`` (the
   search, the judging, the 20 s check, the plots) at 1 kHz with one period of delay
   (target <= 30 s on the 2-core machine).
2. Closed-loop speed of the lqg kernel on the MuJoCo plant against the model-based one:
   control steps per second of the same scenario (constant 300 N, partial compensation,
   1 kHz, the tendon rope), alternated, median of ``--repeats`` (target ratio >= 0.95).
3. The issue's lumped targets for the shipped lqg sets (analysis.drive_sim: the torque
   delay, the 3.8 N m servo, partial compensation, 300 N, max |force error| over 5-20 s).
4. Every shipped gain set re-judged by the margins over the rope 0.5-2x, without and with
   one period of delay.

Usage: .venv/bin/python benchmarks/bench_design.py [--repeats 3] [--duration 10] [--skip-design]
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from analysis import drive_design as dd
from analysis.drive_sim import simulate_drive
from bws_mj.loop import simulate
from bws_mj.params import load_params, shipped_gainsets
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from controllers import make_controller

ROOT = Path(__file__).resolve().parents[1]


def design_time() -> None:
    import json

    for c in ("lqg", "cascade"):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "bws_mj.cli", "design", "--controller", c,
                                "--control-rate", "1000", "--out", f"{tmp}/d"], cwd=ROOT,
                               capture_output=True, text=True, check=False)
            wall = time.perf_counter() - t0
            rep = json.loads(Path(f"{tmp}/d/design.json").read_text()) if r.returncode == 0 else {}
        own = rep.get("elapsed_s", math.nan)
        print(f"1. bws design --controller {c} --control-rate 1000: exit {r.returncode}, "
              f"{wall:.1f} s wall (command's own {own:.1f} s; target <= 30 s)")


def closed_loop_speed(repeats: int, duration: float) -> None:
    runs: dict[str, list[float]] = {"lqg": [], "model-based": []}
    for c, gs in (("lqg", "lqg_1khz"), ("model-based", "rate_1khz_paper_structure")):
        simulate(
            RunSpec.of(load_params(gs), Scenario("constant", "partial", 0.05), c, plant="mujoco",
                       control_rate_hz=1000.0),
            progress=False,
        )  # warm-up: the loop's compilation
    for _ in range(repeats):
        for c, gs in (("lqg", "lqg_1khz"), ("model-based", "rate_1khz_paper_structure")):
            p = load_params(gs)
            res = simulate(
                RunSpec.of(p, Scenario("constant", "partial", duration), c, plant="mujoco",
                           control_rate_hz=1000.0),
                progress=False,
            )
            runs[c].append(res.metrics["control_steps"] / res.metrics["wall_time_s"])
    a, b = statistics.median(runs["lqg"]), statistics.median(runs["model-based"])
    print(f"2. MuJoCo closed loop, 1 kHz, {duration:g} s, median of {repeats}: lqg {a:.0f} "
          f"steps/s, model-based {b:.0f} steps/s, ratio {a / b:.3f} (target >= 0.95)")


def lumped_targets() -> None:
    print("3. lumped plant, one period of delay, 3.8 N m servo, 300 N, partial, 5-20 s:")
    for gs, rate, noise, target in (("lqg_1khz", 1000.0, 0.0, 3.0), ("lqg_500hz", 500.0, 0.0, 6.0),
                                    ("lqg_1khz", 1000.0, 1.0, 4.0), ("lqg_2khz", 2000.0, 0.0, 3.0)):
        p = load_params(gs)
        c = make_controller("lqg", p, 1.0 / rate)
        r = simulate_drive(p, c, rate, delay_periods=1, force_noise_n=noise, torque_limit_nm=3.8)
        ok = "met" if r["max_force_error_n"] <= target else "NOT met"
        print(f"   {gs} force noise {noise:g} N RMS: max {r['max_force_error_n']:.3f} N "
              f"(target <= {target:g} N: {ok}), peak torque after the start "
              f"{r['peak_torque_nm']:.3f} N m")


def rejudge_all() -> None:
    print("4. shipped sets judged by margins (rope 0.5-2x; GM = least of up/down):")
    print("| set | controller | rate [Hz] | delay | GM [dB] | PM [deg] | delay margin [periods] "
          "| modulus | radius | met |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in sorted(shipped_gainsets()):
        p = load_params(name)
        c = p.design.controllers[0]
        for n in (0, 1):
            ms, fails = dd.rejudge(p, delay_periods=n)
            w = dd.lm.worst(ms)
            gm = min(w["gain_margin_up_db"], w["gain_margin_down_db"])
            unstable = w["radius"] >= 1

            def f(v: float, s: str = ".2f", unstable: bool = unstable) -> str:
                if unstable:
                    return "-"
                return "inf" if not math.isfinite(v) else f"{v:{s}}"
            print(f"| {name} | {c} | {p.design.control_rate_hz:g} | {n} | {f(gm)} | "
                  f"{f(w['phase_margin_deg'], '.1f')} | {f(w['delay_margin_periods'])} | "
                  f"{f(w['modulus_margin'], '.3f')} | {w['radius']:.4f} | "
                  f"{'yes' if not fails else 'no'} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--skip-design", action="store_true")
    a = ap.parse_args()
    if not a.skip_design:
        design_time()
    closed_loop_speed(a.repeats, a.duration)
    lumped_targets()
    rejudge_all()


if __name__ == "__main__":
    main()
