"""launchopt: symbolic-numeric optimal launch design.

Mechanisms are declared by geometry and masses, their Lagrangians built and differentiated
in CasADi SX, their throws integrated with CVODES or RK4. Typical use::

    import launchopt
    problem = launchopt.load("problems/paper/dumbbell.yaml")
    traj = problem.with_parameters({"K": 10}).simulate()
    print(traj.range, traj.flight_time, traj.revolutions)
    sol = launchopt.load("problems/dumbbell_min_pulse.yaml").solve()   # verified optimum
    print(sol.status, sol.variables, sol.active)
"""

from . import models, optimize
from .flight import Drag
from .integrators import IntegratorOptions
from .optimize import Solution
from .problem import Problem, load, loads
from .errors import InvalidThrow, SimulationError
from .simulate import Pulses, Release, Throw, simulate
from .trajectory import Phase, State, Trajectory
from .yamlfile import ProblemError

__all__ = [
    "Drag",
    "IntegratorOptions",
    "InvalidThrow",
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
__version__ = "0.1.0"
