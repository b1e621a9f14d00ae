"""What a design problem asks for: decision variables, objective, constraints, solver options.

These are plain frozen data; :mod:`launchopt.problem` builds them from a problem file's
``design`` and ``solver`` blocks and :mod:`launchopt.optimize.nlp` turns them into an NLP.
Bounds and guesses are expressions of the named parameters, evaluated at each solve, so
one NLP serves every parameter value of a study.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

from ..expr import Expression
from ..throw.definition import BASE_QUANTITIES

if TYPE_CHECKING:
    from ..throw import ThrowDefinition

#: Quantities of every throw that objectives and constraints may name (a model adds the times
#: of its events and the extremes of its force histories, see ``ThrowDefinition.quantity_names``).
QUANTITY_NAMES = BASE_QUANTITIES

TRANSCRIPTIONS = ("multiple_shooting", "collocation")
SHOOTING_INTEGRATORS = ("rk", "cvodes")
HESSIANS = ("auto", "limited-memory", "exact")
NLP_SOLVERS = ("auto", "ipopt")
FLIGHTS = ("exact", "transcribed")

#: Intervals per phase when a transcription or shooting integrator is chosen without them:
#: collocation needs a mesh (one interval of degree 3 cannot follow a throw); CVODES shooting
#: a few nodes; RK4 shooting is single shooting.
COLLOCATION_INTERVALS, CVODES_INTERVALS = 40, 4


@dataclass(frozen=True)
class Variable:
    """A decision variable: bounds and guess as expressions of the named parameters."""

    name: str
    lower: Expression | None = None
    upper: Expression | None = None
    guess: Expression | None = None


@dataclass(frozen=True)
class Constraint:
    """``lhs op rhs`` with ``op`` one of ``==``, ``<=``, ``>=``; ``text`` as written."""

    text: str
    lhs: Expression
    op: Literal["==", "<=", ">="]
    rhs: Expression


@dataclass(frozen=True)
class PathConstraint:
    """``history op bound`` at every instant of the listed phases (``op`` ``>=`` or ``<=``):
    enforced at every mesh point of the NLP, checked densely by the verification.

    ``quantity`` is the extreme it bounds (``min_sling_tension`` for ``>=``, ``max_height``
    for a ``<=`` on the flight's ``height``)."""

    text: str
    history: str
    op: Literal[">=", "<="]
    bound: Expression
    phases: tuple[str, ...]

    @property
    def quantity(self) -> str:
        return ("min_" if self.op == ">=" else "max_") + self.history


#: How a robust design's scenarios combine an objective that differs between them.
COMBINE = ("worst", "mean")


@dataclass(frozen=True)
class Design:
    """The design block: variables, the objective (``minimize`` or ``maximize``), constraints
    on quantities, and path constraints on histories.

    ``scenarios`` (a robust design): named parameters and the values each takes, the
    scenarios being every combination of them; the variables are shared, every constraint
    holds in every scenario, and an objective that differs between scenarios is their
    ``combine``: the ``worst`` one (the largest when minimizing, the smallest when
    maximizing) or their ``mean``."""

    variables: tuple[Variable, ...]
    sense: Literal["minimize", "maximize"]
    objective: Expression
    constraints: tuple[Constraint, ...] = ()
    path_constraints: tuple[PathConstraint, ...] = ()
    scenarios: tuple[tuple[str, tuple[float, ...]], ...] = ()
    combine: Literal["worst", "mean"] = "worst"

    def scenario_values(self) -> list[dict[str, float]]:
        """Every scenario: {name: value}, the last name varying fastest (none without scenarios)."""
        import itertools

        names = [n for n, _ in self.scenarios]
        return [dict(zip(names, combo)) for combo in itertools.product(*[v for _, v in self.scenarios])] \
            if self.scenarios else []

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the decision variables, in file order."""
        return tuple(v.name for v in self.variables)

    def quantities_used(self, names: tuple[str, ...] = QUANTITY_NAMES) -> tuple[str, ...]:
        """Quantities (among ``names``) named by the objective or a constraint."""
        used = set(self.objective.names)
        for c in self.constraints:
            used |= c.lhs.names | c.rhs.names
        return tuple(q for q in names if q in used)

    def key(self) -> str:
        """Everything an NLP of this design depends on, as text."""
        key = (self.names, self.sense, self.objective.text, [c.text for c in self.constraints],
               [(c.history, c.op, c.bound.text, c.phases) for c in self.path_constraints])
        if self.scenarios:
            key += (tuple(n for n, _ in self.scenarios), tuple(len(v) for _, v in self.scenarios), self.combine)
        return repr(key)


#: Default seconds a design solve may take (solver.time_limit).
TIME_LIMIT = 600.0

#: Largest sizes the solver options may ask for (a mesh, a search, IPOPT's iterations): beyond
#: them an NLP or a scan would take more memory or time than any design here needs.
SOLVER_LIMITS = {"intervals": 5000, "steps": 100_000, "starts": 1000, "scan": 100_000, "max_iter": 100_000,
                 "refinements": 10}


@dataclass(frozen=True)
class SolverOptions:
    """How the NLP is transcribed and solved.

    Attributes
    ----------
    transcription
        ``multiple_shooting`` (``intervals`` = 1 is single shooting) or ``collocation``
        (Legendre points of ``degree`` on ``intervals`` intervals per phase).
    integrator
        Shooting integrator: ``rk`` (fixed-step RK4 in SX, ``steps`` steps per phase) or
        ``cvodes`` (with forward sensitivities).
    intervals, steps, degree
        Mesh of each phase (time normalized to [0, 1]).
    hessian
        IPOPT's Hessian: ``limited-memory`` (L-BFGS), ``exact``, or ``auto``: exact where
        every phase of the throw is a closed form (a handful of variables, the Hessian cheap:
        the dumbbells), limited-memory where a phase is transcribed.
    starts
        Starting points (the guess, then quasi-random points in the bounds).
    scan
        Samples of the release-time scan that precedes IPOPT on trebuchets.
    nlp_solver
        ``auto``: an NLP with every phase a closed form and at most SQP_MAX_VARIABLES
        variables (the dumbbells) is first solved by CasADi's SQP method (exact Hessian, the
        qrqp active-set QP solver: about a tenth of IPOPT's fixed cost per iteration), and by
        IPOPT when that does not converge (or leaves a multiplier on a constraint that is
        off its bound); every other NLP by IPOPT. ``ipopt``: IPOPT always.
    tol, max_iter
        IPOPT's tolerance and iteration limit (the SQP method's primal and dual tolerance is
        ``tol`` too).
    verify_tol
        Largest deviation of a used quantity between the NLP and the CVODES re-simulation,
        relative to max(1, |value|), before the mesh is refined.
    refinements
        How many times the mesh may be doubled to meet ``verify_tol``.
    jit
        Compile the NLP's functions to C (cached on disk) instead of interpreting them.
    flight
        ``exact``: a flight that has a closed form (a point or a rigid body under linear drag,
        or none, over level ground) is written as it in the NLP, whatever the transcription of
        the launch; ``transcribed``: every flight is transcribed like the launch.
    time_limit
        Seconds the whole solve may take (default TIME_LIMIT, 600 s, ten times the slowest
        shipped design on a loaded 2-core machine; None: no limit): each IPOPT run gets the
        time that is left as its ``max_wall_time``, and the deadline is checked between runs
        and scans; a solve that runs out reports ``failed`` (with the best verified design so far).
    """

    transcription: str = "multiple_shooting"
    integrator: str = "rk"
    intervals: int = 1
    steps: int = 100
    degree: int = 3
    hessian: str = "auto"
    nlp_solver: str = "auto"
    starts: int = 1
    scan: int = 1000
    tol: float = 1e-10
    max_iter: int = 500
    verify_tol: float = 1e-7
    refinements: int = 3
    jit: bool = True
    flight: str = "exact"
    time_limit: float | None = TIME_LIMIT

    def __post_init__(self):
        if self.transcription not in TRANSCRIPTIONS:
            raise ValueError(f"unknown transcription {self.transcription!r}; expected one of {TRANSCRIPTIONS}")
        if self.integrator not in SHOOTING_INTEGRATORS:
            raise ValueError(f"unknown integrator {self.integrator!r}; expected one of {SHOOTING_INTEGRATORS}")
        if self.flight not in FLIGHTS:
            raise ValueError(f"unknown flight {self.flight!r}; expected one of {FLIGHTS}")
        if self.hessian not in HESSIANS:
            raise ValueError(f"unknown hessian {self.hessian!r}; expected one of {HESSIANS}")
        if self.nlp_solver not in NLP_SOLVERS:
            raise ValueError(f"unknown nlp_solver {self.nlp_solver!r}; expected one of {NLP_SOLVERS}")
        for name in ("intervals", "steps", "degree", "starts", "scan", "max_iter"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        for name, limit in SOLVER_LIMITS.items():
            if getattr(self, name) > limit:
                raise ValueError(f"{name} must be at most {limit}, got {getattr(self, name)}")
        if not 1 <= self.degree <= 9:
            raise ValueError(f"degree must be between 1 and 9, got {self.degree}")
        if self.refinements < 0:
            raise ValueError("refinements must not be negative")
        if not (self.tol > 0 and self.verify_tol > 0):
            raise ValueError("tol and verify_tol must be positive")
        if self.time_limit is not None and (isinstance(self.time_limit, bool) or not self.time_limit > 0
                                            or not math.isfinite(self.time_limit)):
            raise ValueError(f"time_limit must be a positive number of seconds, got {self.time_limit!r}")

    def untimed(self) -> SolverOptions:
        """These options without a time limit (what an NLP is built from: the limit only
        bounds how long it is solved)."""
        from dataclasses import replace

        return self if self.time_limit is None else replace(self, time_limit=None)

    def changed(self, **changes) -> SolverOptions:
        """These options with ``changes``; a change of transcription or shooting integrator
        that does not give ``intervals`` takes that method's own (COLLOCATION_INTERVALS,
        CVODES_INTERVALS, 1 for RK4 shooting)."""
        from dataclasses import replace

        method = (self.transcription, self.integrator)
        new = replace(self, **changes)
        if "intervals" not in changes and (new.transcription, new.integrator) != method:
            new = replace(new, intervals=default_intervals(new.transcription, new.integrator))
        return new

    def refined(self, factor: int = 2) -> SolverOptions:
        """The same options on a mesh ``factor`` times as fine."""
        from dataclasses import replace

        if self.transcription == "multiple_shooting" and self.integrator == "rk":
            return replace(self, steps=min(factor * self.steps, SOLVER_LIMITS["steps"]))
        return replace(self, intervals=min(factor * self.intervals, SOLVER_LIMITS["intervals"]))


def default_intervals(transcription: str, integrator: str) -> int:
    """Intervals per phase of a transcription and shooting integrator when none are given."""
    if transcription == "collocation":
        return COLLOCATION_INTERVALS
    return CVODES_INTERVALS if integrator == "cvodes" else 1


@dataclass(frozen=True)
class DesignProblem:
    """What the optimizer solves, with every value evaluated: the throw's definition (its
    inputs are the named parameters ``named``, then the design variables), the design block,
    the named parameters' values ``theta``, the bounds and guesses of the variables, and the
    solver options.

    ``release_variable`` names the design variable that is the release time or angle (the
    release scan samples it); ``where`` names the problem in messages.
    """

    name: str
    definition: ThrowDefinition
    design: Design
    named: tuple[str, ...]
    theta: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    guess: np.ndarray
    options: SolverOptions = field(default_factory=SolverOptions)
    release_variable: str | None = None
    where: str = ""

    def inputs(self, z) -> np.ndarray:
        """The throw's input vector at the design ``z``."""
        return np.concatenate([self.theta, np.asarray(z, dtype=float)])
