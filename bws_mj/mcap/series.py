"""Returns the time series of a run's MCAP file: which columns a run logs
(:class:`RunColumns`) and their channels (:class:`SeriesChannels`: a channel per group of
columns, the fields of each message and the compiled writer of a batch's records), and the
rows' JSON message by message where a value is not finite (:func:`row_messages`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from bws_mj.errors import BwsError
from bws_mj.mcap.schemas import TOPIC_STATE, channels_for, logged_columns
from bws_mj.plants import plant_log_signals
from bws_mj.signals import row_columns

#: Each series channel's field names and their columns in a row.
RowFields = list[tuple[tuple[str, ...], list[int]]]


def _is_adaptive(controller: Any) -> bool:
    """Returns whether the controller (object or name) logs adaptive estimates a_hat.

    An object says so itself (``adaptive``); for a name, the controller it names does
    (there may be more than the paper's two). An unknown name is left for ``simulate`` to
    refuse, so that the file still records how the run ended.
    """
    flag = getattr(controller, "adaptive", None)
    if flag is not None:
        return bool(flag)
    # Here, not at the top: it loads numba, scipy and numpy, which importing this module does not.
    from controllers import controller_class

    try:
        return bool(controller_class(str(controller)).adaptive)
    except BwsError:  # an unknown name: simulate will say so
        return str(controller) == "adaptive"


@dataclass(frozen=True)
class RunColumns:
    """The columns of a run's file: whether the controller logs a_hat (``adaptive``), the
    plant's own signals (the sectioned rope's state) logged after the others
    (``plant_columns``), the logged columns (``columns``) and those of the rows
    ``simulate`` hands on (``row_columns``, t_s first)."""

    adaptive: bool
    plant_columns: Any
    columns: Any
    row_columns: Any

    @classmethod
    def of(cls, controller: Any, plant: Any, plant_options: dict[str, Any]) -> RunColumns:
        """Returns the columns of a run of ``controller`` (object or name) on ``plant``."""
        adaptive = _is_adaptive(controller)
        try:
            plant_columns = plant_log_signals(plant, plant_options)
        except BwsError:  # an unknown plant or option: simulate refuses it, the file says so
            plant_columns = ()
        return cls(adaptive, plant_columns, logged_columns(adaptive, plant_columns),
                   row_columns(plant_columns))


@dataclass(frozen=True)
class SeriesChannels:
    """The series' channels: their ids in the order of a row's messages (``cids``), each
    one's fields (``fields``), the row columns some channel logs (``used``) and the
    compiled writer of a batch's records (``records``: bws_mj.mcap.assemble.RowRecords)."""

    cids: list[int]
    fields: RowFields
    used: list[int]
    records: Any

    @classmethod
    def register(cls, register: Callable[[str, Mapping[str, Any]], int],
                 cols: RunColumns) -> SeriesChannels:
        """Registers a channel per group of the logged columns (``register(topic, schema)
        -> channel id``); returns them."""
        from bws_mj.mcap.assemble import RowRecords  # compiles with numba: not at import

        log_cols = cols.row_columns
        used = [log_cols.index(c) for c in cols.columns]
        cids: list[int] = []
        fields: RowFields = []
        for ch in channels_for(cols.columns):
            cid = register(ch.topic, ch.schema())
            # Simulated time t_s [s] exactly (log_time is it rounded to ns) goes on the state.
            names = (("t_s",) if ch.topic == TOPIC_STATE else ()) + ch.columns
            cids.append(cid)
            fields.append((names, [log_cols.index(n) for n in names]))
        records = RowRecords(
            len(log_cols), [(cid, names, idx) for cid, (names, idx) in zip(cids, fields)])
        return cls(cids, fields, used, records)


def row_messages(rows: np.ndarray, row_fields: Sequence[tuple[tuple[str, ...], list[int]]]
                 ) -> list[bytes]:
    """Returns the JSON of the rows' messages, row by row, channel by channel (each
    channel's field names and their columns: ``row_fields``): the path of a batch holding
    a non-finite value (all finite, the batch's records are written in one pass:
    :class:`bws_mj.mcap.assemble.RowRecords`).

    A non-finite value is left out of its message (JSON has no NaN, and the schema
    declares a number): ``read_timeseries`` reads it back as NaN.
    """
    ns = np.rint(rows[:, 0] * 1e9).astype(np.int64).tolist()
    out = []
    for n, r in zip(ns, rows.tolist()):
        head = '{"timestamp":{"sec":%d,"nsec":%d}' % divmod(n, 1_000_000_000)  # noqa: UP031
        for names, idx in row_fields:
            body = "".join(
                f',"{c}":{r[i]!r}' for c, i in zip(names, idx) if math.isfinite(r[i])
            )
            out.append((head + body + "}").encode())
    return out
