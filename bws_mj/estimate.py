"""Returns the estimate of a run's output size and wall time, checked before it starts.

A run's rows stream to disk as it goes (:func:`bws_mj.runner.run_and_save`): memory stays
flat, so what bounds a long run is the disk of ``--out`` and the wall time. Before the
first period, :func:`check_output` estimates both from the run's plan (rates, rows,
columns; :class:`bws_mj.loop.simulate.RunPlan`) and the per-row sizes and costs measured
below, refuses (exit 2, naming ``--duration`` and ``--log-rate`` and what fits) a run whose
files would not fit the free disk of ``--out``'s file system or ``[limits]
max_output_bytes``, or that would take longer than ``[limits] max_wall_s``, and says on
stderr what a long run will write and how long it takes.

The constants were measured on the project's development machine (2 cores, 20 s lumped
runs at a 2 kHz control rate and 100 / 1000 Hz logs, 4 s MuJoCo runs; see
benchmarks/bench_memory.py, which prints the estimate beside the files a run wrote):
``tests/test_streaming.py`` checks the size estimate against real runs.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from bws_mj.errors import BwsError
from bws_mj.signals import LOG_COLUMNS

#: timeseries.csv: bytes per logged value ("%.10g" and a comma; 12.8-13.2 measured).
CSV_BYTES_PER_VALUE = 13.0
#: run.mcap (zstd chunks): bytes per logged value (one JSON field; 12.4-13.5 measured).
MCAP_BYTES_PER_VALUE = 13.5
#: run.mcap: bytes per 3D-scene instant (transforms and tendons, at --viz-rate; ~300).
MCAP_BYTES_PER_VIZ = {"lumped": 300.0, "mujoco": 310.0}
#: run.mcap: bytes of any run (schemas, channels, provenance with the parameters and the run
#: description, the layout, the scene's description): measured 157 kB for a 2 ms run of
#: either plant (2026-12-24; 85 kB when first measured, before the review scene and
#: the parameter sections and run description of today).
MCAP_FIXED_BYTES = 155.0e3
#: Wall time [s] per control period of the compiled lumped loop, and per physics step of
#: the MuJoCo loop (measured 0.08-0.16 us and 3.6 us; taken high: a shared machine).
WALL_S_PER_PERIOD = {"lumped": 0.2e-6, "mujoco": 5.0e-6, "python": 30.0e-6}
#: Wall time [s] per logged row written, to the CSV and to the MCAP (a writer thread;
#: measured ~5.5 us and ~30 us).
WALL_S_PER_CSV_ROW = 8.0e-6
WALL_S_PER_MCAP_ROW = 40.0e-6
#: Wall time [s] of a run's start (imports, model, compiling the loop).
WALL_S_START = 5.0
#: Wall time of one run of a study on a warm worker, (start [s], per control period [s]),
#: by loop: the weights of the progress line's time left (bws_mj.progress), where only the
#: ratios count. Measured on `bws validate --quick` (2 workers, load average 17-18): its
#: runs' simulations (metrics wall_time_s) took, lumped, 0.2-0.47 s for 150 k periods and
#: 0.3 s for 8 k, MuJoCo 2.2-3.8 s for 150 k and 0.6-0.7 s for 4 k, and each of its 59 saved
#: runs about 1 s more on its worker (its files, its result sent back); a torque program
#: stepped in Python (the open-loop study, nothing saved) about 135 us per period (9 tasks,
#: 0.81 M periods, 110 worker-seconds).
STUDY_RUN_WALL_S = {"lumped": (1.2, 2e-6), "mujoco": (1.6, 17e-6), "python": (0.3, 135e-6)}
#: A run estimated to take longer than this [s] of wall time, or to write more than
#: LONG_RUN_BYTES, says so on stderr before it starts.
LONG_RUN_WALL_S = 60.0
LONG_RUN_BYTES = 1.0e9


@dataclass(frozen=True)
class OutputEstimate:
    """Returns the estimated files and wall time of one run."""

    duration_s: float
    log_rate_hz: float
    n_rows: int
    csv_bytes: float
    mcap_bytes: float
    #: bytes per simulated second at this log rate (CSV + MCAP)
    bytes_per_s: float
    #: bytes per logged row (CSV + MCAP), and per 3D-scene instant (the MCAP's scene: at
    #: viz_rate_hz, at most one per row)
    bytes_per_row: float
    bytes_per_viz: float
    viz_rate_hz: float
    #: bytes of any run, however short (the MCAP's header)
    fixed_bytes: float
    wall_s: float

    def log_rate_that_fits(self, room: float) -> float:
        """Returns the highest log rate [Hz] whose files fit ``room`` bytes (0: none)."""
        per_s = (room - self.fixed_bytes) / self.duration_s
        lr = (per_s - self.bytes_per_viz * self.viz_rate_hz) / self.bytes_per_row
        if lr < self.viz_rate_hz:  # a scene instant with every row
            lr = per_s / (self.bytes_per_row + self.bytes_per_viz)
        return max(lr, 0.0)

    @property
    def total_bytes(self) -> float:
        """Returns CSV + MCAP bytes."""
        return self.csv_bytes + self.mcap_bytes


def _kind(plant: str, compiled: bool) -> str:
    if not compiled:
        return "python"
    return "mujoco" if plant == "mujoco" else "lumped"


def _substeps(plan: Any, params: Any) -> int:
    if plan.substeps is not None:
        return int(plan.substeps)
    if params is None:
        return 1
    # Here, not at the top: it loads mujoco and numpy, which importing this module does not.
    from bws_mj.plants.mujoco.effects import substeps_for

    try:
        return substeps_for(params, 1.0 / plan.control_rate_hz)
    except BwsError:  # refused where the plant is made, with its own message
        return 1


def estimate(plan: Any, *, params: Any = None, mcap: bool = True,
             viz_rate_hz: float | None = None) -> OutputEstimate:
    """Returns the estimate for a run's plan (a :class:`bws_mj.loop.simulate.RunPlan`;
    ``params`` give the MuJoCo plant's default substeps)."""
    ncol = len(plan.columns)
    csv_row = CSV_BYTES_PER_VALUE * ncol
    mcap_row = MCAP_BYTES_PER_VALUE * ncol if mcap else 0.0
    if mcap:
        if viz_rate_hz is None:
            # Here, not at the top: it loads numpy, which importing this module does not.
            from bws_mj.mcap import VIZ_RATE_HZ

            viz_rate_hz = VIZ_RATE_HZ
        viz_rate_hz = max(float(viz_rate_hz), 0.0)
        viz = MCAP_BYTES_PER_VIZ.get(plan.plant, MCAP_BYTES_PER_VIZ["mujoco"])
    else:
        viz_rate_hz, viz = 0.0, 0.0
    dur = float(plan.duration_s)
    lr = float(plan.log_rate_hz)
    per_s = lr * (csv_row + mcap_row) + min(viz_rate_hz, lr) * viz
    kind = _kind(plan.plant, plan.compiled)
    subs = _substeps(plan, params) if plan.plant == "mujoco" else 1
    per_period = WALL_S_PER_PERIOD[kind] * subs
    per_row = WALL_S_PER_CSV_ROW + (WALL_S_PER_MCAP_ROW if mcap else 0.0)
    wall = WALL_S_START + plan.n_steps * per_period + plan.n_rows * per_row
    return OutputEstimate(
        duration_s=dur, log_rate_hz=lr, n_rows=int(plan.n_rows),
        csv_bytes=plan.n_rows * csv_row,
        mcap_bytes=(plan.n_rows * mcap_row + min(viz_rate_hz, lr) * viz * dur
                    + (MCAP_FIXED_BYTES if mcap else 0.0)),
        bytes_per_s=per_s, bytes_per_row=csv_row + mcap_row, bytes_per_viz=viz,
        viz_rate_hz=viz_rate_hz, fixed_bytes=MCAP_FIXED_BYTES if mcap else 0.0, wall_s=wall,
    )


def free_bytes(out: Path) -> tuple[float, Path]:
    """Returns the free bytes (for this user) of the file system ``out`` is on, and the
    existing directory asked (``out`` or its nearest existing parent)."""
    p = Path(os.path.abspath(out))
    while not p.exists() and p != p.parent:
        p = p.parent
    st = os.statvfs(p)
    return float(st.f_bavail) * st.f_frsize, p


def _size(b: float) -> str:
    for unit, div in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= div:
            return f"{b / div:.3g} {unit}"
    return f"{b:.0f} B"


def _wall(s: float) -> str:
    if s >= 86400 * 365:
        return f"{s / (86400 * 365):.3g} years"
    if s >= 86400:
        return f"{s / 86400:.3g} days"
    if s >= 3600:
        return f"{s / 3600:.3g} h"
    if s >= 60:
        return f"{s / 60:.3g} min"
    return f"{s:.0f} s"


def check_wall(est: OutputEstimate, params: Any) -> None:
    """Refuses (BwsError, exit 2) a run estimated to take longer than ``[limits] max_wall_s``,
    naming --duration and the longest that fits."""
    max_wall = float(params.limits.max_wall_s)
    if est.wall_s > max_wall:
        per_sim_s = (est.wall_s - WALL_S_START) / est.duration_s
        dur_max = max(max_wall - WALL_S_START, 0.0) / per_sim_s
        raise BwsError(
            f"--duration {est.duration_s:g} s would take about {_wall(est.wall_s)} of wall time "
            f"(estimated from the plant, the control rate and the {est.n_rows} rows at --log-rate "
            f"{est.log_rate_hz:g} Hz), over [limits] max_wall_s = {_wall(max_wall)}; valid: "
            f"--duration at most {dur_max:.4g} s, or a higher [limits] max_wall_s"
        )


def check_planned_wall(params: Any, *, plant: str, duration_s: float, control_rate_hz: float,
                       log_rate_hz: float, substeps: int | None = None, compiled: bool = True,
                       mcap: bool = False) -> OutputEstimate:
    """Returns the estimate of a run described by its options (a campaign's point, before it
    runs) and refuses it as :func:`check_output` refuses a run that would take longer than
    ``[limits] max_wall_s``: the same estimate, from the same plan."""
    n_steps = max(1, round(float(duration_s) * float(control_rate_hz)))
    every = max(1, round(float(control_rate_hz) / float(log_rate_hz)))
    plan = SimpleNamespace(plant=plant, controller="", duration_s=float(duration_s),
                           control_rate_hz=float(control_rate_hz),
                           log_rate_hz=float(control_rate_hz) / every, n_steps=n_steps,
                           n_rows=(n_steps - 1) // every + 1, columns=LOG_COLUMNS,
                           compiled=compiled, substeps=substeps)
    est = estimate(plan, params=params, mcap=mcap)
    check_wall(est, params)
    return est


def check_output(plan: Any, params: Any, out: Path, *, mcap: bool = True,
                 viz_rate_hz: float | None = None, say: bool = True) -> OutputEstimate:
    """Returns the estimate of the run's files; refuses (BwsError, exit 2) a run whose files
    would not fit ``[limits] max_output_bytes`` or the free disk of ``out``'s file system,
    naming --duration and --log-rate and what fits, or that would take longer than
    ``[limits] max_wall_s``. A long run (LONG_RUN_WALL_S,
    LONG_RUN_BYTES) says what it will write and how long it takes, on stderr (``say``)."""
    est = estimate(plan, params=params, mcap=mcap, viz_rate_hz=viz_rate_hz)
    limit = float(params.limits.max_output_bytes)
    free, where = free_bytes(out)
    if free < limit:
        room, what = free, f"the {_size(free)} free on the file system of {str(where)!r}"
    else:
        room, what = limit, f"[limits] max_output_bytes = {_size(limit)}"
    if est.total_bytes > room:
        dur_max = (max(room - est.fixed_bytes, 0.0) / est.bytes_per_s if est.bytes_per_s > 0
                   else math.inf)
        lr = f"--log-rate at most {est.log_rate_that_fits(room):.3g} Hz"
        raise BwsError(
            f"--duration {est.duration_s:g} s at --log-rate {est.log_rate_hz:g} Hz would write "
            f"about {_size(est.total_bytes)} (timeseries.csv {_size(est.csv_bytes)}, run.mcap "
            f"{_size(est.mcap_bytes)}; {_size(est.bytes_per_s)} per simulated second), over "
            f"{what}; "
            f"valid: --duration at most {dur_max:.4g} s at this log rate, or {lr}"
            + ("" if what.startswith("[limits]") else ", or free space / another --out")
        )
    check_wall(est, params)
    if say and (est.wall_s > LONG_RUN_WALL_S or est.total_bytes > LONG_RUN_BYTES):
        print(f"bws: estimate: {est.duration_s:g} s simulated at a {est.log_rate_hz:g} Hz log "
              f"({est.n_rows} rows) writes about {_size(est.total_bytes)} (timeseries.csv "
              f"{_size(est.csv_bytes)}, run.mcap {_size(est.mcap_bytes)}) and takes about "
              f"{_wall(est.wall_s)} of wall time; memory stays flat (rows stream to disk)",
              file=sys.stderr, flush=True)
    return est
