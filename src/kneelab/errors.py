"""Exception hierarchy for kneelab.

``ConfigError`` is raised for bad user input (it is a ``ValueError``); ``SimulationError`` is
raised when a run diverges (it is a ``RuntimeError``). Both derive from ``KneelabError``.
"""


class KneelabError(Exception):
    """Base class of every error kneelab raises on purpose."""


class ConfigError(KneelabError, ValueError):
    """Invalid configuration or input: the message names the bad value and what is allowed."""


class SimulationError(KneelabError, RuntimeError):
    """A simulation diverged; the message gives the time and the state where it stopped."""

    def __init__(self, message, result=None):
        super().__init__(message)
        self.result = result
