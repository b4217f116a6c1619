"""Benchmark: two checkouts of bws-mj side by side (before and after a change), alternating.

Runs the same timing probe in each tree, one after the other, ``--repeats`` times, and
prints the medians and their ratio (after / before), so that both see the same machine
load. The probes use only the public API both trees share:

- ``lumped``: the 20 s paper scenario (model-based, full compensation, constant 300 N) on
  the lumped plant at 500 kHz (10 M control periods), wall time and the run's thread CPU
  time [s] (CPU time is steadier on a machine shared with other work);
- ``adaptive``: the same with the adaptive controller (the paper's law (A11));
- ``mujoco``: closed-loop steps per second on the MuJoCo plant (Table 1 gains at 500 kHz,
  one physics step per period, 200k steps) against raw ``mj_step`` steps per second of the
  same model, five pairs interleaved in one process, by process CPU time (wall time on this
  shared machine varies by 2x between runs); medians, and the median of the pair ratios;
- ``sectioned``: the sectioned rope with every rope effect (fibre law, turning pulleys with
  bearing friction, capstan slip, length-dependent stiffness, rope mass, permanent
  elongation, rope damping) in the closed loop of the ``rate_2khz_rope`` gain set at 2 kHz
  (10 physics substeps a period), a 4 s run three times in one process: the median process
  CPU time [s] and physics steps per second by it.

    python benchmarks/side_by_side.py --before /tmp/base --after . [--repeats 5]

Each tree is imported from its own directory (PYTHONPATH) with its own interpreter
(``TREE/.venv/bin/python`` unless ``--python-before/--python-after`` say otherwise).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

PROBE = r'''
import json, sys, time
import numpy as np
import mujoco
from bws_mj.loop import simulate
from bws_mj.params import ParamSet
from bws_mj.scenarios import Scenario
try:  # the one run description (RunSpec) first; a tree from before it: the keyword arguments
    from bws_mj.runspec import RunSpec

    def run(p, sc, ctl, **kw):
        return simulate(RunSpec.of(p, sc, ctl, **kw), progress=False)
except ImportError:
    def run(p, sc, ctl, **kw):
        return simulate(p, sc, ctl, progress=False, **kw)
try:
    from bws_mj.plants.mujoco.plant import MujocoPlant
except ImportError:  # a checkout from before the plants/ layout
    from bws_mj.mujoco_plant import MujocoPlant
which = sys.argv[1]
p = ParamSet()
if which in ("lumped", "adaptive"):
    ctl = "model-based" if which == "lumped" else "adaptive"
    run(p, Scenario("constant", "full", 0.01), ctl, control_rate_hz=500e3)
    t0, c0 = time.perf_counter(), time.thread_time()
    run(p, Scenario("constant", "full", 20.0), ctl, control_rate_hz=500e3)
    print(json.dumps({f"{which}_wall_s": time.perf_counter() - t0,
                      f"{which}_cpu_s": time.thread_time() - c0}))
elif which == "sectioned":
    import statistics
    from bws_mj.params import load_params
    gs = load_params("rate_2khz_rope")
    opts = dict(rope="sectioned", rope_law="fibre", pulley_inertia=True, bearing_friction=True,
                capstan_slip=True, length_stiffness=True, rope_mass=True,
                permanent_elongation=True, rope_damping=True)
    def go(duration_s):
        return run(gs, Scenario("constant", "full", duration_s), "model-based",
                   plant="mujoco", control_rate_hz=2000.0, plant_options=opts)
    go(0.01)
    cpu = []
    for _ in range(3):
        c0 = time.process_time()
        r = go(4.0)
        cpu.append(time.process_time() - c0)
    assert r.metrics["ended"] == "completed", r.metrics["ended"]
    steps = 4.0 * 2000.0 * MujocoPlant(gs, 1 / 2000.0, **opts).substeps
    print(json.dumps({"sectioned_cpu_s": statistics.median(cpu),
                      "sectioned_steps_per_s": steps / statistics.median(cpu)}))
else:
    import statistics
    n = 200_000
    run(p, Scenario("constant", "full", 0.004), "model-based", plant="mujoco",
        control_rate_hz=500e3)
    closed, raw = [], []
    for _ in range(5):  # closed loop and raw mj_step interleaved, by process CPU time
        c0 = time.process_time()
        run(p, Scenario("constant", "full", n / 500e3), "model-based", plant="mujoco",
            control_rate_hz=500e3)
        closed.append(n / (time.process_time() - c0))
        plant = MujocoPlant(p, 1 / 500e3)
        plant.reset(np.zeros(3))
        plant.data.ctrl[plant.model.actuator("servo").id] = 0.5
        c0 = time.process_time()
        mujoco.mj_step(plant.model, plant.data, nstep=n)
        raw.append(n / (time.process_time() - c0))
    print(json.dumps({"closed_steps_per_s": statistics.median(closed),
                      "raw_steps_per_s": statistics.median(raw),
                      "ratio": statistics.median(c / r for c, r in zip(closed, raw))}))
'''


def probe(tree: Path, python: str, which: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([python, "-c", PROBE, which], cwd=tree, env=env, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, required=True, help="checkout before the change")
    ap.add_argument("--after", type=Path, default=Path("."), help="checkout after the change")
    ap.add_argument("--python-before", default=None)
    ap.add_argument("--python-after", default=None)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--probes", default="lumped,mujoco",
                    help="comma-separated: lumped, adaptive, mujoco, sectioned")
    args = ap.parse_args(argv)
    trees = {"before": args.before.resolve(), "after": args.after.resolve()}
    pythons = {k: (getattr(args, f"python_{k}") or str(v / ".venv" / "bin" / "python"))
               for k, v in trees.items()}
    for which in args.probes.split(","):
        runs: dict[str, list[dict]] = {"before": [], "after": []}
        for _ in range(args.repeats):
            for k in ("before", "after"):
                runs[k].append(probe(trees[k], pythons[k], which))
        keys = list(runs["before"][0])
        for key in keys:
            med = {k: statistics.median(r[key] for r in runs[k]) for k in runs}
            vals = {k: ", ".join(f"{r[key]:.4g}" for r in runs[k]) for k in runs}
            ratio = med["after"] / med["before"]
            print(f"{which:9s} {key:21s} before {med['before']:.4g} ({vals['before']}) | after "
                  f"{med['after']:.4g} ({vals['after']}) | after/before {ratio:.3f}"
                  f" | median of {args.repeats}, alternating")
        sys.stdout.flush()
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"load average (1, 5, 15 min) at the end: {load}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
