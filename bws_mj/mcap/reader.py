"""Reads bws MCAP files back (``bws inspect``, ``bws export``), truncated ones included.

A complete file is read through its summary and indexes, as Foxglove does. A file whose
writer was killed has no footer or summary; it is read record by record up to the first
incomplete one, and with ``recover=True`` its complete chunks (CRC-checked) are returned.
Every failure is a :class:`bws_mj.errors.McapError` that says what is wrong.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bws_mj.errors import McapError
from bws_mj.mcap.schemas import (
    ALL_SERIES_CHANNELS,
    MESSAGE_ENCODING,
    SERIES_TOPICS,
    TOPIC_METRICS,
    TOPIC_STATE,
    channels_for,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"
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

    @property
    def log_time_zero_ns(self) -> int:
        """Returns the log time [ns] of simulated time 0 (``bws.run`` metadata
        ``log_time_zero_ns``: the run's creation time; 0 for a reproducible run or a file
        written before the field existed)."""
        try:
            return int(self.metadata.get("bws.run", {}).get("log_time_zero_ns", 0))
        except ValueError:
            return 0

    def simulated_s(self, log_ns: int | None) -> float | None:
        """Returns the simulated time [s] of log time log_ns [ns] (None for None)."""
        return None if log_ns is None else (log_ns - self.log_time_zero_ns) / 1e9


@dataclass
class _Scan:
    """Returns what a sequential read of a file found (records by kind, counts, times)."""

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
    # Here, not at the top: mcap's reader is only for reading a file.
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
    """Returns the error for a file without footer: what --recover would read back."""
    n = sum(sc.counts.values())
    upto = "" if sc.end_ns is None else f" up to t = {sc.end_ns / 1e9:.6f} s"
    return McapError(
        f"{str(path)!r} is truncated: it ends without the MCAP footer and summary (its writer "
        f"was killed or the disk filled). {n} messages in {sc.chunks} complete chunks{upto} "
        f"can be read back: rerun with --recover"
    )


def check_summary_crc(path: Path) -> None:
    """Raises McapError where a complete file's summary section does not match the CRC its
    footer records (summary_crc: CRC-32 of the summary section and the footer up to the
    CRC; 0 means none recorded). The summary holds the schemas, channels and indexes a
    reader trusts: a damaged one would be listed as if whole."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        f.seek(size - len(MCAP_MAGIC) - _FOOTER_BYTES)
        footer = f.read(_FOOTER_BYTES)
        summary_start, _offsets, crc = struct.unpack("<QQI", footer[9:])
        if crc == 0 or summary_start == 0:
            return
        footer_at = size - len(MCAP_MAGIC) - _FOOTER_BYTES
        if not len(MCAP_MAGIC) <= summary_start <= footer_at:
            raise McapError(f"{str(path)!r} is a damaged MCAP file: its footer places the summary "
                            f"at byte {summary_start}, outside the file's {size} bytes")
        f.seek(summary_start)
        got = zlib.crc32(f.read(footer_at - summary_start) + footer[:-4])
    if got != crc:
        raise McapError(
            f"{str(path)!r} is a damaged MCAP file: its summary section (schemas, channels, "
            f"indexes; bytes {summary_start}..{footer_at}) fails its CRC (recorded {crc:#010x}, "
            f"computed {got:#010x}); valid: an undamaged copy of the file")


def _damaged_error(path: Path, exc: Exception) -> McapError:
    """Returns the error for a complete file that the mcap reader cannot read."""
    return McapError(f"{str(path)!r} is a damaged MCAP file: {type(exc).__name__}: {exc}")


def _channel_infos(
    channels: Mapping[int, Any], schemas: Mapping[int, Any], counts: Mapping[int, int]
) -> list[ChannelInfo]:
    """Returns one ChannelInfo per channel id, in id order."""
    out = []
    for cid, ch in sorted(channels.items()):
        schema = schemas.get(ch.schema_id)
        out.append(
            ChannelInfo(
                ch.topic,
                schema.name if schema else "",
                schema.encoding if schema else "",
                ch.message_encoding,
                int(counts.get(cid, 0)),
            )
        )
    return out


def _info_from_scan(path: Path, size: int, sc: _Scan, complete: bool) -> McapInfo:
    """Returns the McapInfo of what a sequential read found."""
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


def read_info(
    path: str | os.PathLike[str], *, recover: bool = False, verify: bool = False
) -> McapInfo:
    """Returns the channels, message counts, time range and metadata of an MCAP file.

    A complete file is read through its summary and indexes (as Foxglove does); a
    truncated one raises McapError unless ``recover``, which reads its complete chunks.
    ``verify`` also reads every chunk of a complete file and checks its CRC: a damaged
    chunk raises McapError (what an export of the file would meet).
    """
    path = Path(path)
    size, complete = _check_file(path)
    if complete and verify:
        sc = _scan(path)
        if sc.error:
            raise McapError(
                f"{str(path)!r} is a damaged MCAP file: its footer and summary are whole, but "
                f"reading its chunks stops at: {sc.error} ({sc.chunks} whole chunks before it)"
            )
    if not complete:
        sc = _scan(path)
        if not recover:
            raise _truncated_error(path, sc)
        return _info_from_scan(path, size, sc, complete=False)
    # Here, not at the top: mcap's reader is only for reading a file.
    from mcap.reader import SeekingReader

    try:
        check_summary_crc(path)
    except OSError as exc:
        raise McapError(f"cannot read {str(path)!r}: {exc.strerror}") from None
    try:
        with open(path, "rb") as f:
            reader = SeekingReader(f, validate_crcs=True)
            header = reader.get_header()
            summary = reader.get_summary()
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    except Exception as exc:  # noqa: BLE001
        raise _damaged_error(path, exc) from None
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
        # Here, not at the top: mcap's reader is only for reading a file.
        from mcap.reader import SeekingReader

        try:
            with open(path, "rb") as f:
                reader = SeekingReader(f, validate_crcs=True)
                for _schema, ch, msg in reader.iter_messages(topics=wanted, log_time_order=False):
                    yield ch.topic, msg.log_time, _decode(ch, msg)
        except McapError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise _damaged_error(path, exc) from None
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
    """Returns the JSON message decoded (other message encodings: the raw bytes)."""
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
    present = [c for c in ALL_SERIES_CHANNELS if info.channel(c.topic) is not None]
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
