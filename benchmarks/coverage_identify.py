"""Prints the coverage of ``bws identify``'s 95 % intervals over noise draws: the share of
draws whose interval holds the value that made the log, per parameter, against the range
a correct 95 % interval gives (binomial, 95 %), and the spread of the fitted values in
units of their reported std (1 for a correct interval).

The log: a chirp run of the lumped plant (rate_5khz gains, logged at 5 kHz, default 10 s:
50 000 rows), 1 N RMS white noise added to its measured force, a new draw per seed. Each
draw is fitted from Table 1's values (the optimum does not depend on the start where the
fit converges) on each channel set, with the reported intervals (the larger of the
white-noise and HAC std, see docs/guide/identify.md) and with the white-noise formula
alone. The log's first-row noise enters the fit's initial state (estimated with it).

Usage: .venv/bin/python benchmarks/coverage_identify.py [--draws 20] [--duration 10]
       [--fit k_l,k_s,b_s,I_Z] [--channels "force;force,angle,speed"] [--seed0 1000]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.stats import binom

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis import identify as idf
from bws_mj.cli import main
from bws_mj.params import load_params


def _draws(base: idf.Log, params, names: list[str], channels: list[str], draws: int,
           noise_n: float, seed0: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Returns (errors over the reported std, ... over the white-noise std, HAC lags, s/fit)."""
    true = np.array([getattr(getattr(params, idf.FIT_PARAMS[n].section),
                             idf.FIT_PARAMS[n].field) for n in names])
    z, zw, lags = [], [], []
    t0 = time.perf_counter()
    for seed in range(draws):
        cols = dict(base.columns)
        rng = np.random.default_rng(seed0 + seed)
        cols["force_measured_N"] = cols["force_measured_N"] + rng.normal(0.0, noise_n,
                                                                         base.t.size)
        log = idf.Log(t=base.t, columns=cols, period_s=base.period_s, run_id="bench",
                      source="bench")
        r = idf.fit(params, log, names, channels=channels)
        z.append((r.value - true) / r.std)
        zw.append((r.value - true) / r.std_white)
        lags.append(r.hac_lag)
    return np.array(z), np.array(zw), np.array(lags), (time.perf_counter() - t0) / draws


def main_(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--fit", default="k_l,k_s,b_s,I_Z")
    ap.add_argument("--channels", default="force;force,angle,speed")
    ap.add_argument("--noise", type=float, default=1.0, help="RMS force noise [N]")
    ap.add_argument("--seed0", type=int, default=1000, help="the first draw's seed")
    args = ap.parse_args(argv)
    names = args.fit.split(",")
    print(f"load average: {os.getloadavg()}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    lo_ok, hi_ok = binom.ppf(0.025, args.draws, 0.95), binom.ppf(0.975, args.draws, 0.95)
    print(f"{args.duration:g} s chirp log of the lumped plant at 5 kHz, {args.noise:g} N RMS white "
          f"force noise, {args.draws} draws; a correct 95 % interval covers "
          f"{lo_ok:.0f}..{hi_ok:.0f} of {args.draws} (binomial, 95 %)")
    params = load_params("rate_5khz")
    with tempfile.TemporaryDirectory() as tmp:
        assert main(["simulate", "--reference", "chirp", "--params", "rate_5khz", "--duration",
                     f"{args.duration:g}", "--log-rate", "5000", "--out", f"{tmp}/clean",
                     "--deterministic"]) == 0
        base = idf.read_log(f"{tmp}/clean")
    for chs in args.channels.split(";"):
        channels = chs.split(",")
        z, zw, lags, per = _draws(base, params, names, channels, args.draws, args.noise,
                                 args.seed0)
        print(f"channels {chs}: {per:.2f} s per fit, HAC lag window median {np.median(lags):g} "
              "rows")
        for label, zz in (("reported", z), ("white-noise only", zw)):
            inside = np.sum(np.abs(zz) <= 1.96, axis=0)
            print(f"  {label:>16}: " + ", ".join(
                f"{n} {k}/{args.draws} (spread {np.std(zz[:, i]):.2f} std, mean "
                f"{np.mean(zz[:, i]):+.2f})" for i, (n, k) in enumerate(zip(names, inside))))


if __name__ == "__main__":
    main_()
