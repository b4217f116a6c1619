"""Prints the time of ``bws identify`` on a 10 s chirp log (target <= 60 s on the 2-core
machine), and the accuracy and interval coverage of the fit.

1. A 10 s chirp log of the lumped plant (rate_5khz gains, logged at 5 kHz: 50 000 rows),
   1 N RMS white noise added to the measured force (seeded).
2. ``bws identify`` of k_l, k_s, b_s, I_Z, b_Z, m_w from start values 15-40 % off, whole
   command (reading, fitting, report and plots): wall and process CPU time.
3. With ``--seeds N``: N noise draws fitted (force channel and all channels), the share of
   draws whose 95 % interval holds the true value, per parameter.

On the shared 2-core machine, OpenBLAS's threads contend in scipy's trust-region SVD of the
(3 x 50 000) x 10 Jacobian: 2026-12-24, load 7-8, wall 33.5 s (CPU 17.2 s) with the default
threads, 5.05 s (CPU 3.38 s) with OPENBLAS_NUM_THREADS=1 (before the initial state was
fitted: 11.7 s and 3.97 s).

Usage: .venv/bin/python benchmarks/bench_identify.py [--seeds 0]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from analysis import identify as idf
from bws_mj.cli import main
from bws_mj.params import ParamSet, load_params

NAMES = ["k_l", "k_s", "b_s", "I_Z", "b_Z", "m_w"]
START = {"rope_stiffness_n_per_m": 7.0e5, "spring_stiffness_n_per_m": 1.2e5,
         "spring_damping_ns_per_m": 200.0, "rotor_inertia_kgm2": 2.5e-4,
         "motor_damping_nms": 1e-3, "trolley2_mass_kg": 9.0}


def _noisy(clean: Path, dst: Path, seed: int) -> None:
    dst.mkdir()
    (dst / "metrics.json").write_text((clean / "metrics.json").read_text())
    lines = (clean / "timeseries.csv").read_text().splitlines()
    j = lines[0].split(",").index("force_measured_N")
    rng = np.random.default_rng(seed)
    out = [lines[0]]
    for line in lines[1:]:
        f = line.split(",")
        f[j] = repr(float(f[j]) + rng.normal(0.0, 1.0))
        out.append(",".join(f))
    (dst / "timeseries.csv").write_text("\n".join(out) + "\n")


def main_(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=0)
    args = ap.parse_args(argv)
    print(f"load average: {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        assert main(["simulate", "--reference", "chirp", "--params", "rate_5khz", "--duration",
                     "10", "--log-rate", "5000", "--out", str(root / "clean")]) == 0
        _noisy(root / "clean", root / "noisy", 1)
        start = root / "start.toml"
        start.write_text("[device]\n" + "".join(f"{k} = {v}\n" for k, v in START.items()))
        t0, c0 = time.perf_counter(), time.process_time()
        code = main(["identify", str(root / "noisy"), "--params", str(start), "--fit",
                     ",".join(NAMES), "--out", str(root / "id")])
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        rep = json.loads((root / "id" / "identify.json").read_text())
        print(f"bws identify, 10 s chirp log (50000 rows), {len(NAMES)} parameters: exit {code}, "
              f"wall {wall:.2f} s, CPU {cpu:.2f} s (target wall <= 60 s); "
              f"{rep['evaluations']} evaluations")
        true = ParamSet().device
        for n in NAMES:
            r = rep["parameters"][n]
            v = getattr(true, r["field"])
            inside = r["ci95"][0] <= v <= r["ci95"][1]
            print(f"  {n}: {r['value']:.6g} {r['unit']} (true {v:g}), error "
                  f"{(r['value'] - v) / v:+.3%}, 95 % +-{1.96 * r['std'] / v:.3%}, "
                  f"true inside: {inside}")
        if args.seeds:
            base = idf.read_log(root / "clean")
            p0 = load_params(start)
            v = np.array([getattr(true, idf.FIT_PARAMS[n].field) for n in NAMES])
            for channels in (["force"], ["force", "angle", "speed"]):
                inside = np.zeros(len(NAMES))
                for seed in range(args.seeds):
                    cols = dict(base.columns)
                    rng = np.random.default_rng(1000 + seed)
                    cols["force_measured_N"] = cols["force_measured_N"] + rng.normal(
                        0.0, 1.0, base.t.size)
                    log = idf.Log(t=base.t, columns=cols, period_s=base.period_s, run_id="b",
                                  source="b")
                    r = idf.fit(p0, log, NAMES, channels=channels)
                    lo, hi = r.interval()
                    inside += (lo <= v) & (v <= hi)
                print(f"coverage of the 95 % intervals over {args.seeds} draws, channels "
                      f"{','.join(channels)}: " + ", ".join(
                          f"{n} {k / args.seeds:.0%}" for n, k in zip(NAMES, inside)))


if __name__ == "__main__":
    main_()
