"""Returns the copy of one plant's or controller's whole state, and writes it back.

An object offers its state through ``state_arrays()`` (name -> the LIVE array holding part
of its state between control periods: not configuration, not scratch) and, for state held
in Python, the names in ``state_attributes``; an object holding MuJoCo data (``model``,
``data``) has MuJoCo's state copied too (``mj_getState`` with :func:`mj_state_spec`: the
full physics and the inputs held). A copy takes ``a.copy()`` of each array and
``copy.deepcopy`` of each attribute; restoring writes ``live[...] = saved`` (compiled
kernels holding the arrays see it), sets the attributes and MuJoCo's state, then
``mj_forward`` recomputes what MuJoCo derives from its state (and writes none of it).
A whole run's snapshot is :mod:`bws_mj.loop.snapshot`.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def floats(a: np.ndarray) -> np.ndarray:
    """Returns a flat float64 view of a state array: a float array, or a record array
    (numpy structured dtype) whose fields are all float64 (scalars or subarrays)."""
    if not a.flags.c_contiguous:
        raise ValueError(f"a state array must be C-contiguous (a live view): {a.dtype}{a.shape}")
    flat = a.reshape(-1)
    if a.dtype.names is None:
        return flat
    return flat.view(np.float64)


def _mujoco_pair(obj: Any) -> tuple[Any, Any] | None:
    """Returns (model, data) where ``obj`` holds a MuJoCo model and data, else None (and no
    MuJoCo import for a plant without)."""
    data = getattr(obj, "data", None)
    if data is None or not type(data).__module__.startswith("mujoco"):
        return None
    import mujoco  # heavy and optional: only for a plant that holds MuJoCo data

    if not isinstance(data, mujoco.MjData):
        return None
    return obj.model, data


def mj_state_spec() -> int:
    """Returns the ``mjtState`` bits a snapshot takes of MuJoCo: mjSTATE_INTEGRATION, the
    full physics (mjSTATE_FULLPHYSICS) and the inputs held (ctrl, applied forces, active
    equalities): everything ``mj_step`` reads that a step does not recompute."""
    # Here, not at the top: it loads mujoco, which importing this module does not.
    import mujoco

    return int(mujoco.mjtState.mjSTATE_INTEGRATION)


def get_mujoco_state(model: Any, data: Any) -> np.ndarray:
    """Returns MuJoCo's state (:func:`mj_state_spec`) as a new float array."""
    # Here, not at the top: it loads mujoco, which importing this module does not.
    import mujoco

    spec = mj_state_spec()
    out = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, out, spec)
    return out


def set_mujoco_state(model: Any, data: Any, state: np.ndarray) -> None:
    """Sets MuJoCo's state from :func:`get_mujoco_state`'s array and recomputes what MuJoCo
    derives from it (``mj_forward``: tendon lengths, speeds, the measurement's inputs)."""
    # Here, not at the top: it loads mujoco, which importing this module does not.
    import mujoco

    spec = mj_state_spec()
    size = mujoco.mj_stateSize(model, spec)
    state = np.asarray(state, dtype=np.float64)
    if state.shape != (size,):
        raise ValueError(f"MuJoCo state has shape {state.shape}; this model's is ({size},)")
    mujoco.mj_setState(model, data, state, spec)
    mujoco.mj_forward(model, data)


@dataclass(frozen=True)
class StateCopy:
    """Returns the copy of one object's state: its arrays by name, its Python attributes by
    name, and MuJoCo's state where it holds MuJoCo data (else None)."""

    arrays: dict[str, np.ndarray]
    attributes: dict[str, Any] = field(default_factory=dict)
    mujoco: np.ndarray | None = None

    def fields(self) -> dict[str, np.ndarray]:
        """Returns every array of the copy by name (``mujoco`` for MuJoCo's state)."""
        out = dict(self.arrays)
        if self.mujoco is not None:
            out["mujoco"] = self.mujoco
        return out


def live_arrays(obj: Any) -> dict[str, np.ndarray]:
    """Returns ``obj.state_arrays()`` (name -> live array); {} where it has none."""
    fn = getattr(obj, "state_arrays", None)
    return dict(fn()) if fn is not None else {}


def save_state(obj: Any) -> StateCopy:
    """Returns a copy of the state of a plant or a controller (see the module docstring)."""
    arrays = {name: np.array(a, copy=True) for name, a in live_arrays(obj).items()}
    names = getattr(obj, "state_attributes", ())
    attrs = {name: copy.deepcopy(getattr(obj, name)) for name in names}
    pair = _mujoco_pair(obj)
    mj = get_mujoco_state(*pair) if pair is not None else None
    return StateCopy(arrays, attrs, mj)


def restore_state(obj: Any, saved: StateCopy) -> None:
    """Writes the copy ``saved`` back into ``obj``'s live arrays and attributes (and MuJoCo's
    data); refuses a copy of another layout, naming the field."""
    live = live_arrays(obj)
    if set(live) != set(saved.arrays):
        raise ValueError(f"state fields {sorted(saved.arrays)} do not fit this "
                         f"{type(obj).__name__}'s {sorted(live)}")
    for name, a in live.items():
        s = saved.arrays[name]
        if a.shape != s.shape or a.dtype != s.dtype:
            raise ValueError(f"state field {name!r} is {s.dtype}{s.shape}; this "
                             f"{type(obj).__name__}'s is {a.dtype}{a.shape}")
    pair = _mujoco_pair(obj)
    if (pair is None) != (saved.mujoco is None):
        has = "lacks" if pair is None else "has"
        raise ValueError(f"the copy {'has' if saved.mujoco is not None else 'lacks'} MuJoCo's "
                         f"state; this {type(obj).__name__} {has} it")
    for name, a in live.items():
        a[...] = saved.arrays[name]
    for name, value in saved.attributes.items():
        setattr(obj, name, copy.deepcopy(value))
    if pair is not None and saved.mujoco is not None:
        set_mujoco_state(*pair, saved.mujoco)


def state_vector(saved: StateCopy) -> np.ndarray:
    """Returns the copy as one flat float array: MuJoCo's state, each array (by name), then
    each attribute (numbers, booleans and arrays only)."""
    parts = [] if saved.mujoco is None else [saved.mujoco]
    parts += [floats(saved.arrays[n]).astype(float) for n in sorted(saved.arrays)]
    for name in sorted(saved.attributes):
        v = saved.attributes[name]
        if not isinstance(v, (bool, int, float, np.ndarray, np.number)):
            raise TypeError(f"state attribute {name!r} ({type(v).__name__}) is no number or array")
        parts.append(np.asarray(v, float).ravel())
    return np.concatenate(parts) if parts else np.zeros(0)


def from_vector(template: StateCopy, vector: np.ndarray) -> StateCopy:
    """Returns the copy that :func:`state_vector` made ``vector`` of, laid out as
    ``template`` (a copy of an object built the same way); refuses another size."""
    v = np.asarray(vector, dtype=float)
    size = state_vector(template).size
    if v.shape != (size,):
        raise ValueError(f"state vector has shape {v.shape}; this state's is ({size},)")
    pos = 0

    def take(n: int) -> np.ndarray:
        nonlocal pos
        out = v[pos : pos + n].copy()
        pos += n
        return out

    mj = None if template.mujoco is None else take(template.mujoco.size)
    arrays = {}
    for name in sorted(template.arrays):
        a = template.arrays[name]
        out = np.empty_like(a)
        flat = floats(out)
        flat[:] = take(flat.size)
        arrays[name] = out
    attrs: dict[str, Any] = {}
    for name in sorted(template.attributes):
        t = template.attributes[name]
        if isinstance(t, np.ndarray):
            attrs[name] = take(t.size).reshape(t.shape)
        else:
            attrs[name] = type(t)(take(1)[0])
    return StateCopy(arrays, attrs, mj)
