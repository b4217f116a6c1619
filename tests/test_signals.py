"""Signals at random moments: SIGINT, SIGTERM or SIGHUP, once or twice in quick succession,
before, during or after the loop of a real `bws simulate` process (50 seeded trials).

Each trial must leave either nothing (a signal during start-up) or a complete run directory
whose every file belongs to the run and says how it ended; the exit code is the first
signal's (130 / 143 / 129), or 0 where the process had finished; never a traceback.
(The first ~0.05 s of a process, several times that on a loaded machine, are Python's own
start-up, before bws installs its handler: a signal then has Python's default effect. The
trials begin at 0.5 s, where a CI run once met a SIGTERM at 0.12 s before the handler.)
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from bws_mj.interrupts import EXIT_CODES
from bws_mj.mcap import read_info
from bws_mj.rundir import verify_manifest

ROOT = Path(__file__).resolve().parents[1]
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
TRIALS = 50
FILES = ["manifest.json", "metrics.json", "run.mcap", "timeseries.csv"]


def _trial(out: Path, seed: int) -> str:
    """Runs one trial; returns "" if it kept the promise, else what went wrong."""
    rng = random.Random(seed)
    plant = "mujoco" if seed % 3 == 0 else "lumped"
    delay = rng.uniform(0.5, 2.8 if plant == "mujoco" else 2.0)
    sigs = [rng.choice(SIGNALS) for _ in range(rng.choice((1, 2)))]
    gap = rng.uniform(0.0, 0.05)
    what = f"trial {seed}: {plant}, {[s.name for s in sigs]} at {delay:.3f} s, gap {gap:.3f} s"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"}
    child = subprocess.Popen(
        [sys.executable, "-m", "bws_mj.cli", "simulate", "--params", "rate_2khz", "--plant", plant,
         "--duration", "1", "--out", str(out)],
        # No preexec_fn: trials start from two threads, and a fork that runs Python code in
        # the child can deadlock on a lock another thread held (bws installs its own handler,
        # SIGINT ignored by a shell without job control or not).
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
    )
    time.sleep(delay)
    for i, sig in enumerate(sigs):
        if i:
            time.sleep(gap)
        if child.poll() is None:
            child.send_signal(sig)
    try:
        _, err = child.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        child.kill()
        return f"{what}: did not stop"
    if "Traceback" in err:
        return f"{what}: traceback\n{err}"
    rc = child.returncode
    # Signals pending together are handled in the order of their numbers (CPython): where
    # two different ones came within a few ms, either may be the first.
    if rc not in (0, *(EXIT_CODES[s.value] for s in sigs)):
        return f"{what}: exit code {rc}\n{err}"
    files = sorted(p.name for p in out.iterdir()) if out.exists() else []
    if not files:
        return "" if rc != 0 else f"{what}: exit 0 and no files"
    if files != FILES:
        return f"{what}: files {files}\n{err}"
    left = sorted(p.name for p in out.parent.glob(f"{out.name}.*"))
    if left:  # OUT.partial-PID, OUT.lock: a run that ended normally leaves neither
        return f"{what}: left {left}"
    problems = verify_manifest(out)
    if problems:
        return f"{what}: manifest: {problems}"
    m = json.loads((out / "metrics.json").read_text())
    info = read_info(out / "run.mcap", verify=True)
    if not info.complete or info.ended != m["ended"]:
        return f"{what}: MCAP complete={info.complete} ended={info.ended}, metrics {m['ended']}"
    if m["ended"] not in ("completed", "interrupted") or (rc == 0 and m["ended"] != "completed"):
        return f"{what}: exit {rc} with a run that ended {m['ended']}"
    rows = len((out / "timeseries.csv").read_text().splitlines()) - 1
    state = info.channel("/bws/state")
    if state is not None and state.message_count != rows:
        return f"{what}: MCAP holds {state.message_count} rows, CSV {rows}"
    return ""


@pytest.mark.slow
def test_signals_at_random_moments_leave_nothing_or_a_complete_run(tmp_path):
    with ThreadPoolExecutor(max_workers=2) as pool:
        problems = list(pool.map(lambda s: _trial(tmp_path / f"t{s}", s), range(TRIALS)))
    problems = [p for p in problems if p]
    assert not problems, "\n\n".join(problems)


_CHILD = """\
import bws_mj.commands.layout as layout

def run(args):  # the signal's KeyboardInterrupt lands inside a string exec, as in an import's dataclass
    exec("import os, signal\\nos.kill(os.getpid(), signal.{sig})\\nfor _ in range(10**7): pass")
    return 0

layout.run = run
from bws_mj.cli import console
console()
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_inside_a_string_exec_keeps_the_exit_code_under_python_m(tmp_path, sig):
    # CPython remembers a KeyboardInterrupt that left a string exec even once caught, and a
    # `python -m` process then ended by SIGINT (-2): a CI run of the trials above met it.
    (tmp_path / "kbi_child.py").write_text(_CHILD.format(sig=sig.name))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    r = subprocess.run([sys.executable, "-m", "kbi_child", "layout", "--out", str(tmp_path / "l.svg")],
                       env=env, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == EXIT_CODES[sig.value], r.stderr
    assert r.stderr == "bws layout: interrupted\n"
    assert not (tmp_path / "l.svg").exists()
