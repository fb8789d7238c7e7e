"""The project's exception hierarchy.

User mistakes raise subclasses of built-in exceptions so that callers can catch
``ValueError`` as usual; the CLI turns them into one-line messages without a traceback.
"""

__all__ = ["ITSenseError", "ParameterError", "ScenarioError", "SimulationError",
           "LinearisationError"]


class ITSenseError(Exception):
    """Base class of every error this package raises on purpose."""


class ParameterError(ITSenseError, ValueError):
    """A parameter or argument is outside its allowed range or has the wrong shape."""


class ScenarioError(ITSenseError, ValueError):
    """A scenario file or override is invalid; the message names the file and key."""


class SimulationError(ITSenseError, RuntimeError):
    """A simulation stopped early; carries the time reached and the reason.

    Parameters
    ----------
    message : str
        Why the simulation stopped.
    time : float
        Simulated time (s) at which it stopped.
    partial : object, optional
        Whatever had been computed up to ``time`` (for instance a partial result).
    """

    def __init__(self, message: str, time: float, partial=None):
        super().__init__(f"stopped at t = {time:.6g} s: {message}")
        self.reason = message
        self.time = time
        self.partial = partial


class LinearisationError(ITSenseError, ArithmeticError):
    """A model has no linearisation at a state: an entry of its Jacobians is not finite."""
