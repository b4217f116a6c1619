"""Returns what the studies of ``bws validate`` share: the check record, the plants, the
open-loop torque program and the paired runs of one scenario on both plants.

A plant is made by a factory ``make_plant(params, period_s, **options)``, so that a test
can hand in a deliberately broken model and see the checks fail.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np

from bws_mj.params import DeviceParams, ParamSet, load_params
from bws_mj.plants.lumped import LumpedPlant, state_space, static_equilibrium
from bws_mj.runner import RunStore
from bws_mj.runspec import RunSpec
from bws_mj.scenarios import Scenario
from bws_mj.signals import CONTROL_OUT, MEASUREMENT
from controllers import Controller

PlantFactory = Callable[..., Any]
#: Makes the controller of a run: ``maker(params, period_s)``.
ControllerMaker = Callable[[ParamSet, float], Controller]

#: The MuJoCo plant with every lumped assumption holding (two-sided rope: never slack).
LUMPED_ASSUMPTIONS: dict[str, Any] = {"rope_slack": False}
#: The shipped gain set of the studies at a practical control rate (effects, envelopes);
#: its ``[design]`` table gives the rate they run at.
PRACTICAL_GAINSET = "rate_2khz"

_ANGLE, _VELOCITY = (
    MEASUREMENT.index("motor_angle_rad"),
    MEASUREMENT.index("motor_velocity_rad_per_s"),
)
_TORQUE, _TORQUE_PD = CONTROL_OUT.index("torque_Nm"), CONTROL_OUT.index("torque_pd_Nm")


@dataclass
class Check:
    """Returns one check of the report: value <= tolerance passes."""

    name: str
    metric: str
    value: float | None
    tolerance: float
    scenario: str
    unit: str = ""
    passed: bool = field(init=False)

    def __post_init__(self) -> None:
        v = self.value
        self.passed = bool(v is not None and math.isfinite(v) and v <= self.tolerance)


class TorqueProgram(Controller):
    """Returns an open-loop 'controller': torque = program(t) [N m], plus optional motor hold.

    ``hold_kp`` [N m/rad] and ``hold_kd`` [N m s/rad] add u -= kp (phi - phi_hold) + kd phi'
    (the motor held by a stiff servo). Python only (no kernel), so every plant runs it the
    same way.
    """

    name = "open-loop"

    def __init__(
        self,
        params: ParamSet,
        period_s: float,
        program: Callable[[float], float],
        *,
        hold_kp: float = 0.0,
        hold_kd: float = 0.0,
        phi_hold: float = 0.0,
    ):
        self.program = program
        self.hold_kp, self.hold_kd, self.phi_hold = hold_kp, hold_kd, phi_hold
        super().__init__(params, period_s)

    def step(self, t: float, meas: np.ndarray, ref: np.ndarray) -> float:
        """Returns the programmed torque at t [s] less the motor hold [N m]."""
        u = (
            self.program(t)
            - self.hold_kp * (meas[_ANGLE] - self.phi_hold)
            - self.hold_kd * meas[_VELOCITY]
        )
        self.out[:] = 0.0
        self.out[_TORQUE] = u
        self.out[_TORQUE_PD] = u
        return u


def lumped_factory(params: ParamSet, period_s: float, **_: Any) -> LumpedPlant:
    """Returns the lumped plant behind the Plant interface (options ignored)."""
    return LumpedPlant(params.device, period_s)


class EulerLumpedPlant(LumpedPlant):
    """Returns the lumped plant (Eq. 1) stepped by semi-implicit Euler, as MuJoCo steps by default.

    Velocities first, then positions with the new velocities; one step per control period.
    Used to tell a difference of integration scheme from a difference of physics.
    """

    name = "lumped-euler"

    def __init__(self, dev: DeviceParams, period_s: float):
        super().__init__(dev, period_s)
        self._A, self._Bu, self._Bz = state_space(dev)
        self._dt = period_s

    def advance(self, u: float, z0: float, z1: float) -> None:
        """Advances one control period [s] under torque u [N m] with the torso at z0 [m]."""
        x = self.x
        acc = self._A[2:4] @ x + self._Bu[2:4] * u + self._Bz[2:4] * z0
        x[2:4] += self._dt * acc
        x[0:2] += self._dt * x[2:4]


def mujoco_factory(params: ParamSet, period_s: float, **options: Any) -> Any:
    """Returns the MuJoCo plant with the given effect options."""
    # Here, not at the top: it loads mujoco, which importing this module does not.
    from bws_mj.plants.mujoco.plant import MujocoPlant

    return MujocoPlant(params, period_s, **options)


def static_phi(params: ParamSet, torque_nm: float) -> float:
    """Returns the motor angle [rad] of the static state under a constant torque [N m]."""
    return float(static_equilibrium(params.device, torque_nm)[0])


class Pretensioned:
    """Returns a plant wrapper whose reset starts at rest in the static state under a torque.

    Both plants then start without a transient, so the rope stays taut from t = 0. A plant
    other than the lumped one must offer ``set_generalized_state(phi, x_w, phi', x_w')``.
    """

    def __init__(self, plant: Any, torque_nm: float, params: ParamSet):
        self._p = plant
        self.name = plant.name
        self._torque = torque_nm
        self._params = params

    def reset(self, zp0: np.ndarray) -> None:
        """Resets the plant, then sets the static state under the torque for torso motion zp0 "
        "(3,)."""
        self._p.reset(zp0)
        q = static_equilibrium(self._params.device, self._torque, zp0[0])
        state = (q[0], q[1], 0.0, zp0[1] / 2.0)
        if isinstance(self._p, LumpedPlant):
            self._p.x[:] = state
        else:
            self._p.set_generalized_state(*state)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._p, name)


def rms(a: np.ndarray) -> float:
    """Returns the root mean square of ``a`` (NaN when empty)."""
    return float(np.sqrt(np.mean(a**2))) if a.size else math.nan


def submit_pair(
    store: RunStore,
    params: ParamSet,
    mj_params: ParamSet,
    scenario: Scenario,
    make_controller: ControllerMaker,
    make_plant: PlantFactory,
    options: dict[str, Any],
    rate_hz: float,
    log_rate_hz: float,
    *,
    name: str | None = None,
) -> tuple[Any, Any]:
    """Returns the handles (``.result()``) of (lumped run, other run) of one scenario, submitted
    to the store (made at once without an executor); saved as NAME_lumped, NAME_mujoco.

    The same controller (designed on ``params``) drives both plants; ``mj_params`` makes
    the other plant.
    """
    dt = 1.0 / rate_hz
    lum = store.submit(
        RunSpec.of(params, scenario, control_rate_hz=rate_hz, log_rate_hz=log_rate_hz),
        make_controller=partial(make_controller, params, dt),
        make_plant=partial(lumped_factory, params, dt),
        name=None if name is None else f"{name}_lumped",
    )
    oth = store.submit(
        RunSpec.of(params, scenario, control_rate_hz=rate_hz, log_rate_hz=log_rate_hz),
        make_controller=partial(make_controller, params, dt),
        make_plant=partial(make_plant, mj_params, dt, **options),
        name=None if name is None else f"{name}_mujoco",
    )
    return lum, oth


def practical_params() -> ParamSet:
    """Returns Table 1 with the shipped practical gain set (bws_mj/gainsets/rate_2khz.toml)."""
    return load_params(PRACTICAL_GAINSET)
