"""Returns the run description (:class:`bws_mj.runspec.RunSpec`) of a campaign point's
options.

A campaign names a point's run by the options of `bws simulate` ('-' as '_': ``control_rate``
for ``--control-rate``, ``no_rope_slack = true`` for ``--no-rope-slack``). This table reads
them into a RunSpec without the command line's parser: each option's kind and default
(the defaults of a RunSpec and a Scenario, the ones `bws simulate` has), then the one design
check and choice of rate of :func:`bws_mj.rundesign.resolve_run`, as `bws simulate` makes
them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bws_mj.errors import BwsError
from bws_mj.mcap import VIZ_RATE_HZ
from bws_mj.params import ADAPTATION_LAWS, ROPE_PRESETS
from bws_mj.plants import PLANTS
from bws_mj.plants.mujoco.effects import CHOICES, EFFECTS
from bws_mj.rundesign import RunDesign, resolve_run
from bws_mj.runspec import DEFAULT_LOG_RATE_HZ, RunSpec
from bws_mj.scenarios import ALL_REFERENCES, COMPENSATIONS, Scenario
from controllers import ALL_CONTROLLERS


class OptionError(BwsError):
    """A campaign point's option is unknown or of the wrong kind (exit 2)."""


@dataclass(frozen=True)
class Option:
    """One option: its kind ("choice", "rate", "float", "int", "text", "switch"), default,
    choices, and (for an effect) the plant option it sets and the value a switch gives."""

    kind: str
    default: Any
    choices: tuple[str, ...] = ()
    effect: str | None = None
    switch_value: Any = True


_SC = Scenario()
OPTIONS: dict[str, Option] = {
    "plant": Option("choice", "lumped", tuple(PLANTS)),
    "controller": Option("choice", "model-based", tuple(ALL_CONTROLLERS)),
    "adaptation": Option("choice", None, tuple(ADAPTATION_LAWS)),
    "compensation": Option("choice", _SC.compensation, tuple(COMPENSATIONS)),
    "reference": Option("choice", _SC.reference, tuple(ALL_REFERENCES)),
    "duration": Option("rate", _SC.duration_s),
    "control_rate": Option("rate", None),
    "log_rate": Option("rate", DEFAULT_LOG_RATE_HZ),
    "viz_rate": Option("rate", VIZ_RATE_HZ),  # bws simulate's --viz-rate default
    "params": Option("text", None),
    "seed": Option("int", 0),
    "force": Option("switch", False),
    "rope_preset": Option("choice", None, tuple(ROPE_PRESETS)),
    "substeps": Option("int", None),
}
for _name, (_default, _flag, _help) in EFFECTS.items():
    _key = _flag[2:].replace("-", "_")
    if _name in CHOICES:
        OPTIONS[_key] = Option("choice", _default, tuple(CHOICES[_name]), effect=_name)
    else:  # a switch: given, the effect is on (off for one on by default: --no-rope-slack)
        OPTIONS[_key] = Option("switch", False, effect=_name, switch_value=not _default)


def flag_of(key: str) -> str:
    """Returns the `bws simulate` flag of option ``key`` (``control_rate``: --control-rate)."""
    return "--" + key.replace("_", "-")


def _value(key: str, opt: Option, v: Any) -> Any:
    """Returns the option's value checked for its kind (OptionError naming it)."""
    def bad(valid: str) -> OptionError:
        return OptionError(f"option {key} ({flag_of(key)}): got {v!r}; valid: {valid}")

    if opt.kind == "switch":
        if not isinstance(v, bool):
            raise bad("true or false (a switch)")
        return v
    if opt.kind == "choice":
        if v not in opt.choices:
            raise bad(", ".join(opt.choices))
        return v
    if opt.kind == "rate":
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v <= 0:
            raise bad("a finite number > 0")
        return float(v)
    if opt.kind == "int":
        if isinstance(v, bool) or not isinstance(v, int) or v < (1 if key == "substeps" else 0):
            raise bad(f"a whole number >= {1 if key == 'substeps' else 0}")
        return v
    if not isinstance(v, str) or not v:
        raise bad("a file or a shipped gain set name")
    return v


def read_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """Returns every option's value: those given, checked, and the defaults of the others
    (OptionError for an unknown one, naming the valid ones)."""
    unknown = [k for k in options if k not in OPTIONS]
    if unknown:
        raise OptionError(f"unknown scenario option {unknown[0]!r}; valid options (those of "
                          f"`bws simulate`, '-' as '_'): {', '.join(sorted(OPTIONS))}")
    out = {k: o.default for k, o in OPTIONS.items()}
    out.update({k: _value(k, OPTIONS[k], v) for k, v in options.items()})
    return out


def plant_options(values: Mapping[str, Any]) -> dict[str, Any]:
    """Returns the MuJoCo plant's keyword options of the option values; an effect given
    for another plant is refused (the lumped plant is the paper's model: it has none)."""
    effects = {o.effect: (o.switch_value if values[k] else not o.switch_value)
               if o.kind == "switch" else values[k]
               for k, o in OPTIONS.items() if o.effect is not None}
    given = [flag_of(k) for k, o in OPTIONS.items()
             if (o.effect is not None or k == "substeps") and values[k] != o.default]
    if values["plant"] != "mujoco":
        if given:
            raise OptionError(
                f"{', '.join(given)} apply to --plant mujoco only; the {values['plant']} plant "
                "is the paper's model and has none of these effects; valid: add --plant "
                "mujoco, or drop them")
        return {}
    if values["substeps"] is not None:
        effects["substeps"] = values["substeps"]
    return effects


def spec_from_options(options: Mapping[str, Any], *,
                      overrides: Mapping[str, Mapping[str, Any]] | None = None,
                      supervisor: str | None = None, run_unstable: bool = False,
                      mcap: bool = False) -> tuple[RunSpec, RunDesign]:
    """Returns the description of the run these options name, and its design (errors exit
    2): as `bws simulate` with these options makes it, ``overrides`` applied to the
    parameters; ``run_unstable`` runs a rate where the sampled loop is unstable (recorded
    as design_overridden)."""
    v = read_options(options)
    params, scenario, design = resolve_run(
        v["params"], controller=v["controller"], plant=v["plant"], reference=v["reference"],
        compensation=v["compensation"], duration_s=v["duration"],
        control_rate_hz=v["control_rate"], force=v["force"], adaptation=v["adaptation"],
        rope_preset=v["rope_preset"], overrides=overrides, run_unstable=run_unstable)
    spec = RunSpec(params=params, scenario=scenario, controller=v["controller"],
                   plant=v["plant"], plant_options=plant_options(v),
                   control_rate_hz=design.control_rate_hz, log_rate_hz=v["log_rate"],
                   viz_rate_hz=v["viz_rate"], seed=v["seed"], mcap=mcap,
                   supervisor=supervisor,
                   params_source=None if v["params"] is None else str(Path(v["params"])),
                   notes=design.metrics())
    return spec, design


def options_to_argv(options: Mapping[str, Any]) -> list[str]:
    """Returns the `bws simulate` words of the options (a switch true: its flag)."""
    argv: list[str] = []
    for key, value in options.items():
        if key not in OPTIONS:
            raise OptionError(f"unknown scenario option {key!r}")
        if OPTIONS[key].kind == "switch":
            if not isinstance(value, bool):
                raise OptionError(f"option {key}: a switch, expected true or false, got "
                                  f"{value!r}")
            if value:
                argv.append(flag_of(key))
        else:
            if isinstance(value, bool) or not isinstance(value, (str, int, float)):
                raise OptionError(f"option {key}: expected a number or a string, got {value!r}")
            argv += [flag_of(key), repr(value) if isinstance(value, float) else str(value)]
    return argv
