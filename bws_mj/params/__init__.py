"""Returns the one validated source of every number the models and controllers use.

Each field carries its SI unit and its source: a table or equation of Gembalczyk et al.
(Sensors 2021), or "assumed" with the reason. Users override any field from a TOML file
(``--params FILE``) whose tables are the section names below::

    [device]
    spring_stiffness_n_per_m = 90000.0

    [gains]
    k_da = 0.05

The parameter objects are frozen dataclasses; :func:`load_params` and
:meth:`ParamSet.replace` validate every value and raise :class:`ParameterError` with the
field name and what is valid.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from bws_mj.errors import ParameterError
from bws_mj.params.cascade import CascadeDesignParams, CascadeGains
from bws_mj.params.fields import FINITE, NONNEGATIVE, POSITIVE
from bws_mj.params.identify import IdentifyParams
from bws_mj.params.linearise import LineariseParams
from bws_mj.params.multibody import MultibodyParams, RopeParams, preset_values
from bws_mj.params.paper import (
    ADAPTATION_LAWS,
    AdaptationGains,
    ControllerGains,
    DesignParams,
    DeviceParams,
    LqgParams,
)
from bws_mj.params.ropes import ROPE_PRESETS
from bws_mj.params.run import (
    LimitParams,
    ReferenceParams,
    ReviewParams,
    RunParams,
    SafetyParams,
    SuiteParams,
    TorsoParams,
    ValidationParams,
)
from bws_mj.params.targets import DesignTargets
from bws_mj.params.verdict import VerdictParams

__all__ = [
    "ADAPTATION_LAWS",
    "DEFAULTS",
    "DESIGN_CONTROLLER_KEY",
    "DESIGN_DEPENDS_ON",
    "FINITE",
    "NONNEGATIVE",
    "POSITIVE",
    "ROPE_PRESETS",
    "AdaptationGains",
    "CascadeDesignParams",
    "CascadeGains",
    "ControllerGains",
    "DesignParams",
    "DesignTargets",
    "DeviceParams",
    "IdentifyParams",
    "LimitParams",
    "LineariseParams",
    "LqgParams",
    "MultibodyParams",
    "ParamSet",
    "ReferenceParams",
    "ReviewParams",
    "RopeParams",
    "RunParams",
    "SafetyParams",
    "SuiteParams",
    "TorsoParams",
    "ValidationParams",
    "VerdictParams",
    "load_params",
    "shipped_gainsets",
]

_SECTIONS: dict[str, type] = {
    "device": DeviceParams,
    "gains": ControllerGains,
    "adaptation": AdaptationGains,
    "design": DesignParams,
    "cascade": CascadeGains,
    "cascade_design": CascadeDesignParams,
    "reference": ReferenceParams,
    "torso": TorsoParams,
    "multibody": MultibodyParams,
    "rope": RopeParams,
    "safety": SafetyParams,
    "validation": ValidationParams,
    "suite": SuiteParams,
    "limits": LimitParams,
    "lqg": LqgParams,
    "review": ReviewParams,
    "verdict": VerdictParams,
    "identify": IdentifyParams,
    "run": RunParams,
    "design_targets": DesignTargets,
    "linearise": LineariseParams,
}


@dataclass(frozen=True)
class ParamSet:
    """Returns every parameter section of a run, validated."""

    device: DeviceParams = field(default_factory=DeviceParams)
    gains: ControllerGains = field(default_factory=ControllerGains)
    adaptation: AdaptationGains = field(default_factory=AdaptationGains)
    design: DesignParams = field(default_factory=DesignParams)
    cascade: CascadeGains = field(default_factory=CascadeGains)
    cascade_design: CascadeDesignParams = field(default_factory=CascadeDesignParams)
    reference: ReferenceParams = field(default_factory=ReferenceParams)
    torso: TorsoParams = field(default_factory=TorsoParams)
    multibody: MultibodyParams = field(default_factory=MultibodyParams)
    rope: RopeParams = field(default_factory=RopeParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    validation: ValidationParams = field(default_factory=ValidationParams)
    suite: SuiteParams = field(default_factory=SuiteParams)
    limits: LimitParams = field(default_factory=LimitParams)
    lqg: LqgParams = field(default_factory=LqgParams)
    review: ReviewParams = field(default_factory=ReviewParams)
    verdict: VerdictParams = field(default_factory=VerdictParams)
    identify: IdentifyParams = field(default_factory=IdentifyParams)
    run: RunParams = field(default_factory=RunParams)
    design_targets: DesignTargets = field(default_factory=DesignTargets)
    linearise: LineariseParams = field(default_factory=LineariseParams)

    def __post_init__(self) -> None:
        dz, f = self.adaptation.dead_zone_n, self.reference.constant_force_n
        if self.adaptation.law == "dead-zone" and dz >= f:
            raise ParameterError(
                f"adaptation.dead_zone_n = {dz:g} N must be smaller than the set force "
                f"reference.constant_force_n = {f:g} N (valid: 0 < dead_zone_n < {f:g})"
            )

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Returns {section: {field: value}} (JSON- and TOML-ready: tuples become lists)."""
        return {
            name: {k: list(v) if isinstance(v, tuple) else v
                   for k, v in dataclasses.asdict(getattr(self, name)).items()}
            for name in _SECTIONS
        }

    def to_toml(self) -> str:
        """Returns the values as a TOML parameter file (each with its unit and source).

        ``load_params`` reads it back to the same values (`bws params --toml` prints it; the
        MCAP of a run carries it as an attachment).
        """
        meta = {(r["section"], r["name"]): r for r in self.describe()}
        lines = []
        for section, fields in self.to_dict().items():
            lines.append(f"[{section}]")
            for name, v in fields.items():
                r = meta[(section, name)]
                lines.append(f"{name} = {_toml_value(v)}  # [{r['unit']}] {r['source']}")
            lines.append("")
        return "\n".join(lines) + "\n"

    def replace(self, overrides: Mapping[str, Mapping[str, Any]]) -> ParamSet:
        """Returns a copy with the {section: {field: value}} overrides applied and validated.

        Like a parameter file (:func:`load_params`): overrides of any of DESIGN_DEPENDS_ON
        without a ``design`` section make the design not stated (the rate is then computed
        from the gains), because the design no longer applies to other gains or device.
        """
        base = self
        if isinstance(overrides, Mapping) and "design" not in overrides and any(
            overrides.get(s) for s in DESIGN_DEPENDS_ON
        ):
            base = dataclasses.replace(self, design=DesignParams.not_stated())
        return _apply(base, overrides, origin="overrides")

    @staticmethod
    def describe() -> list[dict[str, str]]:
        """Returns one row per field: section, name, default, unit, source."""
        rows = []
        for sname, cls in _SECTIONS.items():
            for f in dataclasses.fields(cls):
                rows.append(
                    {
                        "section": sname,
                        "name": f.name,
                        "default": repr(f.default),
                        "unit": f.metadata.get("unit", ""),
                        "source": f.metadata.get("source", ""),
                    }
                )
        return rows


#: Sections the design of the gains depends on: a parameter file that overrides any of them
#: and has no [design] table gets DesignParams.not_stated() (the Table 1 design no longer
#: applies to its gains).
DESIGN_DEPENDS_ON = ("device", "gains", "adaptation", "cascade", "lqg")
#: The issue's spelling of design.controllers in TOML: ``controller = ["model-based"]``.
DESIGN_CONTROLLER_KEY = "controller"


def _controller_alias(values: Mapping[str, Any], origin: str) -> dict[str, Any]:
    out = dict(values)
    if "controllers" in out:
        raise ParameterError(
            f"{origin}: [design] gives both controller and controllers; give one of them"
        )
    out["controllers"] = out.pop(DESIGN_CONTROLLER_KEY)
    return out


def _apply(base: ParamSet, overrides: Mapping[str, Any], *, origin: str) -> ParamSet:
    if not isinstance(overrides, Mapping):
        raise ParameterError(
            f"{origin}: expected tables of sections, got {type(overrides).__name__}")
    new = {}
    for sname, values in overrides.items():
        if sname not in _SECTIONS:
            raise ParameterError(
                f"{origin}: unknown section [{sname}]; valid sections: {', '.join(_SECTIONS)}"
            )
        if not isinstance(values, Mapping):
            raise ParameterError(f"{origin}: [{sname}] must be a table of field = value")
        cls = _SECTIONS[sname]
        if sname == "design" and DESIGN_CONTROLLER_KEY in values:
            values = _controller_alias(values, origin)
        valid = [f.name for f in dataclasses.fields(cls)]
        for key in values:
            if key not in valid:
                raise ParameterError(
                    f"{origin}: unknown key {sname}.{key}; valid keys of [{sname}]: "
                    f"{', '.join(valid)}"
                )
        _refuse_fixed(cls, sname, values, origin)
        current = dataclasses.asdict(getattr(base, sname))
        if sname == "rope" and "preset" in values:  # the rope's make, then the table's keys
            if not isinstance(values["preset"], str):
                raise ParameterError(
                    f"{origin}: rope.preset must be a name, one of {', '.join(ROPE_PRESETS)}; "
                    f"got {values['preset']!r}"
                )
            current.update(preset_values(values["preset"]))
        current.update(values)
        new[sname] = cls(**current)
    return dataclasses.replace(base, **new)


def _refuse_fixed(cls: type, sname: str, values: Mapping[str, Any], origin: str) -> None:
    """Raises ParameterError for a value other than the default of a field a parameter file
    may not set (its metadata "fixed" says why); the default itself passes, so that
    ParamSet.to_toml reads back."""
    for f in dataclasses.fields(cls):
        why = f.metadata.get("fixed")
        if why and f.name in values and values[f.name] != f.default:
            raise ParameterError(
                f"{origin}: {sname}.{f.name} = {values[f.name]!r} cannot be set in a parameter "
                f"file: {why} (its value is {f.default!r} [{f.metadata.get('unit', '')}])"
            )


def shipped_gainsets() -> dict[str, Path]:
    """Returns the gain sets shipped in bws_mj/gainsets by name (e.g. "rate_2khz")."""
    folder = resources.files("bws_mj") / "gainsets"
    return {Path(str(f)).stem: Path(str(f)) for f in folder.iterdir() if str(f).endswith(".toml")}


def load_params(path: str | Path | None) -> ParamSet:
    """Returns the Table 1 defaults overridden by the TOML file at ``path`` (None: defaults).

    ``path`` may also name a shipped gain set ("rate_2khz"; see :func:`shipped_gainsets`).
    A file that overrides any of DESIGN_DEPENDS_ON starts from DesignParams.not_stated(),
    so that its design is what its own [design] table says (nothing, if it has none).
    """
    base = ParamSet()
    if path is None:
        return base
    p = Path(path)
    if not p.is_file():
        shipped = shipped_gainsets()
        if str(path) in shipped:
            p = shipped[str(path)]
        elif p.exists():
            kind = "a directory" if p.is_dir() else "not a regular file (a device, FIFO or socket)"
            raise ParameterError(
                f"parameter file {str(p)!r} is {kind}; expected a TOML file or a shipped gain "
                f"set: {', '.join(sorted(shipped))}"
            )
        else:
            raise ParameterError(
                f"parameter file {str(p)!r} does not exist (expected a TOML file or a shipped "
                f"gain set: {', '.join(sorted(shipped))})"
            )
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ParameterError(f"parameter file {str(p)!r} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise ParameterError(f"parameter file {str(p)!r} cannot be read: {exc.strerror}") from None
    if any(data.get(s) for s in DESIGN_DEPENDS_ON):
        base = dataclasses.replace(base, design=DesignParams.not_stated())
    return _apply(base, data, origin=str(p))


def _toml_value(v: Any) -> str:
    """Returns v as a TOML value: true/false, a name, a list of names or numbers, or a float."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)  # a basic string is the same in JSON and TOML
    if isinstance(v, (list, tuple)):
        return json.dumps(list(v))  # a list of strings or numbers is the same in JSON and TOML
    return repr(float(v))


#: The default parameters (Table 1 and every section's default): the one source of the
#: defaults of functions and command-line options (``DEFAULTS.run.log_rate_hz``).
DEFAULTS = ParamSet()
