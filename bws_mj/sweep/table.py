"""Returns a campaign's results on disk: the journal and the tables made from it.

``DIR/campaign.json`` says which campaign a directory holds (its identity, a hash of the
spec's points; another campaign is refused). ``DIR/results.jsonl`` is the journal: one
JSON row per finished point, appended and flushed as the point finishes, so that nothing
finished is lost however the client stops and the client holds no rows in memory.
``DIR/results.parquet`` (pyarrow) and ``DIR/results.csv`` are written from the journal,
sorted by point, every so often while the campaign runs and at its end. The Parquet file
says what it holds (:func:`table_metadata`): each column's unit (field metadata b"unit")
and the campaign (name, identity, source, spec), as JSON under the schema's b"bws" key and
as ``DataFrame.attrs`` for ``pandas.read_parquet``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Self

from bws_mj.mcap.schemas import METRICS_SCHEMA
from bws_mj.params import ParamSet
from bws_mj.sweep.point import STATUS_COLUMNS
from bws_mj.sweep.spec import Campaign, SpecError

JOURNAL = "results.jsonl"
PARQUET = "results.parquet"
CSV = "results.csv"
CAMPAIGN = "campaign.json"


def open_campaign_dir(out: Path, campaign: Campaign) -> None:
    """Makes ``out`` the campaign's directory, or checks that it already is.

    Refuses (exit 2) a directory that holds another campaign, or files but no campaign.
    """
    out = Path(out)
    marker = out / CAMPAIGN
    if marker.is_file():
        held = json.loads(marker.read_text(encoding="utf-8"))
        if held.get("identity") != campaign.identity:
            raise SpecError(
                f"--out {out} holds another campaign ({held.get('name')!r}, identity "
                f"{held.get('identity')}, from {held.get('source')!r}), not this spec's "
                f"(identity {campaign.identity}); valid: a new or empty --out, or the same spec "
                "to resume that campaign"
            )
        return
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise SpecError(f"--out {out} exists and is not an empty directory nor a campaign's "
                        f"(no {CAMPAIGN}); valid: a new or empty directory")
    out.mkdir(parents=True, exist_ok=True)
    info = {"name": campaign.name, "identity": campaign.identity, "source": campaign.source,
            "points": len(campaign.points), "axes": campaign.axis_columns,
            "metric": campaign.metric, "spec": campaign.spec}
    tmp = marker.with_suffix(".tmp")
    tmp.write_text(json.dumps(info, indent=2, default=str) + "\n", encoding="utf-8")
    os.replace(tmp, marker)


def campaign_info(out: Path) -> dict[str, Any]:
    """Returns what ``DIR/campaign.json`` says (SpecError where DIR is no campaign's)."""
    marker = Path(out) / CAMPAIGN
    if not marker.is_file():
        raise SpecError(f"{out} holds no campaign (no {CAMPAIGN}); valid: the --out of a "
                        "`bws sweep`")
    return json.loads(marker.read_text(encoding="utf-8"))


def read_journal(out: Path) -> Iterator[dict[str, Any]]:
    """Returns the journal's rows; a last line cut short (the client was killed) is skipped."""
    path = Path(out) / JOURNAL
    if not path.is_file():
        return
    with path.open(encoding="utf-8") as fh:
        for line in fh:
            try:
                yield json.loads(line)
            except json.JSONDecodeError:
                continue


def done_keys(out: Path) -> set[str]:
    """Returns the keys of the points already in the journal."""
    return {row["key"] for row in read_journal(out)}


class Journal:
    """Returns the appender of rows to ``DIR/results.jsonl`` (one line per row, flushed)."""

    def __init__(self, out: Path) -> None:
        path = Path(out) / JOURNAL
        if path.is_file() and path.stat().st_size:  # a line cut short by a kill: end it
            with path.open("rb") as fh:
                fh.seek(-1, os.SEEK_END)
                cut = fh.read(1) != b"\n"
            if cut:
                with path.open("ab") as fh:
                    fh.write(b"\n")
        self._fh = path.open("a", encoding="utf-8")

    def append(self, row: dict[str, Any]) -> None:
        self._fh.write(json.dumps(_clean(row), default=str) + "\n")
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _clean(row: dict[str, Any]) -> dict[str, Any]:
    """Returns the row with non-finite floats as None (JSON has no NaN)."""
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in row.items()}


#: Units of columns named by their suffix, where no schema names them (the fall scores).
SUFFIX_UNITS = (("_m_per_s", "m/s"), ("_Nm", "N m"), ("_N", "N"), ("_hz", "Hz"), ("_s", "s"),
                ("_m", "m"), ("_rad", "rad"), ("_kg", "kg"))
#: Units of the status columns (STATUS_COLUMNS); the others have none.
STATUS_UNITS = {"point_wall_s": "s"}


def column_unit(name: str) -> str:
    """Returns the unit of a table column ("" where it has none: a name, a flag, a count).

    A ParamSet field (``section.field``) has its field's unit; a run metric the unit its
    MCAP schema gives (bws.Metrics, ``[unit]`` in the description; a list's entries
    ``name_0``, ``name_1``, ... their list's); else the unit its name ends in.
    """
    if name in STATUS_UNITS:
        return STATUS_UNITS[name]
    if name in STATUS_COLUMNS:
        return ""
    if "." in name:
        section, _, fname = name.partition(".")
        sec = getattr(ParamSet(), section, None)
        for f in dataclasses.fields(sec) if dataclasses.is_dataclass(sec) else ():
            if f.name == fname:
                return str(f.metadata.get("unit", ""))
        return ""
    props = METRICS_SCHEMA["properties"]
    base = name.rsplit("_", 1)[0] if name.rsplit("_", 1)[-1].isdigit() else name
    for key in (name, base):
        if key in props:
            found = re.findall(r"\[([^\]]+)\]", props[key].get("description", ""))
            return found[-1] if found else ""
    for suffix, unit in SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    return ""


def table_metadata(out: Path, columns: list[str]) -> dict[str, Any]:
    """Returns what results.parquet says of itself: the unit of each column and the
    campaign (name, identity, source, spec) from DIR/campaign.json."""
    try:
        info = campaign_info(out)
    except SpecError:
        info = {}
    return {"units": {c: column_unit(c) for c in columns},
            "campaign": {k: info.get(k) for k in ("name", "identity", "source", "points",
                                                   "metric", "spec")}}


def _with_metadata(table: Any, meta: dict[str, Any]) -> Any:
    """Returns the table with ``meta`` in its schema: as JSON under b"bws", each field's unit
    under b"unit", and as the DataFrame's ``attrs`` for pandas (its b"pandas" metadata)."""
    # Here, not at the top: pyarrow: optional, slow to import, only for Parquet/Arrow files.
    import pyarrow as pa

    units = meta["units"]
    fields = [f.with_metadata({b"unit": units.get(f.name, "").encode()}) for f in table.schema]
    schema_meta = {b"bws": json.dumps(meta, default=str).encode()}
    try:  # pandas.read_parquet gives the DataFrame these attrs
        empty = table.slice(0, 0).to_pandas()
        empty.attrs = json.loads(json.dumps(meta, default=str))
        pandas_meta = pa.Schema.from_pandas(empty, preserve_index=False).metadata[b"pandas"]
        schema_meta[b"pandas"] = pandas_meta
    except ImportError:  # pyarrow without pandas: the b"bws" metadata still says it
        pass
    return table.cast(pa.schema(fields, metadata=schema_meta))


def write_tables(out: Path, axis_columns: list[str] | None = None) -> int:
    """Writes DIR/results.parquet and DIR/results.csv from the journal; returns the rows.

    Columns: the status columns, the axis values, then the metrics in the order first seen.
    Each is written to a temporary file and renamed, so a reader never sees half a table.
    """
    # Here, not at the top: pyarrow: optional, slow to import, only for Parquet/Arrow files.
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    rows = sorted(read_journal(out), key=lambda r: r["point"])
    seen: dict[str, None] = dict.fromkeys([*STATUS_COLUMNS, *(axis_columns or [])])
    for r in rows:
        seen.update(dict.fromkeys(r))
    columns = {}
    for c in seen:
        cells = [r.get(c) for r in rows]
        try:
            columns[c] = pa.array(cells)
        except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed kinds: keep them as text
            columns[c] = pa.array([None if v is None else str(v) for v in cells], pa.string())
    out = Path(out)
    table = _with_metadata(pa.table(columns), table_metadata(out, list(columns)))
    for name, write in ((PARQUET, lambda p: pq.write_table(table, p)),
                        (CSV, lambda p: pacsv.write_csv(table, p))):
        tmp = out / f".{name}.tmp"
        write(tmp)
        os.replace(tmp, out / name)
    return len(rows)


def load_table(out: Path) -> Any:
    """Returns DIR/results.parquet as a pyarrow Table."""
    # Here, not at the top: pyarrow: optional, slow to import, only for Parquet/Arrow files.
    import pyarrow.parquet as pq

    path = Path(out) / PARQUET
    if not path.is_file():
        raise SpecError(f"{out} has no {PARQUET}; run `bws sweep SPEC --out {out}` first")
    return pq.read_table(path)


class PeriodicTables:
    """Rewrites the tables from the journal at most every ``every_s`` seconds."""

    def __init__(self, out: Path, axis_columns: list[str], every_s: float = 30.0) -> None:
        self.out, self.axis_columns, self.every_s = out, axis_columns, every_s
        self._last = time.monotonic()

    def maybe(self) -> None:
        if time.monotonic() - self._last >= self.every_s:
            write_tables(self.out, self.axis_columns)
            self._last = time.monotonic()
