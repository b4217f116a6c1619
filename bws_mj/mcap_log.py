"""Writes every run to an MCAP file that Foxglove opens, and reads such files back.

The file is chunked (zstd), indexed and has a summary, so Foxglove can seek in it. Every
message is JSON with a JSON Schema (``jsonschema`` schema encoding, ``json`` message
encoding, as the MCAP well-known registry names them) and a ``timestamp {sec, nsec}``
field; ``log_time`` = ``publish_time`` = simulated time [ns].

Channels (one message per logged row of ``bws_mj.loop.LOG_COLUMNS``; field names are
the column names, which carry their units):

==================  =================  =======================================================
topic               schema             fields
==================  =================  =======================================================
/bws/state          bws.State          rope force F and F' (Eq. 1), motor angle and velocity
                                       theta_a, theta_a', torso z, trolley 1 and 2 positions
/bws/reference      bws.Reference      F_d (100)/(102), theta_ad, theta_ad' (A7)/(A9), z (101)
/bws/control        bws.Control        torque, its PD (A6) and compensation (A8)/(A10) parts
/bws/errors         bws.TrackingError  F - F_d, s_a (A1)/(A3), s_p (A2)/(A4)
/bws/estimates      bws.Estimates      a_hat_1..a_hat_8 (A11); adaptive controller only
/bws/metrics        bws.Metrics        one message at the end: the run's metrics, "ended"
/bws/video          foxglove.CompressedVideo   frames of ``bws render`` (on request)
/bws/transforms     foxglove.FrameTransforms   3D poses of the mechanism (on request)
==================  =================  =======================================================

MCAP metadata records: ``bws.run`` (version, git commit, command line, controller, plant,
logged columns), ``bws.parameters`` (every parameter, ``section.field`` -> JSON value),
``bws.scenario``, ``bws.plant_options`` and, at the end, ``bws.end`` (how the run ended).

Nothing is lost on a stop: each batch of rows from ``simulate`` (0.25 s of simulated time)
is closed as its own chunk(s) and flushed to the operating system, with the Python handlers
of SIGINT and SIGTERM deferred while a batch is written. SIGINT/SIGTERM (turned into a
clean "interrupted" end by ``loop.simulate``) and divergence give a complete file whose
``bws.end`` record and metrics say how the run ended. After SIGKILL the file has no
summary or footer, but every chunk written before the kill is complete, and
:func:`read_info` / :func:`read_timeseries` with ``recover=True`` read it back (video
frames and transforms wait at most ``FLUSH_INTERVAL_S`` of wall time in an open chunk).
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import operator
import os
import shlex
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Self

import numpy as np

from bws_mj import __version__
from bws_mj.errors import McapError

#: Uncompressed bytes after which a chunk is closed (each batch of rows closes one anyway).
CHUNK_SIZE_BYTES = 256 * 1024
#: Longest wall time [s] that video frames or transforms wait in an open chunk.
FLUSH_INTERVAL_S = 1.0
MCAP_MAGIC = b"\x89MCAP0\r\n"
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"

TOPIC_STATE = "/bws/state"
TOPIC_REFERENCE = "/bws/reference"
TOPIC_CONTROL = "/bws/control"
TOPIC_ERRORS = "/bws/errors"
TOPIC_ESTIMATES = "/bws/estimates"
TOPIC_METRICS = "/bws/metrics"
TOPIC_VIDEO = "/bws/video"
TOPIC_TRANSFORMS = "/bws/transforms"

#: ``sec``/``nsec`` time as the Foxglove schemas spell it.
_TIME_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}

_FIELD_DOC = {
    "t_s": "simulated time [s]",
    "force_N": "rope force F_l = theta_p [N] (Eq. 1), as the rope carries it",
    "force_measured_N": "rope force as the controller measured it [N] (sensor noise, quantization, delay)",
    "force_rate_N_per_s": "rope force rate F_l' = theta_p' [N/s]",
    "motor_angle_rad": "motor angle theta_a [rad]",
    "motor_velocity_rad_per_s": "motor velocity theta_a' [rad/s]",
    "torso_z_m": "torso (harness) position z_p as the plant has it [m]",
    "trolley1_x_m": "trolley 1 position x_1 = r theta_a [m]",
    "trolley2_x_m": "trolley 2 position x_w [m]",
    "force_ref_N": "set rope force F_d [N] (Eq. 100 or 102)",
    "motor_angle_ref_rad": "virtual set motor angle theta_ad [rad] (integral of A7/A9)",
    "motor_velocity_ref_rad_per_s": "virtual set motor velocity theta_ad' [rad/s] (A7)/(A9)",
    "torso_z_ref_m": "prescribed torso motion z_p [m] (Eq. 101)",
    "torque_Nm": "motor torque u [N m], held for one control period",
    "torque_pd_Nm": "PD part of the torque K_Da s_a [N m] (A6)",
    "torque_comp_Nm": "compensation (model) part of the torque [N m] (A8)/(A10)",
    "force_error_N": "force tracking error F_l - F_d [N]",
    "s_a_rad_per_s": "sliding variable s_a of the active part [rad/s] (A1)/(A3)",
    "s_p_N_per_s": "sliding variable s_p of the passive part [N/s] (A2)/(A4)",
}
for _i in range(1, 9):
    _FIELD_DOC[f"a_hat_{_i}"] = f"adaptive estimate a_hat_{_i} of a_{_i} (Eq. 33, A11)"


@dataclass(frozen=True)
class SeriesChannel:
    """Returns one time-series channel: topic, schema name, description and columns."""

    topic: str
    schema_name: str
    description: str
    columns: tuple[str, ...]

    def schema(self) -> dict[str, Any]:
        """Returns the channel's JSON Schema (Foxglove reads ``title`` as the schema name)."""
        props: dict[str, Any] = {"timestamp": dict(_TIME_SCHEMA, description="simulated time")}
        if self.topic == TOPIC_STATE:
            props["t_s"] = {"type": "number", "description": _FIELD_DOC["t_s"]}
        for c in self.columns:
            doc = _FIELD_DOC.get(c, f"logged column {c} (see bws_mj.loop.LOG_COLUMNS)")
            props[c] = {"type": "number", "description": doc + "; null if not finite"}
        return {
            "title": self.schema_name,
            "description": self.description,
            "type": "object",
            "properties": props,
        }


SERIES_CHANNELS: tuple[SeriesChannel, ...] = (
    SeriesChannel(
        TOPIC_STATE,
        "bws.State",
        "Measured state of the device",
        (
            "force_N",
            "force_measured_N",
            "force_rate_N_per_s",
            "motor_angle_rad",
            "motor_velocity_rad_per_s",
            "torso_z_m",
            "trolley1_x_m",
            "trolley2_x_m",
        ),
    ),
    SeriesChannel(
        TOPIC_REFERENCE,
        "bws.Reference",
        "References of the controller",
        ("force_ref_N", "motor_angle_ref_rad", "motor_velocity_ref_rad_per_s", "torso_z_ref_m"),
    ),
    SeriesChannel(
        TOPIC_CONTROL,
        "bws.Control",
        "Control torque and its parts",
        ("torque_Nm", "torque_pd_Nm", "torque_comp_Nm"),
    ),
    SeriesChannel(
        TOPIC_ERRORS,
        "bws.TrackingError",
        "Tracking errors",
        ("force_error_N", "s_a_rad_per_s", "s_p_N_per_s"),
    ),
    SeriesChannel(
        TOPIC_ESTIMATES,
        "bws.Estimates",
        "Adaptive parameter estimates a_hat (A11)",
        tuple(f"a_hat_{i}" for i in range(1, 9)),
    ),
)
SERIES_TOPICS = tuple(c.topic for c in SERIES_CHANNELS)


def channels_for(columns: Sequence[str]) -> list[SeriesChannel]:
    """Returns the time-series channels that carry ``columns`` (a run's logged columns).

    Each channel keeps the columns of its declared ones that are logged; a logged column
    no channel declares goes on /bws/state, so nothing ``simulate`` logs is dropped. A
    channel with no column (the estimates of the model-based controller) is left out.
    """
    declared = {c for ch in SERIES_CHANNELS for c in ch.columns} | {"t_s"}
    extra = tuple(c for c in columns if c not in declared)
    out = []
    for ch in SERIES_CHANNELS:
        cols = tuple(c for c in ch.columns if c in columns)
        if ch.topic == TOPIC_STATE:
            cols += extra
        cols = tuple(dict.fromkeys(cols))  # a JSON key once
        if cols:
            out.append(dataclasses.replace(ch, columns=cols))
    return out


METRICS_SCHEMA: dict[str, Any] = {
    "title": "bws.Metrics",
    "description": "Metrics of the run, written once at its end (see bws_mj.loop.simulate)",
    "type": "object",
    "properties": {
        "timestamp": dict(_TIME_SCHEMA, description="simulated time at the end of the run"),
        "ended": {"type": "string", "description": "completed, diverged, interrupted or error"},
        "stable": {"type": "boolean"},
        "simulated_s": {"type": "number", "description": "simulated time reached [s]"},
        "control_rate_hz": {"type": "number"},
        "max_force_error_N": {"type": "number"},
        "rms_force_error_N": {"type": "number"},
        "message": {"type": "string"},
    },
}

#: foxglove.CompressedVideo (field names as the official JSON schema has them).
COMPRESSED_VIDEO_SCHEMA: dict[str, Any] = {
    "title": "foxglove.CompressedVideo",
    "description": "A single frame of a compressed video bitstream",
    "type": "object",
    "properties": {
        "timestamp": dict(_TIME_SCHEMA, description="Timestamp of video frame"),
        "frame_id": {"type": "string", "description": "Frame of reference for the video"},
        "data": {
            "type": "string",
            "contentEncoding": "base64",
            "description": "Compressed video frame data (H.264: Annex B, one frame, no B-frames)",
        },
        "format": {"type": "string", "description": "Video format: h264, h265, vp9 or av1"},
    },
}

_VECTOR3 = {
    "title": "foxglove.Vector3",
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z")},
}
_QUATERNION = {
    "title": "foxglove.Quaternion",
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z", "w")},
}

#: foxglove.FrameTransforms (field names as the official JSON schema has them).
FRAME_TRANSFORMS_SCHEMA: dict[str, Any] = {
    "title": "foxglove.FrameTransforms",
    "description": "An array of FrameTransform messages",
    "type": "object",
    "properties": {
        "transforms": {
            "type": "array",
            "description": "Array of transforms",
            "items": {
                "title": "foxglove.FrameTransform",
                "description": "A transform between two reference frames in 3D space",
                "type": "object",
                "properties": {
                    "timestamp": dict(_TIME_SCHEMA, description="Timestamp of transform"),
                    "parent_frame_id": {
                        "type": "string",
                        "description": "Name of the parent frame",
                    },
                    "child_frame_id": {"type": "string", "description": "Name of the child frame"},
                    "translation": dict(
                        _VECTOR3, description="Translation component of the transform"
                    ),
                    "rotation": dict(
                        _QUATERNION, description="Rotation component of the transform"
                    ),
                },
            },
        }
    },
}


def _log_columns() -> tuple[str, ...]:
    from bws_mj.loop import LOG_COLUMNS

    return LOG_COLUMNS


def logged_columns(adaptive: bool) -> tuple[str, ...]:
    """Returns the columns a run logs: those of ``RunResult.columns`` for that controller."""
    from bws_mj.loop import BASE_COLUMNS, LOG_COLUMNS

    return LOG_COLUMNS if adaptive else BASE_COLUMNS


def _is_adaptive(controller: Any, params: Any) -> bool:
    """Returns whether the controller (object or name) logs adaptive estimates a_hat."""
    flag = getattr(controller, "adaptive", None)
    if flag is not None:
        return bool(flag)
    try:  # a name: ask the controller class (there may be more than the paper's two)
        from controllers.base import make_controller

        return bool(make_controller(str(controller), params, 1e-3).adaptive)
    except Exception:  # noqa: BLE001 - an unknown name: simulate will say so
        return str(controller) == "adaptive"


def time_ns(t_s: float) -> int:
    """Returns simulated time t_s [s] as integer nanoseconds (MCAP log_time)."""
    if not math.isfinite(t_s) or t_s < 0:
        raise ValueError(f"log time must be a finite number of seconds >= 0, got {t_s!r}")
    return round(t_s * 1e9)


def _stamp(ns: int) -> dict[str, int]:
    sec, nsec = divmod(ns, 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _clean(x: Any) -> Any:
    """Returns x with non-finite floats as None and numpy scalars/arrays as Python values."""
    if isinstance(x, np.ndarray):
        x = x.tolist()
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, Mapping):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def _dumps(obj: Any) -> bytes:
    return json.dumps(_clean(obj), allow_nan=False, separators=(",", ":")).encode()


def git_commit() -> str:
    """Returns the git commit of the bws-mj source tree, "unknown" where there is none."""
    try:
        here = Path(__file__).resolve().parent
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
        commit = out.stdout.strip()
        if out.returncode != 0 or not commit:
            return "unknown"
        dirty = subprocess.run(
            # --no-optional-locks: never take .git/index.lock from under a concurrent commit
            ["git", "--no-optional-locks", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
        if dirty.returncode == 0 and dirty.stdout.strip():
            commit += "-dirty"
        return commit
    except Exception:  # noqa: BLE001 - a missing git or repository must never fail a run
        return "unknown"


def _now_utc() -> str:
    """Returns the wall-clock time now, ISO 8601 UTC to the second (metadata only)."""
    return datetime.now(UTC).isoformat(timespec="seconds")


@contextmanager
def _signals_held() -> Iterator[None]:
    """Holds SIGINT/SIGTERM off while the block runs; they take effect when it ends.

    Python runs signal handlers in the main thread between bytecodes, so a handler that
    raises (KeyboardInterrupt) could stop a write half-way. Inside the block a recording
    handler stands in; afterwards the old handlers return and each signal caught is
    raised again, so SIGTERM still ends the run "interrupted" one batch later.
    """
    if threading.current_thread() is not threading.main_thread():
        yield  # handlers never run in this thread
        return
    caught: list[int] = []

    def hold(signum: int, frame: Any) -> None:
        caught.append(signum)

    old: dict[int, Any] = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, hold)
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
        for sig in dict.fromkeys(caught):
            signal.raise_signal(sig)


class RunLogger:
    """Returns a context manager that streams one run into an MCAP file.

    ``on_rows(rows)`` takes log rows of ``bws_mj.loop.LOG_COLUMNS`` (n, len(LOG_COLUMNS)) as
    ``simulate`` computes them; ``finish(result)`` writes the metrics; leaving the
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
        bulk: bool | None = None,
    ):
        self.path = Path(path)
        self.params = params
        self.scenario = scenario
        self.controller = str(getattr(controller, "name", controller))
        self.plant = str(getattr(plant, "name", plant))
        self.plant_options = dict(plant_options or {})
        self.argv = [str(a) for a in (argv if argv is not None else sys.argv)]
        self.chunk_size_bytes = int(chunk_size_bytes)
        self.adaptive = _is_adaptive(controller, params)
        #: Whether rows go in through the fast path (byte-identical to Writer.add_message).
        self.bulk = _BULK_AVAILABLE if bulk is None else bool(bulk) and _BULK_AVAILABLE
        self.columns = logged_columns(self.adaptive)
        self.rows_logged = 0
        self.last_t_s: float | None = None
        self.ended: str | None = None
        self._fh: Any = None
        self._writer: Any = None
        self._channels: dict[str, int] = {}
        self._series: list[tuple[int, str, Any]] = []  # (channel, %s template, getter)
        self._used: list[int] = []  # columns of LOG_COLUMNS that some channel logs
        self._seq: dict[int, int] = {}  # next sequence number of the other channels
        self._flushed_at = time.monotonic()

    # -- opening and closing ----------------------------------------------------------
    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        try:
            if self._writer is not None and self.ended is None:
                if exc_type is None:
                    how, msg = "unknown", "the logger was closed without the run's metrics"
                elif issubclass(exc_type, KeyboardInterrupt):
                    how, msg = "interrupted", "interrupted"
                else:
                    how, msg = "error", f"{exc_type.__name__}: {exc}"
                self._write_end({"ended": how, "message": msg, "simulated_s": self._last_t_s()})
        finally:
            self.close()
        return False

    def open(self) -> None:
        """Creates the file and writes the header, schemas, channels and run metadata."""
        from mcap.writer import CompressionType, IndexType, Writer

        try:
            self._fh = open(self.path, "wb")  # noqa: SIM115 - open until close()
        except OSError as exc:
            raise McapError(f"cannot write MCAP file {str(self.path)!r}: {exc.strerror}") from None
        fast = ZSTD_LEVEL is not None and _FastZstdWriter is not None
        writer_class = _FastZstdWriter if fast else Writer
        self._writer = writer_class(
            self._fh,
            chunk_size=self.chunk_size_bytes,
            compression=CompressionType.ZSTD,
            index_types=IndexType.ALL,
            use_chunking=True,
            use_statistics=True,
            use_summary_offsets=True,
            repeat_channels=True,
            repeat_schemas=True,
        )
        self._writer.start(profile="", library=f"bws-mj/{__version__} {_mcap_library()}")
        log_cols = _log_columns()
        self._used = [log_cols.index(c) for c in self.columns]
        order: list[int] = []  # per row: columns of [timestamp, *LOG_COLUMNS], message by message
        row_tmpl: list[str] = []
        for ch in channels_for(self.columns):
            cid = self._register(ch.topic, ch.schema())
            # Simulated time t_s [s] exactly (log_time is it rounded to ns) goes on the state.
            names = (("t_s",) if ch.topic == TOPIC_STATE else ()) + ch.columns
            # %r of a Python float is its shortest repr, which JSON reads back exactly.
            row_tmpl.append('{"timestamp":%s' + "".join(f',"{n}":%r' for n in names) + "}")
            head = '{"timestamp":{"sec":%d,"nsec":%d}'
            tmpl_s = head + "".join(f',"{n}":%s' for n in names) + "}"
            idx = [self.columns.index(n) for n in names]  # into the used columns
            self._series.append((cid, tmpl_s, operator.itemgetter(*idx)))
            order += [0] + [1 + log_cols.index(n) for n in names]
        self._order = np.array(order)
        self._row_tmpl = "\n".join(row_tmpl) + "\n"  # JSON text here never holds a newline
        self._batch_tmpl: dict[int, str] = {}
        self._row_cids = [cid for cid, _, _ in self._series]
        self._register(TOPIC_METRICS, METRICS_SCHEMA)
        self._write_start_metadata()
        self._flush()

    def close(self) -> None:
        """Writes the summary and index and closes the file (idempotent)."""
        if self._writer is None:
            return
        with _signals_held():
            try:
                self._writer.finish()
            finally:
                self._writer = None
                self._fh.close()
                self._fh = None

    # -- time series --------------------------------------------------------------------
    def on_rows(self, rows: np.ndarray) -> None:
        """Writes one message per row on each time-series channel, then flushes a chunk.

        ``rows`` (n, len(LOG_COLUMNS)): columns of ``bws_mj.loop.LOG_COLUMNS``, t_s first.
        """
        self._require_open()
        rows = np.asarray(rows, dtype=float)
        ncol = len(_log_columns())
        if rows.ndim != 2 or rows.shape[1] != ncol:
            raise ValueError(f"rows must have shape (n, {ncol}), got {rows.shape}")
        if rows.shape[0] == 0:
            return
        t = rows[:, 0]
        if not (np.all(np.isfinite(t)) and t[0] >= 0):
            raise ValueError("row times t_s must be finite and >= 0")
        batch = self._messages(rows)
        with _signals_held():
            if self.bulk:
                _add_messages_bulk(self._writer, batch, self.chunk_size_bytes)
            else:
                add = self._writer.add_message
                for cid, n, seq, data in zip(
                    batch.cids.tolist(), batch.ns.tolist(), batch.seqs.tolist(), batch.datas
                ):
                    add(cid, n, data, n, seq)
            self.rows_logged += rows.shape[0]
            self.last_t_s = float(t[-1])
            self._flush()

    def _messages(self, rows: np.ndarray) -> _Batch:
        """Returns the messages of the rows: channel, log time [ns], sequence, JSON; row-major.

        Row-major order means every complete chunk holds whole rows of every channel (up
        to the one row where a size-limited chunk is cut).
        """
        n_rows = rows.shape[0]
        ns_arr = np.rint(rows[:, 0] * 1e9).astype(np.int64)
        ns = ns_arr.tolist()
        cids = self._row_cids
        k = len(cids)
        batch_ns = np.repeat(ns_arr, k)
        batch_cids = np.tile(np.array(cids, dtype=np.int64), n_rows)
        batch_seqs = np.repeat(
            np.arange(self.rows_logged, self.rows_logged + n_rows, dtype=np.int64), k
        )
        if np.all(np.isfinite(rows[:, self._used])):
            # One %-format for the whole batch: the cost is float repr, not Python overhead.
            aug = np.empty((n_rows, 1 + rows.shape[1]), dtype=object)
            aug[:, 0] = ['{"sec":%d,"nsec":%d}' % divmod(n, 1_000_000_000) for n in ns]  # noqa: UP031
            aug[:, 1:] = rows  # Python floats
            tmpl = self._batch_tmpl.get(n_rows)
            if tmpl is None:
                tmpl = self._batch_tmpl[n_rows] = self._row_tmpl * n_rows
            blob = (tmpl % tuple(aug[:, self._order].ravel().tolist())).encode()
        else:  # JSON has no NaN or Infinity: those become null
            vals = [
                [repr(v) if math.isfinite(v) else "null" for v in r]
                for r in rows[:, self._used].tolist()
            ]
            datas = [
                (tmpl_s % ((n // 1_000_000_000, n % 1_000_000_000) + get(v))).encode()
                for n, v in zip(ns, vals)
                for _, tmpl_s, get in self._series
            ]
            blob = b"".join(d + b"\n" for d in datas)
        return _Batch(batch_cids, batch_ns, batch_seqs, blob)

    # -- end of the run -----------------------------------------------------------------
    def finish(self, result: Any) -> None:
        """Writes the run's metrics (``result.metrics``, incl. "ended") on /bws/metrics."""
        self._require_open()
        if self.ended is not None:
            raise McapError(f"the run in {str(self.path)!r} already ended ({self.ended})")
        metrics = dict(getattr(result, "metrics", result))
        self._write_end(metrics)

    def _write_end(self, metrics: Mapping[str, Any]) -> None:
        metrics = dict(metrics)
        t_end = metrics.get("simulated_s")
        if not isinstance(t_end, (int, float)) or not math.isfinite(t_end) or t_end < 0:
            t_end = self._last_t_s()
        ns = time_ns(float(t_end))
        msg = {"timestamp": _stamp(ns), **metrics}
        with _signals_held():
            self._writer.add_message(self._channels[TOPIC_METRICS], ns, _dumps(msg), ns, 0)
            self._writer.add_metadata(
                "bws.end",
                {
                    "ended": str(metrics.get("ended", "unknown")),
                    "message": str(metrics.get("message", "")),
                    "simulated_s": repr(float(t_end)),
                    "rows_logged": str(self.rows_logged),
                    "metrics_json": _dumps(metrics).decode(),
                },
            )
            self._flush()
        self.ended = str(metrics.get("ended", "unknown"))

    # -- other channels for bws render ----------------------------------------------------
    def log_video_frame(
        self, t_s: float, data: bytes, *, frame_id: str = "camera", format: str = "h264"
    ) -> None:
        """Writes one compressed video frame (foxglove.CompressedVideo) on /bws/video.

        ``data``: one frame of Annex-B H.264 (no B-frames; key frames carry SPS/PPS).
        """
        self._require_open()
        ns = time_ns(float(t_s))
        msg = {
            "timestamp": _stamp(ns),
            "frame_id": str(frame_id),
            "data": base64.b64encode(bytes(data)).decode("ascii"),
            "format": str(format),
        }
        cid = self._channel(TOPIC_VIDEO, COMPRESSED_VIDEO_SCHEMA)
        with _signals_held():
            self._writer.add_message(cid, ns, _dumps(msg), ns, self._next_seq(cid))
            self._flush_if_due()

    def log_frame_transforms(self, t_s: float, transforms: Sequence[Mapping[str, Any]]) -> None:
        """Writes poses of frames (foxglove.FrameTransforms) on /bws/transforms.

        Each transform: parent_frame_id, child_frame_id, translation {x, y, z} [m],
        rotation {x, y, z, w} (unit quaternion); its timestamp defaults to t_s.
        """
        self._require_open()
        ns = time_ns(float(t_s))
        out = []
        for i, tf in enumerate(transforms):
            try:
                item = {
                    "timestamp": tf.get("timestamp", _stamp(ns)),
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
            out.append(item)
        cid = self._channel(TOPIC_TRANSFORMS, FRAME_TRANSFORMS_SCHEMA)
        with _signals_held():
            self._writer.add_message(cid, ns, _dumps({"transforms": out}), ns, self._next_seq(cid))
            self._flush_if_due()

    def flush(self) -> None:
        """Closes the chunk in progress and hands everything written to the OS."""
        self._require_open()
        with _signals_held():
            self._flush()

    # -- internals ----------------------------------------------------------------------
    def _require_open(self) -> None:
        if self._writer is None:
            raise McapError(
                f"MCAP file {str(self.path)!r} is not open (use RunLogger as a context manager)"
            )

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

    def _channel(self, topic: str, schema: Mapping[str, Any]) -> int:
        if topic not in self._channels:
            with _signals_held():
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

    def _write_start_metadata(self) -> None:
        w = self._writer
        w.add_metadata(
            "bws.run",
            {
                "bws_mj_version": __version__,
                "git_commit": git_commit(),
                "command_line": shlex.join(self.argv),
                "argv_json": json.dumps(self.argv),
                "controller": self.controller,
                "plant": self.plant,
                "columns_json": json.dumps(list(self.columns)),
                "created_utc": _now_utc(),
                "python": sys.version.split()[0],
                "mcap_library": _mcap_library(),
            },
        )
        params = self.params.to_dict() if hasattr(self.params, "to_dict") else dict(self.params)
        w.add_metadata(
            "bws.parameters",
            {
                f"{sec}.{name}": json.dumps(_clean(v))
                for sec, fields in params.items()
                for name, v in fields.items()
            },
        )
        scen = {
            "reference": getattr(self.scenario, "reference", None),
            "compensation": getattr(self.scenario, "compensation", None),
            "duration_s": getattr(self.scenario, "duration_s", None),
        }
        try:
            win = self.scenario.evaluation_window(self.params)
            scen["evaluation_window_s"] = [float(win[0]), float(win[1])]
        except Exception:  # noqa: BLE001, S110 - metadata is best effort beyond the three fields
            pass
        w.add_metadata("bws.scenario", {k: json.dumps(_clean(v)) for k, v in scen.items()})
        w.add_metadata(
            "bws.plant_options",
            {str(k): json.dumps(_clean(v), default=str) for k, v in self.plant_options.items()},
        )


def _bulk_available() -> bool:
    try:
        from mcap._chunk_builder import ChunkBuilder
        from mcap.writer import Writer
    except ImportError:  # pragma: no cover
        return False
    try:
        cb = ChunkBuilder()
        return (
            callable(getattr(Writer, "_Writer__finalize_chunk", None))
            and hasattr(cb.record_writer, "_buffer")
            and hasattr(cb, "message_indices")
            and hasattr(cb, "num_messages")
        )
    except Exception:  # noqa: BLE001 - any other mcap version: use the public API
        return False


def _message_index(channel_id: int) -> Any:
    """Returns an empty MessageIndex record that writes its entries in one call."""
    global _PackedMessageIndex
    if _PackedMessageIndex is None:
        from mcap.opcode import Opcode
        from mcap.records import MessageIndex

        class _Packed(MessageIndex):
            def write(self, stream: Any) -> None:  # the bytes of MessageIndex.write
                stream.start_record(Opcode.MESSAGE_INDEX)
                stream.write2(self.channel_id)
                stream.write4(len(self.records) * 16)
                stream.write(np.asarray(self.records, dtype="<u8").reshape(-1).tobytes())
                stream.finish_record()

        _PackedMessageIndex = _Packed
    return _PackedMessageIndex(channel_id=channel_id, records=[])


_PackedMessageIndex: Any = None


@dataclass
class _Batch:
    """Returns messages to write: channel ids, log times [ns], sequences (int64 arrays) and
    their JSON texts, each ended by a newline (JSON text here never holds one), in ``blob``.
    """

    cids: np.ndarray
    ns: np.ndarray
    seqs: np.ndarray
    blob: bytes

    def __post_init__(self) -> None:
        raw = np.frombuffer(self.blob, dtype=np.uint8)
        newline = raw == 10
        self.ends = np.flatnonzero(newline)  # where each message's newline is
        self.lens = np.diff(self.ends, prepend=-1) - 1  # bytes of each message
        self.data = raw[~newline]  # the messages' bytes, back to back
        if len(self.ends) != len(self.cids):
            raise ValueError(f"{len(self.ends)} messages for {len(self.cids)} channel ids")

    def __len__(self) -> int:
        return len(self.cids)

    @property
    def datas(self) -> list[bytes]:
        """Returns the JSON text of each message."""
        return self.blob.split(b"\n")[:-1]

    def __getitem__(self, s: slice) -> _Batch:
        a, b, _ = s.indices(len(self))
        lo = 0 if a == 0 else int(self.ends[a - 1]) + 1
        hi = 0 if b == 0 else int(self.ends[b - 1]) + 1
        return _Batch(self.cids[a:b], self.ns[a:b], self.seqs[a:b], self.blob[lo : max(lo, hi)])


#: A Message record's fixed part: opcode, record length, channel, sequence, log and publish time.
_MESSAGE_HEADER = np.dtype(
    [
        ("op", "u1"),
        ("length", "<u8"),
        ("channel", "<u2"),
        ("sequence", "<u4"),
        ("log_time", "<u8"),
        ("publish_time", "<u8"),
    ]
)
assert _MESSAGE_HEADER.itemsize == 31
_MESSAGE_OPCODE = 0x05


def _add_messages_bulk(writer: Any, batch: _Batch, chunk_size: int) -> None:
    """Appends messages to the writer's open chunk as ``Writer.add_message`` would, faster.

    Writes the same bytes, message indexes and statistics as calling
    ``add_message(channel_id, log_time, data, log_time, sequence)`` for each message in
    turn, with the record headers built by numpy (mcap-python 1.x internals; a test
    compares both paths byte for byte).
    """
    m = len(batch)
    if m == 0:
        return
    stats = writer._Writer__statistics
    cb = writer._Writer__chunk_builder
    lens = batch.lens
    hdr = np.empty(m, dtype=_MESSAGE_HEADER)
    hdr["op"] = _MESSAGE_OPCODE
    hdr["length"] = 22 + lens
    hdr["channel"] = batch.cids
    hdr["sequence"] = batch.seqs
    hdr["log_time"] = batch.ns
    hdr["publish_time"] = batch.ns
    # All records back to back: each 31-byte header, then its JSON.
    rec_end = np.cumsum(31 + lens)  # end of each record, relative to the batch start
    rec_start = rec_end - (31 + lens)
    records = np.empty(int(rec_end[-1]), dtype=np.uint8)
    is_header = np.zeros(len(records), dtype=bool)
    at = (rec_start[:, None] + np.arange(31)).ravel()
    records[at] = np.frombuffer(hdr.tobytes(), dtype=np.uint8)
    is_header[at] = True
    records[~is_header] = batch.data
    i0 = 0
    while i0 < m:
        start = cb.record_writer.count
        base = int(rec_start[i0])
        ends = start + rec_end[i0:] - base
        # Writer closes the chunk after the message that takes it past chunk_size.
        over = np.flatnonzero(ends > chunk_size)
        i1 = m if len(over) == 0 else i0 + int(over[0]) + 1
        offs = start + rec_start[i0:i1] - base  # record offsets in the chunk (message index)
        cb.record_writer._buffer.write(records[base : int(rec_end[i1 - 1])].tobytes())
        # The message indexes, statistics and chunk times add_message keeps.
        seg_ns = batch.ns[i0:i1]
        seg_cids = batch.cids[i0:i1]
        for cid in dict.fromkeys(seg_cids.tolist()):  # first-appearance order, as add_message
            sel = seg_cids == cid
            index = cb.message_indices.get(cid)
            if index is None:
                index = cb.message_indices[cid] = _message_index(cid)
            index.records.extend(zip(seg_ns[sel].tolist(), offs[sel].tolist()))
            stats.channel_message_counts[cid] += int(np.count_nonzero(sel))
        lo, hi = int(seg_ns.min()), int(seg_ns.max())
        stats.message_start_time = (
            lo if stats.message_count == 0 else min(lo, stats.message_start_time)
        )
        stats.message_end_time = max(hi, stats.message_end_time)
        stats.message_count += i1 - i0
        cb.message_start_time = lo if cb.num_messages == 0 else min(lo, cb.message_start_time)
        cb.message_end_time = max(hi, cb.message_end_time)
        cb.num_messages += i1 - i0
        if len(over):
            writer._Writer__finalize_chunk()
        i0 = i1


_BULK_AVAILABLE = _bulk_available()

#: zstd level of the chunks (mcap-python's own is 3): level 1 is faster here and, on these
#: JSON chunks, smaller too (20 s adaptive run: 0.046 s vs 0.065 s, 4.5 vs 5.0 MB).
#: None: mcap-python's default.
ZSTD_LEVEL: int | None = 1


def _make_fast_zstd_writer() -> Any:
    from mcap.writer import Writer

    class _Writer(Writer):
        """Returns an mcap Writer whose chunks are zstd level ZSTD_LEVEL (one reused context)."""

        def _Writer__finalize_chunk(self) -> None:  # the name Writer's own calls resolve to
            import mcap.writer as mw

            shim = _ZstdShim.get()
            real = mw.zstandard
            mw.zstandard = shim  # what Writer's finalize calls compress() on, for this call
            try:
                Writer._Writer__finalize_chunk(self)  # type: ignore[attr-defined]
            finally:
                mw.zstandard = real

    return _Writer


class _ZstdShim:
    """Returns a stand-in for the zstandard module whose compress() uses ZSTD_LEVEL."""

    _one: _ZstdShim | None = None

    def __init__(self, level: int):
        import zstandard

        self.level = level
        self._ctx = zstandard.ZstdCompressor(level=level)

    def compress(self, data: bytes) -> bytes:
        return self._ctx.compress(data)

    @classmethod
    def get(cls) -> _ZstdShim:
        level = 3 if ZSTD_LEVEL is None else ZSTD_LEVEL
        if cls._one is None or cls._one.level != level:
            cls._one = cls(level)
        return cls._one


try:
    _FastZstdWriter: Any = _make_fast_zstd_writer() if _BULK_AVAILABLE else None
except Exception:  # noqa: BLE001 - any other mcap version: its own Writer
    _FastZstdWriter = None


def _mcap_library() -> str:
    try:
        from mcap.writer import LIBRARY_IDENTIFIER

        return str(LIBRARY_IDENTIFIER)
    except ImportError:  # pragma: no cover
        return "mcap-python"


# ----------------------------------------------------------------------------------------
# Reading (bws inspect, bws export)
# ----------------------------------------------------------------------------------------

_FOOTER_BYTES = 1 + 8 + 20  # opcode, record length, summary_start, summary_offset_start, crc


@dataclass
class ChannelInfo:
    """Returns what a file holds on one channel."""

    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    message_count: int


@dataclass
class McapInfo:
    """Returns the contents of an MCAP file: channels, counts, time range and metadata.

    ``complete`` is False for a file without footer and summary (its writer was killed);
    then the figures are those of the complete chunks read back (``recover=True``).
    """

    path: Path
    size_bytes: int
    complete: bool
    library: str
    profile: str
    channels: list[ChannelInfo]
    metadata: dict[str, dict[str, str]]
    message_count: int
    start_ns: int | None
    end_ns: int | None
    chunk_count: int
    compression: list[str]
    problem: str = ""

    def channel(self, topic: str) -> ChannelInfo | None:
        """Returns the channel with that topic, None if the file has none."""
        return next((c for c in self.channels if c.topic == topic), None)

    @property
    def ended(self) -> str:
        """Returns how the run ended (from the ``bws.end`` metadata), "unknown" without it."""
        return self.metadata.get("bws.end", {}).get("ended", "unknown")


@dataclass
class _Scan:
    header: Any = None
    schemas: dict[int, Any] = field(default_factory=dict)
    channels: dict[int, Any] = field(default_factory=dict)
    metadata: list[Any] = field(default_factory=list)
    counts: dict[int, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None
    chunks: int = 0
    compression: set[str] = field(default_factory=set)
    footer: bool = False
    error: str = ""


def _check_file(path: Path) -> tuple[int, bool]:
    """Returns (size in bytes, has a footer) of an MCAP file; McapError if it is none."""
    if not path.exists():
        raise McapError(
            f"no such file: {str(path)!r} (give an MCAP file, e.g. OUT/run.mcap of `bws simulate`)"
        )
    if not path.is_file():
        raise McapError(f"{str(path)!r} is not a file (give an MCAP file, e.g. OUT/run.mcap)")
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
            tail = b""
            if size >= 2 * len(MCAP_MAGIC) + _FOOTER_BYTES:
                f.seek(-(len(MCAP_MAGIC) + _FOOTER_BYTES), os.SEEK_END)
                tail = f.read()
    except OSError as exc:
        raise McapError(f"cannot read {str(path)!r}: {exc.strerror}") from None
    if head != MCAP_MAGIC:
        raise McapError(
            f"{str(path)!r} is not an MCAP file: it does not start with the MCAP magic bytes "
            f"(valid: an .mcap file such as OUT/run.mcap written by `bws simulate`)"
        )
    complete = (
        len(tail) == len(MCAP_MAGIC) + _FOOTER_BYTES
        and tail.endswith(MCAP_MAGIC)
        and tail[0] == 0x02
        and struct.unpack("<Q", tail[1:9])[0] == 20
    )
    return size, complete


def _scan(path: Path, *, messages: Any = None) -> _Scan:
    """Returns what a sequential read finds, stopping at the first incomplete record.

    ``messages(channel, message)`` is called for each message of each complete chunk
    (CRC-checked), in file order.
    """
    from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    sc = _Scan()

    def take(rec: Any) -> None:
        if isinstance(rec, Schema):
            sc.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            sc.channels[rec.id] = rec
        elif isinstance(rec, Message):
            sc.counts[rec.channel_id] = sc.counts.get(rec.channel_id, 0) + 1
            t = rec.log_time
            sc.start_ns = t if sc.start_ns is None else min(sc.start_ns, t)
            sc.end_ns = t if sc.end_ns is None else max(sc.end_ns, t)
            if messages is not None:
                messages(sc.channels[rec.channel_id], rec)

    with open(path, "rb") as f:
        reader = StreamReader(f, emit_chunks=True, validate_crcs=True)
        try:
            for rec in reader.records:
                if isinstance(rec, Chunk):
                    inner = breakup_chunk(rec, validate_crc=True)  # raises unless whole
                    sc.chunks += 1
                    sc.compression.add(rec.compression or "none")
                    for r in inner:
                        take(r)
                elif isinstance(rec, Header):
                    sc.header = rec
                elif isinstance(rec, Metadata):
                    sc.metadata.append(rec)
                elif isinstance(rec, Footer):
                    sc.footer = True
                else:
                    take(rec)
        except Exception as exc:  # noqa: BLE001 - any failure ends what can be read
            sc.error = f"{type(exc).__name__}: {exc}".rstrip(": ")
    return sc


def _truncated_error(path: Path, sc: _Scan) -> McapError:
    n = sum(sc.counts.values())
    upto = "" if sc.end_ns is None else f" up to t = {sc.end_ns / 1e9:.6f} s"
    return McapError(
        f"{str(path)!r} is truncated: it ends without the MCAP footer and summary (its writer "
        f"was killed or the disk filled). {n} messages in {sc.chunks} complete chunks{upto} "
        f"can be read back: rerun with --recover"
    )


def _channel_infos(channels: Mapping[int, Any], schemas: Mapping[int, Any],
                   counts: Mapping[int, int]) -> list[ChannelInfo]:
    """Returns one ChannelInfo per channel id, in id order."""
    out = []
    for cid, ch in sorted(channels.items()):
        schema = schemas.get(ch.schema_id)
        out.append(ChannelInfo(ch.topic, schema.name if schema else "", schema.encoding if schema else "",
                               ch.message_encoding, int(counts.get(cid, 0))))
    return out


def _info_from_scan(path: Path, size: int, sc: _Scan, complete: bool) -> McapInfo:
    chans = _channel_infos(sc.channels, sc.schemas, sc.counts)
    return McapInfo(
        path=path,
        size_bytes=size,
        complete=complete,
        library=getattr(sc.header, "library", ""),
        profile=getattr(sc.header, "profile", ""),
        channels=chans,
        metadata={m.name: dict(m.metadata) for m in sc.metadata},
        message_count=sum(sc.counts.values()),
        start_ns=sc.start_ns,
        end_ns=sc.end_ns,
        chunk_count=sc.chunks,
        compression=sorted(sc.compression),
        problem=sc.error,
    )


def read_info(path: str | os.PathLike[str], *, recover: bool = False) -> McapInfo:
    """Returns the channels, message counts, time range and metadata of an MCAP file.

    A complete file is read through its summary and indexes (as Foxglove does); a
    truncated one raises McapError unless ``recover``, which reads its complete chunks.
    """
    path = Path(path)
    size, complete = _check_file(path)
    if not complete:
        sc = _scan(path)
        if not recover:
            raise _truncated_error(path, sc)
        return _info_from_scan(path, size, sc, complete=False)
    from mcap.reader import SeekingReader

    try:
        with open(path, "rb") as f:
            reader = SeekingReader(f, validate_crcs=True)
            header = reader.get_header()
            summary = reader.get_summary()
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    except Exception as exc:  # noqa: BLE001
        raise McapError(
            f"{str(path)!r} is a damaged MCAP file: {type(exc).__name__}: {exc}"
        ) from None
    if summary is None or summary.statistics is None:
        sc = _scan(path)  # a valid file without summary: count by reading it through
        return _info_from_scan(path, size, sc, complete=True)
    st = summary.statistics
    chans = _channel_infos(summary.channels, summary.schemas, st.channel_message_counts)
    n = int(st.message_count)
    return McapInfo(
        path=path,
        size_bytes=size,
        complete=True,
        library=header.library,
        profile=header.profile,
        channels=chans,
        metadata=metadata,
        message_count=n,
        start_ns=int(st.message_start_time) if n else None,
        end_ns=int(st.message_end_time) if n else None,
        chunk_count=len(summary.chunk_indexes),
        compression=sorted({ci.compression or "none" for ci in summary.chunk_indexes}),
    )


def iter_messages(
    path: str | os.PathLike[str],
    *,
    topics: Sequence[str] | None = None,
    recover: bool = False,
) -> Iterator[tuple[str, int, Any]]:
    """Yields (topic, log time [ns], decoded JSON message) in file order (per topic: time order).

    Raises McapError for a file that is not MCAP, truncated (unless ``recover``) or damaged.
    """
    path = Path(path)
    _size, complete = _check_file(path)
    wanted = None if topics is None else set(topics)
    if complete:
        from mcap.reader import SeekingReader

        try:
            with open(path, "rb") as f:
                reader = SeekingReader(f, validate_crcs=True)
                for _schema, ch, msg in reader.iter_messages(topics=wanted, log_time_order=False):
                    yield ch.topic, msg.log_time, _decode(ch, msg)
        except McapError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise McapError(
                f"{str(path)!r} is a damaged MCAP file: {type(exc).__name__}: {exc}"
            ) from None
        return
    got: list[tuple[str, int, Any]] = []

    def keep(ch: Any, msg: Any) -> None:
        if wanted is None or ch.topic in wanted:
            got.append((ch.topic, msg.log_time, _decode(ch, msg)))

    sc = _scan(path, messages=keep)
    if not recover:
        raise _truncated_error(path, sc)
    yield from got


def _decode(ch: Any, msg: Any) -> Any:
    if ch.message_encoding != MESSAGE_ENCODING:
        return msg.data
    try:
        return json.loads(msg.data)
    except ValueError as exc:
        raise McapError(
            f"message on {ch.topic} at log time {msg.log_time} ns is not JSON: {exc}"
        ) from None


@dataclass
class McapTimeseries:
    """Returns the time series of a bws MCAP file: columns as logged, rows, metrics."""

    columns: tuple[str, ...]
    data: np.ndarray  # (n_rows, len(columns)); NaN where a value was not finite
    metrics: dict[str, Any] | None
    info: McapInfo

    def column(self, name: str) -> np.ndarray:
        """Returns one column by name."""
        return self.data[:, self.columns.index(name)]


def read_timeseries(path: str | os.PathLike[str], *, recover: bool = False) -> McapTimeseries:
    """Returns the logged time series (the columns of ``RunResult.columns``) of a bws MCAP file.

    Rows are matched across channels by log time; for a recovered file whose last chunk
    cut a row, only the rows every channel holds are returned.
    """
    info = read_info(path, recover=recover)
    cols: tuple[str, ...] | None = None
    raw = info.metadata.get("bws.run", {}).get("columns_json")
    if raw:
        try:
            cols = tuple(json.loads(raw))
        except ValueError:
            cols = None
    present = [c for c in SERIES_CHANNELS if info.channel(c.topic) is not None]
    if not present:
        raise McapError(
            f"{str(path)!r} holds no bws time series (no channel among {', '.join(SERIES_TOPICS)})"
        )
    if cols is None:
        cols = ("t_s",) + tuple(c for ch in present for c in ch.columns)
    where: dict[str, str] = {"t_s": TOPIC_STATE}
    for ch in channels_for(cols):
        for c in ch.columns:
            where[c] = ch.topic
    missing = [c for c in cols if c not in where or info.channel(where[c]) is None]
    if missing:
        raise McapError(f"{str(path)!r} lacks the channels of logged columns {', '.join(missing)}")
    topics = sorted({where[c] for c in cols})
    per: dict[str, list[tuple[int, Any]]] = {t: [] for t in topics}
    metrics = None
    for topic, t_ns, msg in iter_messages(path, topics=topics + [TOPIC_METRICS], recover=recover):
        if topic == TOPIC_METRICS:
            metrics = msg
        else:
            per[topic].append((t_ns, msg))
    n = min(len(v) for v in per.values())
    times = [t for t, _ in per[topics[0]][:n]]
    for t in topics[1:]:
        if [x for x, _ in per[t][:n]] != times:
            raise McapError(f"{str(path)!r}: channel {t} does not have one message per logged row")
    data = np.empty((n, len(cols)))
    for j, c in enumerate(cols):
        msgs = per[where[c]]
        vals = [m.get(c) for _, m in msgs[:n]]
        data[:, j] = [np.nan if v is None else v for v in vals]
    if isinstance(metrics, dict):
        metrics = {k: v for k, v in metrics.items() if k != "timestamp"}
    return McapTimeseries(columns=cols, data=data, metrics=metrics, info=info)
