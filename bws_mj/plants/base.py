"""Returns the interface every plant offers to the loop (and nothing else).

A plant never sees a controller: the loop senses it, hands the measurement to a controller
and holds the torque while the plant advances (:mod:`bws_mj.loop`).
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np


class StepKernels(NamedTuple):
    """Returns a plant's compiled steps for the loop's compiled driver.

    ``sense(args, k, zp, meas4, extra)`` writes the measurement [theta_a rad, theta_a' rad/s,
    theta_p N, theta_p' N/s] and the true extras (:data:`bws_mj.signals.PLANT_EXTRAS`);
    ``advance(args, k, u, z0, z1)`` advances one control period with the torque u [N m]
    held and the torso moved z0 -> z1 [m]. ``args`` is the plant's one live array (state and
    constants; the lumped plant's is a record, ``lumped.PLANT``): one array, not a tuple,
    because taking arrays out of a tuple at every period costs reference counting that is
    dearer than a lumped step.
    """

    sense: Any
    advance: Any
    args: Any


class Plant(Protocol):
    """The small interface every plant offers to :func:`bws_mj.loop.simulate`."""

    name: str

    def reset(self, zp0: np.ndarray) -> None:
        """Sets the state at t = 0 for the torso motion zp0 = (z, z', z'') [m, m/s, m/s^2]."""
        ...

    def measure(self, zp: np.ndarray) -> np.ndarray:
        """Returns [theta_a, theta_a', theta_p, theta_p'] as the controller sees them."""
        ...

    def extras(self) -> np.ndarray:
        """Returns [torso_z_m, trolley1_x_m, trolley2_x_m, true rope force N]."""
        ...

    def advance(self, u: float, z0: float, z1: float) -> None:
        """Advances one control period with torque u [N m] held and the torso z0 -> z1 [m]."""
        ...

    def kernels(self) -> Any:
        """Returns the plant's compiled steps (a :class:`StepKernels`, or a plant-specific
        kernel object the loop has a driver for), or None: Python only."""
        ...
