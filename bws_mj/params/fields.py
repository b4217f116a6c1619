"""The field helpers of every parameter section: a number's unit, source and check, and the
validation each section runs on construction (:func:`_validate`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import field
from typing import Any

from bws_mj.errors import ParameterError

POSITIVE = "positive"
NONNEGATIVE = "nonnegative"
FINITE = "finite"


def _f(default: float, unit: str, source: str, check: str = POSITIVE, *, fixed: str = "") -> Any:
    """Returns a numeric field. ``fixed``: why a parameter file may not change it (a number
    compiled into a kernel, or the default of a command-line option, which sets it instead);
    ``load_params`` then refuses any value but the default, naming the field and the reason."""
    meta = {"unit": unit, "source": source, "check": check}
    if fixed:
        meta["fixed"] = fixed
    return field(default=default, metadata=meta)


def _floats(default: tuple[float, ...], unit: str, source: str, check: str = POSITIVE) -> Any:
    """Returns a field of len(default) numbers (a MuJoCo solref or solimp, an inertia's
    diagonal), each with the same unit and check."""
    return field(default=default, metadata={"unit": unit, "source": source, "check": check,
                                            "floats": len(default)})


def _numbers(name: str, value: Any, n: int, unit: str, check: str) -> tuple[float, ...]:
    """Returns ``value`` (a list or tuple of ``n`` numbers) as a tuple of floats passing
    ``check``."""
    if not (isinstance(value, (list, tuple)) and len(value) == n and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise ParameterError(f"{name} must be a list of {n} numbers [{unit}], got {value!r}")
    out = tuple(float(v) for v in value)
    low = {POSITIVE: "> 0", NONNEGATIVE: ">= 0"}.get(check)
    if not all(math.isfinite(v) and (check != POSITIVE or v > 0.0)
               and (check != NONNEGATIVE or v >= 0.0) for v in out):
        raise ParameterError(
            f"{name} must be {n} finite numbers{' ' + low if low else ''} [{unit}], "
            f"got {list(value)!r}")
    return out


def _names(name: str, value: Any) -> tuple[str, ...]:
    """Returns ``value`` (one name, or a list or tuple of names) as a tuple of distinct names."""
    if isinstance(value, str):
        value = (value,)
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) and v for v in value):
        raise ParameterError(f"{name} must be a list of names (strings), got {value!r}")
    if len(set(value)) != len(value):
        raise ParameterError(f"{name} names one entry twice: {list(value)!r}")
    return tuple(value)


def _per_parameter(name: str, value: Any, unit: str) -> tuple[float, ...]:
    """Returns ``value`` (one number, or a list of 8: a1..a8 of Eq. (33)) as 8 floats > 0."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * 8
    if not (isinstance(value, (list, tuple)) and len(value) == 8 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise ParameterError(
            f"{name} must be a number or a list of 8 numbers (a1..a8) [{unit}], got {value!r}"
        )
    out = tuple(float(v) for v in value)
    if not all(math.isfinite(v) and v > 0.0 for v in out):
        raise ParameterError(f"{name} must be finite numbers > 0 [{unit}], got {list(value)!r}")
    return out


def _validate(obj: Any, section: str) -> None:
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        name = f"{section}.{f.name}"
        kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        if kind == "bool":
            if not isinstance(value, bool):
                raise ParameterError(f"{name} must be true or false, got {value!r}")
            continue
        if f.metadata.get("per_parameter"):  # one number > 0 for each of a1..a8 (or one for all)
            object.__setattr__(obj, f.name, _per_parameter(name, value, f.metadata.get("unit", "")))
            continue
        if kind == "str":  # one of a fixed set of names
            choices = f.metadata.get("choices", ())
            if not isinstance(value, str) or (choices and value not in choices):
                raise ParameterError(
                    f"{name} must be one of {', '.join(choices)}, got {value!r}"
                )
            continue
        if f.metadata.get("floats"):  # a fixed number of numbers
            object.__setattr__(obj, f.name, _numbers(
                name, value, f.metadata["floats"], f.metadata.get("unit", ""),
                f.metadata.get("check", POSITIVE)))
            continue
        if kind.startswith("tuple"):  # a tuple of names; TOML and JSON give lists
            object.__setattr__(obj, f.name, _names(name, value))
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(
                f"{name} must be a number ({f.metadata.get('unit', '')}), "
                f"got {type(value).__name__} {value!r}"
            )
        value = float(value)
        object.__setattr__(obj, f.name, value)
        if not math.isfinite(value):
            raise ParameterError(f"{name} must be a finite number, got {value!r}")
        check = f.metadata.get("check", POSITIVE)
        unit = f.metadata.get("unit", "")
        if check == POSITIVE and value <= 0.0:
            raise ParameterError(f"{name} must be > 0 [{unit}], got {value!r}")
        if check == NONNEGATIVE and value < 0.0:
            raise ParameterError(f"{name} must be >= 0 [{unit}], got {value!r}")

