"""Benchmark of the stability analysis: sampled map, bisection, gain-set evaluation.

Run: .venv/bin/python benchmarks/bench_stability.py [--repeat N]; prints medians [s].
"""

from __future__ import annotations

import argparse
import statistics
import time


def _median(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    """Runs the benchmark and prints one line per case."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    from analysis import gain_design as gd
    from bws_mj import stability as st
    from bws_mj.params import ParamSet

    p = ParamSet()
    st.sampled_map(p, "model-based", 5e5)  # compile
    cases = {
        "sampled_map (Table 1, 500 kHz)": lambda: st.sampled_map(p, "model-based", 5e5),
        "minimum_stable_rate_hz (Table 1)": lambda: st.minimum_stable_rate_hz(p),
        "continuous_matrix + eigvals": lambda: st.continuous_eigenvalues(p),
        "evaluate rate_2khz (8 s lumped, no sigmoid)": lambda: gd.evaluate(gd.load_gainset("rate_2khz"), sigmoid=False),
        "evaluate rate_1khz (force-integral, Python step)": lambda: gd.evaluate(gd.load_gainset("rate_1khz"), sigmoid=False),
    }
    for name, fn in cases.items():
        print(f"{name}: median {_median(fn, args.repeat):.4f} s over {args.repeat}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
