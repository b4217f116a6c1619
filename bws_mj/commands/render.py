"""bws render: one closed-loop run drawn offscreen on the multibody scene, as an H.264 MP4.

Writes FILE.mp4 (H.264, yuv420p, no B-frames, +faststart: plays in browsers) and, in
FILE.d/ next to it, metrics.json (with a "render" section), timeseries.csv and run.mcap
(with the video and body transforms for Foxglove). Video time = simulation time / speed.
The OpenGL backend is EGL (hardware where a GPU driver provides it, else Mesa's software
EGL) or OSMesa; without --backend, EGL is tried first, then OSMesa.
"""

from __future__ import annotations

import argparse
import sys

from bws_mj.commands.common import (
    add_output_args,
    add_scenario_args,
    out_path,
    positive_float,
    spec_from_args,
)
from bws_mj.loop.verdict import verdict_line
from bws_mj.render import BACKENDS, RenderSettings, render_scenario


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected an integer number of pixels, got {text!r}"
        ) from None


def add_parser(sub) -> None:
    p = sub.add_parser(
        "render",
        help="render a run of the multibody model to an MP4",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_scenario_args(p, default_plant="mujoco")
    p.add_argument(
        "--out", type=out_path, required=True, metavar="FILE.mp4", help="video file to write"
    )
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default=None,
        help="OpenGL backend (default: egl, then osmesa)",
    )
    p.add_argument(
        "--fps",
        type=positive_float,
        default=RenderSettings.fps,
        help="video frame rate (default %(default)s)",
    )
    for side in ("width", "height"):
        p.add_argument(
            f"--{side}",
            type=_int,
            default=getattr(RenderSettings, side),
            metavar="PX",
            help="even (default %(default)s)",
        )
    p.add_argument(
        "--camera",
        default=None,
        metavar="NAME",
        help="a camera of the scene, or 'free' (default: the scene's first camera)",
    )
    p.add_argument(
        "--speed",
        type=positive_float,
        default=RenderSettings.speed,
        help="simulated seconds per second of video (default %(default)s)",
    )
    p.add_argument(
        "--high-quality",
        action="store_true",
        help="shadows, reflections and 4x multisampling (about 10x slower in software GL)",
    )
    p.add_argument("--no-mcap", action="store_true", help="do not write FILE.d/run.mcap")
    add_output_args(p, what="render (FILE.mp4 and FILE.d/)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    settings = RenderSettings(
        width=args.width,
        height=args.height,
        fps=args.fps,
        speed=args.speed,
        camera=args.camera,
        backend=args.backend,
        high_quality=args.high_quality,
    )
    result, stats = render_scenario(
        spec_from_args(args, mcap=not args.no_mcap),
        out_mp4=args.out,
        settings=settings,
        argv=args.argv,
        overwrite=args.overwrite,
    )
    m = result.metrics
    print(
        f"{m['ended']}, verdict {m['verdict']}: {m['controller']} on {m['plant']}, "
        f"{m['simulated_s']:.3f} s at "
        f"{m['control_rate_hz']:g} Hz (wall {m['wall_time_s']:.2f} s); "
        f"video {stats['frames']} frames "
        f"{stats['width_px']}x{stats['height_px']} at {stats['fps']:g} fps, "
        f"{stats['video_duration_s']:.3f} s, {stats['frames_per_s']:.1f} frames/s "
        f"({stats['backend']}: {stats['gl_renderer']}) -> {args.out} (+ {stats['sidecar_dir']})"
    )
    if m["verdict"] != "ok":
        print(f"bws render: {verdict_line(m)}", file=sys.stderr)
    if not m["stable"]:
        print(f"bws render: {m['message']}", file=sys.stderr)
        return 3
    if m["ended"] == "interrupted" or stats["ended"] == "interrupted":
        return 130
    return 0
