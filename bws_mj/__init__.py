"""bws-mj: control design checks for a dynamic body-weight-support device.

The device and its controllers come from Gembalczyk, Gierlak and Duda, "Control System
Design of an Underactuated Dynamic Body Weight Support System Using Its Stability",
Sensors 2021, 21, 5051.
"""

from __future__ import annotations

import sys

__version__ = "0.1.0"


class _NumbaImportHook:
    """Sets up numba's cache (:func:`bws_mj.numba_cache.prepare`) as numba is first imported,
    by whatever imports it: importing bws_mj itself does no work (``bws --help`` and a
    program that never compiles pay nothing)."""

    def find_spec(self, name: str, path: object, target: object = None) -> object:
        if name != "numba":
            return None
        sys.meta_path.remove(self)  # type: ignore[arg-type]
        # Imported here, when numba is: its hashlib, tempfile and shutil cost import bws_mj
        # ~15 ms, and a program without numba never needs them.
        from bws_mj import numba_cache

        numba_cache.prepare()
        # numba's own spec, found by the other finders (the import system iterates the very
        # list this finder just left, so it must not be asked to go on)
        return numba_cache.find_spec(name)


def _install_numba_hook() -> None:
    if "numba" in sys.modules:  # imported before bws_mj: its decorators are still to come
        from bws_mj import numba_cache  # as in _NumbaImportHook.find_spec

        numba_cache.prepare()
    elif not any(isinstance(f, _NumbaImportHook) for f in sys.meta_path):
        sys.meta_path.insert(0, _NumbaImportHook())  # type: ignore[arg-type]


_install_numba_hook()
