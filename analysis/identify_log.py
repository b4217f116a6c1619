"""Returns a logged run as ``bws identify`` reads it: its columns, sample period and run id
(a run directory, its ``timeseries.csv`` or its ``run.mcap``), and the errors of the
identification (:class:`IdentifyError`, exit 2; :class:`NotConvergedError`, exit 3)."""

from __future__ import annotations

import csv
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bws_mj.errors import BwsError, DivergenceError

#: Columns of the log the fit needs, and the ones it uses where present.
REQUIRED_COLUMNS = ("t_s", "torque_Nm", "force_measured_N", "torso_z_m")
ANGLE_COLUMNS = ("motor_angle_rad", "motor_velocity_rad_per_s")
#: Residual channels: name -> (log column, [identify] floor field, unit).
CHANNELS = {
    "force": ("force_measured_N", "force_sigma_n", "N"),
    "angle": ("motor_angle_rad", "angle_sigma_rad", "rad"),
    "speed": ("motor_velocity_rad_per_s", "speed_sigma_rad_per_s", "rad/s"),
}
#: The fewest rows a window of the log must hold.
MIN_ROWS = 50


class IdentifyError(BwsError):
    """The log, the names to fit or their bounds are not usable (exit 2)."""


class NotConvergedError(DivergenceError):
    """The fit did not converge (exit 3): it says why and the best point it reached."""


@dataclass
class Log:
    """Returns the columns of a logged run the fit reads, its sample period and run id."""

    t: np.ndarray
    columns: dict[str, np.ndarray]
    period_s: float
    run_id: str
    source: str
    control_rate_hz: float | None = None
    notes: list[str] = field(default_factory=list)
    #: The run's metrics.json (its plant, options and seed), {} where the log has none.
    metrics: dict[str, Any] = field(default_factory=dict)


def _csv_columns(path: Path) -> dict[str, np.ndarray]:
    with path.open(encoding="utf-8", newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise IdentifyError(f"log {str(path)!r} is empty (no header row)") from None
        rows = []
        for i, row in enumerate(reader, start=2):
            if len(row) != len(header):
                raise IdentifyError(
                    f"log {str(path)!r}, line {i}: {len(row)} fields, the header has {len(header)}"
                )
            rows.append(row)
    try:
        data = np.array(rows, dtype=float).reshape(len(rows), len(header))
    except ValueError as exc:
        raise IdentifyError(
            f"log {str(path)!r} holds a value that is not a number: {exc}") from None
    return {name: data[:, j] for j, name in enumerate(header)}


def _log_file(path: str | Path) -> Path:
    """Returns the file of the log at ``path`` (a run directory's timeseries.csv, else its
    run.mcap; or the file itself)."""
    p = Path(path)
    if p.is_dir():
        if (p / "timeseries.csv").is_file():
            return p / "timeseries.csv"
        if (p / "run.mcap").is_file():
            return p / "run.mcap"
        raise IdentifyError(
            f"log {str(path)!r} is a directory without timeseries.csv or run.mcap; valid: a "
            "run directory of bws simulate, a timeseries.csv or a run.mcap"
        )
    if not p.is_file():
        raise IdentifyError(
            f"log {str(path)!r} does not exist; valid: a run directory, a timeseries.csv or a "
            "run.mcap"
        )
    return p


def _load(p: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Returns (the columns, the run's metrics) of the log file p."""
    metrics: dict[str, Any] = {}
    if p.suffix == ".mcap":
        # Here, not at the top: it loads mcap and the MCAP writer, which importing this
        # module does not.
        from bws_mj.mcap.reader import read_timeseries

        ts = read_timeseries(p)
        return {c: ts.column(c) for c in ts.columns}, dict(ts.metrics or {})
    cols = _csv_columns(p)
    mfile = p.parent / "metrics.json"
    if mfile.is_file():
        try:
            metrics = json.loads(mfile.read_text(encoding="utf-8"))
        except ValueError:
            metrics = {}
    return cols, metrics


def _check_columns(p: Path, cols: dict[str, np.ndarray]) -> None:
    missing = [c for c in REQUIRED_COLUMNS if c not in cols]
    if missing:
        raise IdentifyError(
            f"log {str(p)!r} lacks column(s) {', '.join(missing)}; the fit needs "
            f"{', '.join(REQUIRED_COLUMNS)} (and uses {', '.join(ANGLE_COLUMNS)} where present); "
            f"it has {', '.join(cols) or 'none'}"
        )
    used = [c for c in (*REQUIRED_COLUMNS, *ANGLE_COLUMNS, "force_rate_N_per_s") if c in cols]
    for c in used:
        bad = np.flatnonzero(~np.isfinite(cols[c]))
        if bad.size:
            raise IdentifyError(
                f"log {str(p)!r}: column {c} is NaN or infinite at {bad.size} row(s), the first "
                f"at t = {cols['t_s'][bad[0]] if np.isfinite(cols['t_s'][bad[0]]) else '?'} s "
                f"(row {bad[0]}); valid: finite numbers (a run that diverged cannot be fitted)"
            )


def _window(p: Path, cols: dict[str, np.ndarray], start_s: float,
            end_s: float | None) -> tuple[dict[str, np.ndarray], float]:
    """Returns (the columns of the rows start_s <= t <= end_s, the sample period [s])."""
    t = cols["t_s"]
    keep = (t >= start_s - 1e-12) & (t <= (np.inf if end_s is None else end_s + 1e-12))
    if int(keep.sum()) < MIN_ROWS:
        raise IdentifyError(
            f"log {str(p)!r} has {int(keep.sum())} rows in the window t = {start_s:g}.."
            f"{'end' if end_s is None else f'{end_s:g}'} s; the fit needs at least {MIN_ROWS}"
        )
    cols = {c: v[keep] for c, v in cols.items()}
    t = cols["t_s"]
    dt = np.diff(t)
    period = float(np.median(dt))
    if period <= 0 or np.max(np.abs(dt - period)) > 1e-6 * period + 1e-9:
        k = int(np.argmax(np.abs(dt - period)))
        raise IdentifyError(
            f"log {str(p)!r}: t_s is not evenly spaced (step {dt[k]:.6g} s at t = {t[k]:.6g} s, "
            f"the median step {period:.6g} s); valid: one row per log period"
        )
    return cols, period


def _notes(log: Log) -> None:
    period = log.period_s
    if log.control_rate_hz and abs(log.control_rate_hz * period - 1.0) > 1e-6:
        log.notes.append(
            f"the log's rows are {period:g} s apart while the loop ran at "
            f"{log.control_rate_hz:g} Hz: the torque between rows is not in the log, the fit "
            "holds each row's torque over its row period (log at the control rate, "
            "--log-rate equal to --control-rate, for an exact input)"
        )
    if float(np.min(log.columns["force_measured_N"])) <= 0.0:
        log.notes.append(
            "the measured rope force reaches 0 N or less: a real rope goes slack there, which the "
            "lumped model does not (its rope pushes); keep the experiment's band above 0 N"
        )


def read_log(path: str | Path, *, start_s: float = 0.0, end_s: float | None = None) -> Log:
    """Returns the log at ``path``: a run directory (its timeseries.csv, else run.mcap), a
    ``timeseries.csv`` or a ``.mcap`` file; rows with start_s <= t <= end_s.

    Raises IdentifyError (exit 2) for a missing file, missing columns, a NaN or an infinite
    value, uneven time steps, or a window with too few rows.
    """
    p = _log_file(path)
    cols, metrics = _load(p)
    _check_columns(p, cols)
    cols, period = _window(p, cols, start_s, end_s)
    run_id = str(metrics.get("run_id") or "")
    if not run_id:
        run_id = "sha256:" + hashlib.sha256(p.read_bytes()).hexdigest()[:16]
    rate = metrics.get("control_rate_hz")
    log = Log(t=cols["t_s"], columns=cols, period_s=period, run_id=run_id, source=str(p),
              control_rate_hz=float(rate) if isinstance(rate, (int, float)) else None,
              metrics=metrics)
    _notes(log)
    return log
