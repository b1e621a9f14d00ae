"""What a design problem asks for: decision variables, objective, constraints, solver options.

These are plain frozen data; :mod:`launchopt.problem` builds them from a problem file's
``design`` and ``solver`` blocks and :mod:`launchopt.optimize.nlp` turns them into an NLP.
Bounds and guesses are expressions of the named parameters, evaluated at each solve, so
one NLP serves every parameter value of a study.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from ..expr import Expression

#: Quantities of a throw that objectives and constraints may name.
QUANTITY_NAMES = (
    "range",
    "flight_time",
    "revolutions",
    "release_time",
    "release_speed",
    "release_angle",
    "impact_speed",
    "spin_rate",
    "max_height",
    "landing_x",
    "landing_y",
)

TRANSCRIPTIONS = ("multiple_shooting", "collocation")
SHOOTING_INTEGRATORS = ("rk", "cvodes")
HESSIANS = ("limited-memory", "exact")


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
class Design:
    """The design block: variables, the objective (``minimize`` or ``maximize``), constraints."""

    variables: tuple[Variable, ...]
    sense: Literal["minimize", "maximize"]
    objective: Expression
    constraints: tuple[Constraint, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the decision variables, in file order."""
        return tuple(v.name for v in self.variables)

    def quantities_used(self) -> tuple[str, ...]:
        """Quantities named by the objective or a constraint."""
        used = set(self.objective.names)
        for c in self.constraints:
            used |= c.lhs.names | c.rhs.names
        return tuple(q for q in QUANTITY_NAMES if q in used)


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
        IPOPT's Hessian: ``limited-memory`` (L-BFGS) or ``exact``.
    starts
        Starting points (the guess, then quasi-random points in the bounds).
    scan
        Samples of the release-time scan that precedes IPOPT on trebuchets.
    tol, max_iter
        IPOPT's tolerance and iteration limit.
    verify_tol
        Largest deviation of a used quantity between the NLP and the CVODES re-simulation,
        relative to max(1, |value|), before the mesh is refined.
    refinements
        How many times the mesh may be doubled to meet ``verify_tol``.
    jit
        Compile the NLP's functions to C (cached on disk) instead of interpreting them.
    """

    transcription: str = "multiple_shooting"
    integrator: str = "rk"
    intervals: int = 1
    steps: int = 100
    degree: int = 3
    hessian: str = "limited-memory"
    starts: int = 1
    scan: int = 1000
    tol: float = 1e-10
    max_iter: int = 500
    verify_tol: float = 1e-7
    refinements: int = 3
    jit: bool = True

    def __post_init__(self):
        if self.transcription not in TRANSCRIPTIONS:
            raise ValueError(f"unknown transcription {self.transcription!r}; expected one of {TRANSCRIPTIONS}")
        if self.integrator not in SHOOTING_INTEGRATORS:
            raise ValueError(f"unknown integrator {self.integrator!r}; expected one of {SHOOTING_INTEGRATORS}")
        if self.hessian not in HESSIANS:
            raise ValueError(f"unknown hessian {self.hessian!r}; expected one of {HESSIANS}")
        for name in ("intervals", "steps", "degree", "starts", "scan", "max_iter"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not 1 <= self.degree <= 9:
            raise ValueError(f"degree must be between 1 and 9, got {self.degree}")
        if self.refinements < 0:
            raise ValueError("refinements must not be negative")
        if not (self.tol > 0 and self.verify_tol > 0):
            raise ValueError("tol and verify_tol must be positive")

    def refined(self, factor: int = 2) -> "SolverOptions":
        """The same options on a mesh ``factor`` times as fine."""
        from dataclasses import replace

        if self.transcription == "collocation":
            return replace(self, intervals=factor * self.intervals)
        if self.integrator == "rk":
            return replace(self, steps=factor * self.steps)
        return replace(self, intervals=factor * self.intervals)
