"""bws-mj: control design checks for a dynamic body-weight-support device.

The device and its controllers come from Gembalczyk, Gierlak and Duda, "Control System
Design of an Underactuated Dynamic Body Weight Support System Using Its Stability",
Sensors 2021, 21, 5051.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

__version__ = "0.1.0"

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


def _use_checkout_numba_cache() -> None:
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


_use_checkout_numba_cache()
