"""Writes and reads the files of a run: metrics.json and timeseries.csv."""

from __future__ import annotations

import contextlib
import json
import math
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from bws_mj.errors import BwsError
from bws_mj.loop import RunResult
from bws_mj.mcap.provenance import reproducible
from bws_mj.rundir import OUTPUT_MARKERS, _Lock
from bws_mj.runspec import RunSpecError


def _clean(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def prepare_out_dir(out: Path, *, option: str = "--out") -> Path:
    """Returns out, created; a clear error naming ``option`` if it exists as a file or cannot
    be made."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BwsError(f"{option} {str(out)!r} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BwsError(f"cannot create {option} directory {str(out)!r}: {exc.strerror}") from None
    return out


def write_json(path: Path, obj: Any) -> None:
    """Writes obj as JSON (non-finite floats become null) atomically: a failed write (a full
    disk) leaves the old file, or none, never a cut one."""
    tmp = Path(str(path) + ".tmp")
    try:
        tmp.write_text(json.dumps(_clean(obj), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    tmp.replace(path)


def prepare_fresh_dir(out: Path, *, overwrite: bool = False, option: str = "--out",
                      create: bool = True) -> Path:
    """Returns ``out``, empty (and created, with ``create``), for a study that writes several
    runs and a report.

    A non-empty ``out`` (an older study: its files would stay beside the new ones) is
    refused unless ``overwrite``, which removes it first, and only where it holds a bws
    output (one of :data:`OUTPUT_MARKERS`); errors exit 2 and name ``option``.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BwsError(f"{option} {str(out)!r} exists and is not a directory")
    if out.is_dir():
        held = sorted(p.name for p in out.iterdir())
        if held and not overwrite:
            shown = ", ".join(held[:4]) + (", ..." if len(held) > 4 else "")
            raise BwsError(f"{option} {str(out)!r} is not empty (holds {shown}): an older "
                           "output; valid: a new or empty directory, or pass --overwrite to "
                           "replace it whole")
        if held:
            if not any(m in held for m in OUTPUT_MARKERS):
                raise BwsError(f"--overwrite: {option} {str(out)!r} does not hold a bws output "
                               f"(none of {', '.join(OUTPUT_MARKERS)}); not removed; valid: a "
                               "new or empty directory")
            try:
                shutil.rmtree(out)
            except OSError as exc:
                raise BwsError(f"--overwrite: cannot remove {option} {str(out)!r}: "
                               f"{exc.strerror}") from None
    return prepare_out_dir(out, option=option) if create else out


class StreamedCsv:
    """Writes a run's timeseries.csv row batch by row batch, as the run goes: into
    ``timeseries.csv.tmp``, renamed into place by :meth:`finish` (a run that fails leaves
    the ``.tmp``, which the run directory removes: never a CSV that looks whole).

    The bytes are those of ``np.savetxt(path, data, delimiter=",", header=...,
    comments="", fmt="%.10g")`` of the whole run's rows, however they come in batches.
    """

    FMT = "%.10g"

    def __init__(self, path: Path):
        self.path = Path(path)
        self.tmp = Path(str(self.path) + ".tmp")
        self.columns: tuple[str, ...] | None = None
        self.rows = 0
        self._fh: Any = None
        self._tmpl: dict[int, str] = {}

    def _open(self, columns: tuple[str, ...]) -> None:
        self.columns = tuple(columns)
        self._fh = open(self.tmp, "w", encoding="utf-8")  # noqa: SIM115 - closed by finish/close
        self._fh.write(",".join(self.columns) + "\n")

    def write(self, columns: tuple[str, ...], rows: np.ndarray) -> None:
        """Appends rows (n, len(columns)); the header goes first, with the first batch."""
        if self._fh is None:
            if self.columns is not None:
                raise BwsError(f"{str(self.path)!r} was already finished")
            self._open(columns)
        elif tuple(columns) != self.columns:
            raise ValueError(f"columns changed while writing {str(self.path)!r}")
        n, ncol = rows.shape
        if n:  # one %-format of the whole batch: the text np.savetxt writes row by row
            line = ",".join([self.FMT] * ncol) + "\n"
            tmpl = self._tmpl.get(n)
            if tmpl is None:
                tmpl = self._tmpl[n] = line * n
            self._fh.write(tmpl % tuple(np.asarray(rows, dtype=float).ravel().tolist()))
            self.rows += n

    def finish(self, columns: tuple[str, ...]) -> Path:
        """Closes the file (just the header where no row came) and renames it into place."""
        if self._fh is None:
            self._open(columns)
        self.close()
        self.tmp.replace(self.path)
        return self.path

    def close(self) -> None:
        """Closes the file, left as ``.tmp`` (a write that finds no room raises here)."""
        if self._fh is not None:
            fh, self._fh = self._fh, None
            fh.close()

    def abandon(self) -> None:
        """Closes the file of a run that failed, whatever its last write finds (a full disk
        again): its ``.tmp`` is left to be removed, never renamed into place."""
        try:
            self.close()
        except OSError:
            pass


@contextlib.contextmanager
def study_root(out: Path, *, overwrite: bool = False, fresh: bool = True, option: str = "--out",
               create: bool = True) -> Iterator[Path]:
    """Returns the root of a study (``bws reproduce``, ``validate``, ``safety``, ``study``,
    ``stability``, ``sweep``) while this process alone writes it: the block runs holding
    ``OUT.lock`` beside it (``flock``, as a run directory's: a second process writing the
    same root is refused, exit 2, naming the holder's pid; released when the block ends,
    however it ends). ``fresh``: ``out`` is checked and emptied under the lock as
    :func:`prepare_fresh_dir` does (refused unless ``overwrite`` where it holds an older
    output); a sweep resumes its own campaign and passes ``fresh=False``.
    """
    out = Path(out)
    if not out.name or out.name in (".", ".."):
        raise BwsError(f"{option} {str(out)!r} does not name a directory")
    if out.exists() and not out.is_dir():
        raise BwsError(f"{option} {str(out)!r} exists and is not a directory")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BwsError(f"cannot create {option} directory {str(out)!r}: {exc.strerror}") from None
    lock = _Lock(out.with_name(out.name + ".lock"), f"{option} {str(out)!r}")
    lock.acquire()
    try:
        if fresh:
            prepare_fresh_dir(out, overwrite=overwrite, option=option, create=create)
        elif create:
            prepare_out_dir(out, option=option)
        yield out
    finally:
        lock.release()


def save_run(result: RunResult, out: Path, *, csv: StreamedCsv | None = None) -> dict[str, Path]:
    """Writes DIR/metrics.json and DIR/timeseries.csv (from ``result.data``, or where the
    rows were streamed, ``csv`` finished); returns their paths."""
    out = prepare_out_dir(out)
    metrics = reproducible(result.metrics)  # no wall times under SOURCE_DATE_EPOCH
    metrics["parameters"] = result.params.to_dict()
    metrics["plant_options"] = result.options
    spec = _spec_dict(result)
    if spec is not None:  # the description the run reruns from (bws simulate --spec)
        metrics["spec"] = spec
    paths = {"metrics": out / "metrics.json", "timeseries": out / "timeseries.csv"}
    # The CSV first, metrics.json last: a metrics.json is only there beside a whole CSV.
    if csv is None:
        csv = StreamedCsv(paths["timeseries"])
        try:
            csv.write(result.columns, result.data)
        except BaseException:
            csv.abandon()
            csv.tmp.unlink(missing_ok=True)
            raise
    if csv.rows != result.n_rows:
        raise BwsError(f"{str(csv.path)!r} holds {csv.rows} rows, the run logged {result.n_rows}")
    csv.finish(result.columns)
    write_json(paths["metrics"], metrics)
    return paths


def _spec_dict(result: RunResult) -> dict[str, Any] | None:
    """Returns the JSON of the run's description; None where it has none (no spec, or an
    object for its controller or plant)."""
    if result.spec is None:
        return None
    try:
        return result.spec.to_dict()
    except RunSpecError:
        return None


def read_timeseries(path: Path) -> dict[str, np.ndarray]:
    """Returns the columns of a timeseries.csv by name."""
    with open(path, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, i] for i, name in enumerate(header)}
