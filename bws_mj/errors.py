"""Exceptions of bws-mj. Every message says what is wrong and what is valid."""


class BwsError(Exception):
    """Base class of every error bws-mj raises on purpose."""

    exit_code = 2


class ParameterError(BwsError):
    """A parameter value, type, key or file is invalid."""


class ScenarioError(BwsError):
    """A scenario option (reference, compensation, duration, rate) is invalid."""


class DivergenceError(BwsError):
    """A closed-loop run diverged."""

    exit_code = 3


class BackendError(BwsError):
    """No usable OpenGL backend for offscreen rendering."""


class McapError(BwsError):
    """A file is not a readable MCAP file."""
