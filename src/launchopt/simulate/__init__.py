"""Simulation of throws: integrators, event location, the frozen Trajectory.

:func:`simulate` integrates a throw's phases (:mod:`launchopt.throw`) one after the other, each
to its end — a time, or an event located to the integrator's accuracy — and the landing.
"""

from ..throw import Drag, Pulses, Release, Throw
from .integrators import IntegratorOptions, Propagator, propagator
from .run import compile_throw, landing_height, run_phases, simulate, simulate_launch, start_state, validate
from .trajectory import QUANTITIES, Phase, State, Trajectory

__all__ = [
    "Drag", "IntegratorOptions", "Phase", "Propagator", "Pulses", "QUANTITIES", "Release", "State", "Throw",
    "Trajectory", "compile_throw", "landing_height", "propagator", "run_phases", "simulate", "simulate_launch",
    "start_state", "validate",
]
