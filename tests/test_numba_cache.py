"""numba's cache in a checkout: a function is compiled again when a callee in another file
changed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from bws_mj.numba_cache import numba_cache_dir

ROOT = Path(__file__).resolve().parents[1]
CALLEE = "import numba\n\n\n@numba.njit(cache=True)\ndef f():\n    return {value}\n"
CALLER = ("import numba\n\nfrom pkg.callee import f\n\n\n@numba.njit(cache=True)\ndef g():\n"
          "    return f()\n")


def _g(root: Path, cache: Path) -> str:
    env = {**os.environ, "PYTHONPATH": str(root), "NUMBA_CACHE_DIR": str(cache)}
    run = subprocess.run([sys.executable, "-c", "from pkg.caller import g; print(g())"], env=env,
                         cwd=root, capture_output=True, text=True, check=True, timeout=300)
    return run.stdout.strip()


def test_a_caller_is_compiled_again_when_its_callee_in_another_file_changes(tmp_path):
    root = tmp_path / "checkout"
    (root / ".git").mkdir(parents=True)
    pkg = root / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "callee.py").write_text(CALLEE.format(value=1))
    (pkg / "caller.py").write_text(CALLER)
    fixed = tmp_path / "one-cache"  # numba's own behaviour: one folder whatever the sources
    first = numba_cache_dir(root, ("pkg",))
    assert _g(root, fixed) == "1" and _g(root, first) == "1"
    (pkg / "callee.py").write_text(CALLEE.format(value=2))
    # The reason: numba checks the caller's own file only, so its cached code is stale ...
    assert _g(root, fixed) == "1"
    # ... and the checkout's folder follows the content of every numba module.
    second = numba_cache_dir(root, ("pkg",))
    assert second != first and _g(root, second) == "2"
    (pkg / "notes.py").write_text("x = 1\n")  # a module without numba does not count
    assert numba_cache_dir(root, ("pkg",)) == second
    assert numba_cache_dir(tmp_path / "no-checkout", ("pkg",)) is None


def _probe(code: str, env: dict[str, str]) -> str:
    return subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True,
                          text=True, check=True).stdout.strip()


def test_bws_mj_in_this_tree_uses_the_checkout_cache_unless_told_otherwise():
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = str(ROOT)
    show = "import os; print(os.environ.get('NUMBA_CACHE_DIR'), numba.config.CACHE_DIR)"
    want = str(numba_cache_dir(ROOT))
    # numba imported after bws_mj (every entry point), or before it: the checkout's folder
    assert _probe("import bws_mj, numba; " + show, env) == f"{want} {want}"
    assert _probe("import numba, bws_mj; " + show, env) == f"{want} {want}"
    assert _probe("import bws_mj, numba; " + show, env | {"NUMBA_CACHE_DIR": "/x"}) == "/x /x"


def test_importing_bws_mj_does_no_work_until_numba_is_imported():
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = str(ROOT)
    code = ("import os, sys, bws_mj; print(os.environ.get('NUMBA_CACHE_DIR'), "
            "'bws_mj.numba_cache' in sys.modules, 'numba' in sys.modules)")
    assert _probe(code, env) == "None False False"


LOCK_PROBE = """
import fcntl, os, sys
import bws_mj  # before numba, as every entry point imports it
import numba
from numba.core import caching

held = []
index_save = caching.IndexDataCacheFile._save_index


def probe(self, overloads):  # is the entry's lock held while the index is written?
    with open(self._index_path + ".lock", "a") as other:  # a second open file: its own lock
        try:
            fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(other, fcntl.LOCK_UN)
            held.append(False)
        except BlockingIOError:
            held.append(True)
    return index_save(self, overloads)


caching.IndexDataCacheFile._save_index = probe


@numba.njit(cache=True)
def f(x):
    return x + 1


print(f(1), f(1.5), held)
"""


def test_numba_saves_a_cache_entry_under_a_lock(tmp_path):
    """Two signatures of one function, saved as the tests' workers or a sweep's Dask workers
    save them into one cache: each index write holds the entry's lock (numba alone takes
    none, and two processes could give two signatures one data file)."""
    (tmp_path / "mod.py").write_text(LOCK_PROBE)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    run = subprocess.run([sys.executable, str(tmp_path / "mod.py")], env=env, cwd=tmp_path,
                         capture_output=True, text=True, check=True, timeout=300)
    assert run.stdout.split() == ["2", "2.5", "[True,", "True]"]
    assert list((tmp_path / "cache").rglob("*.nbi.lock"))
