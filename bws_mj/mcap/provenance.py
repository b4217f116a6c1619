"""Returns the MCAP metadata records that say where a run came from and how it ended.

Records: ``bws.run`` (version, git commit, command line, controller, plant, logged
columns), ``bws.parameters`` (every parameter, ``section.field`` -> JSON value),
``bws.scenario``, ``bws.plant_options`` and, at the end, ``bws.end`` (how the run ended).
Every value is a string, as MCAP metadata holds them; structured values are JSON.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from bws_mj import __version__
from bws_mj.errors import BwsError
from bws_mj.mcap.encoding import clean, dumps

#: What :func:`git_commit` returns where the source tree is not a git checkout.
UNKNOWN_COMMIT = "unknown"


def git_commit() -> str:
    """Returns the git commit of the bws-mj source tree, "unknown" where there is none.

    The commit is ``git rev-parse HEAD`` in the folder of this package, with ``-dirty``
    appended when tracked files differ from it.
    """
    try:
        out = _git("rev-parse", "HEAD")
        commit = out.stdout.strip()
        if out.returncode != 0 or not commit:
            return UNKNOWN_COMMIT
        # --no-optional-locks: never take .git/index.lock from under a concurrent commit
        dirty = _git("--no-optional-locks", "status", "--porcelain", "--untracked-files=no")
        if dirty.returncode == 0 and dirty.stdout.strip():
            commit += "-dirty"
        return commit
    except Exception:  # noqa: BLE001 - a missing git or repository must never fail a run
        return UNKNOWN_COMMIT


def _git(*args: str) -> subprocess.CompletedProcess[str]:
    """Returns the answer of ``git ARGS`` run in the folder of this package (5 s at most)."""
    here = Path(__file__).resolve().parent
    return subprocess.run(
        ["git", *args], cwd=here, capture_output=True, text=True, timeout=5, check=False
    )


#: The creation time [s since 1970] that ``--deterministic`` fixes where SOURCE_DATE_EPOCH
#: is not set (:func:`set_deterministic`): 0, 1970-01-01T00:00:00Z.
DETERMINISTIC_EPOCH = 0
_deterministic = False


def set_deterministic(on: bool = True) -> None:
    """Makes this process's outputs reproducible (``--deterministic``) as SOURCE_DATE_EPOCH
    does: the creation time is SOURCE_DATE_EPOCH where set, else :data:`DETERMINISTIC_EPOCH`,
    and wall times are left out. ``on`` False undoes it (``bws_mj.cli.main`` at its end)."""
    global _deterministic
    _deterministic = bool(on)


def source_date_epoch() -> int | None:
    """Returns SOURCE_DATE_EPOCH [s since 1970] when set (reproducible outputs), else
    :data:`DETERMINISTIC_EPOCH` under ``--deterministic``, else None.

    The reproducible-builds convention: with it, the creation time of every file is that
    time and wall times are left out, so the same command and seed give the same bytes.
    """
    value = os.environ.get("SOURCE_DATE_EPOCH", "")
    if not value:
        return DETERMINISTIC_EPOCH if _deterministic else None
    try:
        epoch = int(value)
        if epoch < 0:
            raise ValueError
    except ValueError:
        raise BwsError(
            f"SOURCE_DATE_EPOCH must be a whole number of seconds >= 0 since 1970-01-01 UTC, "
            f"got {value!r}"
        ) from None
    return epoch


#: Options whose value is where a command writes: reproducible outputs record OUT_PLACEHOLDER
#: in their place (the same run written to two folders gives the same bytes).
OUT_OPTIONS = ("--out",)
OUT_PLACEHOLDER = "OUT"


def recorded_argv(argv: Sequence[str]) -> list[str]:
    """Returns the command line to record: as given, or, where outputs are reproducible
    (SOURCE_DATE_EPOCH, ``--deterministic``), with the value of ``--out`` replaced by
    :data:`OUT_PLACEHOLDER` (the files then do not depend on where they are written)."""
    args = [str(a) for a in argv]
    if source_date_epoch() is None:
        return args
    out: list[str] = []
    skip = False
    for a in args:
        if skip:
            out.append(OUT_PLACEHOLDER)
            skip = False
        elif a in OUT_OPTIONS:
            out.append(a)
            skip = True
        elif any(a.startswith(o + "=") for o in OUT_OPTIONS):
            out.append(a.split("=", 1)[0] + "=" + OUT_PLACEHOLDER)
        else:
            out.append(a)
    return out


def now_utc() -> str:
    """Returns the creation time, ISO 8601 UTC to the second (metadata only): now, or
    SOURCE_DATE_EPOCH where it is set."""
    epoch = source_date_epoch()
    when = datetime.now(UTC) if epoch is None else datetime.fromtimestamp(epoch, UTC)
    return when.isoformat(timespec="seconds")


def reproducible(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Returns the metrics to write: without wall times (``wall_time*``) where
    SOURCE_DATE_EPOCH is set, else as they are."""
    if source_date_epoch() is None:
        return dict(metrics)
    return {k: v for k, v in metrics.items() if not k.startswith("wall_time")}


def reproducible_data(obj: Any) -> Any:
    """Returns ``obj`` (a report's JSON data) to write: as it is, or where outputs are
    reproducible (SOURCE_DATE_EPOCH, ``--deterministic``) without wall times at any depth
    (keys ``wall_time*``, ``*_wall_s``, ``wall_s``): the same bytes on every rerun."""
    if source_date_epoch() is None:
        return obj

    def strip(x: Any) -> Any:
        if isinstance(x, Mapping):
            return {k: strip(v) for k, v in x.items() if not (
                isinstance(k, str) and (k.startswith("wall_time") or k.endswith("_wall_s")
                                        or k == "wall_s"))}
        if isinstance(x, (list, tuple)):
            return [strip(v) for v in x]
        return x

    return strip(obj)


def mcap_library() -> str:
    """Returns the identifier of the mcap library that writes the file."""
    try:
        # Here, not at the top: the mcap library may be missing (the name falls back).
        from mcap.writer import LIBRARY_IDENTIFIER

        return str(LIBRARY_IDENTIFIER)
    except ImportError:  # pragma: no cover
        return "mcap-python"


def start_records(
    *,
    argv: Sequence[str],
    controller: str,
    plant: str,
    columns: Sequence[str],
    params: Any,
    scenario: Any,
    plant_options: Mapping[str, Any],
    run_id: str | None = None,
) -> list[tuple[str, dict[str, str]]]:
    """Returns the (name, record) metadata written when a run starts, in file order.

    ``params``: a ParamSet (or its ``to_dict()``); ``scenario``: a Scenario, of which the
    reference, compensation, duration and, where it can say, evaluation window are kept.
    ``run_id``: the id of the run directory (its manifest.json), recorded in ``bws.run``.
    """
    argv = recorded_argv(argv)
    run = {
        "bws_mj_version": __version__,
        "git_commit": git_commit(),
        "command_line": shlex.join(argv),
        "argv_json": json.dumps(list(argv)),
        "controller": controller,
        "plant": plant,
        "columns_json": json.dumps(list(columns)),
        "created_utc": now_utc(),
        "python": sys.version.split()[0],
        "mcap_library": mcap_library(),
    }
    if run_id is not None:
        run["run_id"] = run_id
    values = params.to_dict() if hasattr(params, "to_dict") else dict(params)
    parameters = {
        f"{sec}.{name}": json.dumps(clean(v))
        for sec, fields in values.items()
        for name, v in fields.items()
    }
    scen = {
        "reference": getattr(scenario, "reference", None),
        "compensation": getattr(scenario, "compensation", None),
        "duration_s": getattr(scenario, "duration_s", None),
    }
    try:
        win = scenario.evaluation_window(params)
        scen["evaluation_window_s"] = [float(win[0]), float(win[1])]
    except Exception:  # noqa: BLE001, S110 - metadata is best effort beyond the three fields
        pass
    options = {str(k): json.dumps(clean(v), default=str) for k, v in plant_options.items()}
    return [
        ("bws.run", run),
        ("bws.parameters", parameters),
        ("bws.scenario", {k: json.dumps(clean(v)) for k, v in scen.items()}),
        ("bws.plant_options", options),
    ]


def end_record(
    metrics: Mapping[str, Any], *, simulated_s: float, rows_logged: int
) -> dict[str, str]:
    """Returns the ``bws.end`` record: how the run ended, at what simulated time [s], rows."""
    return {
        "ended": str(metrics.get("ended", "unknown")),
        "message": str(metrics.get("message", "")),
        "simulated_s": repr(float(simulated_s)),
        "rows_logged": str(rows_logged),
        "metrics_json": dumps(metrics).decode(),
    }
