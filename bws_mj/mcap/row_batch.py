"""Returns the records of a batch of a run's rows, as :class:`bws_mj.mcap.writer.RunLogger`
hands them to :meth:`bws_mj.mcap.chunks.BatchWriter.add_records`: :class:`Records`; the other
messages that go right after a row's (the 3D scene's instants, events, running metrics)
merged in (:func:`after_rows`); the checked items of a FrameTransforms (:func:`frame_items`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from bws_mj.mcap.chunks import message_records
from bws_mj.mcap.encoding import stamp

#: {row: [(channel, JSON)]}: messages to write right after a row's.
RowMessages = dict[int, list[tuple[int, bytes]]]


class Records(NamedTuple):
    """Messages as BatchWriter.add_records takes them: the channel and log time [ns] of
    each, their Message records back to back and the offset of each in them."""

    cids: np.ndarray
    times: np.ndarray
    blob: bytes
    starts: np.ndarray


def after_rows(rec: Records, k: int, extra: RowMessages, ns: np.ndarray,
               next_seq: Callable[[int], int]) -> Records:
    """Returns ``rec`` (k messages per row) with each row's ``extra`` messages right after
    its k, at the row's log time ns[row] [ns], numbered by ``next_seq(channel)`` in order."""
    at_rows = sorted(extra)
    vc = [c for r in at_rows for c, _ in extra[r]]
    vs = [next_seq(c) for c in vc]
    vt = [int(ns[r]) for r in at_rows for _ in extra[r]]
    vblob, vstarts = message_records(np.array(vc, dtype=np.int64),
                                     np.array(vs, dtype=np.int64),
                                     np.array(vt, dtype=np.int64),
                                     [d for r in at_rows for _, d in extra[r]])
    blob, starts = rec.blob, rec.starts
    # Each row's records go after its row's k: one insert per array, one slice of the
    # rows' records per row.
    n_viz = [len(extra[r]) for r in at_rows]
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
    starts = np.zeros(len(lens), dtype=np.int64)
    np.cumsum(lens[:-1], out=starts[1:])
    return Records(np.insert(rec.cids, at, np.array(vc, dtype=np.int64)),
                   np.insert(rec.times, at, np.array(vt, dtype=np.int64)),
                   b"".join(parts), starts)


def frame_items(ns: int, transforms: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Returns the foxglove.FrameTransform items of ``transforms`` (their timestamps default
    to log time ns [ns]); one with a non-finite number is left out. Raises ValueError for
    one that lacks a field."""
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
    return out
