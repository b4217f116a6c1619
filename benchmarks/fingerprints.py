"""Prints the sha256 of the outputs a refactor must keep equal (run from a checkout's root).

    .venv/bin/python benchmarks/fingerprints.py [--only reproduce,sets,stability] [--sets A,B]

- reproduce: every figure (PNG) and every timeseries.csv of `bws reproduce --deterministic
  --no-mcap` (20 s, the paper's six runs);
- sets: each shipped gain set's timeseries.csv of an 8 s MuJoCo run with the set's design
  controller (`bws simulate --plant mujoco --params NAME --controller C --duration 8`);
- stability: the stability table (`bws stability --gainsets --no-plots`: stability.md and
  the JSON without wall times).

Lines: `<part>/<file> <sha256>`: run it before and after a change and diff the two outputs
(docs/measurements.md, "Output fingerprints", lists those of the last refactor). It runs the
tree's own code (PYTHONPATH), not the copy `make install` last put in .venv.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path.cwd()
# The tree's own code (PYTHONPATH), not the copy `make install` last put in .venv.
BWS = [sys.executable, "-c", "import sys; from bws_mj.cli import console; sys.exit(console())"]
ENV = {**__import__("os").environ, "PYTHONPATH": str(ROOT)}


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run(args: list[str]) -> int:
    p = subprocess.run(BWS + args, capture_output=True, text=True, env=ENV, cwd=ROOT,
                       check=False)
    if p.returncode not in (0, 3):
        print(f"# {' '.join(args)}: exit {p.returncode}\n# {p.stderr.strip()[-400:]}", flush=True)
    return p.returncode


def reproduce(tmp: Path) -> None:
    out = tmp / "reproduce"
    run(["reproduce", "--out", str(out), "--deterministic", "--no-mcap"])
    for f in sorted(out.rglob("*")):
        if f.suffix in (".png", ".csv") and f.is_file():
            print(f"reproduce/{f.relative_to(out)} {sha(f)}", flush=True)


def design_controller(name: str) -> str:
    cfg = tomllib.loads((ROOT / "bws_mj" / "gainsets" / f"{name}.toml").read_text())
    return cfg.get("design", {}).get("controller", ["model-based"])[0]


def sets(tmp: Path, names: list[str]) -> None:
    for name in names:
        out = tmp / "sets" / name
        rc = run(["simulate", "--plant", "mujoco", "--params", name, "--controller",
                  design_controller(name), "--duration", "8", "--out", str(out), "--no-mcap",
                  "--deterministic"])
        f = out / "timeseries.csv"
        print(f"sets/{name} {sha(f) if f.exists() else 'MISSING'} exit={rc}", flush=True)


def stability(tmp: Path) -> None:
    out = tmp / "stability"
    run(["stability", "--gainsets", "--no-plots", "--out", str(out)])
    for f in sorted(out.rglob("*")):
        if f.suffix == ".md":
            print(f"stability/{f.relative_to(out)} {sha(f)}", flush=True)
        elif f.suffix == ".json":
            data = json.loads(f.read_text())

            def strip(o):
                if isinstance(o, dict):
                    return {k: strip(v) for k, v in o.items()
                            if not any(w in k for w in ("wall", "elapsed", "created", "time_s"))}
                if isinstance(o, list):
                    return [strip(v) for v in o]
                return o

            text = json.dumps(strip(data), sort_keys=True).encode()
            print(f"stability/{f.relative_to(out)} {hashlib.sha256(text).hexdigest()}",
                  flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", default="reproduce,sets,stability")
    ap.add_argument("--sets", default="", help="comma-separated gain sets (default: all)")
    a = ap.parse_args()
    parts = a.only.split(",")
    names = a.sets.split(",") if a.sets else sorted(
        p.stem for p in (ROOT / "bws_mj" / "gainsets").glob("*.toml"))
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if "reproduce" in parts:
            reproduce(tmp)
        if "sets" in parts:
            sets(tmp, names)
        if "stability" in parts:
            stability(tmp)


if __name__ == "__main__":
    sys.exit(main())
