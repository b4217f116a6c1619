"""Returns named records: the numpy structured dtypes that compiled code reads by field name.

A compiled array of a layer (a controller's configuration and state, the lumped plant's, the
loop's metrics accumulator) is one numpy structured array of shape (1,) of a
:class:`Record`'s dtype. numba compiles field access on it (``c = cfg[0]; c.gamma[i]``) to
the same loads and stores as the hand-numbered slots it replaces, and passes a record by
pointer (no reference count). Every field is float64 (or a nested record of them; flags
0.0/1.0, codes as floats), so that :func:`flat` views a record as one float vector (the
linearisations perturb it by slot: :meth:`Record.slots`). Each field carries its unit and
meaning; tests tie each name to them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Field:
    """Returns one field of a record: ``name``, ``shape`` (() a scalar), ``unit`` ("-" for
    a pure number, "flag" 0/1, "code" an index) and ``meaning`` (one line); ``record`` a
    nested :class:`Record` (then unit "record", shape ())."""

    name: str
    shape: tuple[int, ...]
    unit: str
    meaning: str
    record: Record | None = None

    @property
    def dtype_entry(self) -> tuple:
        """Returns the field's entry of a numpy structured dtype."""
        if self.record is not None:
            return (self.name, self.record.dtype)
        return (self.name, np.float64, self.shape) if self.shape else (self.name, np.float64)


def field(name: str, unit: str, meaning: str, shape: int | tuple[int, ...] = ()) -> Field:
    """Returns a :class:`Field` (``shape`` an int n for a vector (n,))."""
    return Field(name, (shape,) if isinstance(shape, int) else tuple(shape), unit, meaning)


def nested(name: str, record: Record, meaning: str) -> Field:
    """Returns a field holding a nested record (compiled: ``rec.name.field``)."""
    return Field(name, (), "record", meaning, record)


class Record:
    """Returns a named record type: ``Record("paper controller configuration", fields)``.

    ``dtype`` is the numpy structured dtype (float64 fields, no padding); :meth:`new` a
    zeroed array (1,) of it; :meth:`slots` the flat float slots of a field.
    """

    def __init__(self, title: str, fields: tuple[Field, ...]):
        names = [f.name for f in fields]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"record {title!r}: field names repeated: {sorted(dup)}")
        self.title = title
        self.fields = tuple(fields)
        self.dtype = np.dtype([f.dtype_entry for f in fields])

    @property
    def names(self) -> tuple[str, ...]:
        """Returns the field names, in memory order."""
        return tuple(f.name for f in self.fields)

    def __getitem__(self, name: str) -> Field:
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(
            f"record {self.title!r} has no field {name!r}; valid: {', '.join(self.names)}")

    def new(self) -> np.ndarray:
        """Returns a zeroed record array, shape (1,)."""
        return np.zeros(1, self.dtype)

    @property
    def size(self) -> int:
        """Returns the number of float64 slots of one record."""
        return self.dtype.itemsize // 8

    def slots(self, name: str) -> range:
        """Returns the slots of field ``name`` in :func:`flat` of a record of this type."""
        f = self[name]
        start = self.dtype.fields[name][1] // 8  # type: ignore[index]  # a structured dtype
        n = f.record.size if f.record is not None else int(np.prod(f.shape, dtype=np.int64))
        return range(start, start + n)


def flat(rec: np.ndarray) -> np.ndarray:
    """Returns the float64 view (size,) of a record array (1,) (same memory)."""
    return rec.reshape(-1).view(np.float64)
