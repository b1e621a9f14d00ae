"""What one design solve works with: the problem's NLPs (built once per process), its
setting (the named parameters' values, the variables' scales), and the context of one solve
(:class:`Context`: its bounds, deadline, simulations for guesses, scans and best runs so far).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from ..codegen import numeric
from ..errors import InvalidThrow, SimulationError
from ..simulate import IntegratorOptions
from ..simulate.run import run_phases, validate
from .nlp import WALL_TIME_STATUS, Branch, DesignNLP, RawResult, Setting, branch_at, nlp_key
from .spec import DesignProblem, SolverOptions

#: Options of the simulations that make guesses (durations, transcription variables).
GUESS_INTEGRATOR = IntegratorOptions(method="cvodes", rtol=1e-9, atol=1e-9, output_step=0.01)

#: Backoffs of the path constraints after a verification finds one broken between mesh points,
#: at most; each adds the dense check's shortfall (times BACKOFF_MARGIN) to the backoff.
BACKOFFS, BACKOFF_MARGIN = 8, 1.05

#: NLPs built in this process, by :func:`launchopt.optimize.nlp.nlp_key`.
_NLPS: dict[str, DesignNLP] = {}


def design_nlp(problem: DesignProblem, options: SolverOptions | None = None, branch: Branch | None = None,
               dips: tuple[tuple[int, int], ...] = (), window: bool = False) -> DesignNLP:
    """The problem's NLP for these options, branch (default: the guess's) and dips held
    exactly (``window``: its release window, see :class:`DesignNLP`), built once per process
    and kept by everything it depends on."""
    options = (options or problem.options).untimed()
    if branch is None:
        branch = branch_at(problem.definition, problem.inputs(problem.guess))
    key = nlp_key(problem, options, branch, dips) + ("window" if window else "")
    if key not in _NLPS:
        name = f"launchopt_{_c_name(problem.name)}" + ("_window" if window else "")
        _NLPS[key] = DesignNLP(problem, options, branch, name=name, dips=dips, window=window)
    return _NLPS[key]


def _c_name(name: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in name)


def _scale(lo: float, hi: float, guess: float) -> float:
    finite = [abs(v) for v in (lo, hi) if math.isfinite(v)]
    return max(finite + [abs(guess), 1e-3]) if finite else max(abs(guess), 1.0)


def setting_of(problem: DesignProblem) -> Setting:
    """The named parameters' values and the variables' scales of a problem."""
    scales = np.array([_scale(lo, hi, g) for lo, hi, g in zip(problem.lower, problem.upper, problem.guess)])
    return Setting(np.asarray(problem.theta, float), scales)


class TimeLimitReached(Exception):
    """The solve's ``time_limit`` ran out (raised inside a solve, reported by :func:`solve_design`)."""


class Context:
    """What one solve works with: the problem, its setting, its bounds, the NLPs it built,
    its deadline and what it found so far."""

    def __init__(self, problem: DesignProblem, options: SolverOptions):
        self.problem, self.options = problem, options
        self.setting = setting_of(problem)
        self.lb, self.ub = np.asarray(problem.lower, float), np.asarray(problem.upper, float)
        self.setup_time = 0.0
        self.sign = 1.0 if problem.design.sense == "minimize" else -1.0
        self.elastic_backoffs = 0
        self.t0 = time.perf_counter()
        self.deadline = None if options.time_limit is None else self.t0 + options.time_limit
        self.iterations, self.ipopt_time = 0, 0.0  # of every run (a time-out's report)
        self.best_run: tuple[DesignNLP, RawResult] | None = None  # the best successful run so far
        self.verified: tuple | None = None  # (nlp, run, Verified, options) of the last verification
        # scans of designs (no NLP given) by (the other variables, release index, count, backoffs so far)
        self.scans: dict[tuple, tuple] = {}
        self.backoffs = 0

    def check(self) -> None:
        """Raise :class:`TimeLimitReached` once the deadline has passed."""
        if self.deadline is not None and time.perf_counter() >= self.deadline:
            raise TimeLimitReached

    def solve(self, nlp: DesignNLP, lb, ub, w0, warm: RawResult | None = None, start: str = "",
              durations=None) -> RawResult:
        """One IPOPT run by the deadline (see :meth:`DesignNLP.solve`); the best successful
        run is kept for a time-out's report."""
        self.check()
        run = nlp.solve(self.setting, lb, ub, w0, warm=warm, start=start, deadline=self.deadline, durations=durations)
        self.iterations += run.iterations
        self.ipopt_time += run.solve_time
        best = self.best_run
        if run.success and (best is None or self.sign * run.objective < self.sign * best[1].objective):
            self.best_run = (nlp, run)
        if run.status == WALL_TIME_STATUS:
            raise TimeLimitReached
        return run

    def back_off(self, gaps: np.ndarray) -> None:
        """Hold the path constraints further inside their bounds by their shortfalls."""
        backoff = self.setting.backoff if self.setting.backoff.size == len(gaps) else np.zeros(len(gaps))
        gaps = np.where(np.isfinite(gaps), gaps, 0.0)
        self.setting = replace(self.setting, backoff=backoff + BACKOFF_MARGIN * gaps + 1e-9)
        self.backoffs += 1  # the scans' merits read the setting

    def nlp(self, branch: Branch, options: SolverOptions | None = None, dips: tuple = ()) -> DesignNLP:
        t0 = time.perf_counter()
        nlp = design_nlp(self.problem, options or self.options, branch, dips)
        self.setup_time += time.perf_counter() - t0
        return nlp

    def window_nlp(self, nlp: DesignNLP) -> DesignNLP:
        """The release window of ``nlp`` (see :func:`windowed`)."""
        t0 = time.perf_counter()
        window = design_nlp(self.problem, nlp.options, nlp.branch, window=True)
        self.setup_time += time.perf_counter() - t0
        return window

    def guess_run(self, z: np.ndarray):
        """A simulation of the design ``z`` for guesses: (branch, free durations, runs) or
        (branch, None, None) when it cannot be simulated."""
        P = self.problem.inputs(z)
        definition = self.problem.definition
        branch = branch_at(definition, P)
        phases = definition.phases
        exact = self.options.flight == "exact" and phases[-1].exact_landing is not None
        try:
            validate(definition, P)
            runs = run_phases(definition, P, GUESS_INTEGRATOR, upto=len(phases) - 1 if exact else None)
        except (SimulationError, InvalidThrow):
            return branch, None, None
        if exact:  # the NLP writes the flight in its closed form: its landing is all it needs
            flight = phases[-1]
            start = numeric(flight.start)
            x0 = (start.values(runs[-1][1][-1], P) if runs else start.values(P))[0]
            t, end, _ = numeric(flight.exact_landing).values(x0, P)
            if not np.isfinite(t[0]):
                return branch, None, None
            t0 = float(runs[-1][0][-1]) if runs else 0.0
            runs.append((np.array([t0, t0 + t[0]]), np.vstack([x0, end])))
        durations = np.array([runs[k][0][-1] - runs[k][0][0] for k, ph in enumerate(phases)
                              if branch.active[k] and ph.end == "event"])
        return branch, durations, runs

    def start_w(self, nlp: DesignNLP, z, durations=None, runs=None) -> np.ndarray:
        if durations is None:
            durations = np.ones(nlp.nD)
        return nlp.initial_w(self.setting, z, np.maximum(durations, 1e-3), runs)


def windowed(problem: DesignProblem, nlp: DesignNLP) -> bool:
    """Whether ``nlp`` has a release window that can stand in for it: the release time is the
    only design variable and ends the launch, the one phase before a closed-form flight, which
    single shooting transcribes with no variables of its own and no path constraint on it
    (the window's NLP then has the same variables and constraints, in the same order)."""
    phases, o = problem.definition.phases, nlp.options
    launch_paths = any(phases[0].name in con.phases for con in problem.design.path_constraints)
    return (list(problem.design.names) == [problem.release_variable] and len(phases) == 2
            and phases[0].end == "time" and nlp.branch.active[0] and not nlp.dips and not launch_paths
            and o.flight == "exact" and phases[-1].exact is not None and o.transcription == "multiple_shooting"
            and o.integrator == "rk" and nlp.nw == nlp.nz + nlp.nD + nlp.n_epigraph)
