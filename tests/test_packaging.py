"""The installed package (not the source tree) finds its data files and commands."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = """
import json, os, sys
from pathlib import Path
import bws_mj, bws_mj.cli
from bws_mj.mjcf_build import asset_path
from bws_mj.params import shipped_gainsets
print(json.dumps({
    "package": bws_mj.__file__,
    "scene": asset_path("scene.xml"), "device": asset_path("bws.xml"),
    "scene_exists": Path(asset_path("scene.xml")).is_file(),
    "gainsets": sorted(shipped_gainsets()),
    "commands": sorted(bws_mj.cli.build_parser()._subparsers._group_actions[0].choices),
}))
"""


def test_installed_package_finds_mjcf_gainsets_and_every_command(tmp_path):
    # Run away from the source tree so that the installed package is the one imported.
    r = subprocess.run([sys.executable, "-c", SCRIPT], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120, env={"PATH": "/usr/bin:/bin", "MUJOCO_GL": "egl"})
    assert r.returncode == 0, r.stderr
    import json

    info = json.loads(r.stdout.strip().splitlines()[-1])
    assert info["scene_exists"], info
    assert {"rate_1khz", "rate_2khz", "rate_5khz"} <= set(info["gainsets"])
    assert {"simulate", "reproduce", "validate", "render", "stability", "inspect", "export",
            "params"} <= set(info["commands"])
