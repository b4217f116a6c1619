"""Writes every run to an MCAP file that Foxglove opens: :class:`RunLogger`.

The file is chunked (zstd), indexed, has a summary and CRCs of data section, summary and
chunks, so Foxglove can seek in it; it is written with the public record classes of
``mcap`` (:mod:`bws_mj.mcap.chunks`: a batch of rows' records in one call, laid out by
one compiled pass over orjson's text of the batch, :mod:`bws_mj.mcap.assemble`; the 3D
scene's instants from JSON templates) and in global log-time order (chunks do not overlap
in time: a seek reads only the chunks of that time). Its channels are those of
:mod:`bws_mj.mcap.schemas`, its metadata records
those of :mod:`bws_mj.mcap.provenance`; with ``scene`` it also carries the device in 3D
(:mod:`bws_mj.mcap.scene3d`: geometry once, body transforms and tendons at ``viz_rate_hz``,
from the logged rows) and it attaches the Foxglove layout ``bws-review.json``, the
parameters as TOML and, with the scene, the compiled MJCF. ``scene=True`` builds the scene
(MuJoCo compiles and the MJCF, which release the GIL) in a thread of its own from
:meth:`RunLogger.open` on, so that the simulation starts meanwhile; the first write after
open() writes its part of the file, in the order a logger given the scene built writes it
(the same bytes). A render logs its frames after the run: ``hold_rows`` keeps the rows until a frame (or the
end) of a later time releases them, so that series, scene and video stay in time order. Nothing is lost on a stop: each batch of rows from ``simulate`` (0.25 s of simulated time)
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
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from typing import Any, Literal, Self

import numpy as np

from bws_mj import __version__
from bws_mj.errors import McapError
from bws_mj.interrupts import signals_held
from bws_mj.mcap.attachments import attachment_files, fitted_layout
from bws_mj.mcap.chunks import message_records
from bws_mj.mcap.encoding import dumps, finite_only, stamp, time_ns
from bws_mj.mcap.provenance import (
    end_record,
    mcap_library,
    reproducible,
    start_records,
)
from bws_mj.mcap.row_batch import Records, after_rows, frame_items
from bws_mj.mcap.scene_stream import SceneStream
from bws_mj.mcap.schemas import (
    CAMERA_CALIBRATION_SCHEMA,
    COMPRESSED_VIDEO_SCHEMA,
    FRAME_TRANSFORMS_SCHEMA,
    LOG_SCHEMA,
    METRICS_SCHEMA,
    RUNNING_METRICS_SCHEMA,
    TOPIC_CAMERA_INFO,
    TOPIC_EVENTS,
    TOPIC_METRICS,
    TOPIC_RUNNING,
    TOPIC_TRANSFORMS,
    TOPIC_VIDEO,
)
from bws_mj.mcap.series import RunColumns, SeriesChannels, row_messages
from bws_mj.mcap.stream import McapStream
from bws_mj.params import DEFAULTS, ParamSet

#: Uncompressed bytes after which a chunk is closed (each batch of rows closes one anyway).
CHUNK_SIZE_BYTES = 256 * 1024
#: Longest wall time [s] that video frames or transforms wait in an open chunk.
FLUSH_INTERVAL_S = 1.0
#: Default rate [Hz] of the body transforms and tendon lines of the 3D scene (``--viz-rate``).
VIZ_RATE_HZ = DEFAULTS.run.viz_rate_hz


class RunLogger(McapStream):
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
        super().__init__(path, chunk_size_bytes)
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
        if not (isinstance(viz_rate_hz, (int, float)) and math.isfinite(viz_rate_hz)
                and viz_rate_hz > 0):
            raise McapError(f"the viz rate must be a number of Hz > 0, got {viz_rate_hz!r}")
        # The 3D scene's part of the file: its DeviceScene (True: built from open() on, in a
        # thread of its own; see the property scene), or None.
        self._scene3d = SceneStream(scene, viz_rate_hz)
        self.viz_rate_hz = float(viz_rate_hz)
        self.hold_rows = bool(hold_rows)
        self._cols = RunColumns.of(controller, plant, self.plant_options)
        self.adaptive = self._cols.adaptive
        #: The plant's own signals (the sectioned rope's state) logged after the others.
        self.plant_columns = self._cols.plant_columns
        self.columns = self._cols.columns
        #: The columns of the rows ``on_rows`` takes (those ``simulate`` hands on).
        self.row_columns = self._cols.row_columns
        self.rows_logged = 0
        self.last_t_s: float | None = None
        self.ended: str | None = None
        self._events: Any = None  # bws_mj.mcap.events.RunEvents, from open() on
        self._held: list[np.ndarray] = []  # rows kept back (hold_rows)

    # -- opening and closing ----------------------------------------------------------
    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> Literal[False]:
        scene_error = None
        try:
            if self._writer is not None and self._scene3d.building:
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
        self._create(library=f"bws-mj/{__version__} {mcap_library()}")
        self._series = SeriesChannels.register(self._register, self._cols)
        self._rows_written = 0
        self._register(TOPIC_METRICS, METRICS_SCHEMA)
        self._events_cid = self._register(TOPIC_EVENTS, LOG_SCHEMA)
        self._running_cid = self._register(TOPIC_RUNNING, RUNNING_METRICS_SCHEMA)
        # Here, not at the top: importing bws_mj.mcap.events loads this module (an import cycle).
        from bws_mj.mcap.events import RunEvents

        if all(hasattr(self.params, k) for k in ("safety", "multibody", "review")):
            events_params = self.params
        else:  # parameters as a mapping (start_records takes one): the defaults' thresholds
            events_params = ParamSet()
        self._events = RunEvents(events_params, self.row_columns)
        review = getattr(self.params, "review", None)
        self._scene3d.geometry_period_s = float(getattr(review, "geometry_period_s", 1.0))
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
        if self._scene3d.scene is True:  # built meanwhile: _open_rest writes it when needed
            self._scene3d.start_build(self.params, self.plant_options)
            self._attach(with_scene=False)
            # No message is pending: this only hands the bytes so far to the OS (the file
            # is the same as one flushed after the scene's part).
            self._flush()
            return
        self._attach()
        if self._scene3d.scene is not None:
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
        if self._scene3d.building:
            self._open_rest()
        return self._scene3d.scene

    def _open_rest(self) -> None:
        """Waits for the scene built since open() and writes its part of the file: the MJCF
        attachment, the 3D channels and the geometry, then flushes; raises McapError (once;
        the logger then goes on without a scene) where it could not be built."""
        s3 = self._scene3d
        with s3.lock:  # a second caller waits until the part is written
            if not s3.building:
                return
            try:
                xml, geometry = s3.join(self.path)
                with signals_held():
                    self._writer.add_attachment(create_time=0, log_time=0, name="scene.xml",
                                                media_type="application/xml", data=xml.encode())
                    self._open_scene(geometry)
                    # Not _flush: FLUSH_INTERVAL_S counts from open(), as where the scene
                    # came first.
                    self._writer.flush()
            finally:
                s3.built()

    def _attach(self, *, with_scene: bool = True) -> None:
        """Attaches the Foxglove layout, the parameters (TOML) and, with a scene, the MJCF
        (with_scene=False: not yet, :meth:`_open_rest` attaches it next)."""
        scene = self._scene3d.scene if with_scene else None
        for name, media, text in attachment_files(self.params, self.layout_text(), scene):
            self._writer.add_attachment(
                create_time=0, log_time=0, name=name, media_type=media, data=text.encode()
            )

    def layout_text(self) -> str:
        """Returns the Foxglove layout fitted to the file's channels (those known at open:
        the series of the logged columns, metrics, events; with the scene its topics; for
        a render, hold_rows, the video), as the attachment bws-review.json holds it."""
        return fitted_layout(self.columns, self.params, scene=self._scene3d.scene is not None,
                             render=self.hold_rows)

    def _open_scene(self, geometry: Any = None) -> None:
        """Registers the 3D channels and writes the geometry (at simulated time 0; its
        template, where the scene's thread made it already)."""
        s3 = self._scene3d
        s3.open(self._register, self.row_columns, geometry)
        self._add(s3.scene_cid, self._last_ns, s3.geometry_at(self._last_ns))

    def close(self) -> None:
        """Writes the summary and index and closes the file (idempotent)."""
        if self._writer is None:
            return
        scene_error = None
        with signals_held():
            try:
                if self._scene3d.building:  # the file has the scene's part, as always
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
        seq0 = self._rows_written
        n_rows = rows.shape[0]
        self._rows_written += n_rows
        ns = np.rint(rows[:, 0] * 1e9).astype(np.int64) + self.log_time_zero_ns
        series = self._series
        k = len(series.cids)
        cids = np.tile(np.asarray(series.cids, dtype=np.int64), n_rows)
        times = np.repeat(ns, k)
        if np.all(np.isfinite(rows[:, series.used])):  # the compiled path (bws_mj.mcap.assemble)
            blob, starts = series.records.records(rows, ns, seq0)
        else:  # a non-finite value is left out of its message: message by message
            seqs = np.repeat(np.arange(seq0, seq0 + n_rows, dtype=np.int64), k)
            blob, starts = message_records(cids, seqs, times, row_messages(rows, series.fields))
        rec = Records(cids, times, blob, starts)
        more = self._scene3d.viz_messages(rows, ns) if self.scene is not None else {}
        self._review_messages(rows, ns, more)
        if more:  # each instant's messages right after its row's
            rec = after_rows(rec, k, more, ns, self._next_seq)
        self._writer.add_records(*rec)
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
        if self.scene is not None:
            self._scene3d.geometry_due(rows, ns, out)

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
        self._scene3d.camera_tf = [tf]
        cid = self._channel(TOPIC_CAMERA_INFO, CAMERA_CALIBRATION_SCHEMA)
        with signals_held():
            self._add(self._scene3d.tf_cid, ns,
                      dumps({"transforms": self.scene.transforms(stamp(ns)) + [tf]}))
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
        out = frame_items(ns, transforms)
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
        if self._scene3d.building:  # the first write after open(): the scene's part
            self._open_rest()

    def _last_t_s(self) -> float:
        return 0.0 if self.last_t_s is None else float(self.last_t_s)

    def _flush_if_due(self) -> None:
        # Frames come one by one: close a chunk at least every FLUSH_INTERVAL_S of wall time
        # so that a killed render keeps its frames up to then.
        if time.monotonic() - self._flushed_at >= FLUSH_INTERVAL_S:
            self._flush()
