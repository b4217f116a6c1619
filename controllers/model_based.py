"""Returns the model-based controller of Section 5 / Eqs. (A6)-(A8)."""

from controllers.base import Controller


class ModelBasedController(Controller):
    """Returns the controller u = f_a + K_Da s_a with the nominal parameters a (Eq. (33))."""

    name = "model-based"
    adaptive = False

    def initial_estimates(self):
        """Returns the nominal a (the model-based controller knows the parameters)."""
        return self.params.device.a_vector()
