"""Errors of the numeric core (no dependency on files or the command line)."""


class SimulationError(RuntimeError):
    """A throw that cannot be completed: it never lands, the integrator fails, ..."""


class InvalidThrow(SimulationError, ValueError):
    """A throw whose inputs make no physical sense (negative masses, non-finite values,
    a singular mass matrix, a release time that is not positive, ...): bad input."""
