"""Returns one snapshot of a closed-loop run's whole state, and restores a run from it.

What a run carries from one control period to the next, and so what a snapshot copies:

- MuJoCo's state, for a plant with ``model``/``data`` (``mujoco.mj_getState`` with
  :data:`MJ_STATE`: the full physics, time, positions, speeds, actuator states, the
  solver's warm start, the mocap bodies, and the inputs held, ``ctrl`` and the applied
  forces); after ``mj_setState`` an ``mj_forward`` recomputes what MuJoCo derives from it
  (it writes nothing of the state);
- the plant's own state: its ``state_arrays()`` (name -> the live array: the lumped
  plant's x; the MuJoCo plant's pstate without its scratch: delay buffer, rope nodes,
  slip, mean and highest tensions, the driver's place in the period) and the Python
  attributes it names in ``state_attributes`` (the MuJoCo plant's period index). The
  force noise needs nothing more: it is counter-based, drawn from (seed, period k);
- the controller's: its ``state_arrays()`` (theta_ad, integrals, estimates, observer,
  filters) and ``state_attributes`` (the fall-arrest supervisor's memory);
- the loop's: the period index, the metrics accumulator and the period's signals.

A snapshot copies each array (``a.copy()``) and attribute (``copy.deepcopy``); restoring
writes them back into the live arrays (``live[...] = saved``), so that compiled kernels
holding those arrays see the restored state. A snapshot restores into the run it came from
or into any run built the same way (same parameters, plant options, controller, rate).
:class:`bws_mj.loop.stepping.ClosedLoop` runs a loop in steps from Python with it.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np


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
    import mujoco

    return int(mujoco.mjtState.mjSTATE_INTEGRATION)


def get_mujoco_state(model: Any, data: Any) -> np.ndarray:
    """Returns MuJoCo's state (:func:`mj_state_spec`) as a new float array."""
    import mujoco

    spec = mj_state_spec()
    out = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, out, spec)
    return out


def set_mujoco_state(model: Any, data: Any, state: np.ndarray) -> None:
    """Sets MuJoCo's state from :func:`get_mujoco_state`'s array and recomputes what MuJoCo
    derives from it (``mj_forward``: tendon lengths, speeds, the measurement's inputs)."""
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
    parts += [np.asarray(saved.arrays[n], float).ravel() for n in sorted(saved.arrays)]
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
        arrays[name] = take(a.size).reshape(a.shape).astype(a.dtype)
    attrs: dict[str, Any] = {}
    for name in sorted(template.attributes):
        t = template.attributes[name]
        if isinstance(t, np.ndarray):
            attrs[name] = take(t.size).reshape(t.shape)
        else:
            attrs[name] = type(t)(take(1)[0])
    return StateCopy(arrays, attrs, mj)


@dataclass(frozen=True)
class RunSnapshot:
    """Returns the whole state of a closed-loop run at the start of control period
    ``period``: the plant's, the controller's and the loop's (accumulator, signals)."""

    period: int
    period_s: float
    plant: StateCopy
    controller: StateCopy
    loop: dict[str, np.ndarray]

    @property
    def time_s(self) -> float:
        """Returns the time [s] the run resumes at, t = k T."""
        return self.period * self.period_s

    def fields(self) -> dict[str, np.ndarray]:
        """Returns every array of the snapshot by a dotted name (``plant.mujoco``,
        ``plant.pstate``, ``controller.state``, ``loop.acc``, ...)."""
        out = {f"plant.{n}": a for n, a in self.plant.fields().items()}
        out.update({f"controller.{n}": a for n, a in self.controller.fields().items()})
        out.update({f"loop.{n}": a for n, a in self.loop.items()})
        return out
