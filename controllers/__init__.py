"""Controllers of Gembalczyk et al. (Sensors 2021): model-based (A6)-(A8), adaptive (A9)-(A11).

A controller sees measurements, never a plant: the same object drives the lumped model
and the MuJoCo model.
"""

from controllers.base import Controller, make_controller, CONTROLLERS
from controllers.model_based import ModelBasedController
from controllers.adaptive import AdaptiveController

__all__ = ["Controller", "ModelBasedController", "AdaptiveController", "make_controller", "CONTROLLERS"]
