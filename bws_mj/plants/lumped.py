"""Returns the paper's lumped 2-DOF plant: Eq. (1)/(9) and its task-coordinate form (26)/(A5).

Generalized coordinates q = [phi_Z, x_w] (rad, m); task coordinates theta = [phi_Z, F_l]
(rad, N) with F_l = k_l (2 x_w - z_p) (Eq. (10)). The rope of the lumped model is a
linear spring: it pushes when "slack" (F_l < 0), as in the paper.

State vector of the generalized form: x = [phi, x_w, phi', x_w'];
state vector of the task form: xt = [theta_a, theta_p, theta_a', theta_p'].
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import scipy.linalg

from bws_mj.params import DeviceParams, ParamSet
from bws_mj.plants.base import StepKernels
from bws_mj.record import Record, field, nested

STATE_LABELS = ("phi_rad", "x_w_m", "phi_dot_rad_per_s", "x_w_dot_m_per_s")
TASK_STATE_LABELS = ("theta_a_rad", "theta_p_n", "theta_a_dot_rad_per_s", "theta_p_dot_n_per_s")


def matrices(dev: DeviceParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Returns M, B, K (2x2) and xi (2,) of Eqs. (3)-(5), (8) (:meth:`DeviceParams.matrices`)."""
    return dev.matrices()


def state_space(dev: DeviceParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Returns (A, B_u, B_z) of x' = A x + B_u M_Z + B_z z_p, shapes (4,4), (4,), (4,)
    (:meth:`DeviceParams.state_space`)."""
    return dev.state_space()


def rhs(t: float, x: np.ndarray, u: float, z: float, dev: DeviceParams) -> np.ndarray:
    """Returns x' of Eq. (1) for state x [phi, x_w, phi', x_w'], torque u [N m], torso z [m]."""
    A, Bu, Bz = state_space(dev)
    return A @ x + Bu * u + Bz * z


def rhs_task(
    t: float, xt: np.ndarray, u: float, zp: tuple[float, float, float], dev: DeviceParams
) -> np.ndarray:
    """Returns xt' of Eq. (A5) for xt [theta_a, theta_p, theta_a', theta_p'] and
    zp = (z, z', z'')."""
    a = dev.a_vector()
    r = dev.r_m_per_rad
    th_a, th_p, dth_a, dth_p = xt
    z, dz, ddz = zp
    ddth_a = (
        u
        - a[2] * dth_a
        + a[3] * r * (0.5 * dz - r * dth_a)
        + 0.5 * a[4] * r * dth_p
        + a[5] * r * (0.5 * z - r * th_a)
        + 0.5 * a[6] * r * th_p
    ) / a[0]
    ddth_p = (
        a[3] * (2 * r * dth_a - dz)
        - a[4] * dth_p
        + a[5] * (2 * r * th_a - z)
        - a[6] * th_p
        - 4 * th_p
        - a[7] * ddz
    ) / a[1]
    return np.array([dth_a, dth_p, ddth_a, ddth_p])


def to_task(x: np.ndarray, z: float, dz: float, dev: DeviceParams) -> np.ndarray:
    """Returns the task-coordinate state of Eq. (15) from x = [phi, x_w, phi', x_w']."""
    kl = dev.rope_stiffness_n_per_m
    return np.array([x[0], kl * (2 * x[1] - z), x[2], kl * (2 * x[3] - dz)])


def static_equilibrium(dev: DeviceParams, torque_nm: float, z: float = 0.0) -> np.ndarray:
    """Returns q = [phi, x_w] at rest under a constant torque and torso height z."""
    _, _, K, xi = matrices(dev)
    return np.linalg.solve(K, np.array([torque_nm, 0.0]) - xi * z)


@dataclass(frozen=True)
class Discretization:
    """Returns the exact zero-order-hold (torque) / first-order-hold (torso) discrete plant.

    x[k+1] = Phi x[k] + Gu u[k] + Gz z[k] + Gs (z[k+1] - z[k]); exact when z is piecewise
    linear between samples (the torso error is O(T^2 z'') otherwise).
    """

    period_s: float
    Phi: np.ndarray
    Gu: np.ndarray
    Gz: np.ndarray
    Gs: np.ndarray

    @staticmethod
    def of(dev: DeviceParams, period_s: float) -> Discretization:
        """Returns the discretization of the lumped plant over one period [s]."""
        A, Bu, Bz = state_space(dev)
        n = 4
        big = np.zeros((n + 3, n + 3))
        big[:n, :n] = A
        big[:n, n] = Bu
        big[:n, n + 1] = Bz
        big[n + 1, n + 2] = 1.0 / period_s  # z' = (z1 - z0) / T carried by the slope state
        E = scipy.linalg.expm(big * period_s)
        return Discretization(
            period_s, E[:n, :n].copy(), E[:n, n].copy(), E[:n, n + 1].copy(), E[:n, n + 2].copy()
        )


@numba.njit(cache=True)
def lumped_step(Phi, Gu, Gz, Gs, x, u, z0, z1):  # pragma: no cover - compiled
    """Advances x (4,) in place by one period with torque u and torso z0 -> z1."""
    dz = z1 - z0
    x0, x1, x2, x3 = x[0], x[1], x[2], x[3]
    for i in range(4):
        x[i] = (
            Phi[i, 0] * x0 + Phi[i, 1] * x1 + Phi[i, 2] * x2 + Phi[i, 3] * x3
            + Gu[i] * u + Gz[i] * z0 + Gs[i] * dz
        )


def initial_state(zp0: np.ndarray) -> np.ndarray:
    """Returns x = [phi, x_w, phi', x_w'] at t = 0: phi = 0, motor at rest, rope just taut.

    F_l(0) = 0 and F_l'(0) = 0: x_w = z_p(0)/2 and x_w' = z_p'(0)/2 for the torso motion
    zp0 = (z, z', z'') (the paper gives no initial conditions; with trolley 2 at rest
    instead, the torso velocity of (101) at t = 0 would start the rope force at 50 kN/s).
    """
    return np.array([0.0, zp0[0] / 2.0, 0.0, zp0[1] / 2.0])


_X = "x = [phi, x_w, phi', x_w'] (rad, m, rad/s, m/s)"
#: The compiled plant's state between periods.
STATE = Record("lumped plant state", (
    field("x", "rad, m, rad/s, m/s", f"the state {_X}", 4),
    field("torso_z", "m", "the torso height of the last measure() (what extras() reports)"),
))
#: The compiled plant's configuration: the exact discretization (:class:`Discretization`).
CONFIG = Record("lumped plant configuration", (
    field("k_l", "N/m", "rope stiffness k_l (device.rope_stiffness_n_per_m)"),
    field("r", "m/rad", "pulley radius r (device.r_m_per_rad)"),
    field("phi", "-", f"Phi of x[k+1] = Phi x + Gu u + Gz z0 + Gs (z1 - z0), on {_X}", (4, 4)),
    field("gu", "per N m", "Gu, the torque's column (zero-order hold)", 4),
    field("gz", "per m", "Gz, the torso height's column", 4),
    field("gs", "per m", "Gs, the torso step's column (first-order hold)", 4),
))
#: The compiled plant's one record (``kernels().args``): its state apart from its
#: configuration.
PLANT = Record("lumped plant", (
    nested("state", STATE, "the live state"),
    nested("cfg", CONFIG, "what a step reads"),
))


@numba.njit(cache=True)
def sense(plant, k, zp, meas4, extra):  # pragma: no cover - compiled
    """Writes [theta_a, theta_a', theta_p, theta_p'] (rad, rad/s, N, N/s) into meas4 and
    [torso_z_m, trolley1_x_m, trolley2_x_m, rope force N] into extra (exact sensor).

    plant: the record (1,) of :data:`PLANT` (see :meth:`LumpedPlant.kernels`).
    """
    p = plant[0]
    x = p.state.x
    kl = p.cfg.k_l
    meas4[0] = x[0]
    meas4[1] = x[2]
    meas4[2] = kl * (2.0 * x[1] - zp[0])
    meas4[3] = kl * (2.0 * x[3] - zp[1])
    extra[0] = zp[0]
    extra[1] = p.cfg.r * x[0]
    extra[2] = x[1]
    extra[3] = meas4[2]


@numba.njit(cache=True)
def advance(plant, k, u, z0, z1):  # pragma: no cover - compiled
    """Advances the state of ``plant`` (the record of :data:`PLANT`) by one period (torque
    u held, torso z0 -> z1); the arithmetic of :func:`lumped_step`, in the same order."""
    p = plant[0]
    x = p.state.x
    c = p.cfg
    phi, gu, gz, gs = c.phi, c.gu, c.gz, c.gs
    dz = z1 - z0
    x0, x1, x2, x3 = x[0], x[1], x[2], x[3]
    for i in range(4):
        x[i] = (
            phi[i, 0] * x0 + phi[i, 1] * x1 + phi[i, 2] * x2 + phi[i, 3] * x3
            + gu[i] * u + gz[i] * z0 + gs[i] * dz
        )


class LumpedPlant:
    """Returns the lumped plant behind the interface every plant offers (:class:`Plant`).

    ``reset(zp0)``, ``measure(zp)`` -> [theta_a, theta_a', theta_p, theta_p'],
    ``extras()`` and ``advance(u, z0, z1)``; :meth:`kernels` gives the same steps compiled
    (:func:`sense`, :func:`advance`) for the loop's compiled driver.
    """

    name = "lumped"

    def __init__(self, dev: DeviceParams, period_s: float):
        self.dev = dev
        self.period_s = float(period_s)
        self.disc = Discretization.of(dev, period_s)
        d = self.disc
        self._rec = PLANT.new()
        c = self._rec[0]["cfg"]
        c["k_l"], c["r"] = dev.rope_stiffness_n_per_m, dev.r_m_per_rad
        c["phi"], c["gu"], c["gz"], c["gs"] = d.Phi, d.Gu, d.Gz, d.Gs

    @property
    def x(self) -> np.ndarray:
        """Returns the live state [phi, x_w, phi', x_w'] (a view of the compiled plant's record)."""
        return self._rec[0]["state"]["x"]

    @x.setter
    def x(self, value: np.ndarray) -> None:
        self._rec[0]["state"]["x"] = value

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Returns the live state: the record (1,) of x and the torso height last measured."""
        return {"state": self._rec["state"]}

    def reset(self, zp0: np.ndarray) -> None:
        """Sets the state of :func:`initial_state` for torso motion zp0 (3,)."""
        self.x[:] = initial_state(zp0)
        self._rec[0]["state"]["torso_z"] = float(zp0[0])

    @classmethod
    def from_params(cls, params: ParamSet, period_s: float) -> LumpedPlant:
        """Returns the lumped plant of ``params.device`` for the control period [s]."""
        return cls(params.device, period_s)

    def kernels(self) -> StepKernels | None:
        """Returns the compiled sense/advance of this plant on its live state (None for a
        subclass that redefines a step: it then runs through its Python methods)."""
        for name in ("measure", "extras", "advance"):
            if getattr(type(self), name) is not getattr(LumpedPlant, name):
                return None
        return StepKernels(sense, advance, self._rec)

    def _sense(self, zp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        meas4, extra = np.zeros(4), np.zeros(4)
        sense(self._rec, 0, np.asarray(zp, float), meas4, extra)
        return meas4, extra

    def extras(self) -> np.ndarray:
        """Returns [torso_z_m, trolley1_x_m, trolley2_x_m, rope force N] (kinematic torso,
        exact sensor) at the torso height of the last measurement."""
        return self._sense(np.array([self._rec[0]["state"]["torso_z"], 0.0, 0.0]))[1]

    def measure(self, zp: np.ndarray) -> np.ndarray:
        """Returns [theta_a, theta_a', theta_p, theta_p'] (rad, rad/s, N, N/s)."""
        self._rec[0]["state"]["torso_z"] = float(zp[0])
        return self._sense(zp)[0]

    def advance(self, u: float, z0: float, z1: float) -> None:
        """Advances one control period under torque u [N m] held, torso z0 -> z1 [m]."""
        advance(self._rec, 0, float(u), float(z0), float(z1))
