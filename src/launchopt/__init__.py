"""launchopt: symbolic-numeric optimal launch design.

Mechanisms are declared by geometry and masses, their Lagrangians built and differentiated
in CasADi SX, their throws — a sequence of phases ended by times or events — integrated with
CVODES or RK4, their designs optimized by IPOPT. Typical use::

    import launchopt
    problem = launchopt.load("problems/paper/dumbbell.yaml")
    traj = problem.with_parameters({"K": 10}).simulate()
    print(traj.range, traj.flight_time, traj.revolutions)
    sol = launchopt.load("problems/dumbbell_min_pulse.yaml").solve()   # verified optimum
    print(sol.status, sol.variables, sol.active)
"""

from . import models, optimize
from .errors import EventNotReached, InputError, InvalidThrow, LaunchoptError, ProblemError, SimulationError
from .optimize import Solution
from .problem import Problem, load, loads
from .simulate import IntegratorOptions, Phase, State, Trajectory, simulate
from .throw import CdTable, Drag, Pulses, Release, Throw

__all__ = [
    "CdTable",
    "Drag",
    "EventNotReached",
    "InputError",
    "IntegratorOptions",
    "InvalidThrow",
    "LaunchoptError",
    "Phase",
    "Problem",
    "ProblemError",
    "Pulses",
    "Release",
    "SimulationError",
    "Solution",
    "State",
    "Throw",
    "Trajectory",
    "load",
    "loads",
    "models",
    "optimize",
    "simulate",
]
__version__ = "0.2.0"
