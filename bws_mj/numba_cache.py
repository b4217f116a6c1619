"""numba's cache for this project, set up when numba is first imported (bws_mj's import
hook calls :func:`prepare`): in a git checkout a cache folder per content of the modules that
use numba, and a lock on each save of a cache entry."""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

try:
    import fcntl
except ImportError:  # not POSIX: numba's own behaviour, no lock
    fcntl = None  # type: ignore[assignment]

#: The checkout's top-level packages whose modules numba compiles.
COMPILED_PACKAGES = ("bws_mj", "controllers", "analysis")


def numba_cache_dir(root: Path, packages: tuple[str, ...] = COMPILED_PACKAGES) -> Path | None:
    """Returns the numba cache folder of the git checkout at ``root``: one per content of its
    modules that use numba, under the temporary folder; None where ``root`` is no checkout.

    numba invalidates a cached function by the stamp of its own file only, not of the files
    its callees come from: ``kernels.plant_forces`` compiles ``rope_sections._capstan`` into
    itself, so an edit of rope_sections.py alone left a checkout's tests running the old
    ``_capstan`` from kernels' ``__pycache__``. A copy that pip installs rewrites every file,
    so there every stamp changes.
    """
    if not (root / ".git").exists():
        return None
    digest = hashlib.sha256()
    for top in packages:
        for path in sorted((root / top).rglob("*.py")):
            data = path.read_bytes()
            if b"numba" in data:
                digest.update(path.relative_to(root).as_posix().encode() + b"\0" + data)
    user = os.getuid() if hasattr(os, "getuid") else "user"
    return Path(tempfile.gettempdir()) / f"bws-mj-numba-{user}" / digest.hexdigest()[:16]


def use_checkout_cache() -> None:
    """In a git checkout (the tests, ``pip install -e``) numba caches in
    :func:`numba_cache_dir`, unless NUMBA_CACHE_DIR is set; an installed copy keeps numba's
    own ``__pycache__``."""
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    path = numba_cache_dir(Path(__file__).resolve().parent.parent)
    if path is None:
        return
    if not path.exists():  # a new content: the folders of contents 7 days untouched go
        for old in path.parent.glob("*"):
            try:
                if time.time() - old.stat().st_mtime > 7 * 86400:
                    shutil.rmtree(old, ignore_errors=True)
            except OSError:
                pass
    os.environ["NUMBA_CACHE_DIR"] = str(path)  # read by numba at import, and by subprocesses
    if "numba" in sys.modules:  # imported before bws_mj: the decorators read its config
        sys.modules["numba"].config.CACHE_DIR = str(path)


def _lock_numba_index(caching: Any) -> None:
    """Makes numba's cache safe for processes that compile into one folder at once (the
    tests' xdist workers, a sweep's Dask workers): each save of an entry holds an exclusive
    lock on ``<index>.lock`` beside the function's index.

    numba saves an entry by reading the index, picking the first free data file number for a
    new signature and writing both back, unlocked (``IndexDataCacheFile.save``). Two
    processes saving two signatures of one function at once could both pick ``<f>.1.nbc``:
    the index that survives then names the other signature's machine code. Each file is
    written atomically (a temporary file renamed), so a reader needs no lock."""
    cls = caching.IndexDataCacheFile
    if getattr(cls.save, "_bws_locked", False):
        return
    if fcntl is None:
        return
    save = cls.save

    def locked_save(self: Any, key: Any, data: Any) -> Any:
        os.makedirs(self._cache_path, exist_ok=True)
        with open(self._index_path + ".lock", "a") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                return save(self, key, data)
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    locked_save._bws_locked = True  # type: ignore[attr-defined]
    cls.save = locked_save


class _NumbaCachingHook:
    """Applies :func:`_lock_numba_index` when numba's caching module is imported (a
    meta-path finder: ``find_spec`` only)."""

    def find_spec(self, name: str, path: Any, target: Any = None) -> Any:
        if name != "numba.core.caching":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        run = spec.loader.exec_module

        def exec_module(module: Any) -> None:
            run(module)
            _lock_numba_index(module)

        spec.loader.exec_module = exec_module  # type: ignore[method-assign]
        return spec


def prepare() -> None:
    """Sets up numba's cache for this process: the checkout's folder
    (:func:`use_checkout_cache`), and the lock of :func:`_lock_numba_index` once numba's
    caching module is imported. Called by bws_mj's import hook as numba is first imported
    (numba reads NUMBA_CACHE_DIR then, and a ``cache=True`` decorator picks its folder as
    its module is imported: a later call would come too late)."""
    use_checkout_cache()
    _hook_numba_cache()


def _hook_numba_cache() -> None:
    if "numba.core.caching" in sys.modules:
        _lock_numba_index(sys.modules["numba.core.caching"])
    elif not any(isinstance(f, _NumbaCachingHook) for f in sys.meta_path):
        sys.meta_path.insert(0, _NumbaCachingHook())


def find_spec(name: str) -> Any:
    """Returns the spec of module ``name`` as the import system finds it."""
    return importlib.util.find_spec(name)
