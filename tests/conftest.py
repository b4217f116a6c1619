"""Shared fixtures: parameter sets and small helpers."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from bws_mj.params import ParamSet

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def params() -> ParamSet:
    """Returns the Table 1 parameter set."""
    return ParamSet()


def run_bws(*args: str, timeout: float = 300, env: dict | None = None, **kw) -> subprocess.CompletedProcess:
    """Returns the completed `bws` command run in a subprocess with this interpreter."""
    env = dict(os.environ if env is None else env)
    env.setdefault("MUJOCO_GL", "egl")
    return subprocess.run(
        [sys.executable, "-m", "bws_mj.cli", *args], capture_output=True, text=True,
        timeout=timeout, env=env, **kw,
    )
