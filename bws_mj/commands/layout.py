"""bws layout: writes the Foxglove layout of a run (bws-review.json) to a file.

    bws layout --out FILE            every panel bws can fill (the shipped layout)
    bws layout RUN --out FILE        fitted to a run: RUN is its run.mcap (or the folder
                                     holding it); only the panels whose topics the file
                                     holds, in each plot only the fields it declares

Import it in Foxglove (Layouts > Import from file) and open a run's MCAP file: the 3D device,
the video of a render, the events, the running and the final metrics, and plots of the rope
force against the set force, the force error, the torque, the motor angle and its
reference, the trolleys, the torso, s_a, s_p, the section tensions and the adaptive
estimates. Every run.mcap also carries a layout fitted to its channels as the attachment
bws-review.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from types import SimpleNamespace

from bws_mj.commands.common import out_path
from bws_mj.errors import BwsError


def add_parser(sub) -> None:
    p = sub.add_parser("layout", help="write the Foxglove layout of a run (bws-review.json)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_file", nargs="?", type=Path, default=None, metavar="RUN",
                   help="a run's run.mcap, or the folder holding it: fit the layout to it "
                        "(default: every panel)")
    p.add_argument("--out", type=out_path, required=True, metavar="FILE",
                   help="the layout file to write, e.g. bws-review.json (a new file, or one "
                        "to replace; not a directory)")
    p.set_defaults(run=run)


def _mcap_of(run_arg: Path) -> Path:
    path = run_arg / "run.mcap" if run_arg.is_dir() else run_arg
    if not path.is_file():
        where = (f"the folder {str(run_arg)!r} holds no run.mcap" if run_arg.is_dir()
                 else f"{str(run_arg)!r} does not exist")
        raise BwsError(f"RUN: {where}; valid: a run's run.mcap (bws simulate --out DIR writes "
                       "DIR/run.mcap) or its folder")
    return path


def _scale(info) -> str:
    """Returns the 3D scene's colour scale recorded in a file's parameters ("" without)."""
    # Here, not at the top: bws --help imports this module (the MCAP writer).
    from bws_mj.mcap.scene3d import tension_scale_text

    values = info.metadata.get("bws.parameters", {})
    try:
        slack = float(json.loads(values["safety.slack_force_n"]))
        red = float(json.loads(values["review.tension_red_n"]))
    except (KeyError, TypeError, ValueError):
        return ""
    return tension_scale_text(SimpleNamespace(safety=SimpleNamespace(slack_force_n=slack),
                                              review=SimpleNamespace(tension_red_n=red)))


def run(args: argparse.Namespace) -> int:
    # Here, not at the top: bws --help imports this module (the MCAP writer).
    from bws_mj.mcap import layout_text

    out: Path = args.out
    if out.is_dir():
        raise BwsError(f"--out {str(out)!r} is a directory; valid: a file name such as "
                       f"{str(out / 'bws-review.json')!r}")
    if not out.parent.is_dir():
        raise BwsError(f"--out {str(out)!r}: the folder {str(out.parent)!r} does not exist; "
                       "valid: a file in an existing folder")
    what = "the Foxglove layout"
    text = layout_text()
    if args.run_file is not None:
        # Here, not at the top: bws --help imports this module (the MCAP writer).
        from bws_mj.mcap import read_info
        from bws_mj.mcap.layout import file_fields, fit_layout, layout_json

        path = _mcap_of(args.run_file)
        fields = file_fields(path)
        layout = fit_layout(fields, scale=_scale(read_info(path, recover=True)))
        text = layout_json(layout)
        what = f"the Foxglove layout of {path} ({len(layout['configById'])} panels)"
    try:
        out.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise BwsError(f"cannot write --out {str(out)!r}: {exc.strerror}") from None
    print(f"wrote {what} to {out} (Foxglove: Layouts > Import from file)")
    return 0
