"""The records of a batch of rows with other messages merged after their rows
(bws_mj.mcap.row_batch.after_rows): the same bytes as the records of the merged messages
laid out in one call (bws_mj.mcap.chunks.message_records), and the checked items of a
FrameTransforms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bws_mj.mcap.chunks import message_records
from bws_mj.mcap.row_batch import Records, after_rows, frame_items


def _rows_records(n_rows: int, k: int, rng: np.random.Generator):
    cids = np.tile(np.arange(1, k + 1, dtype=np.int64), n_rows)
    ns = np.sort(rng.integers(0, 10**9, n_rows)).astype(np.int64)
    times = np.repeat(ns, k)
    seqs = np.repeat(np.arange(n_rows, dtype=np.int64), k)
    datas = [b'{"v":%d}' % i + b"x" * int(rng.integers(0, 40)) for i in range(n_rows * k)]
    blob, starts = message_records(cids, seqs, times, datas)
    return Records(cids, times, blob, starts), ns, seqs, datas


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_merged_records_are_those_of_the_merged_messages(seed):
    rng = np.random.default_rng(seed)
    n_rows, k = 12, 3
    rec, ns, seqs, datas = _rows_records(n_rows, k, rng)
    extra_rows = sorted(rng.choice(n_rows, size=5, replace=False).tolist())
    extra = {r: [(int(rng.integers(10, 13)), b'{"e":%d}' % r + b"y" * int(rng.integers(0, 30)))
                 for _ in range(int(rng.integers(1, 4)))] for r in extra_rows}
    counter: dict[int, int] = {}

    def next_seq(c: int) -> int:
        counter[c] = counter.get(c, 0) + 1
        return counter[c] - 1

    got = after_rows(rec, k, extra, ns, next_seq)
    # The oracle: every message in order, each row's extras after its k, numbered in turn.
    c2, s2, t2, d2, seen = [], [], [], [], {}
    for r in range(n_rows):
        for j in range(k):
            i = r * k + j
            c2.append(int(rec.cids[i]))
            s2.append(int(seqs[i]))
            t2.append(int(rec.times[i]))
            d2.append(datas[i])
        for c, d in extra.get(r, []):
            seen[c] = seen.get(c, 0) + 1
            c2.append(c)
            s2.append(seen[c] - 1)
            t2.append(int(ns[r]))
            d2.append(d)
    blob, starts = message_records(np.array(c2), np.array(s2), np.array(t2), d2)
    assert got.blob == blob
    assert got.starts.tolist() == starts.tolist()
    assert got.cids.tolist() == c2 and got.times.tolist() == t2


def test_frame_items_default_the_stamp_and_leave_out_non_finite_ones():
    ok = {"parent_frame_id": "world", "child_frame_id": "a",
          "translation": {"x": 1, "y": 2, "z": 3}, "rotation": {"x": 0, "y": 0, "z": 0, "w": 1}}
    bad = dict(ok, child_frame_id="b", translation={"x": math.nan, "y": 0, "z": 0})
    items = frame_items(1_500_000_000, [ok, bad])
    assert [it["child_frame_id"] for it in items] == ["a"]
    assert items[0]["timestamp"] == {"sec": 1, "nsec": 500_000_000}
    assert items[0]["translation"] == {"x": 1.0, "y": 2.0, "z": 3.0}
    with pytest.raises(ValueError, match="transform 0 needs"):
        frame_items(0, [{"parent_frame_id": "world"}])
