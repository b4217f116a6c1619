"""Returns the sampled closed-loop map of any plant and controller, linearised from the
state a snapshot holds (:mod:`bws_mj.state`), with its conditioning.

The state of the map is every entry of the run's state that the loop carries from one
period to the next: MuJoCo's positions, speeds and actuator states (a plant holding MuJoCo
data), each entry of the plant's ``state_arrays()`` (the MuJoCo plant: the delay buffer, the
rope's nodes and the ends they last saw, ...) and of the controller's. An entry that one
period leaves exactly as it was, whatever the others (a counter, a flag, a frozen estimate,
the driver's place in the period) is a parameter of the map, not its state, and is left
out, as is one that feeds no other entry and is forgotten or held each period. Each column
is one control period run by the plant's own ``measure``/``advance`` and the controller's
``step`` (the very code a run executes), from the state at rest with that entry moved by
+-h_i: a central difference.

The steps are scaled to each entry: a first map with one step for all
(BALANCE_STEP) is balanced (``scipy.linalg.matrix_balance``: D such that
D^-1 J D has rows and columns of like size), and the map is taken again with h_i = eps d_i
(d normalised to a geometric mean of 1). A single step for entries of units and sizes 1e7
apart (a pulley's angle and the controller's derivative memory) leaves a map whose
dominant eigenvalue is ill-conditioned in those coordinates (condition 8e7 for rate_2khz on
the sectioned rope with turning pulleys; about 5 in the balanced ones): its radius then
moves by 0.03 with the step. The conditioning reported (:class:`SampledMap`): the radius
at ``eps`` and at ``eps / CHECK_RATIO`` and their difference, the condition number of the
balanced map, and that of its dominant eigenvalue (1 / |y^H x| of unit left and right
eigenvectors).

MuJoCo's own finite-difference transition (``mujoco.mjd_transitionFD``) does not serve
here: it linearises one physics step with ``ctrl`` as its input, while one control period
is ``substeps`` physics steps whose inputs the plant computes at each step from its own
state (the sectioned rope's tensions and the rope nodes live in the plant, not in MuJoCo),
and the controller's state closes the loop through the measurement.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg

from bws_mj.params import DEFAULTS
from bws_mj.state import StateCopy, floats, restore_state, save_state

#: The second map of the conditioning check takes steps this many times smaller; a row
#: below INERT_TOL (relative) is one period leaving the entry as it was; BALANCE_STEP is the
#: one step of every entry of the first map, which finds the entries that are state and the
#: balancing ([linearise]: the reasons of each).
CHECK_RATIO = DEFAULTS.linearise.check_ratio
INERT_TOL = DEFAULTS.linearise.inert_tolerance
BALANCE_STEP = DEFAULTS.linearise.balance_step


@dataclass(frozen=True)
class Entry:
    """Returns one scalar of the run's state: its owner ("plant", "controller"), its field
    ("mujoco.qpos", "state", ...) and index."""

    owner: str
    field: str
    index: int

    @property
    def label(self) -> str:
        """Returns ``owner.field[index]``."""
        return f"{self.owner}.{self.field}[{self.index}]"


@dataclass(frozen=True)
class SampledMap:
    """Returns the one-period map J (n, n) of the state ``labels``, its steps, radius and
    conditioning (see the module docstring)."""

    J: np.ndarray
    labels: list[str]
    steps: np.ndarray
    radius: float
    conditioning: dict[str, float] = field(default_factory=dict)


def _mj_fields(plant: Any) -> dict[str, np.ndarray]:
    d = getattr(plant, "data", None)
    if d is None or not hasattr(d, "qpos"):
        return {}
    return {"mujoco.qpos": d.qpos, "mujoco.qvel": d.qvel, "mujoco.act": d.act}


class StateMap:
    """Returns the one-period map of ``plant`` and ``controller`` on the entries of their
    state (``period(x)``), around the state they are in when it is built.

    ``step(plant, controller)`` runs one period (the caller's measure/step/advance, with
    the references and the torso it linearises at).
    """

    def __init__(self, plant: Any, controller: Any, step: Callable[[Any, Any], None]):
        self.plant, self.controller, self._step = plant, controller, step
        self.base = {"plant": save_state(plant), "controller": save_state(controller)}
        entries = []
        for owner, obj in (("plant", plant), ("controller", controller)):
            for name, a in {**_mj_fields(obj), **self._arrays(obj)}.items():
                entries += [Entry(owner, name, i) for i in range(floats(a).size)]
        self.all_entries = entries
        self.entries = entries
        self.x0 = self.values()

    @staticmethod
    def _arrays(obj: Any) -> dict[str, np.ndarray]:
        fn = getattr(obj, "state_arrays", None)
        return dict(fn()) if fn is not None else {}

    def _live(self, owner: str) -> dict[str, np.ndarray]:
        obj = self.plant if owner == "plant" else self.controller
        return {**_mj_fields(obj), **self._arrays(obj)}

    def values(self, entries: list[Entry] | None = None) -> np.ndarray:
        """Returns the entries' values now."""
        live = {o: self._live(o) for o in ("plant", "controller")}
        return np.array([floats(live[e.owner][e.field])[e.index]
                         for e in (self.entries if entries is None else entries)])

    def period(self, x: np.ndarray) -> np.ndarray:
        """Returns the entries after one period from the base state with the entries ``x``."""
        for owner, obj in (("plant", self.plant), ("controller", self.controller)):
            base: StateCopy = self.base[owner]
            restore_state(obj, base)
        live = {o: self._live(o) for o in ("plant", "controller")}
        for e, v in zip(self.entries, x):
            floats(live[e.owner][e.field])[e.index] = v
        self._step(self.plant, self.controller)
        return self.values()

    def jacobian(self, steps: np.ndarray) -> np.ndarray:
        """Returns the central-difference map with step ``steps[i]`` for entry i."""
        n = len(self.entries)
        J = np.zeros((n, n))
        for i in range(n):
            dx = np.zeros(n)
            dx[i] = steps[i]
            J[:, i] = (self.period(self.x0 + dx) - self.period(self.x0 - dx)) / (2 * steps[i])
        return J

    def drop_inert(self, eps: float) -> np.ndarray:
        """Leaves out the entries that are no state of the map: one period leaves them as they
        were (row e_i: a counter, a flag, a frozen estimate), or they feed no other entry and
        are forgotten or held (column zero off the diagonal, J_ii 0 or 1). Returns the map of
        one step ``eps`` for every entry on the entries kept."""
        J = self.jacobian(np.full(len(self.entries), eps))
        keep = []
        for i in range(len(self.entries)):
            tol = INERT_TOL * max(1.0, float(np.max(np.abs(J[i]))))
            row, col = J[i].copy(), J[:, i].copy()
            row[i] -= 1.0
            col[i] = 0.0
            held = np.max(np.abs(row)) <= tol
            idle = np.max(np.abs(col)) <= tol and min(abs(J[i, i]), abs(J[i, i] - 1.0)) <= tol
            if not (held or idle):
                keep.append(i)
        self.entries = [self.entries[i] for i in keep]
        self.x0 = self.x0[keep]
        return J[np.ix_(keep, keep)]


def at_rest(plant: Any, controller: Any) -> StateMap:
    """Returns the :class:`StateMap` of ``plant`` and ``controller`` (its state set) at rest
    between two periods, references and torso zero: one period is the plant's ``measure``,
    the controller's ``step`` at t = 0 (a time-invariant law) and the plant's ``advance``."""
    zero, ref, meas = np.zeros(3), np.zeros(3), np.zeros(7)
    plant.reset(zero)
    if getattr(plant, "name", "") == "mujoco":  # its configuration and state records
        pc = plant.config[0]
        if pc["delay"] != 0.0:  # the held measurement is the one taken at rest
            plant.measure(zero)
        if pc["rope"]["nseg"] > 1:  # between periods the nodes are due (the bodies stepped)
            plant.state[0]["rope"]["due"] = 1.0

    def period(pl: Any, c: Any) -> None:
        meas[:4] = pl.measure(zero)
        pl.advance(c.step(0.0, meas, ref), 0.0, 0.0)

    return StateMap(plant, controller, period)


def dominant_condition(J: np.ndarray) -> tuple[float, float]:
    """Returns (spectral radius, condition number of the dominant eigenvalue)."""
    w, vl, vr = scipy.linalg.eig(J, left=True, right=True)
    i = int(np.argmax(np.abs(w)))
    y, x = vl[:, i], vr[:, i]
    s = abs(np.vdot(y, x)) / (np.linalg.norm(y) * np.linalg.norm(x))
    return float(abs(w[i])), float(1.0 / s) if s > 0 else float("inf")


def balanced_steps(J: np.ndarray, eps: float) -> np.ndarray:
    """Returns the steps eps d_i of the balancing D of J (d of geometric mean 1)."""
    _, (d, _) = scipy.linalg.matrix_balance(J, permute=False, separate=True)
    d = np.asarray(d, float)
    return eps * d / np.exp(np.mean(np.log(d)))


def sampled_map(state_map: StateMap, eps: float, *, check: bool = True) -> SampledMap:
    """Returns the map of ``state_map`` with steps eps d_i scaled to each entry (module
    docstring; d from a first map of BALANCE_STEP for every entry), and with
    ``check`` its conditioning (a second map at eps / CHECK_RATIO)."""
    h0 = BALANCE_STEP
    steps = balanced_steps(state_map.drop_inert(h0), eps)
    J = state_map.jacobian(steps)
    scaled = np.diag(1.0 / steps) @ J @ np.diag(steps)
    radius, cond_lam = dominant_condition(scaled)
    cond: dict[str, float] = {"step": eps, "eigenvalue_condition": cond_lam,
                              "map_condition": float(np.linalg.cond(scaled))}
    if check:
        J2 = state_map.jacobian(steps / CHECK_RATIO)
        r2 = float(np.max(np.abs(np.linalg.eigvals(J2))))
        cond.update({"check_step": eps / CHECK_RATIO, "check_radius": r2,
                     "radius_spread": abs(r2 - radius)})
    return SampledMap(J, [e.label for e in state_map.entries], steps, radius, cond)
