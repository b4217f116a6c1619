"""Returns an MCAP file of JSON channels written in log-time order: :class:`McapStream`,
the file side of :class:`bws_mj.mcap.writer.RunLogger`.

The file is written with :class:`bws_mj.mcap.chunks.BatchWriter`: what ``mcap.Writer``
writes with chunk_size, ZSTD, IndexType.ALL, chunking, statistics, summary offsets,
repeated channels and schemas, chunk and data CRCs; but a batch of rows' messages in one
call. A channel is registered once per topic with its JSON schema; each channel but the
series (whose records :mod:`bws_mj.mcap.assemble` numbers) counts its own sequence; no
message goes before the latest one written.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from bws_mj.errors import McapError
from bws_mj.interrupts import signals_held
from bws_mj.mcap.chunks import BatchWriter
from bws_mj.mcap.provenance import source_date_epoch
from bws_mj.mcap.schemas import MESSAGE_ENCODING, SCHEMA_ENCODING


class McapStream:
    """The MCAP file at ``path``, chunks closed at ``chunk_size_bytes`` (uncompressed).

    :meth:`_create` opens it; ``_writer`` is its BatchWriter until it is closed.
    """

    def __init__(self, path: str | os.PathLike[str], chunk_size_bytes: int):
        self.path = Path(path)
        self.chunk_size_bytes = int(chunk_size_bytes)
        self._fh: Any = None
        self._writer: Any = None
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}  # next sequence number of the other channels
        self._flushed_at = time.monotonic()
        #: Log time [ns] of simulated time 0: the run's creation time (wall clock at open()),
        #: 0 under --deterministic or SOURCE_DATE_EPOCH (bws.run metadata log_time_zero_ns).
        self.log_time_zero_ns = 0
        self._last_ns = 0  # log time of the latest message: none goes before it

    def _create(self, library: str) -> None:
        """Creates the file and writes its header (``library``: the writer's name)."""
        try:
            self._fh = open(self.path, "wb")  # noqa: SIM115 - open until close()
        except OSError as exc:
            raise McapError(f"cannot write MCAP file {str(self.path)!r}: {exc.strerror}") from None
        self._writer = BatchWriter(self._fh, chunk_size=self.chunk_size_bytes)
        self.log_time_zero_ns = time.time_ns() if source_date_epoch() is None else 0
        self._last_ns = self.log_time_zero_ns
        self._writer.start(profile="", library=library)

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

    def _next_seq(self, cid: int) -> int:
        n = self._seq.get(cid, 0)
        self._seq[cid] = n + 1
        return n
