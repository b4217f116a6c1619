"""bws viewer: dm_control's interactive viewer on the BWS environment, a controller as policy.

Opens a window (it needs a display: without one it exits 2 and points to `bws render`,
which writes the same scene to an MP4 offscreen). The bare model also opens in MuJoCo's own
viewer: `python -m mujoco.viewer --mjcf mjcf/scene.xml`.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from bws_mj.commands.common import nonnegative_int, positive_float
from bws_mj.errors import BackendError, ScenarioError
from bws_mj.scenarios import COMPENSATIONS
from controllers import names

#: Environment variables through which a window system is reached.
DISPLAY_VARIABLES = ("DISPLAY", "WAYLAND_DISPLAY")


def add_parser(sub) -> None:
    p = sub.add_parser("viewer", help="interactive viewer on the dm_control environment",
                       description=__doc__)
    p.add_argument("--task", choices=("hold_force", "sigmoid_profile", "legs_give_way"),
                   default="hold_force", help="(default %(default)s)")
    p.add_argument("--controller", default="model-based", metavar="NAME",
                   help="a registered controller driving the device, or 'none' for zero torque "
                        "(default %(default)s)")
    p.add_argument("--params", type=Path, default=Path("rate_2khz"), metavar="FILE",
                   help="TOML overrides or a shipped gain set (default %(default)s)")
    p.add_argument("--control-rate", type=positive_float, default=2000.0, metavar="HZ",
                   help="control rate of the environment [Hz] (default %(default)s)")
    p.add_argument("--compensation", choices=COMPENSATIONS, default=None,
                   help="compensation variant (default: the task's)")
    p.add_argument("--seed", type=nonnegative_int, default=None, metavar="N",
                   help="force-noise seed of every episode (default: drawn per episode)")
    p.set_defaults(run=run)


def has_display() -> bool:
    """Returns whether a window can be opened (a display server is named; macOS and Windows
    always have one)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return any(os.environ.get(v) for v in DISPLAY_VARIABLES)


def run(args: argparse.Namespace) -> int:
    if not has_display():
        raise BackendError(
            "no display: the interactive viewer needs a window system (DISPLAY or "
            "WAYLAND_DISPLAY is unset). Use `bws render --plant mujoco ... --out FILE.mp4` "
            "to render the run offscreen instead"
        )
    # Here, not at the top: it loads mujoco, scipy and dm_control, which importing this module
    # does not.
    from bws_mj import suite

    if args.controller != "none" and args.controller not in names():
        raise ScenarioError(
            f"unknown controller {args.controller!r}; valid: none, {', '.join(names())}")

    def load():
        return suite.load(args.task, params=args.params, control_rate_hz=args.control_rate,
                          compensation=args.compensation, seed=args.seed)

    env = load()  # bad parameters fail here, before a window opens
    policy = None if args.controller == "none" else suite.controller_policy(env, args.controller)
    try:
        # Here, not at the top: dm_control's viewer: needs a display, only for bws viewer.
        from dm_control import viewer
    except Exception as exc:  # noqa: BLE001 - a GL library failing to load is the set-up's fault
        raise BackendError(f"the dm_control viewer cannot start ({exc}); use `bws render` "
                           "to render offscreen") from None
    try:
        viewer.launch(lambda: env, policy=policy)
    except Exception as exc:  # noqa: BLE001 - GLFW raises its own errors without a display
        raise BackendError(f"the viewer could not open a window ({exc}); use `bws render` "
                           "to render offscreen") from None
    return 0
