"""Returns the axes of a campaign spec (``[[axis]]`` tables), read and checked: a list of
values, a grid, or a random draw (:class:`Axis`); a bad one is a :class:`SpecError` (exit
2) naming the axis and what is valid."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bws_mj.errors import BwsError

LIST_KINDS = ("values", "grid")
RANDOM_KINDS = ("uniform", "loguniform", "normal")
AXIS_KEYS = ("name", *LIST_KINDS, *RANDOM_KINDS)
#: Parameters of each random distribution: required, optional.
DIST_PARAMS = {"uniform": (("low", "high"), ()), "loguniform": (("low", "high"), ()),
               "normal": (("mean", "std"), ("min", "max"))}
#: The largest campaign accepted (points).
MAX_POINTS = 1_000_000


class SpecError(BwsError):
    """A campaign spec is invalid (exit 2)."""


@dataclass(frozen=True)
class Axis:
    """Returns one axis: its names (several for a zipped axis), kind, and values or law."""

    names: tuple[str, ...]
    kind: str  # "values", "grid", or a RANDOM_KINDS entry
    values: tuple[tuple[Any, ...], ...] = ()  # list/grid: one tuple per value
    law: dict[str, float] = field(default_factory=dict)  # random: its parameters

    @property
    def label(self) -> str:
        """Returns the axis as the report names it."""
        return "+".join(self.names)

    @property
    def random(self) -> bool:
        return self.kind in RANDOM_KINDS

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Returns the draws for uniform numbers u in [0, 1) (the inverse of the CDF)."""
        if self.kind == "uniform":
            return self.law["low"] + u * (self.law["high"] - self.law["low"])
        if self.kind == "loguniform":
            lo, hi = math.log(self.law["low"]), math.log(self.law["high"])
            return np.exp(lo + u * (hi - lo))
        # Here, not at the top: scipy.stats/signal: slow to import, only for this computation.
        from scipy.stats import norm

        x = norm.ppf(np.clip(u, 1e-12, 1 - 1e-12), loc=self.law["mean"], scale=self.law["std"])
        return np.clip(x, self.law.get("min", -np.inf), self.law.get("max", np.inf))


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SpecError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _parse_axis(i: int, raw: Any) -> Axis:
    where = f"[[axis]] #{i + 1}"
    if not isinstance(raw, dict):
        raise SpecError(f"{where}: expected a table with name and one of "
                        f"{', '.join(AXIS_KEYS[1:])}")
    unknown = [k for k in raw if k not in AXIS_KEYS]
    if unknown:
        raise SpecError(f"{where}: unknown key {unknown[0]!r}; valid keys: {', '.join(AXIS_KEYS)}")
    name = raw.get("name")
    names = tuple(name) if isinstance(name, list) else (name,)
    if not names or not all(isinstance(n, str) and n for n in names):
        raise SpecError(f"{where}: name must be a string (a `bws simulate` option or "
                        "section.field of the parameters) or a list of them (a zipped axis)")
    where = f"axis {'+'.join(names)!r}"
    kinds = [k for k in AXIS_KEYS[1:] if k in raw]
    if len(kinds) != 1:
        raise SpecError(f"{where}: give exactly one of {', '.join(AXIS_KEYS[1:])}, got "
                        f"{', '.join(kinds) or 'none'}")
    kind = kinds[0]
    body = raw[kind]
    if kind == "values":
        return _values_axis(where, names, body)
    if len(names) > 1:
        raise SpecError(f"{where}: a zipped axis takes values = [[...], ...] only")
    if not isinstance(body, dict):
        raise SpecError(f"{where}: {kind} must be a table, e.g. {kind} = {{ ... }}")
    if kind == "grid":
        return _grid_axis(where, names, body)
    return _random_axis(where, names, kind, body)


def _values_axis(where: str, names: tuple[str, ...], body: Any) -> Axis:
    """Returns the axis of a list of values (one list per value of a zipped axis)."""
    if not isinstance(body, list) or not body:
        raise SpecError(f"{where}: values must be a non-empty list")
    if len(names) > 1:
        rows = []
        for v in body:
            if not isinstance(v, list) or len(v) != len(names):
                raise SpecError(f"{where}: a zipped axis takes values as lists of "
                                f"{len(names)} ({', '.join(names)}), got {v!r}")
            rows.append(tuple(v))
    else:
        rows = [(v,) for v in body]
    if len(set(map(repr, rows))) != len(rows):
        raise SpecError(f"{where}: values repeat; each value must appear once")
    return Axis(names, "values", tuple(rows))


def _grid_axis(where: str, names: tuple[str, ...], body: dict[str, Any]) -> Axis:
    """Returns the axis of a grid (start, stop, num, scale linear or log)."""
    valid = ("start", "stop", "num", "scale")
    bad = [k for k in body if k not in valid]
    if bad or any(k not in body for k in valid[:3]):
        raise SpecError(f"{where}: grid takes start, stop, num and optionally scale "
                        f"(linear or log), got {', '.join(body) or 'nothing'}")
    start = _number(f"{where} grid.start", body["start"])
    stop = _number(f"{where} grid.stop", body["stop"])
    num = body["num"]
    if isinstance(num, bool) or not isinstance(num, int) or num < 1:
        raise SpecError(f"{where}: grid.num must be a whole number >= 1, got {num!r}")
    if num > MAX_POINTS:  # refused before its values are made (1e9 floats: 8 GB)
        raise SpecError(f"{where}: grid.num = {num} is over the {MAX_POINTS} points a "
                        f"campaign accepts; valid: 1 <= num <= {MAX_POINTS}")
    scale = body.get("scale", "linear")
    if scale not in ("linear", "log"):
        raise SpecError(f"{where}: grid.scale must be linear or log, got {scale!r}")
    if not start < stop and num > 1:
        raise SpecError(f"{where}: grid range is empty or inverted (start {start:g} >= stop "
                        f"{stop:g}); valid: start < stop")
    if scale == "log":
        if start <= 0:
            raise SpecError(f"{where}: a log grid needs start > 0, got {start:g}")
        vals = np.geomspace(start, stop, num)
    else:
        vals = np.linspace(start, stop, num)
    return Axis(names, "grid", tuple((float(v),) for v in vals))


def _random_axis(where: str, names: tuple[str, ...], kind: str, body: dict[str, Any]) -> Axis:
    """Returns the axis of a random draw (its law's parameters checked)."""
    required, optional = DIST_PARAMS[kind]
    bad = [k for k in body if k not in required + optional]
    missing = [k for k in required if k not in body]
    if bad or missing:
        raise SpecError(f"{where}: {kind} takes {', '.join(required)}"
                        f"{' and optionally ' + ', '.join(optional) if optional else ''}; "
                        + ("unknown " + ", ".join(bad) if bad else "missing " + ", ".join(missing)))
    law = {k: _number(f"{where} {kind}.{k}", v) for k, v in body.items()}
    if kind in ("uniform", "loguniform") and not law["low"] < law["high"]:
        raise SpecError(f"{where}: {kind} range is empty or inverted (low {law['low']:g} >= high "
                        f"{law['high']:g}); valid: low < high")
    if kind == "loguniform" and law["low"] <= 0:
        raise SpecError(f"{where}: loguniform needs low > 0, got {law['low']:g}")
    if kind == "normal":
        if law["std"] <= 0:
            raise SpecError(f"{where}: normal needs std > 0, got {law['std']:g}")
        if law.get("min", -np.inf) >= law.get("max", np.inf):
            raise SpecError(f"{where}: normal min {law['min']:g} >= max {law['max']:g}; "
                            "valid: min < max")
    return Axis(names, kind, (), law)
