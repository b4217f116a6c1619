"""Returns the 3D scene's part of a run's MCAP file: :class:`SceneStream`.

It holds the :class:`bws_mj.mcap.scene3d.DeviceScene` (or builds it, with its MJCF and the
geometry's template, in a thread of its own: :meth:`SceneStream.start_build`), registers
the scene's channels (body transforms, geometry, tendons), and picks from the logged rows
the messages of the scene: the geometry again at each k * ``geometry_period_s`` and the
body transforms and tendons at the instants k / ``viz_rate_hz``. What it returns is written
by :class:`bws_mj.mcap.writer.RunLogger`, in log-time order among the rows' messages.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bws_mj.errors import McapError
from bws_mj.mcap import scene3d
from bws_mj.mcap.encoding import hole, json_template
from bws_mj.mcap.schemas import (
    FRAME_TRANSFORMS_SCHEMA,
    SCENE_UPDATE_SCHEMA,
    TOPIC_SCENE,
    TOPIC_TENDONS,
    TOPIC_TRANSFORMS,
)
from bws_mj.signals import PULLEY_NAMES, ROPE_TENSIONS

#: Columns of a logged row that pose the 3D scene, and the rope's force and set force.
_POSE_COLUMNS = ("motor_angle_rad", "trolley1_x_m", "trolley2_x_m", "torso_z_m")
_ROPE_COLUMNS = ("force_N", "force_ref_N")
#: The sectioned rope's pulley angles (signals.PULLEY_NAMES order), where logged.
_ANGLE_COLUMNS = tuple(f"pulley_{p}_angle_rad" for p in PULLEY_NAMES)

#: {row: [(channel, JSON)]}: messages to write right after a row's.
RowMessages = dict[int, list[tuple[int, bytes]]]


def geometry_template(scene: Any) -> tuple[bytes, tuple[int, ...]]:
    """Returns the JSON template of the scene's geometry (holes 0, 1: sec, nsec)."""
    return json_template(scene.geometry({"sec": hole(0), "nsec": hole(1)}))


class SceneStream:
    """The 3D scene of a run's file, at ``viz_rate_hz`` [Hz].

    ``scene``: the DeviceScene, True while one is to be built (:meth:`start_build`), or
    None without a scene. :meth:`open` registers the channels (its channel ids then are
    ``tf_cid``, ``scene_cid``, ``lines_cid``).
    """

    def __init__(self, scene: Any, viz_rate_hz: float):
        self.scene: Any = scene if scene not in (False, None) else None
        self.viz_rate_hz = float(viz_rate_hz)
        #: Period [s] of the geometry's repeats (review.geometry_period_s; set at open).
        self.geometry_period_s = 1.0
        self._build: threading.Thread | None = None  # the thread building it, until built()
        self._made: list[Any] = []  # what that thread made: (scene, MJCF, geometry), or an error
        #: Held while the scene's part is written (a second caller waits until it is).
        self.lock = threading.Lock()
        #: The render camera's frame, added to every FrameTransforms (log_camera).
        self.camera_tf: list[dict[str, Any]] = []
        self._geom_next = 1  # index k of the next repeat of the geometry, k * geometry_period_s
        self._viz_next = 0  # index k of the next viz instant k / viz_rate_hz
        self.tf_cid = self.scene_cid = self.lines_cid = -1

    # -- building (scene=True) ------------------------------------------------------------
    @property
    def building(self) -> bool:
        """Returns whether the scene's thread was started and its part is not yet written."""
        return self._build is not None

    def start_build(self, params: Any, effects: Mapping[str, Any]) -> None:
        """Starts the thread that builds the DeviceScene, its MJCF and geometry template."""
        made = self._made

        def build() -> None:
            try:
                sc = scene3d.DeviceScene(params, effects=effects)
                made.append((sc, sc.mjcf_xml(), geometry_template(sc)))
            except BaseException as exc:  # noqa: BLE001 - handed to the thread that joins
                made.append(exc)

        self._build = threading.Thread(target=build, name="bws-scene", daemon=True)
        self._build.start()

    def join(self, path: str | Path) -> tuple[str, tuple[bytes, tuple[int, ...]]]:
        """Waits for the scene's thread; returns the MJCF and the geometry's template (the
        scene is then ``scene``); raises McapError (the stream then has no scene) where it
        could not be built. Call :meth:`built` when its part is written."""
        assert self._build is not None
        self._build.join()
        made = self._made.pop()
        if isinstance(made, BaseException):
            self.scene = None
            raise McapError(f"the 3D scene of {str(path)!r} could not be built: "
                            f"{type(made).__name__}: {made}") from made
        self.scene, xml, geometry = made
        return xml, geometry

    def built(self) -> None:
        """Says the scene's part of the file is written (or failed): no thread to wait for."""
        self._build = None

    # -- channels and messages ------------------------------------------------------------
    def open(self, register: Callable[[str, Mapping[str, Any]], int],
             row_columns: Sequence[str], geometry: Any = None) -> None:
        """Registers the 3D channels (``register(topic, schema) -> channel id``) and finds
        the columns of the rows that pose and colour the scene; ``geometry``: the template
        the scene's thread made (None: made here)."""
        self.tf_cid = register(TOPIC_TRANSFORMS, FRAME_TRANSFORMS_SCHEMA)
        self.scene_cid = register(TOPIC_SCENE, SCENE_UPDATE_SCHEMA)
        self.lines_cid = register(TOPIC_TENDONS, SCENE_UPDATE_SCHEMA)
        cols = list(row_columns)
        self._pose_idx = [cols.index(c) for c in _POSE_COLUMNS]
        self._rope_idx = [cols.index(c) for c in _ROPE_COLUMNS]
        self._angle_idx = ([cols.index(c) for c in _ANGLE_COLUMNS]
                           if all(c in cols for c in _ANGLE_COLUMNS) else None)
        self._tension_idx = ([cols.index(c) for c in ROPE_TENSIONS]
                             if all(c in cols for c in ROPE_TENSIONS) else None)
        self._geometry = geometry_template(self.scene) if geometry is None else geometry

    def geometry_at(self, ns: int) -> bytes:
        """Returns the JSON of the geometry's SceneUpdate stamped at log time ns [ns]."""
        tmpl, holes = self._geometry
        toks = [b"%d" % v for v in divmod(int(ns), 1_000_000_000)]
        return tmpl % tuple(toks[h] for h in holes)

    def geometry_due(self, rows: np.ndarray, ns: np.ndarray, out: RowMessages) -> None:
        """Adds to ``out`` the geometry again at each k * geometry_period_s (k >= 1) due
        among the rows, first among the messages of the first row at or after it."""
        t = rows[:, 0]
        while True:
            due = self._geom_next * self.geometry_period_s
            r = int(np.searchsorted(t, due - 1e-9 * self.geometry_period_s, side="left"))
            if r >= len(t):
                return
            out.setdefault(r, []).insert(0, (self.scene_cid, self.geometry_at(int(ns[r]))))
            self._geom_next = math.floor(float(t[r]) / self.geometry_period_s + 1e-9) + 1

    def viz_messages(self, rows: np.ndarray, ns_rows: np.ndarray) -> RowMessages:
        """Returns {row: [(channel, JSON)]}: transforms and tendons at the viz instants.

        Instant k is k / viz_rate_hz; each goes with the first row at or after it. A row
        whose pose is not finite (a diverged run) shows no instant.
        """
        t = rows[:, 0]
        kk = np.floor(t * self.viz_rate_hz + 1e-9).astype(np.int64)
        # A row is picked where its instant is past every earlier row's and at least the
        # next one due (the first row of each instant from the next one on, in any order).
        floor = np.maximum.accumulate(np.concatenate([[self._viz_next - 1], kk]))[:-1]
        picked = np.flatnonzero(kk > floor).tolist()
        if not picked:
            return {}
        self._viz_next = int(kk[picked[-1]]) + 1
        sel = rows[picked]
        ns = ns_rows[picked].tolist()
        msgs = self.scene.instants(
            ns, sel[:, self._pose_idx], sel[:, self._rope_idx[0]], None, extra=self.camera_tf,
            pulley_angles=None if self._angle_idx is None else sel[:, self._angle_idx],
            tensions=None if self._tension_idx is None else sel[:, self._tension_idx])
        return {r: [(self.tf_cid, m[0]), (self.lines_cid, m[1])]
                for r, m in zip(picked, msgs) if m is not None}
