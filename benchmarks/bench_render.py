"""Benchmarks `bws render`: frames per second of render plus encode, and where time goes.

Runs the whole pipeline of ``bws render`` (simulation, render worker, overlay, H.264,
MCAP video and transforms, side files) ``--repeat`` times and prints the medians:

- frames/s of the render phase (drawing, overlay, encoding, MCAP; target >= 20 at 640x480);
- the share of the total wall time spent in the simulation, the render phase, and the rest
  (worker start, side files);
- per frame [ms]: drawing (in the worker, overlapped with the parent's work), the parent's
  wait for a drawn frame, overlay, encoding, MCAP logging.

Usage: python benchmarks/bench_render.py [--plant mujoco|lumped] [--backend egl|osmesa]
[--width 640 --height 480 --fps 30 --duration 10 --repeat 3] [--no-mcap] [--high-quality]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from bws_mj.params import ParamSet
from bws_mj.render import RenderSettings, render_scenario
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario

#: Gains stable at a few kHz (minimum stable rate about 1.46 kHz): a cheap simulation.
LOW_GAINS = {"gains": {"k_da": 0.05, "k_dp": 0.01}}
CONTROL_RATE_HZ = 5000.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--plant", default=None, help="default: mujoco if built, else lumped")
    ap.add_argument("--backend", default=None)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--high-quality", action="store_true")
    ap.add_argument("--no-mcap", action="store_true")
    args = ap.parse_args(argv)
    plant = args.plant
    if plant is None:
        import importlib.util

        plant = "mujoco" if importlib.util.find_spec("mujoco") else "lumped"
    params = ParamSet().replace(LOW_GAINS)
    scenario = Scenario("constant", "partial", args.duration)
    settings = RenderSettings(
        width=args.width,
        height=args.height,
        fps=args.fps,
        backend=args.backend,
        high_quality=args.high_quality,
    )
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            t0 = time.perf_counter()
            _, st = render_scenario(
                RunSpec.of(params, scenario, "model-based", plant=plant,
                           control_rate_hz=CONTROL_RATE_HZ, mcap=not args.no_mcap),
                out_mp4=Path(tmp) / f"v{k}.mp4",
                settings=settings,
                progress=False,
            )
            total = time.perf_counter() - t0
            n = st["frames"]
            runs.append(
                {
                    "total_s": total,
                    "sim_s": st["simulation_wall_s"],
                    "render_s": st["render_wall_s"],
                    "fps": st["frames_per_s"],
                    "frames": n,
                    **{
                        k2: 1e3 * st[k2] / n
                        for k2 in ("draw_s", "wait_s", "overlay_s", "encode_s", "mcap_s")
                    },
                }
            )
            print(
                f"run {k + 1}: {n} frames, {st['frames_per_s']:.1f} frames/s, total {total:.2f} s",
                file=sys.stderr,
            )
    med = {key: statistics.median(r[key] for r in runs) for key in runs[0]}
    other = med["total_s"] - med["sim_s"] - med["render_s"]
    print(
        f"bws render benchmark: {plant} plant at {CONTROL_RATE_HZ:g} Hz, {args.duration:g} s, "
        f"{args.width}x{args.height} at {args.fps:g} fps, backend {st['backend']} "
        f"({st['gl_renderer']}), quality {'high' if args.high_quality else 'fast'}, "
        f"MCAP {'off' if args.no_mcap else 'on'}; medians of {args.repeat} runs"
    )
    print(
        f"  render + encode: {med['fps']:.1f} frames/s (target >= 20)  "
        f"[{'met' if med['fps'] >= 20 else 'NOT met'}]"
    )
    print(
        f"  wall {med['total_s']:.2f} s: simulation {med['sim_s']:.2f} s "
        f"({100 * med['sim_s'] / med['total_s']:.0f} %), render phase {med['render_s']:.2f} s "
        f"({100 * med['render_s'] / med['total_s']:.0f} %), worker start + side files "
        f"{other:.2f} s ({100 * other / med['total_s']:.0f} %)"
    )
    print(
        f"  per frame [ms]: drawing {med['draw_s']:.1f} (worker, overlapped), "
        f"waiting for it {med['wait_s']:.1f}, overlay {med['overlay_s']:.1f}, "
        f"encoding {med['encode_s']:.1f}, MCAP {med['mcap_s']:.1f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
