"""The one error hierarchy of launchopt (no dependency on files or the command line).

::

    LaunchoptError
    +-- InputError          bad input: the caller can fix it (the CLI exits 2)
    |   +-- ProblemError    ... located in a problem file: ``file:line: key: what was expected``
    |   +-- InvalidThrow    ... a throw whose values make no physical sense
    +-- SimulationError     a throw that cannot be completed (the CLI exits 4)
        +-- EventNotReached ... a phase whose end event never happens

Messages are one line and speak the library's language (keys, values, phases); only the
command line adds its flags.
"""

from __future__ import annotations


class LaunchoptError(Exception):
    """Base of every error launchopt raises on purpose."""


class InputError(LaunchoptError, ValueError):
    """Bad input: a value, a key, a file or a combination the caller can fix."""


class ProblemError(InputError):
    """Bad input in a problem file or in overrides of it (one-line message with its location)."""


class InvalidThrow(InputError):
    """A throw whose inputs make no physical sense (negative masses, non-finite values, a
    singular mass matrix, an initial state that breaks a constraint, ...)."""


class SimulationError(LaunchoptError, RuntimeError):
    """A throw that cannot be completed: it never lands, the integrator fails, ..."""


class EventNotReached(SimulationError):
    """The end event of a phase does not happen within the phase's time limit.

    Attributes
    ----------
    event, phase
        Names of the event (``lift_off``, ``release``, ``landing``) and of its phase.
    """

    def __init__(self, message: str, event: str = "", phase: str = ""):
        super().__init__(message)
        self.event, self.phase = event, phase
