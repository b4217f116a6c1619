"""Returns campaigns read from a spec file, expanded into points.

A spec (TOML)::

    [campaign]
    name = "rates"            # a label
    seed = 2021               # the campaign seed: draws and per-point seeds derive from it
    draws = 100               # random draws (with random axes)
    sampler = "lhs"           # "lhs" (Latin hypercube, scipy.stats.qmc) or "random"
    seeds = "per-draw"        # seed of a point: "per-draw" (shared across grid cells) or
                              # "per-point"
    metric = "rms_force_error_N"   # the metric the report maps
    supervisor = "fall-arrest"  # optional: every point's controller inside the fall-arrest
                                # supervisor; the rows get locked_at_s and the fall scores

    [scenario]                # the base: options of `bws simulate` (--control-rate -> control_rate)
    plant = "lumped"
    params = "rate_2khz"
    duration = 2.0

    [set]                     # ParamSet fields fixed for every point
    "torso.amplitude_m" = 0.01

    [[axis]]                  # a list ...
    name = "controller"
    values = ["model-based", "adaptive"]
    [[axis]]                  # ... a grid (scale "linear" or "log") ...
    name = "device.rope_stiffness_n_per_m"
    grid = { start = 5e5, stop = 2e6, num = 4 }
    [[axis]]                  # ... or a random draw: uniform, loguniform (low, high),
                              # normal (mean, std[, min, max])
    name = "torso.amplitude_m"
    uniform = { low = 0.003, high = 0.017 }
    [[axis]]                  # zipped: several names that change together
    name = ["controller", "params"]
    values = [["model-based", "rate_2khz"], ["force-integral", "rate_2khz_delay_robust"]]

The points are the Cartesian product of the list and grid axes, times the draws of the
random axes (the same draws in every grid cell, so that cells compare on equal patients).
An axis name with a dot is a ParamSet field; ``gait_speed_m_per_s`` sets the torso amplitude
of (101) from the trunk excursion of walking at that speed (DERIVED_AXES); any other is a
`bws simulate` option. Every
point is checked here (its run description made from its options as `bws simulate` makes
it, bws_mj.sweep.options: its parameters validated, the gains' design checked): a bad spec
is refused before anything runs (exit 2), naming the field and what is valid. A point's key
is the hash of that description (RunSpec.key): it changes with the seed and every override.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bws_mj.errors import BwsError, ParameterError
from bws_mj.estimate import check_planned_wall
from bws_mj.params import ParamSet
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import torso_amplitude_for_gait_speed
from bws_mj.sweep.axes import (  # noqa: F401 - Axis, _parse_axis: read here by the report too
    AXIS_KEYS,
    MAX_POINTS,
    RANDOM_KINDS,
    Axis,
    SpecError,
    _number,
    _parse_axis,
)
from bws_mj.sweep.options import OPTIONS, spec_from_options

CAMPAIGN_KEYS = ("name", "seed", "draws", "sampler", "seeds", "metric", "supervisor")
#: Supervisors a campaign may wrap every point's controller in (beyond `bws simulate`:
#: the fall-arrest supervisor of `bws safety`, controllers/fall_arrest.py).
SUPERVISORS = ("fall-arrest",)
SAMPLERS = ("lhs", "random")
SEED_MODES = ("per-draw", "per-point")
TOP_KEYS = ("campaign", "scenario", "set", "axis")
#: Axes that are neither a `bws simulate` option nor a parameter: each sets parameters from
#: one number. gait_speed_m_per_s [m/s]: the torso amplitude of (101) whose peak to peak is
#: the trunk excursion of walking at that speed (bws_mj.scenarios.torso_amplitude_for_gait_speed).
DERIVED_AXES = {"gait_speed_m_per_s": ("torso.amplitude_m",)}


def derived_overrides(name: str, value: Any) -> dict[str, dict[str, Any]]:
    """Returns the parameters a derived axis (DERIVED_AXES) sets for ``value``; a value out
    of its range is a spec error naming the axis."""
    v = _number(f"axis {name!r}", value)
    if not (math.isfinite(v) and 0.0 < v <= 3.0):
        raise SpecError(f"axis {name!r}: a gait speed must be in (0, 3] m/s, got {value!r}")
    return {"torso": {"amplitude_m": torso_amplitude_for_gait_speed(v)}}


def _fmt(d: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in d.items())


#: Table columns of the `bws simulate` options that carry a unit: the column names it, as
#: the run's metrics do (an axis ``control_rate`` is the column ``control_rate_hz``, beside
#: nothing: the metric of the same name holds the same value).
OPTION_COLUMNS = {"duration": "duration_s", "control_rate": "control_rate_hz",
                  "log_rate": "log_rate_hz", "viz_rate": "viz_rate_hz"}


def column_of(name: str) -> str:
    """Returns the table column of the axis ``name`` (its unit appended, OPTION_COLUMNS)."""
    return OPTION_COLUMNS.get(name, name)


@dataclass(frozen=True)
class Point:
    """Returns one point of a campaign: its index, its axis values, its full scenario
    options and parameter overrides, its seed and its key (a hash of all of them)."""

    index: int
    values: dict[str, Any]  # axis name -> value
    options: dict[str, Any]  # `bws simulate` options (seed included)
    overrides: dict[str, dict[str, Any]]  # {section: {field: value}}
    seed: int
    key: str
    supervisor: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Campaign:
    """Returns a campaign: its spec (as read), its axes and its points, and its identity
    (a hash of everything that decides the points)."""

    name: str
    spec: dict[str, Any]
    axes: tuple[Axis, ...]
    points: tuple[Point, ...]
    identity: str
    metric: str
    source: str = ""

    @property
    def axis_columns(self) -> list[str]:
        """Returns the table columns of the axes (:func:`column_of` each name)."""
        return [column_of(n) for a in self.axes for n in a.names]


def canonical_hash(obj: Any, n: int = 16) -> str:
    """Returns the first ``n`` hex digits of the SHA-256 of ``obj`` as canonical JSON."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:n]


def load_spec(path: str | Path) -> Campaign:
    """Returns the campaign of the spec file at ``path`` (errors exit 2, naming the field)."""
    p = Path(path)
    if not p.is_file():
        raise SpecError(f"spec file {str(p)!r} does not exist or is not a file; expected a TOML "
                        "campaign spec (see studies/ for examples)")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SpecError(f"spec file {str(p)!r} is not valid TOML: {exc}") from None
    try:
        return campaign_from_dict(data, source=str(p))
    except SpecError as exc:
        raise SpecError(f"{p}: {exc}") from None


def _param_field(name: str) -> tuple[str, str]:
    """Returns (section, field) of a dotted ParamSet name; a spec error names the valid ones."""
    section, _, fname = name.partition(".")
    sections = ParamSet().to_dict()
    if section not in sections:
        raise SpecError(f"unknown parameter section {section!r} in {name!r}; valid sections: "
                        f"{', '.join(sections)}")
    if fname not in sections[section]:
        raise SpecError(f"unknown parameter {name!r}; valid fields of [{section}]: "
                        f"{', '.join(sections[section])}")
    return section, fname


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    return v


def campaign_from_dict(data: dict[str, Any], *, source: str = "") -> Campaign:
    """Returns the campaign of a parsed spec (see the module docstring)."""
    if not data:
        raise SpecError("the spec is empty: it names no [campaign], [scenario], [set] nor "
                        "[[axis]]; valid: a campaign spec as in studies/*.toml (at least one "
                        "[[axis]] or [scenario] option)")
    unknown = [k for k in data if k not in TOP_KEYS]
    if unknown:
        raise SpecError(f"unknown table [{unknown[0]}]; valid: {', '.join(TOP_KEYS)} "
                        "([[axis]] for each axis)")
    camp = data.get("campaign", {})
    seed, sampler, seed_mode, supervisor, metric = _campaign_table(camp)
    base = dict(data.get("scenario", {}))
    fixed = dict(data.get("set", {}))
    raw_axes = data.get("axis", [])
    if not isinstance(raw_axes, list):
        raise SpecError("axis must be an array of tables: write [[axis]] for each axis")
    axes = tuple(_parse_axis(i, a) for i, a in enumerate(raw_axes))
    names = [n for a in axes for n in a.names]
    _check_names(names, base, fixed)
    random_axes = [a for a in axes if a.random]
    grid_axes = [a for a in axes if not a.random]
    draws = _draw_count(camp, random_axes, grid_axes)
    draws_u = _unit_draws(len(random_axes), draws, seed=seed, sampler=sampler)
    drawn = {a.names[0]: a.from_unit(draws_u[:, j]) for j, a in enumerate(random_axes)}
    identity = canonical_hash({"scenario": base, "set": fixed, "axis": raw_axes, "seed": seed,
                               "draws": draws, "sampler": sampler, "seeds": seed_mode,
                               **({"supervisor": supervisor} if supervisor else {})})
    points: list[Point] = []
    for cell in itertools.product(*(a.values for a in grid_axes)):
        for d in range(draws):
            values: dict[str, Any] = {}
            for a, vals in zip(grid_axes, cell):
                values.update(zip(a.names, vals))
            for a in random_axes:
                values[a.names[0]] = float(drawn[a.names[0]][d])
            values = {n: _jsonable(values[n]) for n in names}  # in the spec's axis order
            points.append(_make_point(len(points), values, base, fixed, seed=seed, draw=d,
                                      seed_mode=seed_mode, supervisor=supervisor))
    return Campaign(str(camp.get("name", Path(source).stem if source else "campaign")), data,
                    axes, tuple(points), identity, metric, source)


def _campaign_table(camp: dict[str, Any]) -> tuple[int, str, str, str | None, str]:
    """Returns the [campaign] table's seed, sampler, seed mode, supervisor and metric."""
    bad = [k for k in camp if k not in CAMPAIGN_KEYS]
    if bad:
        raise SpecError(f"unknown key campaign.{bad[0]}; valid keys of [campaign]: "
                        f"{', '.join(CAMPAIGN_KEYS)}")
    seed = camp.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SpecError(f"campaign.seed must be a whole number >= 0, got {seed!r}")
    sampler = camp.get("sampler", "lhs")
    if sampler not in SAMPLERS:
        raise SpecError(f"campaign.sampler must be one of {', '.join(SAMPLERS)}, got {sampler!r}")
    seed_mode = camp.get("seeds", "per-draw")
    if seed_mode not in SEED_MODES:
        raise SpecError(f"campaign.seeds must be one of {', '.join(SEED_MODES)}, got {seed_mode!r}")
    supervisor = camp.get("supervisor")
    if supervisor is not None and supervisor not in SUPERVISORS:
        raise SpecError(f"campaign.supervisor must be one of {', '.join(SUPERVISORS)}, got "
                        f"{supervisor!r}")
    metric = camp.get("metric", "rms_force_error_N")
    if not isinstance(metric, str):
        raise SpecError(f"campaign.metric must be a metric name, got {metric!r}")
    return seed, sampler, seed_mode, supervisor, metric


def _check_names(names: list[str], base: dict[str, Any], fixed: dict[str, Any]) -> None:
    """Refuses an axis, [scenario] option or [set] field that is unknown or given twice."""
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SpecError(f"axis {dup[0]!r} appears more than once; each name may be one axis only")
    for n in names + list(fixed):
        if n in DERIVED_AXES and n not in fixed:
            taken = [f for f in DERIVED_AXES[n] if f in names or f in fixed]
            if taken:
                raise SpecError(f"axis {n!r} sets {taken[0]}, which is also given; "
                                "give one of them")
        elif "." in n:
            _param_field(n)
        elif n in fixed:
            raise SpecError(f"[set] {n!r}: [set] takes section.field parameters; put scenario "
                            f"options in [scenario]")
        elif n not in OPTIONS:
            raise SpecError(f"unknown axis {n!r}: not a `bws simulate` option "
                            f"({', '.join(sorted(OPTIONS))}), section.field of the parameters "
                            f"(see `bws params`) nor {', '.join(DERIVED_AXES)}")
    for n in base:
        if n not in OPTIONS:
            raise SpecError(f"unknown scenario option {n!r} in [scenario]; valid options (those "
                            f"of `bws simulate`, '-' as '_'): {', '.join(sorted(OPTIONS))}")
    for n in names:
        if n in base or n in fixed:
            raise SpecError(f"axis {n!r} is also fixed in [scenario] or [set]; give it in one "
                            "place")


def _draw_count(camp: dict[str, Any], random_axes: list[Axis], grid_axes: list[Axis]) -> int:
    """Returns campaign.draws, checked; the campaign's size is checked from the counts
    alone, before any draw or point is made."""
    draws = camp.get("draws", 1 if not random_axes else None)
    if random_axes and draws is None:
        raise SpecError("random axes need campaign.draws (the number of draws), e.g. draws = 100")
    if isinstance(draws, bool) or not isinstance(draws, int) or draws < 1:
        raise SpecError(f"campaign.draws must be a whole number >= 1, got {draws!r}")
    if not random_axes and draws != 1:
        raise SpecError(f"campaign.draws = {draws} but no axis is random (uniform, loguniform, "
                        "normal); drop draws or add a random axis")
    n_points = draws * math.prod(len(a.values) for a in grid_axes)
    if n_points > MAX_POINTS:
        raise SpecError(f"the campaign has {n_points} points (campaign.draws = {draws} x the grid "
                        f"cells), over the {MAX_POINTS} accepted; valid: fewer draws or values")
    return draws


def _unit_draws(d: int, n: int, *, seed: int, sampler: str) -> np.ndarray:
    """Returns n x d numbers in [0, 1): a Latin hypercube (scipy.stats.qmc) or plain draws."""
    if d == 0:
        return np.zeros((n, 0))
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0,)))
    if sampler == "lhs":
        # Here, not at the top: scipy.stats/signal: slow to import, only for this computation.
        from scipy.stats import qmc

        return qmc.LatinHypercube(d=d, rng=rng).random(n)
    return rng.random((n, d))


def derived_seed(campaign_seed: int, *parts: Any) -> int:
    """Returns a seed in [0, 2**31) derived from the campaign seed and ``parts``."""
    ints = [int(canonical_hash(parts, 8), 16)] if parts else []
    ss = np.random.SeedSequence(campaign_seed, spawn_key=(1, *ints))
    return int(ss.generate_state(1, dtype=np.uint32)[0] >> 1)


def _make_point(index: int, values: dict[str, Any], base: dict[str, Any], fixed: dict[str, Any], *,
                seed: int, draw: int, seed_mode: str, supervisor: str | None = None) -> Point:
    options = dict(base)
    overrides: dict[str, dict[str, Any]] = {}
    for n, v in {**fixed, **values}.items():
        if n in DERIVED_AXES:
            for section, fields in derived_overrides(n, v).items():
                overrides.setdefault(section, {}).update(fields)
        elif "." in n:
            section, fname = n.split(".", 1)
            overrides.setdefault(section, {})[fname] = v
        else:
            options[n] = v
    if "seed" not in options:
        key_parts = (draw,) if seed_mode == "per-draw" else (options, overrides)
        options["seed"] = derived_seed(seed, *key_parts)
    pseed = int(options["seed"])
    where = f"point {index} ({_fmt(values)})" if values else f"point {index}"
    spec = check_point(options, overrides, where=where, supervisor=supervisor)
    # The key is the hash of the run's description: its seed, parameters, options, rates.
    return Point(index, values, options, overrides, pseed, spec.key(), supervisor)


def check_point(options: dict[str, Any], overrides: dict[str, dict[str, Any]], *,
                where: str, supervisor: str | None = None) -> RunSpec:
    """Returns the point's run description (:func:`bws_mj.sweep.options.spec_from_options`),
    checked as `bws simulate` would accept it: its options, its parameters, the gains'
    design and the plant's options (SpecError naming ``where``). A rate where the sampled
    loop is unstable runs (a campaign asks where loops diverge), recorded."""
    try:
        spec, _ = spec_from_options(options, overrides=overrides or None, supervisor=supervisor,
                                    run_unstable=True)
        rate = spec.control_rate_hz
        if rate:  # the estimate bws simulate refuses a run by, before the campaign begins
            spec.params.limits.check_control_rate(rate)
            check_planned_wall(spec.params, plant=spec.plant_name,
                               duration_s=spec.scenario.duration_s, control_rate_hz=rate,
                               log_rate_hz=spec.log_rate_hz,
                               substeps=spec.plant_options.get("substeps"))
    except SpecError as exc:
        raise SpecError(f"{where}: {exc}") from None
    except BwsError as exc:
        raise SpecError(f"{where}: {exc}") from None
    except (TypeError, ValueError) as exc:  # a parameter of the wrong type
        raise ParameterError(f"{where}: {exc}") from None
    return spec
