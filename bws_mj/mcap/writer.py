"""Writes every run to an MCAP file that Foxglove opens: :class:`RunLogger`.

The file is chunked (zstd), indexed, has a summary and CRCs of data section, summary and
chunks, so Foxglove can seek in it; it is written with the public record classes of
``mcap`` (:mod:`bws_mj.mcap.chunks`: a batch of rows' records in one call, laid out by
one compiled pass over orjson's text of the batch, :mod:`bws_mj.mcap.assemble`; the 3D
scene's instants from JSON templates) and in global log-time order: every message's log time
is at or after the previous one's, so chunks do not overlap in time and a seek reads only the chunks
of that time. Its channels are those of :mod:`bws_mj.mcap.schemas`, its metadata records
those of :mod:`bws_mj.mcap.provenance`; with ``scene`` it also carries the device in 3D
(:mod:`bws_mj.mcap.scene3d`: geometry once, body transforms and tendons at ``viz_rate_hz``,
from the logged rows) and it attaches the Foxglove layout ``bws-review.json``, the
parameters as TOML and, with the scene, the compiled MJCF. ``scene=True`` builds the scene
(MuJoCo compiles and the MJCF, which release the GIL) in a thread of its own from
:meth:`RunLogger.open` on, so that the simulation starts meanwhile; the first write after
open() writes its part of the file, in the order a logger given the scene built writes it
(the same bytes).

A render logs its frames after the run: ``hold_rows`` keeps the rows until a frame (or the
end) of a later time releases them, so that series, scene and video stay in time order.

Nothing is lost on a stop: each batch of rows from ``simulate`` (0.25 s of simulated time)
is closed as its own chunk(s) and flushed to the operating system, with the Python handlers
of SIGINT and SIGTERM deferred while a batch is written. SIGINT/SIGTERM (turned into a
clean "interrupted" end by ``loop.simulate``) and divergence give a complete file whose
``bws.end`` record and metrics say how the run ended. After SIGKILL the file has no
summary or footer, but every chunk written before the kill is complete, and
:func:`bws_mj.mcap.read_info` / :func:`bws_mj.mcap.read_timeseries` with ``recover=True``
read it back (video frames and transforms wait at most ``FLUSH_INTERVAL_S`` of wall time
in an open chunk). Of the threads: ``simulate`` hands each batch to one writer thread and
waits for it before handing the next, so at most one batch is in flight, and every batch
is written before the run returns; the scene's thread writes nothing: until the first
write after open() joins it (the first batch), the file on disk has header, metadata, the
layout and the parameters but not the scene's part, and an error building the scene is
raised there (in ``simulate``'s thread through its writer) as a McapError, the file
closing readably with ``bws.end`` "error".
"""

from __future__ import annotations

import base64
import json
import math
import os
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, Self

import numpy as np

from bws_mj import __version__
from bws_mj.errors import BwsError, McapError
from bws_mj.interrupts import signals_held
from bws_mj.mcap.encoding import dumps, finite_only, hole, json_template, stamp, time_ns
from bws_mj.mcap.provenance import (
    end_record,
    mcap_library,
    reproducible,
    source_date_epoch,
    start_records,
)
from bws_mj.mcap.schemas import (
    CAMERA_CALIBRATION_SCHEMA,
    COMPRESSED_VIDEO_SCHEMA,
    FRAME_TRANSFORMS_SCHEMA,
    LOG_SCHEMA,
    MESSAGE_ENCODING,
    METRICS_SCHEMA,
    RUNNING_METRICS_SCHEMA,
    SCENE_UPDATE_SCHEMA,
    SCHEMA_ENCODING,
    TOPIC_CAMERA_INFO,
    TOPIC_EVENTS,
    TOPIC_METRICS,
    TOPIC_RUNNING,
    TOPIC_SCENE,
    TOPIC_STATE,
    TOPIC_TENDONS,
    TOPIC_TRANSFORMS,
    TOPIC_VIDEO,
    channels_for,
    logged_columns,
)
from bws_mj.signals import PULLEY_NAMES, ROPE_TENSIONS, row_columns

#: Uncompressed bytes after which a chunk is closed (each batch of rows closes one anyway).
CHUNK_SIZE_BYTES = 256 * 1024
#: Longest wall time [s] that video frames or transforms wait in an open chunk.
FLUSH_INTERVAL_S = 1.0
#: Default rate [Hz] of the body transforms and tendon lines of the 3D scene (``--viz-rate``).
VIZ_RATE_HZ = 60.0
#: Columns of a logged row that pose the 3D scene, and the rope's force and set force.
_POSE_COLUMNS = ("motor_angle_rad", "trolley1_x_m", "trolley2_x_m", "torso_z_m")
_ROPE_COLUMNS = ("force_N", "force_ref_N")
#: The sectioned rope's pulley angles (signals.PULLEY_NAMES order), where logged.
_ANGLE_COLUMNS = tuple(f"pulley_{p}_angle_rad" for p in PULLEY_NAMES)
#: Name of the layout attachment (and of the shipped file foxglove/bws-review.json).
LAYOUT_NAME = "bws-review.json"


def layout_text() -> str:
    """Returns the shipped Foxglove layout (foxglove/bws-review.json, package data)."""
    from importlib import resources

    try:  # installed: foxglove/ ships as the package bws_mj.foxglove
        path: Any = resources.files("bws_mj.foxglove").joinpath(LAYOUT_NAME)
    except ModuleNotFoundError:  # a source checkout on sys.path: foxglove/ beside bws_mj/
        path = Path(__file__).resolve().parents[2] / "foxglove" / LAYOUT_NAME
    return path.read_text(encoding="utf-8")


def _is_adaptive(controller: Any, params: Any) -> bool:
    """Returns whether the controller (object or name) logs adaptive estimates a_hat.

    An object says so itself (``adaptive``); for a name, the controller it names does
    (there may be more than the paper's two). An unknown name is left for ``simulate`` to
    refuse, so that the file still records how the run ended.
    """
    flag = getattr(controller, "adaptive", None)
    if flag is not None:
        return bool(flag)
    from controllers import controller_class

    try:
        return bool(controller_class(str(controller)).adaptive)
    except BwsError:  # an unknown name: simulate will say so
        return str(controller) == "adaptive"


class RunLogger:
    """Returns a context manager that streams one run into an MCAP file.

    ``on_rows(rows)`` takes log rows of ``bws_mj.signals.row_columns`` for the plant (n, its
    length; LOG_COLUMNS unless the plant logs its state) as ``simulate`` computes them;
    ``finish(result)`` writes the metrics; leaving the
    ``with`` block always closes the file readably and, if ``finish`` was not called,
    records how the run ended ("interrupted" on KeyboardInterrupt, else "error").
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        params: Any,
        scenario: Any,
        controller: Any,
        plant: Any,
        plant_options: Mapping[str, Any] | None = None,
        argv: Sequence[str] | None = None,
        chunk_size_bytes: int = CHUNK_SIZE_BYTES,
        scene: Any = False,
        viz_rate_hz: float = VIZ_RATE_HZ,
        hold_rows: bool = False,
        run_id: str | None = None,
    ):
        self.path = Path(path)
        self.run_id = run_id
        #: More metadata records written at open() (name -> {key: text}): the run's
        #: description, ``bws.spec`` (bws_mj.runner).
        self.extra_metadata: dict[str, dict[str, str]] = {}
        self.params = params
        self.scenario = scenario
        self.controller = str(getattr(controller, "name", controller))
        self.plant = str(getattr(plant, "name", plant))
        self.plant_options = dict(plant_options or {})
        self.argv = [str(a) for a in (argv if argv is not None else sys.argv)]
        self.chunk_size_bytes = int(chunk_size_bytes)
        self.adaptive = _is_adaptive(controller, params)
        if not (isinstance(viz_rate_hz, (int, float)) and math.isfinite(viz_rate_hz)
                and viz_rate_hz > 0):
            raise McapError(f"the viz rate must be a number of Hz > 0, got {viz_rate_hz!r}")
        # The 3D scene (a bws_mj.mcap.scene3d.DeviceScene; True: built from open() on, in a
        # thread of its own; see the property scene), or None.
        self._scene: Any = scene if scene not in (False, None) else None
        self._scene_build: Any = None  # the thread building it (scene=True), until joined
        self._scene_made: list[Any] = []  # what that thread made: (scene, MJCF), or an error
        self._scene_lock = threading.Lock()  # held while the scene's part is written
        self.viz_rate_hz = float(viz_rate_hz)
        self.hold_rows = bool(hold_rows)
        from bws_mj.plants import plant_log_signals

        #: The plant's own signals (the sectioned rope's state) logged after the others.
        try:
            self.plant_columns = plant_log_signals(plant, self.plant_options)
        except BwsError:  # an unknown plant or option: simulate refuses it, the file says so
            self.plant_columns = ()
        self.columns = logged_columns(self.adaptive, self.plant_columns)
        #: The columns of the rows ``on_rows`` takes (those ``simulate`` hands on).
        self.row_columns = row_columns(self.plant_columns)
        self.rows_logged = 0
        self.last_t_s: float | None = None
        self.ended: str | None = None
        self._fh: Any = None
        self._writer: Any = None
        self._channels: dict[str, int] = {}
        self._row_cids: list[int] = []  # the series channels, in the order of a row's messages
        self._used: list[int] = []  # columns of the rows that some channel logs
        self._seq: dict[int, int] = {}  # next sequence number of the other channels
        self._flushed_at = time.monotonic()
        #: Log time [ns] of simulated time 0: the run's creation time (wall clock at open()),
        #: 0 under --deterministic or SOURCE_DATE_EPOCH (bws.run metadata log_time_zero_ns).
        self.log_time_zero_ns = 0
        self._last_ns = 0  # log time of the latest message: none goes before it
        self._geom_next = 1  # index k of the next repeat of the geometry, k * geometry_period_s
        self._events: Any = None  # bws_mj.mcap.events.RunEvents, from open() on
        self._viz_next = 0  # index k of the next viz instant k / viz_rate_hz
        self._held: list[np.ndarray] = []  # rows kept back (hold_rows)
        self._camera_tf: list[dict[str, Any]] = []  # the render camera's frame

    # -- opening and closing ----------------------------------------------------------
    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> Literal[False]:
        scene_error = None
        try:
            if self._writer is not None and self._scene_build is not None:
                try:
                    self._open_rest()
                except McapError as err:  # the file records it as the run's end, then it raises
                    scene_error = err
                    if exc_type is None:
                        exc_type, exc = McapError, err
            if self._writer is not None and self.ended is None:
                self._release(None)
                if exc_type is None:
                    how, msg = "unknown", "the logger was closed without the run's metrics"
                elif issubclass(exc_type, KeyboardInterrupt):
                    how, msg = "interrupted", "interrupted"
                else:
                    how, msg = "error", f"{exc_type.__name__}: {exc}"
                self._write_end({"ended": how, "message": msg, "simulated_s": self._last_t_s(),
                                 "verdict": "degraded" if how == "interrupted" else "failed",
                                 "reasons": [f"{how}: {msg}"]})
        finally:
            self.close()
        if scene_error is not None and exc is scene_error:
            raise scene_error
        return False

    def open(self) -> None:
        """Creates the file and writes the header, schemas, channels and run metadata."""
        from bws_mj.mcap.chunks import BatchWriter

        try:
            self._fh = open(self.path, "wb")  # noqa: SIM115 - open until close()
        except OSError as exc:
            raise McapError(f"cannot write MCAP file {str(self.path)!r}: {exc.strerror}") from None
        # What mcap.Writer writes with chunk_size, ZSTD, IndexType.ALL, chunking, statistics,
        # summary offsets, repeated channels and schemas, chunk and data CRCs; but a batch
        # of rows' messages in one call (bws_mj.mcap.chunks).
        self._writer = BatchWriter(self._fh, chunk_size=self.chunk_size_bytes)
        self.log_time_zero_ns = time.time_ns() if source_date_epoch() is None else 0
        self._last_ns = self.log_time_zero_ns
        self._writer.start(profile="", library=f"bws-mj/{__version__} {mcap_library()}")
        log_cols = self.row_columns
        self._used = [log_cols.index(c) for c in self.columns]
        self._row_fields: list[tuple[tuple[str, ...], list[int]]] = []
        self._rows_written = 0
        for ch in channels_for(self.columns):
            cid = self._register(ch.topic, ch.schema())
            # Simulated time t_s [s] exactly (log_time is it rounded to ns) goes on the state.
            names = (("t_s",) if ch.topic == TOPIC_STATE else ()) + ch.columns
            self._row_cids.append(cid)
            self._row_fields.append((names, [log_cols.index(n) for n in names]))
        from bws_mj.mcap.assemble import RowRecords

        self._row_records = RowRecords(
            len(log_cols), [(cid, names, idx) for cid, (names, idx)
                            in zip(self._row_cids, self._row_fields)])
        self._register(TOPIC_METRICS, METRICS_SCHEMA)
        self._events_cid = self._register(TOPIC_EVENTS, LOG_SCHEMA)
        self._running_cid = self._register(TOPIC_RUNNING, RUNNING_METRICS_SCHEMA)
        from bws_mj.mcap.events import RunEvents

        if all(hasattr(self.params, k) for k in ("safety", "multibody", "review")):
            events_params = self.params
        else:  # parameters as a mapping (start_records takes one): the defaults' thresholds
            from bws_mj.params import ParamSet

            events_params = ParamSet()
        self._events = RunEvents(events_params, log_cols)
        review = getattr(self.params, "review", None)
        self.geometry_period_s = float(getattr(review, "geometry_period_s", 1.0))
        records = start_records(
            argv=self.argv,
            controller=self.controller,
            plant=self.plant,
            columns=self.columns,
            params=self.params,
            scenario=self.scenario,
            plant_options=self.plant_options,
            run_id=self.run_id,
        )
        records[0][1]["log_time_zero_ns"] = str(self.log_time_zero_ns)
        for name, record in [*records, *self.extra_metadata.items()]:
            self._writer.add_metadata(name, record)
        if self._scene is True:  # built meanwhile: _open_rest writes its part when it is needed
            self._start_scene()
            self._attach(with_scene=False)
            # No message is pending: this only hands the bytes so far to the OS (the file
            # is the same as one flushed after the scene's part).
            self._flush()
            return
        self._attach()
        if self._scene is not None:
            self._open_scene()
        self._flush()

    @property
    def scene(self) -> Any:
        """The 3D scene (a :class:`bws_mj.mcap.scene3d.DeviceScene`), or None without one.

        With ``scene=True`` it is built from :meth:`open` on in a thread of its own (its
        model's compiles and the MJCF, about 25 ms of CPU, that release the GIL), while the caller
        goes on to make the plant and run; the file's scene part (the MJCF attachment,
        the 3D channels, the geometry) is written, in the order a logger that built it
        first would write it, by the first call that writes anything after open().
        """
        if self._scene_build is not None:
            self._open_rest()
        return self._scene

    def _start_scene(self) -> None:
        """Starts the thread that builds the DeviceScene and its MJCF (scene=True)."""
        from bws_mj.mcap.scene3d import DeviceScene

        params, effects, made = self.params, self.plant_options, self._scene_made

        def build() -> None:
            try:
                sc = DeviceScene(params, effects=effects)
                made.append((sc, sc.mjcf_xml(), _geometry_template(sc)))
            except BaseException as exc:  # noqa: BLE001 - handed to the thread that joins
                made.append(exc)

        self._scene_build = threading.Thread(target=build, name="bws-scene", daemon=True)
        self._scene_build.start()

    def _open_rest(self) -> None:
        """Waits for the scene built since open() and writes its part of the file: the MJCF
        attachment, the 3D channels and the geometry, then flushes; raises McapError (once;
        the logger then goes on without a scene) where it could not be built."""
        with self._scene_lock:  # a second caller waits until the part is written
            build = self._scene_build
            if build is None:
                return
            try:
                build.join()
                made = self._scene_made.pop()
                if isinstance(made, BaseException):
                    self._scene = None
                    raise McapError(f"the 3D scene of {str(self.path)!r} could not be built: "
                                    f"{type(made).__name__}: {made}") from made
                self._scene, xml, geometry = made
                with signals_held():
                    self._writer.add_attachment(create_time=0, log_time=0, name="scene.xml",
                                                media_type="application/xml", data=xml.encode())
                    self._open_scene(geometry)
                    # Not _flush: FLUSH_INTERVAL_S counts from open(), as where the scene
                    # came first.
                    self._writer.flush()
            finally:
                self._scene_build = None

    def _attach(self, *, with_scene: bool = True) -> None:
        """Attaches the Foxglove layout, the parameters (TOML) and, with a scene, the MJCF
        (with_scene=False: not yet, :meth:`_open_rest` attaches it next)."""
        files = [(LAYOUT_NAME, "application/json", self.layout_text())]
        if hasattr(self.params, "to_toml"):
            files.append(("parameters.toml", "application/toml", self.params.to_toml()))
        if with_scene and self._scene is not None:
            files.append(("scene.xml", "application/xml", self._scene.mjcf_xml()))
        for name, media, text in files:
            self._writer.add_attachment(
                create_time=0, log_time=0, name=name, media_type=media, data=text.encode()
            )

    def layout_text(self) -> str:
        """Returns the Foxglove layout fitted to the file's channels (those known at open:
        the series of the logged columns, metrics, events; with the scene its topics; for
        a render, hold_rows, the video), as the attachment bws-review.json holds it."""
        from bws_mj.mcap.layout import fit_layout, layout_json
        from bws_mj.mcap.scene3d import tension_scale_text

        fields = {ch.topic: set(ch.schema()["properties"]) for ch in channels_for(self.columns)}
        fields[TOPIC_METRICS] = set(METRICS_SCHEMA["properties"])
        fields[TOPIC_EVENTS] = set(LOG_SCHEMA["properties"])
        fields[TOPIC_RUNNING] = set(RUNNING_METRICS_SCHEMA["properties"])
        if self._scene is not None:
            for topic in (TOPIC_SCENE, TOPIC_TENDONS):
                fields[topic] = set(SCENE_UPDATE_SCHEMA["properties"])
            fields[TOPIC_TRANSFORMS] = set(FRAME_TRANSFORMS_SCHEMA["properties"])
            if self.hold_rows:
                fields[TOPIC_VIDEO] = set(COMPRESSED_VIDEO_SCHEMA["properties"])
                fields[TOPIC_CAMERA_INFO] = set(CAMERA_CALIBRATION_SCHEMA["properties"])
        try:
            scale = tension_scale_text(self.params)
        except AttributeError:  # parameters without [review] (a plain mapping)
            scale = ""
        return layout_json(fit_layout(fields, scale=scale))

    def _open_scene(self, geometry: Any = None) -> None:
        """Registers the 3D channels and writes the geometry (at simulated time 0; its
        template, where the scene's thread made it already)."""
        self._tf_cid = self._register(TOPIC_TRANSFORMS, FRAME_TRANSFORMS_SCHEMA)
        self._scene_cid = self._register(TOPIC_SCENE, SCENE_UPDATE_SCHEMA)
        self._lines_cid = self._register(TOPIC_TENDONS, SCENE_UPDATE_SCHEMA)
        cols = self.row_columns
        self._pose_idx = [cols.index(c) for c in _POSE_COLUMNS]
        self._rope_idx = [cols.index(c) for c in _ROPE_COLUMNS]
        self._angle_idx = ([cols.index(c) for c in _ANGLE_COLUMNS]
                           if all(c in cols for c in _ANGLE_COLUMNS) else None)
        self._tension_idx = ([cols.index(c) for c in ROPE_TENSIONS]
                             if all(c in cols for c in ROPE_TENSIONS) else None)
        self._geometry = _geometry_template(self._scene) if geometry is None else geometry
        self._add(self._scene_cid, self._last_ns, self._geometry_at(self._last_ns))

    def _geometry_at(self, ns: int) -> bytes:
        """Returns the JSON of the geometry's SceneUpdate stamped at log time ns [ns]."""
        tmpl, holes = self._geometry
        toks = [b"%d" % v for v in divmod(int(ns), 1_000_000_000)]
        return tmpl % tuple(toks[h] for h in holes)

    def close(self) -> None:
        """Writes the summary and index and closes the file (idempotent)."""
        if self._writer is None:
            return
        scene_error = None
        with signals_held():
            try:
                if self._scene_build is not None:  # the file has the scene's part, as always
                    try:
                        self._open_rest()
                    except McapError as err:  # the file is still closed readably first
                        scene_error = err
                self._writer.finish()
            finally:
                self._writer = None
                self._fh.close()
                self._fh = None
        if scene_error is not None:
            raise scene_error

    # -- time series --------------------------------------------------------------------
    def on_rows(self, rows: np.ndarray) -> None:
        """Writes one message per row on each time-series channel, then flushes a chunk.

        ``rows`` (n, len(row_columns)): columns of ``bws_mj.signals.row_columns`` for the
        plant (LOG_COLUMNS, and STATE_ROW_COLUMNS for a plant that logs its state), t_s first.
        """
        self._require_open()
        rows = np.asarray(rows, dtype=float)
        ncol = len(self.row_columns)
        if rows.ndim != 2 or rows.shape[1] != ncol:
            raise ValueError(f"rows must have shape (n, {ncol}), got {rows.shape}")
        if rows.shape[0] == 0:
            return
        t = rows[:, 0]
        if not (np.all(np.isfinite(t)) and t[0] >= 0):
            raise ValueError("row times t_s must be finite and >= 0")
        with signals_held():
            if self.hold_rows:
                self._held.append(rows.copy())
            else:
                self._write_rows(rows)
            self.rows_logged += rows.shape[0]
            self.last_t_s = float(t[-1])
            if not self.hold_rows:
                self._flush()

    def _write_rows(self, rows: np.ndarray) -> None:
        """Writes rows (and the scene's instants among them) in log-time order."""
        from bws_mj.mcap.chunks import message_records

        seq0 = self._rows_written
        n_rows = rows.shape[0]
        self._rows_written += n_rows
        ns = np.rint(rows[:, 0] * 1e9).astype(np.int64) + self.log_time_zero_ns
        k = len(self._row_cids)
        cids = np.tile(np.asarray(self._row_cids, dtype=np.int64), n_rows)
        times = np.repeat(ns, k)
        if np.all(np.isfinite(rows[:, self._used])):  # the compiled path (bws_mj.mcap.assemble)
            blob, starts = self._row_records.records(rows, ns, seq0)
        else:  # a non-finite value is left out of its message: message by message
            seqs = np.repeat(np.arange(seq0, seq0 + n_rows, dtype=np.int64), k)
            blob, starts = message_records(cids, seqs, times, self._messages(rows))
        viz = self._viz_messages(rows, ns) if self.scene is not None else {}
        self._review_messages(rows, ns, viz)
        if viz:  # each instant's messages right after its row's
            at_rows = sorted(viz)
            vc = [c for r in at_rows for c, _ in viz[r]]
            vs = [self._next_seq(c) for c in vc]
            vt = [int(ns[r]) for r in at_rows for _ in viz[r]]
            vblob, vstarts = message_records(np.array(vc, dtype=np.int64),
                                             np.array(vs, dtype=np.int64),
                                             np.array(vt, dtype=np.int64),
                                             [d for r in at_rows for _, d in viz[r]])
            # Each instant's records go after its row's k: one insert per array, one slice
            # of the rows' records per instant.
            n_viz = [len(viz[r]) for r in at_rows]
            at = np.repeat((np.asarray(at_rows, dtype=np.int64) + 1) * k, n_viz)
            ends = np.append(starts, len(blob))
            vends = np.append(vstarts, len(vblob))
            lens = np.insert(np.diff(ends), at, np.diff(vends))
            cut = [0, *(int(ends[(r + 1) * k]) for r in at_rows), len(blob)]
            vcut = vends[np.concatenate([[0], np.cumsum(n_viz)])].tolist()
            parts = [blob[cut[0] : cut[1]]]
            for i in range(len(at_rows)):
                parts.append(vblob[vcut[i] : vcut[i + 1]])
                parts.append(blob[cut[i + 1] : cut[i + 2]])
            blob = b"".join(parts)
            starts = np.zeros(len(lens), dtype=np.int64)
            np.cumsum(lens[:-1], out=starts[1:])
            cids = np.insert(cids, at, np.array(vc, dtype=np.int64))
            times = np.insert(times, at, np.array(vt, dtype=np.int64))
        self._writer.add_records(cids, times, blob, starts)
        if n_rows:
            self._last_ns = max(self._last_ns, int(ns[-1]))

    def _review_messages(self, rows: np.ndarray, ns: np.ndarray,
                         out: dict[int, list[tuple[int, bytes]]]) -> None:
        """Adds to ``out`` ({row: [(channel, JSON)]}) the rows' events, the running metrics
        due among them and, with the scene, the geometry again at each k *
        geometry_period_s (k >= 1; with the first row at or after it)."""
        events, running = self._events.rows(rows)
        for ev in events:
            out.setdefault(ev.row, []).append(
                (self._events_cid, dumps(ev.log(stamp(int(ns[ev.row]))))))
        for r, snap in running:
            out.setdefault(r, []).append(
                (self._running_cid, dumps(finite_only({"timestamp": stamp(int(ns[r])),
                                                       **snap}))))
        if self.scene is None:
            return
        t = rows[:, 0]
        while True:
            due = self._geom_next * self.geometry_period_s
            r = int(np.searchsorted(t, due - 1e-9 * self.geometry_period_s, side="left"))
            if r >= len(t):
                return
            out.setdefault(r, []).insert(0, (self._scene_cid, self._geometry_at(int(ns[r]))))
            self._geom_next = math.floor(float(t[r]) / self.geometry_period_s + 1e-9) + 1

    def _viz_messages(self, rows: np.ndarray, ns_rows: np.ndarray
                      ) -> dict[int, list[tuple[int, bytes]]]:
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
            ns, sel[:, self._pose_idx], sel[:, self._rope_idx[0]], None, extra=self._camera_tf,
            pulley_angles=None if self._angle_idx is None else sel[:, self._angle_idx],
            tensions=None if self._tension_idx is None else sel[:, self._tension_idx])
        return {r: [(self._tf_cid, m[0]), (self._lines_cid, m[1])]
                for r, m in zip(picked, msgs) if m is not None}

    def _release(self, upto_ns: int | None) -> None:
        """Writes the held rows up to log time upto_ns [ns] (all for None)."""
        while self._held:
            rows = self._held[0]
            if upto_ns is None:
                n = rows.shape[0]
            else:
                n = int(np.searchsorted(np.rint(rows[:, 0] * 1e9) + self.log_time_zero_ns,
                                        upto_ns, side="right"))
            if n == 0:
                return
            self._write_rows(rows[:n])
            if n == rows.shape[0]:
                self._held.pop(0)
            else:
                self._held[0] = rows[n:]
                return

    def _messages(self, rows: np.ndarray) -> list[bytes]:
        """Returns the JSON of the rows' messages, row by row, channel by channel, message by
        message: the path of a batch holding a non-finite value (all finite, the batch's
        records are written in one pass: :class:`bws_mj.mcap.assemble.RowRecords`).

        A non-finite value is left out of its message (JSON has no NaN, and the schema
        declares a number): ``read_timeseries`` reads it back as NaN.
        """
        ns = np.rint(rows[:, 0] * 1e9).astype(np.int64).tolist()
        out = []
        for n, r in zip(ns, rows.tolist()):
            head = '{"timestamp":{"sec":%d,"nsec":%d}' % divmod(n, 1_000_000_000)  # noqa: UP031
            for names, idx in self._row_fields:
                body = "".join(
                    f',"{c}":{r[i]!r}' for c, i in zip(names, idx) if math.isfinite(r[i])
                )
                out.append((head + body + "}").encode())
        return out

    # -- end of the run -----------------------------------------------------------------
    def finish(self, result: Any) -> None:
        """Writes the run's metrics (``result.metrics``, incl. "ended") on /bws/metrics."""
        self._require_open()
        if self.ended is not None:
            raise McapError(f"the run in {str(self.path)!r} already ended ({self.ended})")
        metrics = dict(getattr(result, "metrics", result))
        self._write_end(metrics)

    def _write_end(self, metrics: Mapping[str, Any]) -> None:
        self._release(None)
        metrics = reproducible(metrics)  # no wall times under SOURCE_DATE_EPOCH
        t_end = metrics.get("simulated_s")
        if not isinstance(t_end, (int, float)) or not math.isfinite(t_end) or t_end < 0:
            t_end = self._last_t_s()
        # never before a message written
        ns = max(time_ns(float(t_end)) + self.log_time_zero_ns, self._last_ns)
        msg = {"timestamp": stamp(ns), **finite_only(metrics)}
        with signals_held():
            if self._events is not None:
                snap = self._events.snapshot(float(t_end))
                self._add(self._running_cid, ns,
                          dumps(finite_only({"timestamp": stamp(ns), **snap})))
                for ev in self._events.end_events(metrics, float(t_end)):
                    self._add(self._events_cid, ns, dumps(ev.log(stamp(ns))))
            self._add(self._channels[TOPIC_METRICS], ns, dumps(msg))
            self._writer.add_metadata(
                "bws.end",
                end_record(metrics, simulated_s=float(t_end), rows_logged=self.rows_logged),
            )
            self._flush()
        self.ended = str(metrics.get("ended", "unknown"))

    # -- other channels for bws render ----------------------------------------------------
    def log_video_frame(
        self, t_s: float, data: bytes, *, frame_id: str = "camera", format: str = "h264"
    ) -> None:
        """Writes one compressed video frame (foxglove.CompressedVideo) on /bws/video.

        ``data``: one frame of Annex-B H.264 (no B-frames; key frames carry SPS/PPS). Rows
        held back (``hold_rows``) up to t_s go first; frames come in time order.
        """
        self._require_open()
        ns = time_ns(float(t_s)) + self.log_time_zero_ns
        msg = {
            "timestamp": stamp(ns),
            "frame_id": str(frame_id),
            "data": base64.b64encode(bytes(data)).decode("ascii"),
            "format": str(format),
        }
        cid = self._channel(TOPIC_VIDEO, COMPRESSED_VIDEO_SCHEMA)
        with signals_held():
            self._release(ns)
            self._add(cid, ns, dumps(msg))
            self._flush_if_due()

    def log_camera(self, name: str, *, width: int, height: int) -> str:
        """Puts the render camera ``name`` (an MJCF camera of the scene, or "free": MuJoCo's
        default free camera) in the frame tree; returns its frame id.

        Writes its foxglove.CameraCalibration on /bws/camera_info (at the latest log time,
        0 before the rows of a render) and adds its pose to every later FrameTransforms, so
        that Foxglove places the video (``frame_id`` = the returned id) in the 3D scene.
        """
        self._require_open()
        if self.scene is None:
            raise McapError("log_camera needs the 3D scene (RunLogger(scene=True))")
        ns = self._last_ns
        tf, calib = self.scene.camera(name, stamp(ns), width=width, height=height)
        self._camera_tf = [tf]
        cid = self._channel(TOPIC_CAMERA_INFO, CAMERA_CALIBRATION_SCHEMA)
        with signals_held():
            self._add(self._tf_cid, ns, dumps({"transforms": self.scene.transforms(stamp(ns))
                                               + [tf]}))
            self._add(cid, ns, dumps(calib))
        return str(tf["child_frame_id"])

    def log_frame_transforms(self, t_s: float, transforms: Sequence[Mapping[str, Any]]) -> None:
        """Writes poses of frames (foxglove.FrameTransforms) on /bws/transforms.

        Each transform: parent_frame_id, child_frame_id, translation {x, y, z} [m],
        rotation {x, y, z, w} (unit quaternion); its timestamp defaults to t_s. A transform
        with a non-finite number (a diverged run) is left out: the official schema wants
        numbers, and Foxglove keeps the frame's last pose.
        """
        self._require_open()
        ns = time_ns(float(t_s)) + self.log_time_zero_ns
        out = []
        for i, tf in enumerate(transforms):
            try:
                item = {
                    "timestamp": tf.get("timestamp", stamp(ns)),
                    "parent_frame_id": str(tf["parent_frame_id"]),
                    "child_frame_id": str(tf["child_frame_id"]),
                    "translation": {k: float(tf["translation"][k]) for k in ("x", "y", "z")},
                    "rotation": {k: float(tf["rotation"][k]) for k in ("x", "y", "z", "w")},
                }
            except (KeyError, TypeError) as exc:
                raise ValueError(
                    f"transform {i} needs parent_frame_id, child_frame_id, translation {{x,y,z}} "
                    f"and rotation {{x,y,z,w}}; missing {exc}"
                ) from None
            values = [*item["translation"].values(), *item["rotation"].values()]
            if all(math.isfinite(v) for v in values):
                out.append(item)
        cid = self._channel(TOPIC_TRANSFORMS, FRAME_TRANSFORMS_SCHEMA)
        with signals_held():
            self._release(ns)
            self._add(cid, ns, dumps({"transforms": out}))
            self._flush_if_due()

    def flush(self) -> None:
        """Closes the chunk in progress and hands everything written to the OS."""
        self._require_open()
        with signals_held():
            self._flush()

    # -- internals ----------------------------------------------------------------------
    def _require_open(self) -> None:
        if self._writer is None:
            raise McapError(
                f"MCAP file {str(self.path)!r} is not open (use RunLogger as a context manager)"
            )
        if self._scene_build is not None:  # the first write after open(): the scene's part
            self._open_rest()

    def _last_t_s(self) -> float:
        return 0.0 if self.last_t_s is None else float(self.last_t_s)

    def _register(self, topic: str, schema: Mapping[str, Any]) -> int:
        sid = self._writer.register_schema(
            name=schema["title"], encoding=SCHEMA_ENCODING, data=json.dumps(schema).encode()
        )
        cid = self._writer.register_channel(
            topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=sid
        )
        self._channels[topic] = cid
        return cid

    def _add(self, cid: int, ns: int, data: bytes) -> None:
        """Writes one message of a channel other than the series (its own sequence)."""
        if ns < self._last_ns:
            raise McapError(
                f"message at t = {ns / 1e9:.9f} s after one at t = {self._last_ns / 1e9:.9f} s: "
                "an MCAP file of bws is written in log-time order"
            )
        self._writer.add_message(cid, ns, data, ns, self._next_seq(cid))
        self._last_ns = ns

    def _channel(self, topic: str, schema: Mapping[str, Any]) -> int:
        if topic not in self._channels:
            with signals_held():
                self._register(topic, schema)
        return self._channels[topic]

    def _flush(self) -> None:
        self._writer.flush()  # closes the chunk, writes its message indexes, flushes the stream
        self._flushed_at = time.monotonic()

    def _flush_if_due(self) -> None:
        # Frames come one by one: close a chunk at least every FLUSH_INTERVAL_S of wall time
        # so that a killed render keeps its frames up to then.
        if time.monotonic() - self._flushed_at >= FLUSH_INTERVAL_S:
            self._flush()

    def _next_seq(self, cid: int) -> int:
        n = self._seq.get(cid, 0)
        self._seq[cid] = n + 1
        return n


def _geometry_template(scene: Any) -> tuple[bytes, tuple[int, ...]]:
    """Returns the JSON template of the scene's geometry (holes 0, 1: sec, nsec)."""
    return json_template(scene.geometry({"sec": hole(0), "nsec": hole(1)}))
