"""Returns the one description of a closed-loop run: :class:`RunSpec`.

A run is its parameters, scenario, plant and its options, controller (and the supervisor
around it), rates (control, log, 3D scene), seed and outputs. :func:`bws_mj.loop.simulate`,
:func:`bws_mj.runner.run_and_save`, the renderer, the studies and a campaign's points all
take one; only the commands layer builds one from a command line. What a process does with
the run (progress, streaming its rows) is not part of it: those stay keyword arguments.

Its JSON (:meth:`RunSpec.to_json`) holds every parameter, so that it reruns the run
bit-identical wherever it is read (``bws simulate --spec run.json``); a run's metrics.json
and run.mcap record it. :meth:`RunSpec.key` is a hash of that JSON: it changes with the
seed and with every parameter, option and rate.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from bws_mj.errors import BwsError
from bws_mj.params import DEFAULTS, ParamSet
from bws_mj.scenarios import Scenario

__all__ = ["DEFAULT_LOG_RATE_HZ", "SPEC_FORMAT", "RunSpec", "RunSpecError", "load_spec"]

#: Rate of the written time series [Hz] where a description names none: [run] log_rate_hz.
DEFAULT_LOG_RATE_HZ = DEFAULTS.run.log_rate_hz
#: The ``format`` entry of a description's JSON (and its version).
SPEC_FORMAT = "bws-mj run"
SPEC_VERSION = 1
#: Supervisors a controller can run inside (controllers.fall_arrest).
SUPERVISORS = ("fall-arrest",)


class RunSpecError(BwsError):
    """A run description that cannot be read or is not valid (exit 2)."""


def _name(x: Any) -> str:
    return x if isinstance(x, str) else str(getattr(x, "name", type(x).__name__))


@dataclass(frozen=True)
class RunSpec:
    """Returns the description of one run (frozen; :meth:`with_` returns a changed copy).

    ``controller`` and ``plant`` are registry names (:mod:`controllers`,
    :mod:`bws_mj.plants`) or objects (a description with objects runs, but has no JSON);
    ``plant_options`` are the named plant's keyword options, without ``seed``: ``seed`` is
    the seed of every random effect, handed to a plant that takes one.
    ``control_rate_hz`` None: the gains' design rate, or the stable default computed from
    them. ``viz_rate_hz`` None: ``bws_mj.mcap.VIZ_RATE_HZ``. ``supervisor`` names a
    supervisor the controller runs inside ("fall-arrest"). ``params_source`` says where the
    parameters came from (a gain set name or a file; for messages, the values are in
    ``params``); ``notes`` are entries the run's metrics record about how the description
    was made (the design check: control_rate_source, design_overridden).
    """

    params: ParamSet
    scenario: Scenario
    controller: Any = "model-based"
    plant: Any = "lumped"
    plant_options: Mapping[str, Any] = field(default_factory=dict)
    control_rate_hz: float | None = None
    log_rate_hz: float = DEFAULT_LOG_RATE_HZ
    viz_rate_hz: float | None = None
    seed: int = 0
    mcap: bool = True
    supervisor: str | None = None
    params_source: str | None = None
    notes: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.params, ParamSet):
            raise RunSpecError(f"params must be a ParamSet, got {type(self.params).__name__}")
        if not isinstance(self.scenario, Scenario):
            raise RunSpecError(f"scenario must be a Scenario, got {type(self.scenario).__name__}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise RunSpecError(f"seed must be an integer >= 0, got {self.seed!r}")
        for name in ("control_rate_hz", "log_rate_hz", "viz_rate_hz"):
            v = getattr(self, name)
            if v is None and name != "log_rate_hz":
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v <= 0:
                raise RunSpecError(f"{name} must be a finite number of Hz > 0, got {v!r}")
        if self.supervisor is not None and self.supervisor not in SUPERVISORS:
            raise RunSpecError(f"supervisor {self.supervisor!r} is not one; valid: "
                               f"{', '.join(SUPERVISORS)} or null")
        if "seed" in self.plant_options:
            raise RunSpecError("plant_options hold no seed: the description's seed is the "
                               "seed of every random effect (RunSpec.of moves it there)")

    # -- construction ---------------------------------------------------------------------
    @classmethod
    def of(cls, params: ParamSet, scenario: Scenario, controller: Any = "model-based", *,
           plant: Any = "lumped", plant_options: Mapping[str, Any] | None = None,
           control_rate_hz: float | None = None, log_rate_hz: float = DEFAULT_LOG_RATE_HZ,
           seed: int | None = None, **more: Any) -> RunSpec:
        """Returns the description of a run of ``controller`` on ``plant`` for ``scenario``
        (the short form for library users and tests). A ``seed`` in ``plant_options``
        becomes the description's seed; ``more``: the other fields (``viz_rate_hz``,
        ``mcap``, ``supervisor``, ``params_source``, ``notes``)."""
        opts = dict(plant_options or {})
        opt_seed = opts.pop("seed", None)
        if seed is None:
            seed = 0 if opt_seed is None else int(opt_seed)
        return cls(params=params, scenario=scenario, controller=controller, plant=plant,
                   plant_options=opts, control_rate_hz=control_rate_hz,
                   log_rate_hz=log_rate_hz, seed=seed, **more)

    def with_(self, **changes: Any) -> RunSpec:
        """Returns a copy with ``changes`` (field: value) applied."""
        return replace(self, **changes)

    # -- what the run uses ----------------------------------------------------------------
    @property
    def plant_name(self) -> str:
        """Returns the plant's name (of a name or an object)."""
        return _name(self.plant)

    @property
    def controller_name(self) -> str:
        """Returns the controller's name (of a name or an object)."""
        return _name(self.controller)

    def run_plant_options(self) -> dict[str, Any]:
        """Returns the keyword options the named plant is made with: ``plant_options`` and,
        for a plant with random effects (the MuJoCo plant), ``seed``."""
        opts = dict(self.plant_options)
        if self.plant == "mujoco":
            opts["seed"] = self.seed
        return opts

    # -- JSON -----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Returns the description as JSON-ready values; RunSpecError where the controller
        or the plant is an object (it has no name to rebuild it from)."""
        for what in ("controller", "plant"):
            if not isinstance(getattr(self, what), str):
                raise RunSpecError(
                    f"this description's {what} is an object ({_name(getattr(self, what))}), "
                    f"not a registry name: it has no JSON; valid: a {what} name")
        sc = self.scenario
        return {
            "format": SPEC_FORMAT,
            "version": SPEC_VERSION,
            "controller": self.controller,
            "supervisor": self.supervisor,
            "plant": self.plant,
            "plant_options": _plain(dict(self.plant_options)),
            "scenario": {"reference": sc.reference, "compensation": sc.compensation,
                         "duration_s": sc.duration_s, "window_start_s": sc.window_start_s},
            "control_rate_hz": self.control_rate_hz,
            "log_rate_hz": self.log_rate_hz,
            "viz_rate_hz": self.viz_rate_hz,
            "seed": self.seed,
            "mcap": self.mcap,
            "params_source": self.params_source,
            "notes": _plain(dict(self.notes)),
            "params": self.params.to_dict(),
        }

    def to_json(self, *, indent: int | None = 2) -> str:
        """Returns the description's JSON (:meth:`from_json` reads it back equal)."""
        return json.dumps(self.to_dict(), indent=indent, sort_keys=indent is None)

    def key(self, n: int = 16) -> str:
        """Returns a hash of the description (its canonical JSON): equal descriptions have
        equal keys, and any change (seed, parameter, option, rate) changes it."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:n]

    @classmethod
    def from_dict(cls, data: Any, *, origin: str = "run description") -> RunSpec:
        """Returns the description of ``data`` (as :meth:`to_dict` writes it); RunSpecError
        (exit 2) naming the field for an unknown field, a missing one or a wrong type."""
        if not isinstance(data, Mapping):
            raise RunSpecError(f"{origin}: expected a JSON object, got {type(data).__name__}")
        known = {"format", "version", *(f.name for f in fields(cls))}
        unknown = sorted(set(data) - known)
        if unknown:
            raise RunSpecError(f"{origin}: unknown field {', '.join(map(repr, unknown))}; "
                               f"valid: {', '.join(sorted(known))}")
        if data.get("format", SPEC_FORMAT) != SPEC_FORMAT:
            raise RunSpecError(f"{origin}: format is {data.get('format')!r}, not a run "
                               f"description; valid: {SPEC_FORMAT!r}")
        if data.get("version", SPEC_VERSION) != SPEC_VERSION:
            raise RunSpecError(f"{origin}: version {data.get('version')!r} is not read by this "
                               f"bws-mj; valid: {SPEC_VERSION}")
        for need in ("params", "scenario"):
            if need not in data:
                raise RunSpecError(f"{origin}: field {need!r} is missing")
        kw: dict[str, Any] = {}
        for f in fields(cls):
            if f.name in data and f.name not in ("params", "scenario"):
                kw[f.name] = _checked(origin, f.name, data[f.name])
        return cls(params=_params(origin, data["params"]),
                   scenario=_scenario(origin, data["scenario"]), **kw)

    @classmethod
    def from_json(cls, text: str, *, origin: str = "run description") -> RunSpec:
        """Returns the description of a JSON text (:meth:`to_json`'s)."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise RunSpecError(f"{origin}: not valid JSON: {exc}") from None
        return cls.from_dict(data, origin=origin)


def load_spec(path: str | Path) -> RunSpec:
    """Returns the description in the JSON file at ``path``: a description (``to_json``), or
    a run's metrics.json (its ``spec`` entry); RunSpecError (exit 2) where it cannot be read."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RunSpecError(f"run description {str(p)!r} does not exist; valid: a JSON file "
                           "written by RunSpec.to_json, or a run's metrics.json") from None
    except (OSError, UnicodeDecodeError) as exc:
        why = getattr(exc, "strerror", None) or exc
        raise RunSpecError(f"run description {str(p)!r} cannot be read: {why}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RunSpecError(f"run description {str(p)!r} is not valid JSON: {exc}") from None
    if isinstance(data, Mapping) and "spec" in data and "format" not in data:
        data = data["spec"]  # a run's metrics.json
    return RunSpec.from_dict(data, origin=str(p))


#: Field -> (the JSON types it takes, what is valid), for the messages of from_dict.
_TYPES: dict[str, tuple[tuple[type, ...], str]] = {
    "controller": ((str,), "a controller name"),
    "plant": ((str,), "a plant name"),
    "plant_options": ((dict,), "an object of the plant's options"),
    "control_rate_hz": ((int, float, type(None)), "a number of Hz > 0, or null"),
    "log_rate_hz": ((int, float), "a number of Hz > 0"),
    "viz_rate_hz": ((int, float, type(None)), "a number of Hz > 0, or null"),
    "seed": ((int,), "an integer >= 0"),
    "mcap": ((bool,), "true or false"),
    "supervisor": ((str, type(None)), f"{' or '.join(SUPERVISORS)}, or null"),
    "params_source": ((str, type(None)), "a text, or null"),
    "notes": ((dict,), "an object"),
}


def _checked(origin: str, name: str, v: Any) -> Any:
    types, valid = _TYPES[name]
    bad_bool = isinstance(v, bool) and bool not in types
    if bad_bool or not isinstance(v, types):
        raise RunSpecError(f"{origin}: field {name!r} is {json.dumps(v)}, of the wrong type; "
                           f"valid: {valid}")
    value: Any = v  # a JSON number of Hz: held as a float
    if name in ("control_rate_hz", "log_rate_hz", "viz_rate_hz") and value is not None:
        return float(value)
    return value


def _params(origin: str, data: Any) -> ParamSet:
    if not isinstance(data, Mapping):
        raise RunSpecError(f"{origin}: field 'params' must be an object of sections "
                           f"({{section: {{field: value}}}}), got {json.dumps(data)[:60]}")
    try:  # every section given: the design too, so it stays as recorded
        return ParamSet().replace(_tuples(data))
    except (TypeError, ValueError) as exc:
        raise RunSpecError(f"{origin}: field 'params': {exc}") from None


def _tuples(data: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Returns the sections with lists as tuples (ParamSet's fields hold tuples)."""
    return {s: ({k: tuple(v) if isinstance(v, list) else v for k, v in vals.items()}
                if isinstance(vals, Mapping) else vals) for s, vals in data.items()}


def _scenario(origin: str, data: Any) -> Scenario:
    valid = ("reference", "compensation", "duration_s", "window_start_s")
    if not isinstance(data, Mapping):
        raise RunSpecError(f"{origin}: field 'scenario' must be an object with "
                           f"{', '.join(valid)}")
    unknown = sorted(set(data) - set(valid))
    if unknown:
        raise RunSpecError(f"{origin}: unknown field scenario.{unknown[0]}; valid: "
                           f"{', '.join(valid)}")
    try:
        return Scenario(**data)
    except TypeError as exc:
        raise RunSpecError(f"{origin}: field 'scenario': {exc}") from None


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    """Returns ``d`` with tuples as lists (as JSON reads them back); RunSpecError where a
    value has no JSON."""
    try:
        return json.loads(json.dumps(d))
    except (TypeError, ValueError) as exc:
        raise RunSpecError(f"this description holds a value with no JSON: {exc}") from None
