"""Transcriptions of one phase of a throw into NLP variables and constraints.

Every phase runs on normalized time tau in [0, 1] with its duration ``D`` as an NLP
expression (a free duration that ends at an event, or what a fixed end time leaves), so
``dx/dtau = D f(x, P)``, ``f`` the phase's ODE Function of the throw's definition.

* :class:`RKShooting` - fixed-step RK4 written in SX, ``steps`` steps per phase split over
  ``intervals`` shooting intervals (``intervals = 1`` is single shooting);
* :class:`CvodesShooting` - the same intervals, each integrated by CVODES with forward
  sensitivities;
* :class:`Collocation` - Legendre collocation of ``degree`` on ``intervals`` intervals;
* :func:`exact_phase` - a flight that has a closed form, written as it (any transcription);
* :func:`window_phase` - the end of a launch phase from a state simulated near its end (the
  release window: the release time is then the only thing the NLP integrates over).

Each returns a :class:`PhaseResult`: the end state, the states the NLP knows along the
phase (for path constraints such as ``max_height``), the extra variables with the
normalized times their guesses are read at, and the defect constraints (all ``== 0``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import casadi as ca
import numpy as np

from ..simulate.integrators import rk4_step
from .spec import SolverOptions


@dataclass
class PhaseResult:
    """One transcribed phase.

    Attributes
    ----------
    end
        State at tau = 1 (MX).
    path
        States known along the phase, one column each (MX, nx x m).
    variables
        Extra NLP variables (MX symbols, nx x k) ...
    taus
        ... and the normalized times of their columns (for guesses).
    defects
        Equality constraints ``== 0`` (MX column).
    segments
        For each block of ``variables``: ``""``, or ``"a"`` / ``"b"`` when the phase is split
        (its taus are then those of the segment before / after the split).
    """

    end: ca.MX
    path: ca.MX
    variables: list[ca.MX] = field(default_factory=list)
    taus: list[np.ndarray] = field(default_factory=list)
    defects: ca.MX = field(default_factory=lambda: ca.MX(0, 1))
    segments: list[str] = field(default_factory=list)


class Transcription(Protocol):
    def phase(self, name: str, f: ca.Function, P: ca.MX, x0: ca.MX, D: ca.MX,
              grading: float = 1.0) -> PhaseResult: ...


def graded(n: int, grading: float) -> np.ndarray:
    """``n + 1`` normalized times ``1 - (1 - k/n)**grading``: uniform for 1, finer towards the
    phase's end for > 1 (a sling whips just before release)."""
    return 1.0 - (1.0 - np.linspace(0.0, 1.0, n + 1)) ** grading


#: ODEs up to this many instructions are inlined into the RK4 step of the transcription.
INLINE_INSTRUCTIONS = 200


def _shooting_nodes(name: str, nx: int, n: int) -> tuple[list[ca.MX], list[np.ndarray]]:
    if n == 1:
        return [], []
    nodes = ca.MX.sym(f"{name}_nodes", nx, n - 1)
    return [nodes], [np.arange(1, n) / n]


class RKShooting:
    """Fixed-step RK4 shooting: ``steps`` steps per phase over ``intervals`` intervals."""

    def __init__(self, options: SolverOptions):
        self.intervals = options.intervals
        self.per_interval = max(1, -(-options.steps // options.intervals))
        self._steps: dict[str, ca.Function] = {}

    def phase(self, name, f, P, x0, D, grading: float = 1.0) -> PhaseResult:
        key = f.name()
        if key not in self._steps:
            # a large ODE (a constrained phase) is called, not inlined, by the step: its derivative
            # code is generated once
            inline = f.n_instructions() < INLINE_INSTRUCTIONS
            self._steps[key] = rk4_step(f, f.name(), inline).mapaccum(self.per_interval)
        run = self._steps[key]
        n, nx, s = self.intervals, x0.numel(), self.per_interval
        tau = graded(n * s, grading)
        variables, taus = _shooting_nodes(name, nx, n)
        if taus:
            taus = [tau[s:-1:s]]
        starts = [x0] + ([variables[0][:, k] for k in range(n - 1)] if variables else [])
        path, defects, end = [x0], [], None
        for k, xs in enumerate(starts):
            h = D * ca.DM(np.diff(tau[k * s:(k + 1) * s + 1])).T
            X = run(xs, ca.repmat(P, 1, s), h)
            path.append(X)
            end = X[:, -1]
            if k + 1 < n:
                defects.append(variables[0][:, k] - end)
        return PhaseResult(end, ca.horzcat(*path), variables, taus, ca.vertcat(*defects) if defects else ca.MX(0, 1),
                           [""] * len(variables))


class CvodesShooting:
    """Multiple shooting with one CVODES integration (forward sensitivities) per interval."""

    def __init__(self, options: SolverOptions, rtol: float = 1e-10, atol: float = 1e-10):
        self.intervals = options.intervals
        self.rtol, self.atol = rtol, atol
        self._integrators: dict[str, ca.Function] = {}

    def _integrator(self, f: ca.Function) -> ca.Function:
        key = f.name()
        if key not in self._integrators:
            x = ca.SX.sym("x", f.size1_in(0))
            P = ca.SX.sym("P", f.size1_in(1))
            D = ca.SX.sym("D")
            dae = {"x": x, "p": ca.vertcat(P, D), "ode": D * f(x, P)}
            opts = dict(abstol=self.atol, reltol=self.rtol, max_num_steps=100_000, linear_multistep_method="adams",
                        nonlinear_solver_iteration="functional", disable_internal_warnings=True,
                        show_eval_warnings=False)
            self._integrators[key] = ca.integrator(f"{f.name()}_cvodes", "cvodes", dae, 0.0, 1.0 / self.intervals,
                                                   opts)
        return self._integrators[key]

    def phase(self, name, f, P, x0, D, grading: float = 1.0) -> PhaseResult:
        integ = self._integrator(f)
        n, nx = self.intervals, x0.numel()
        tau = graded(n, grading)
        variables, taus = _shooting_nodes(name, nx, n)
        if taus:
            taus = [tau[1:-1]]
        starts = [x0] + ([variables[0][:, k] for k in range(n - 1)] if variables else [])
        path, defects, end = [x0], [], None
        for k, xs in enumerate(starts):  # each interval integrated over [0, 1/n]: scale its duration
            end = integ(x0=xs, p=ca.vertcat(P, D * (tau[k + 1] - tau[k]) * n))["xf"]
            path.append(end)
            if k + 1 < n:
                defects.append(variables[0][:, k] - end)
        return PhaseResult(end, ca.horzcat(*path), variables, taus, ca.vertcat(*defects) if defects else ca.MX(0, 1),
                           [""] * len(variables))


class Collocation:
    """Direct collocation at the Legendre points of ``degree`` on ``intervals`` intervals.

    A phase's ODE is one map over its ``intervals x degree`` points; the defects, the
    intervals' ends and the states in time order are linear in the NLP's variables and are
    written as a few matrix operations (not one per interval), so that an MX NLP stays
    small and what depends on a phase's end only does not differentiate through its mesh."""

    def __init__(self, options: SolverOptions):
        self.intervals, self.degree = options.intervals, options.degree
        tau = np.append(0.0, ca.collocation_points(self.degree, "legendre"))
        d = self.degree
        self.C = np.zeros((d + 1, d + 1))  # C[r, j]: derivative of basis r at point j
        self.E = np.zeros(d + 1)  # basis values at the interval's end
        for r in range(d + 1):
            basis = np.poly1d([1.0])
            for s in range(d + 1):
                if s != r:
                    basis *= np.poly1d([1.0, -tau[s]]) / (tau[r] - tau[s])
            self.E[r] = basis(1.0)
            deriv = np.polyder(basis)
            for j in range(d + 1):
                self.C[r, j] = deriv(tau[j])
        self.tau = tau
        self.instructions = 0  # of the ODEs collocated so far (points x instructions of each)

    def _order(self, n: int) -> ca.DM:
        """The permutation that puts ``[points, ends]`` (every interval's ``d`` points, then
        every interval's end) in time order: each interval's points, then its end."""
        d = self.degree
        order = np.array([[k * d + j for j in range(d)] + [n * d + k] for k in range(n)]).ravel()
        return ca.DM(ca.Sparsity.triplet(n * (d + 1), n * (d + 1), order.tolist(), list(range(n * (d + 1)))),
                     np.ones(n * (d + 1)))

    def phase(self, name, f, P, x0, D, grading: float = 1.0) -> PhaseResult:
        n, d, nx = self.intervals, self.degree, x0.numel()
        mesh = graded(n, grading)
        points = ca.MX.sym(f"{name}_colloc", nx, n * d)
        starts = ca.MX.sym(f"{name}_starts", nx, n - 1) if n > 1 else None
        firsts = x0 if starts is None else ca.horzcat(x0, starts)
        h = D * ca.DM(np.diff(mesh)).T
        # the ODE mapped over every collocation point, the rest linear in matrix form (a few MX
        # operations per phase): the Hessian's colours are those of one point's ODE
        rates = f.map(n * d)(points, ca.repmat(P, 1, n * d))
        self.instructions += n * d * f.n_instructions()
        X = [firsts] + [points[:, j::d] for j in range(d)]  # nx x n each: every interval's r-th point
        steps = ca.repmat(h, nx, 1)
        collocated = ca.vertcat(*[sum(self.C[r, j] * X[r] for r in range(d + 1)) - steps * rates[:, j - 1::d]
                                  for j in range(1, d + 1)])  # nx d x n: every interval's defects
        # the ends are linear in the variables too: what depends on a phase's end only (an
        # event, the range) does not differentiate through the intervals
        ends = sum(self.E[r] * X[r] for r in range(d + 1))
        # per interval: its collocation defects, then the continuity of the next interval's start
        defects = collocated[:, -1] if n == 1 else ca.vertcat(
            ca.vec(ca.vertcat(collocated[:, :-1], starts - ends[:, :-1])), collocated[:, -1])
        known = ca.mtimes(ca.horzcat(points, ends), self._order(n))
        col_taus = (mesh[:-1, None] + np.diff(mesh)[:, None] * self.tau[None, 1:]).ravel()
        variables, taus = [points], [col_taus]
        if starts is not None:
            variables.append(starts)
            taus.append(mesh[1:-1])
        return PhaseResult(ends[:, -1], ca.horzcat(x0, known), variables, taus, defects, [""] * len(variables))


#: States of a closed-form flight known to the NLP for path constraints (besides its apex).
EXACT_PATH_POINTS = 64


def exact_phase(ph, P: ca.MX, x0: ca.MX, D: ca.MX) -> PhaseResult:
    """A flight that has a closed form (a point or a rigid body under linear drag, level
    ground: ``ph.exact``), written as it: its state after ``D`` is exact, with no variables and
    no defects, and it knows its states at EXACT_PATH_POINTS times and at its apex (where the
    height is highest, so that a bound on ``max_height`` is held exactly)."""
    taus = np.linspace(0.0, 1.0, EXACT_PATH_POINTS + 1)
    path = [x0] + [ph.exact(x0, P, tau * D) for tau in taus[1:]]
    apex = ca.fmin(ca.fmax(ph.apex(x0, P), 0), D)
    path.append(ph.exact(x0, P, apex))
    return PhaseResult(path[-2], ca.horzcat(*path))


#: RK4 steps of a release window (:func:`window_phase`): over the few milliseconds of a scan's
#: bracket a step is a few 1e-4 s, so RK4 is exact there to about 1e-11 of the state (the
#: verification of M1 agrees to 3e-11, of M2 to 3e-13).
WINDOW_STEPS = 16


def window_phase(f: ca.Function, P: ca.MX, xa: ca.MX, span: ca.MX) -> PhaseResult:
    """A launch phase's end ``span`` (either sign) after the state ``xa`` (an NLP parameter: the
    phase simulated up to a time near its end), by WINDOW_STEPS RK4 steps: the release time
    of a given machine enters the NLP only through this short stretch."""
    inline = f.n_instructions() < INLINE_INSTRUCTIONS
    run = rk4_step(f, f.name(), inline).mapaccum(WINDOW_STEPS)
    X = run(xa, ca.repmat(P, 1, WINDOW_STEPS), ca.repmat(span / WINDOW_STEPS, 1, WINDOW_STEPS))
    return PhaseResult(X[:, -1], ca.horzcat(xa, X))


def split_phase(tr: Transcription, name: str, f: ca.Function, P: ca.MX, x0: ca.MX, D: ca.MX, sigma: ca.MX,
                grading: float = 1.0) -> tuple[PhaseResult, ca.MX]:
    """A phase transcribed as two segments, split at the normalized time ``sigma`` (an NLP
    variable), each on the transcription's full mesh: returns the phase and its state at the
    split. A path constraint's sharp extreme is held there exactly (see
    :class:`launchopt.optimize.nlp.DesignNLP`), not only at mesh points that straddle it."""
    a = tr.phase(f"{name}_a", f, P, x0, D * sigma)
    b = tr.phase(f"{name}_b", f, P, a.end, D * (1 - sigma), grading)
    whole = PhaseResult(b.end, ca.horzcat(a.path, b.path[:, 1:]), a.variables + b.variables, a.taus + b.taus,
                        ca.vertcat(a.defects, b.defects), ["a"] * len(a.variables) + ["b"] * len(b.variables))
    return whole, a.end


def transcription(options: SolverOptions) -> Transcription:
    """The transcription the options name."""
    if options.transcription == "collocation":
        return Collocation(options)
    if options.integrator == "cvodes":
        return CvodesShooting(options)
    return RKShooting(options)
