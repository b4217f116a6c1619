"""Returns the result row of one campaign point, run as `bws simulate` would run it.

:func:`run_point` is the task a Dask worker runs (or this process, serially). It never
raises: a point that diverges is a row with ``stable`` false and the run's message, one
that raises is a row with ``error`` set; every row has the run's ``verdict`` and ``reasons``.
The compiled loop is compiled once per worker
process (:func:`bws_mj.loop.drivers.compiled_loop` keeps it per process; the kernels are
numba's on-disk cache), so a worker's first point pays the compilation and the others do
not. What remains per point is its set-up (its run description,
:func:`point_spec`: parameters, the gains' design; the MuJoCo model: about 11 ms for the
MuJoCo plant, against 150 ms for 2 s at 2 kHz).
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import socket
import time
from pathlib import Path
from typing import Any

from analysis.safety import score
from bws_mj.loop import simulate
from bws_mj.mcap.schemas import METRICS_SCHEMA
from bws_mj.rundir import MANIFEST, DiskFullError, disk_full_errno, manifest
from bws_mj.runner import run_and_save
from bws_mj.runspec import RunSpec
from bws_mj.sweep.options import options_to_argv, spec_from_options
from bws_mj.sweep.spec import SpecError, column_of

KEEP = ("none", "failed", "all")
#: Columns every row has, before the axis values and the metrics.
STATUS_COLUMNS = ("point", "key", "seed", "stable", "verdict", "reasons", "ended", "error",
                  "point_wall_s", "worker", "rerun")
#: The parameters of a kept point with overrides, in its folder (``--params`` of its rerun).
POINT_PARAMS = "parameters.toml"

def flat_metrics(metrics: dict[str, Any]) -> dict[str, Any]:
    """Returns the metrics as table cells: a list becomes name_0, name_1, ...; a table JSON."""
    out: dict[str, Any] = {}
    for k, v in metrics.items():
        if k == "verdict_checks":  # the reasons as records: in the reasons' cell already
            continue
        if k in ("reasons", "verdict_not_judged"):  # one cell: the sentences joined
            out[k] = "; ".join(str(x) for x in v or ())
        elif isinstance(v, (list, tuple)):
            for i, x in enumerate(v):
                out[f"{k}_{i}"] = x
        elif isinstance(v, dict):
            out[k] = json.dumps(v, sort_keys=True)
        else:
            out[k] = v
    return out


def rerun_argv(point: dict[str, Any], run_dir: str | None) -> list[str]:
    """Returns the command that reruns ``point`` alone: ``bws simulate`` with its options (and
    seed), ``--params RUN_DIR/parameters.toml`` where it overrides parameters (the folder of
    a kept point holds them, :data:`POINT_PARAMS`), ``--out RUN_DIR`` (``OUT`` where it is
    not kept). A point run inside the fall-arrest supervisor has no ``bws simulate`` flag for
    it: its command ends with a comment that says so."""
    options = dict(point["options"])
    if point.get("overrides"):
        options["params"] = str(Path(run_dir or "OUT") / POINT_PARAMS)
    argv = ["bws", "simulate", *options_to_argv(options),
            "--out", run_dir or "OUT"]
    if point.get("supervisor"):
        argv += ["#", f"inside the {point['supervisor']} supervisor (bws safety)"]
    return argv


def _write_point_params(folder: Path, params: Any) -> None:
    """Writes the point's parameters (its overrides applied) as folder/parameters.toml, the
    ``--params`` of its rerun, and lists it in the folder's manifest.json."""
    (folder / POINT_PARAMS).write_text(params.to_toml(), encoding="utf-8")
    old = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    new = manifest(folder, run_id=old["run_id"], ended=old["ended"])
    new["created_utc"] = old.get("created_utc", new["created_utc"])
    (folder / MANIFEST).write_text(json.dumps(new, indent=2) + "\n", encoding="utf-8")


#: The fall study's scores a supervised campaign's rows carry (analysis.safety.score, each
#: prefixed fall_), beside locked_at_s.
FALL_SCORES = ("max_drop_below_gait_m", "drop_last_second_mean_m", "drop_last_second_range_m",
               "max_rope_force_N", "slack_time_s", "max_abs_torque_after_fall_Nm")
#: Array metrics and their lengths (flattened to name_0, name_1, ...).
_ARRAY_METRICS = {"final_estimates": 8}


def metric_columns(campaign: Any) -> list[str]:
    """Returns the numeric columns a campaign's table will hold, known before any point runs:
    the metrics the run declares (bws_mj.mcap.schemas.METRICS_SCHEMA), their arrays'
    elements, the axes, the seed and wall time, and the fall scores of a supervised one."""
    cols = ["seed", "point_wall_s", *campaign.axis_columns]
    for name, s in METRICS_SCHEMA["properties"].items():
        kind = s.get("type")
        if kind in ("number", "integer"):
            cols.append(name)
        elif kind == "array" and s.get("items", {}).get("type") == "number":
            cols += [f"{name}_{i}" for i in range(_ARRAY_METRICS.get(name, 2))]
    if getattr(campaign, "supervisor", None) or campaign.spec.get("campaign", {}).get("supervisor"):
        cols += ["locked_at_s", *(f"fall_{k}" for k in FALL_SCORES)]
    return list(dict.fromkeys(cols))


def check_metric(metric: str, campaign: Any, *, option: str = "--metric") -> None:
    """Refuses (SpecError, exit 2) a metric that will not be a numeric column of the table,
    before the first point runs."""
    cols = metric_columns(campaign)
    if metric not in cols:
        raise SpecError(f"{option} {metric!r} is not a metric of the campaign's table; valid: "
                        f"{', '.join(cols)}")


def _fall_scores(result: Any, controller: Any, params: Any) -> dict[str, Any]:
    """Returns the supervisor's lock time and the fall study's scores (analysis.safety.score)
    after multibody.fall_at_s, each prefixed ``fall_``."""
    scores = {f"fall_{k}": v for k, v in score(result, params.multibody.fall_at_s).items()
              if k in FALL_SCORES}
    locked = controller.tripped_at_s
    return {"locked_at_s": locked, "supervisor_triggered": locked is not None, **scores}


def point_spec(point: dict[str, Any], *, mcap: bool = False,
               viz_rate_hz: float | None = None) -> RunSpec:
    """Returns the run description of ``point`` (a :class:`bws_mj.sweep.spec.Point` as a
    dict): made from its options as `bws simulate` makes it, its overrides applied, the
    controller inside its supervisor where it names one; a rate where the sampled loop is
    unstable runs (a campaign asks where loops diverge), recorded as design_overridden.
    ``viz_rate_hz`` None: the point's own ``--viz-rate``."""
    spec, _ = spec_from_options(point["options"], overrides=point["overrides"] or None,
                                supervisor=point.get("supervisor"), run_unstable=True,
                                mcap=mcap)
    return spec if viz_rate_hz is None else spec.with_(viz_rate_hz=viz_rate_hz)


def run_point(point: dict[str, Any], *, run_dir: str | None = None, keep: str = "none",
              mcap: bool = False, viz_rate_hz: float | None = None) -> dict[str, Any]:
    """Returns the table row of ``point`` (a :class:`bws_mj.sweep.spec.Point` as a dict).

    With ``keep`` "all" the run's files (metrics.json, timeseries.csv, run.mcap with
    ``mcap``) go to ``run_dir``; with "failed" only where the point's verdict is failed (it
    diverged, or failed a check of bws_mj.loop.verdict).
    ``viz_rate_hz``: rate of the 3D scene in run.mcap (None: the point's own ``--viz-rate``).
    """
    t0 = time.perf_counter()
    row: dict[str, Any] = {"point": point["index"], "key": point["key"], "seed": point["seed"],
                           **{column_of(k): v for k, v in point["values"].items()},
                           "stable": False, "verdict": "failed",
                           "reasons": "", "ended": "error", "error": None,
                           "worker": f"{socket.gethostname()}:{os.getpid()}"}
    row["rerun"] = shlex.join(rerun_argv(point, run_dir))
    try:
        spec = point_spec(point, mcap=mcap, viz_rate_hz=viz_rate_hz)
        params = spec.params
        if keep == "none" or run_dir is None:
            result = simulate(spec, progress=False)
        else:
            result = run_and_save(
                spec, out=Path(run_dir), argv=rerun_argv(point, run_dir), progress=False,
                overwrite=True,  # a point that reruns on resume replaces its own folder whole
            )
        if point.get("overrides") and keep != "none" and run_dir is not None:
            _write_point_params(Path(run_dir), params)
        m = result.metrics
        row.update({k: v for k, v in flat_metrics(m).items() if k not in row})
        if point.get("supervisor"):
            row.update(_fall_scores(result, result.controller_obj, params))
        row["stable"] = bool(m["stable"])
        row["verdict"] = str(m["verdict"])
        row["ended"] = m["ended"]
        if not m["stable"]:
            row["error"] = m.get("message") or f"ended {m['ended']}"
        if keep == "failed" and run_dir is not None and row["verdict"] != "failed":
            shutil.rmtree(run_dir, ignore_errors=True)
    except Exception as exc:  # noqa: BLE001 -- a point that raises is a row, not the campaign's end
        row["error"] = f"{type(exc).__name__}: {exc}"
        row["reasons"] = f"error: {row['error']}"
        if isinstance(exc, DiskFullError) or disk_full_errno(exc) is not None:
            row["ended"] = "disk-full"
        if run_dir is not None and Path(run_dir).is_dir() and not any(Path(run_dir).iterdir()):
            Path(run_dir).rmdir()  # raised before it wrote anything
    row["point_wall_s"] = time.perf_counter() - t0
    return row
