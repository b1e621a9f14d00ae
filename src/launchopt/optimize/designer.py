"""Solve a design problem: scan, IPOPT from the best starts, verify, refine, report.

Strategy (global before local):

1. Starts: a warm start when one is given; otherwise the guess and ``starts - 1`` Halton
   points in the bounds. When the release (its time, or the level of its event) is a design
   variable, each start's release comes from a dense release scan
   (:mod:`launchopt.optimize.scan`): the best local optima of the scan (up to three for the
   first start) each seed an IPOPT run. With other variables too, 16 designs per start are
   sampled and release-scanned and the best ``starts`` kept; the release is scanned again at
   each converged design (and after a warm start, which follows its own peak), and IPOPT
   climbs again from a higher peak until there is none.
2. IPOPT polishes every start inside a moving trust region (:func:`_polish`), in the NLP of
   the start's branch (which phases take place, which side of each start rule); the best
   successful run wins.
3. Verification: the design is re-simulated by tight-tolerance CVODES, independently of the
   transcription. Each quantity the objective or a constraint names is compared; a
   deviation above ``verify_tol`` (relative to max(1, |value|)) refines the mesh (by the
   factor the method's order asks for, polished in a small trust region) up to
   ``refinements`` times. Path constraints are checked densely (the extremes refined
   between the output samples). A design whose re-simulation breaks a constraint is not
   reported as optimal.
4. No successful run: an elastic NLP minimizes the total violation of the constraints. If
   it cannot reach zero the target is ``out_of_reach`` and the constraints report the best
   achievable values; otherwise IPOPT restarts from the feasible point, and a second
   failure is ``failed``.
5. ``time_limit``: every IPOPT run stops by the solve's deadline (its ``max_wall_time``)
   and the deadline is checked before every run and scan; a solve that runs out is
   ``failed`` ("time limit of N s reached"), with the last verified design if it held.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from ..codegen import mapped, numeric
from ..errors import InvalidThrow, SimulationError
from ..simulate import IntegratorOptions, Trajectory
from ..simulate.run import run_phases, simulate, validate
from .nlp import WALL_TIME_STATUS, Branch, DesignNLP, RawResult, Setting, branch_at, nlp_key
from .scan import EVENT_LEVELS, halton, local_optima, release_grid, scan_at, scan_launch, scannable
from .solution import ConstraintReport, Solution
from .spec import DesignProblem, SolverOptions
from .transcription import WINDOW_STEPS

#: Options of the verification re-simulation (events are located exactly whatever the
#: output grid; 0.05 is fine enough for pictures of the flight).
VERIFY_INTEGRATOR = IntegratorOptions(method="cvodes", rtol=1e-12, atol=1e-12, output_step=0.05)

#: Options of the simulations that make guesses (durations, transcription variables).
GUESS_INTEGRATOR = IntegratorOptions(method="cvodes", rtol=1e-9, atol=1e-9, output_step=0.01)

#: A constraint holds when violated by at most this, relative to max(1, |right side|).
FEASIBILITY_TOL = 1e-6

#: A constraint is active when its slack is below this, relative to max(1, |right side|).
ACTIVE_TOL = 1e-6

#: Local optima of the release scan that seed IPOPT runs (first start), at most ...
SCAN_CANDIDATES = 3

#: Half-width of the bracket around a scanned peak, in scan spacings.
BRACKET = 3

#: Designs sampled (and release-scanned) per IPOPT start on trebuchets with more variables,
#: and at least per design variable besides the release (a counterweight alone: 24; the
#: HCW's two: 48).
SAMPLES_PER_START = 16
MIN_SAMPLES_PER_VARIABLE = 24

#: Release scans at a converged design (multi-variable trebuchet problems), at most.
RESCANS = 10

#: Half-width of the default trust region, as a fraction of each variable's range, and how
#: many times it may move.
TRUST_REGION = 0.05
TRUST_STEPS = 20

#: ... and only those whose scanned merit is within this fraction of the best one's (the scan's
#: spacing resolves a peak's value far better than that; distinct peaks differ by more).
SCAN_MARGIN = 0.01

#: Backoffs of the path constraints after a verification finds one broken between mesh points,
#: at most; each adds the dense check's shortfall (times BACKOFF_MARGIN) to the backoff.
BACKOFFS, BACKOFF_MARGIN = 8, 1.05

#: NLPs built in this process, by :func:`launchopt.optimize.nlp.nlp_key`.
_NLPS: dict[str, DesignNLP] = {}


@dataclass
class _Verified:
    trajectory: Trajectory | None
    quantities: dict[str, float]
    deviation: dict[str, float]
    worst: float
    objective: float
    lhs: np.ndarray
    path_violation: float = 0.0
    message: str = ""
    path_gaps: np.ndarray | None = None  # how far each path constraint falls short of its bound (>= 0)
    extreme_phase: dict[int, int] = field(default_factory=dict)  # path constraint -> phase of its extreme
    interior: dict[int, bool] = field(default_factory=dict)  # ... and whether it lies inside the phase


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


def _describe(options: SolverOptions, definition=None, window: bool = False) -> str:
    """The transcription in words (with the ``definition``: whether its flight is its closed
    form; ``window``: the optimum came from the release window)."""
    if window:
        return f"release window: {WINDOW_STEPS} RK4 steps from the CVODES launch, flight in closed form"
    if options.transcription == "collocation":
        text = f"collocation degree={options.degree} intervals={options.intervals}"
    elif options.integrator == "cvodes":
        text = f"multiple_shooting/cvodes intervals={options.intervals}"
    else:
        text = f"multiple_shooting/rk intervals={options.intervals} steps={options.steps}"
    if definition is not None and options.flight == "exact" and definition.phases[-1].exact is not None:
        return "flight in closed form" if len(definition.phases) == 1 else f"{text}, flight in closed form"
    return text


class TimeLimitReached(Exception):
    """The solve's ``time_limit`` ran out (raised inside a solve, reported by :func:`solve_design`)."""


class _Context:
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
        self.verified: tuple | None = None  # (nlp, run, _Verified, options) of the last verification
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


def solve_design(problem: DesignProblem, warm: Solution | None = None, trajectory: bool = True) -> Solution:
    """Solve a design problem (see the module docstring for the strategy).

    ``trajectory=False`` leaves the verified throw's histories out of the solution (studies
    keep only its quantities).
    """
    ctx = _Context(problem, problem.options)
    try:
        sol = _solve_design(ctx, warm, problem.options, trajectory)
    except TimeLimitReached:
        sol = _timed_out(ctx)
    return sol if trajectory else replace(sol, trajectory=None)


def _timed_out(ctx: _Context) -> Solution:
    """The report of a solve whose time limit ran out: ``failed``, with the last verified
    design when it held (the best verified so far), else the best unverified run's design."""
    limit = f"time limit of {ctx.options.time_limit:g} s reached"
    elapsed = time.perf_counter() - ctx.t0
    if ctx.verified is not None:
        nlp, run, verified, options = ctx.verified
        sol = _report(ctx, nlp, run, verified, elapsed, ctx.iterations, 1, options)
        if sol.status == "optimal":
            return replace(sol, status="failed", ipopt_time=ctx.ipopt_time,
                           message=f"{limit}; the best verified design so far ({sol.message})")
    names = ctx.problem.design.names
    found = ctx.best_run
    z = found[1].z if found else np.clip(ctx.problem.guess, ctx.lb, ctx.ub)
    return Solution(
        "failed",
        limit + ("; the best design so far is not verified" if found else " before any design was found"),
        math.nan,
        dict(zip(names, map(float, z))),
        dict(found[1].quantities) if found else {},
        {},
        (),
        ctx.iterations,
        found[1].status if found else WALL_TIME_STATUS,
        ctx.setup_time,
        elapsed - ctx.setup_time,
        _describe(found[0].options if found else ctx.options),
        ipopt_time=ctx.ipopt_time,
        parameters=dict(zip(ctx.problem.named, map(float, ctx.setting.theta))),
    )


def _solve_design(ctx: _Context, warm: Solution | None, options: SolverOptions, histories: bool) -> Solution:
    problem = ctx.problem
    t0 = ctx.t0
    starts = _starts(ctx, warm)
    runs = []
    follow = problem.design.names.index(problem.release_variable) if problem.release_variable else None
    origins = {}  # a run's start: (design, bracket), for its refinement (see _refined)
    for label, nlp, w0, bracket, previous in starts:
        z0 = np.clip(w0[: nlp.nz] * ctx.setting.scales, ctx.lb, ctx.ub)
        origins[label] = (z0, bracket)
        run = _polish(ctx, nlp, w0, label, bracket, previous, follow if bracket is not None else None)
        if nlp.dips and not (run.success or run.stalled):  # the dip the start showed did not hold: the mesh alone
            nlp, w_plain = _start_nlp(ctx, z0, dips=False)
            again = _polish(ctx, nlp, w_plain, f"{label}, on the mesh", bracket, None,
                            follow if bracket is not None else None)
            again.iterations += run.iterations
            run = again
        runs.append((nlp, run))
    if problem.release_variable in problem.design.names and (len(problem.design.names) > 1 or warm is not None) \
            and scannable(problem):
        # the range is multi-peaked in the release: a warm start follows its own peak, which
        # may no longer be the highest (a sweep over K): scan again at the optimum
        runs = [(nlp, _rescan(ctx, nlp, run) if run.success else run) for nlp, run in runs]
    # IPOPT converged; else stopped short of its tolerance near a KKT point (verified, and
    # reported with the tolerance it reached)
    good = [(nlp, r) for nlp, r in runs if r.success] or [(nlp, r) for nlp, r in runs if r.stalled]
    iterations = sum(r.iterations for _, r in runs)
    if not good:
        nlp = runs[0][0] if runs else ctx.nlp(branch_at(problem.definition, problem.inputs(problem.guess)))
        sol = _no_solution(ctx, nlp, [r for _, r in runs], starts, t0, iterations)
        return replace(sol, ipopt_time=ctx.ipopt_time)
    nlp, best = min(good, key=lambda nr: ctx.sign * nr[1].objective)
    verified = _verify(ctx, nlp, best, histories)
    refinements, backoffs = 0, 0
    while _needs_refinement(verified, options) and verified.trajectory:
        if verified.worst <= options.verify_tol:  # only a path constraint broken between mesh points
            dips = _dips(ctx, nlp, verified)
            if dips:  # held exactly at its extreme, on a phase split there
                exact = ctx.nlp(best.branch, options, nlp.dips + dips)
                _, durations, guess_runs = ctx.guess_run(best.z)
                if durations is not None:
                    run = _polish(ctx, exact, exact.initial_w(ctx.setting, best.z, best.durations, guess_runs),
                                  f"{best.start}, dip held")
                    iterations += run.iterations
                    if run.success:
                        nlp, best = exact, run
                        verified = _verify(ctx, nlp, best, histories)
                        continue
            if backoffs == BACKOFFS:
                break
            backoffs += 1  # held further inside its bound at the mesh points, on the same mesh
            ctx.back_off(verified.path_gaps)
            run = _polish(ctx, nlp, best.w, f"backed off {backoffs}", None, best)
            iterations += run.iterations
            if not run.success:
                break
            best = run
            verified = _verify(ctx, nlp, best, histories)
            continue
        if refinements == options.refinements:
            break
        refinements += 1
        options = options.refined(_refinement_factor(verified.worst, options))
        finer = ctx.nlp(best.branch, options, nlp.dips)
        run = _refined(ctx, finer, best, verified.worst, origins.get(best.start), follow, options)
        iterations += run.iterations
        if not (run.success or run.stalled):  # the coarse optimum is an artefact of its mesh (e.g. just beyond reach)
            sol = _no_solution(ctx, finer, [run], starts, t0, iterations)
            return replace(sol, ipopt_time=ctx.ipopt_time,
                           message=f"{sol.message} (on the refined mesh: {_describe(options, problem.definition)})")
        nlp, best = finer, run
        verified = _verify(ctx, nlp, best, histories)
    sol = _report(ctx, nlp, best, verified, time.perf_counter() - t0, iterations, len(runs) + refinements, options)
    return replace(sol, ipopt_time=ctx.ipopt_time)  # every IPOPT run's time


#: A coarse mesh whose quantities deviate from the re-simulation by more than this (relative)
#: may have moved a design's optimum to another peak: the M1 design's peaks lie 2e-5 apart.
PEAK_SEPARATION = 1e-5


def _refined(ctx: _Context, finer: DesignNLP, best: RawResult, worst: float, origin, follow: int | None,
             options: SolverOptions) -> RawResult:
    """The optimum on a finer mesh: polished from the coarse optimum, in a small trust region,
    and, where the coarse mesh deviated by more than PEAK_SEPARATION (``worst``) and its
    optimum lies outside that region around its start (``origin``: the start's design and
    bracket, found by the global search on simulations), from the start too, as the start
    was first polished: the coarse mesh may have moved the optimum to another peak (the M1
    design in collocation: on 40 intervals, off by 6e-4, from l4 = 1.132 to a peak at 1.144
    that lies 5e-3 below it on a fine mesh). The better of the two."""
    label = f"refined {options.steps}" if options.transcription == "multiple_shooting" else \
        f"refined {options.intervals} intervals"
    _, _, guess_runs = ctx.guess_run(best.z)
    run = _polish(ctx, finer, finer.initial_w(ctx.setting, best.z, best.durations, guess_runs), label,
                  _trust_region(best.z, ctx.lb, ctx.ub))
    if origin is None or not worst > PEAK_SEPARATION:
        return run
    z, bracket = origin
    low, high = _trust_region(z, ctx.lb, ctx.ub)
    if np.all((best.z >= low) & (best.z <= high)):
        return run
    _, durations, runs = ctx.guess_run(z)
    if durations is None:
        return run
    again = _polish(ctx, finer, ctx.start_w(finer, z, durations, runs), f"{label}, from {best.start}", bracket,
                    follow=follow if bracket is not None else None)
    again.iterations += run.iterations
    if again.success and (not run.success or ctx.sign * again.objective < ctx.sign * run.objective):
        return again
    run.iterations = again.iterations
    return run


def _dips(ctx: _Context, nlp: DesignNLP, verified: _Verified) -> tuple[tuple[int, int], ...]:
    """The path constraints broken between mesh points at an extreme inside a phase (not at
    its ends) that the NLP does not hold exactly yet: (constraint, phase) pairs, one per phase."""
    held = {k for _, k in nlp.dips}
    out = []
    for j in range(len(ctx.problem.design.path_constraints)):
        if verified.path_gaps is None or not verified.path_gaps[j] > 0:
            continue
        k = verified.extreme_phase.get(j)
        if k is not None and k not in held and verified.interior.get(j, False):
            out.append((j, k))
            held.add(k)
    return tuple(out)


def _previous_run(warm: Solution | None, nlp: DesignNLP) -> RawResult | None:
    """The multipliers of a warm start's solution, when they belong to this NLP."""
    if warm is None or "lam_g" not in warm.warm:
        return None
    lam_g, lam_x = (np.asarray(warm.warm.get(k, []), dtype=float) for k in ("lam_g", "lam_x"))
    if lam_g.size != nlp.lbg.size or lam_x.size != nlp.nw:
        return None
    w = np.asarray(warm.warm["w"], dtype=float)
    durations = np.asarray(warm.warm.get("durations", [warm.warm.get("flight_time", 1.0)]), dtype=float)
    return RawResult(True, "warm", 0, w, w[: nlp.nz], durations, warm.objective, {}, np.zeros(0), np.zeros(0), 0.0,
                     0.0, "warm", lam_g, lam_x, float(warm.warm.get("fscale", 1.0)), nlp.branch)


def _needs_refinement(verified: _Verified, options: SolverOptions) -> bool:
    """Whether the solve must go on: the quantities deviate from the re-simulation (a finer
    mesh), or a path constraint held at the mesh points is broken between them (a backoff)."""
    return verified.worst > options.verify_tol or verified.path_violation > FEASIBILITY_TOL


#: The largest refinement of a collocation mesh in one step (RK4 shooting: 16). An IPOPT
#: iteration on an uncompiled collocation NLP costs more than its mesh grows (the HCW design:
#: 0.16 s on 40 intervals; on 160, MUMPS's factorization of the KKT system alone took
#: minutes): its error estimate asked for 4.3x and the power of two above it was 8x.
COLLOCATION_REFINEMENT = 4


def _refinement_factor(worst: float, options: SolverOptions) -> int:
    """How much finer the mesh must be: RK4's and collocation's errors fall as h**4 (degree 3:
    h**(2d) at the mesh points), aimed at a third of the tolerance, as a power of 2 in [2, 16]
    (collocation: at most COLLOCATION_REFINEMENT; another refinement follows if need be)."""
    collocation = options.transcription != "multiple_shooting"
    order = 2 * options.degree if collocation else 4
    need = (3 * worst / options.verify_tol) ** (1 / order) if math.isfinite(worst) else 2
    most = COLLOCATION_REFINEMENT if collocation else 16
    return int(min(most, max(2, 2 ** math.ceil(math.log2(max(need, 1.0))))))


def _polish(ctx: _Context, nlp: DesignNLP, w0, label: str, box=None, warm: RawResult | None = None,
            follow: int | None = None) -> RawResult:
    """IPOPT from a start, inside a trust region that moves.

    The range of a trebuchet is sharply peaked (in the release, and through it in every
    length), and IPOPT's first quasi-Newton steps can leap from one peak to another, lower
    one. So IPOPT runs in a box around the start (``box``: the bracket of a scanned peak or a
    refinement's trust region; by default TRUST_REGION of each variable's range); a solution
    on the box's edge recentres a box twice as wide, and only an improvement is accepted —
    except in the variable ``follow`` (the scanned release), whose box keeps the width of the
    peak's bracket and moves with the peak, so that it never takes in a neighbouring peak.
    A start whose box holds no feasible point is solved in the full bounds. A throw whose
    phases are all closed forms and that has no release to scan (the dumbbells) has no such
    peaks: it is polished in the full bounds at once (from a guess far from the target its
    box held no feasible point, and proving that took IPOPT 6-9 ms of a 3 ms solve).
    """
    lb, ub, setting = ctx.lb, ctx.ub, ctx.setting
    if box is not None and warm is None and windowed(ctx.problem, nlp):
        w0, run = _window_polish(ctx, nlp, w0, label, box)
        if run is not None:
            return run
    z0 = np.clip(w0[: nlp.nz] * setting.scales, lb, ub)  # a predicted warm start may overshoot a bound
    w0 = np.concatenate([z0 / setting.scales, w0[nlp.nz:]])
    width = np.where(np.isfinite(ub - lb), TRUST_REGION * (ub - lb), TRUST_REGION * np.maximum(np.abs(z0), 1.0))
    if box is None and not nlp.graph.transcribed and ctx.problem.release_variable is None:
        width = np.full(len(z0), np.inf)
    low, high = z0 - width, z0 + width
    if box is not None:  # a given box where it is finite, the default elsewhere
        low = np.where(np.isfinite(box[0]), box[0], low)
        high = np.where(np.isfinite(box[1]), box[1], high)
    current: RawResult | None = None
    stalled: RawResult | None = None  # the first run, when it stopped short of IPOPT's tolerance near a KKT point
    iterations = 0
    on_edge = np.zeros(len(z0), dtype=bool)
    boxed = _launch_durations(ctx, nlp)
    dbox = _duration_box(w0[nlp.nz:nlp.nz + nlp.nD], boxed)
    for _ in range(TRUST_STEPS):
        blb, bub = np.maximum(lb, low), np.minimum(ub, high)
        run = ctx.solve(nlp, blb, bub, w0, warm=warm, start=label, durations=dbox)
        warm = None
        iterations += run.iterations
        if not run.success:
            if current is None and run.stalled:
                edge = 1e-9 * np.maximum(1.0, np.abs(run.z))
                inside = not np.any(((run.z - blb <= edge) & (blb > lb)) | ((bub - run.z <= edge) & (bub < ub)))
                stalled = run if inside else None
            if current is not None and on_edge.any():  # the last optimum was only the box's
                current = _beyond_box(ctx, nlp, current)
                iterations += current.iterations
            break
        if current is not None and ctx.sign * run.objective >= ctx.sign * current.objective:
            break
        current = run
        edge = 1e-9 * np.maximum(1.0, np.abs(run.z))
        on_edge = ((run.z - blb <= edge) & (blb > lb)) | ((bub - run.z <= edge) & (bub < ub))
        d_edge = boxed & ((run.durations - dbox[0] <= 1e-9 * run.durations) |
                          (dbox[1] - run.durations <= 1e-9 * run.durations))
        dbox = _duration_box(run.durations, boxed)  # recentred on the new point
        if not (on_edge.any() or d_edge.any()):
            break
        half = np.where(np.isfinite(high - low), high - low, np.inf)  # twice as wide, centred on the new point
        basin = None
        if follow is not None:  # the release's bracket moves with the peak, as wide as it was
            half[follow] = 0.5 * (high[follow] - low[follow])
            if on_edge[follow]:  # the optimum moves along the peak: the bracket takes in its basin
                basin = _peak_basin(ctx, nlp, run.z, follow)
        low, high = run.z - half, run.z + half
        if basin is not None:
            low[follow], high[follow] = min(low[follow], basin[0]), max(high[follow], basin[1])
        w0 = run.w
    if current is None:  # no feasible point near the start: the full bounds
        current = ctx.solve(nlp, lb, ub, w0, start=label + ", unboxed")
        iterations += current.iterations
        if not current.success and stalled is not None and not (
            current.stalled and ctx.sign * current.objective < ctx.sign * stalled.objective
        ):
            current = stalled
    current.iterations = iterations
    return current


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


#: The end of the label of a run on a release window.
WINDOW_LABEL = ", release window"


def _window_polish(ctx: _Context, nlp: DesignNLP, w0, label: str, box) -> tuple[np.ndarray, RawResult | None]:
    """IPOPT on the release window of ``nlp`` within the scanned peak's bracket ``box``: the
    launch simulated by CVODES (the verification's tolerance) to the start's release, and
    the NLP integrating only from there to its release time; the run stands for one of
    ``nlp`` (same variables and multipliers).

    Returns the start (its flight time the closed-form landing of the simulated throw: the
    start needs no simulation of its own) and the run, which is None when the start cannot
    be simulated, IPOPT fails or the optimum lies on the bracket's edge (the peak moves on:
    :func:`_polish` follows it on the whole launch)."""
    problem, setting = ctx.problem, ctx.setting
    lo, hi = np.maximum(ctx.lb, box[0]), np.minimum(ctx.ub, box[1])
    z = np.clip(w0[: nlp.nz] * setting.scales, lo, hi)
    P = problem.inputs(z)
    flight = problem.definition.phases[-1]
    try:
        validate(problem.definition, P)
        t, X = run_phases(problem.definition, P, VERIFY_INTEGRATOR, upto=1)[0]
        landing = float(np.asarray(flight.exact_landing(flight.start(X[-1], P), P)[0]).ravel()[0])
    except (SimulationError, InvalidThrow):
        return w0, None
    if not (math.isfinite(landing) and landing > 0):
        return w0, None
    w0 = np.concatenate([z / setting.scales, [landing], np.zeros(nlp.n_epigraph)])
    window = ctx.window_nlp(nlp)
    window.anchor = np.concatenate([[t[-1]], X[-1]])
    run = ctx.solve(window, lo, hi, w0, start=f"{label}{WINDOW_LABEL}")
    edge = 1e-9 * np.maximum(1.0, np.abs(run.z))
    if not run.success or np.any(((run.z - lo <= edge) & (lo > ctx.lb)) | ((hi - run.z <= edge) & (hi < ctx.ub))):
        return w0, None
    return w0, run


#: A polish keeps each launch phase's free duration within this fraction of where its box is
#: centred (moved with the trust region): an NLP event is a boundary condition only, and
#: unboxed, IPOPT may end a phase at a later crossing of its event than the first (the HCW
#: once stayed on the ground through its lift-off, 2.9 s instead of 1.2 s, for a throw of 192
#: that no simulation makes). A real optimum's durations move little within the trust region.
DURATION_BOX = 0.25


def _launch_durations(ctx: _Context, nlp: DesignNLP) -> np.ndarray:
    """Which of the NLP's free durations are launch phases' (the flight's is not boxed)."""
    last = len(ctx.problem.definition.phases) - 1
    return np.array([k != last for k in nlp.free], dtype=bool)


def _duration_box(durations: np.ndarray, boxed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the free durations around ``durations`` (DURATION_BOX where ``boxed``)."""
    d = np.asarray(durations, float)
    return np.where(boxed, d * (1 - DURATION_BOX), -np.inf), np.where(boxed, d * (1 + DURATION_BOX), np.inf)


def _beyond_box(ctx: _Context, nlp: DesignNLP, edge: RawResult) -> RawResult:
    """A trust region's optimum on its edge, when the wider box failed: IPOPT in the full
    bounds from there. If that fails too the edge point is no optimum and the run fails."""
    full = ctx.solve(nlp, ctx.lb, ctx.ub, edge.w, start=edge.start + ", unboxed")
    if full.success and ctx.sign * full.objective <= ctx.sign * edge.objective:
        return full
    failed = replace(edge, success=False, status=f"{full.status} (beyond the trust region at {edge.z})")
    failed.iterations = full.iterations
    return failed


def _bracket(z: np.ndarray, r: int, value: float, spacing: float):
    n = len(z)
    return (np.where(np.arange(n) == r, value - BRACKET * spacing, -np.inf),
            np.where(np.arange(n) == r, value + BRACKET * spacing, np.inf))


def _rescan(ctx: _Context, nlp: DesignNLP, run: RawResult) -> RawResult:
    """Once the other variables have moved, another peak of the release may be the higher
    one: scan again at the converged design and climb from a better peak, until the scan
    finds none (IPOPT alone follows the peak it started on)."""
    problem = ctx.problem
    r = problem.design.names.index(problem.release_variable)
    spacing = _scan_spacing(ctx, r)
    for _ in range(RESCANS):
        found = _scan_candidates(ctx, nlp, run.z, r, 1)
        if not found or abs(found[0][0] - run.z[r]) <= BRACKET * spacing:
            return run
        infeasible, primary, _ = found[0][1]
        if infeasible or primary >= ctx.sign * run.objective:  # no higher peak (only lower feasible ones)
            return run
        value = found[0][0]
        z = run.z.copy()
        z[r] = value
        target, w0 = _start_nlp(ctx, z)
        new = _polish(ctx, target, w0, run.start + ", rescanned",
                      _bracket(z, r, value, spacing), follow=r)
        new.iterations += run.iterations
        better = ctx.sign * new.objective < ctx.sign * run.objective - 1e-9 * max(1.0, abs(run.objective))
        if not (new.success and better):
            return run
        run = new
    return run


def _trust_region(z: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A small box around ``z``: a finer mesh moves the optimum by its discretization error."""
    width = np.where(np.isfinite(ub - lb), 1e-3 * (ub - lb), 1e-3 * np.maximum(np.abs(z), 1.0))
    width = np.maximum(width, 1e-3 * np.abs(z))
    return z - width, z + width


def _starts(ctx: _Context, warm: Solution | None) -> list[tuple]:
    """(label, NLP, initial variable vector, box or None, warm run or None) of every IPOPT run."""
    problem = ctx.problem
    names = list(problem.design.names)
    guess = np.clip(problem.guess, ctx.lb, ctx.ub)
    if warm is not None and warm.variables:
        z = np.array([warm.variables.get(n, g) for n, g in zip(names, guess)])
        branch = branch_at(problem.definition, problem.inputs(z))
        nlp = ctx.nlp(branch)
        w = np.asarray(warm.warm.get("w", []), dtype=float)
        if w.size == nlp.nw and _same_branch(warm.warm.get("branch"), branch):
            w = w.copy()  # the warm NLP's own variables: no simulation of the guess is needed
            w[: nlp.nz] = z / ctx.setting.scales
            if windowed(problem, nlp):  # the release window, bracketed around the warm release
                r = names.index(problem.release_variable)
                return [("warm", nlp, w, _bracket(z, r, z[r], _scan_spacing(ctx, r)), None)]
            return [("warm", nlp, w, None, _previous_run(warm, nlp))]
        branch, durations, runs = ctx.guess_run(z)
        nlp = ctx.nlp(branch)
        return [("warm", nlp, ctx.start_w(nlp, z, durations, runs), None, None)]
    r = names.index(problem.release_variable) if problem.release_variable in names and scannable(problem) else None
    count = ctx.options.starts
    # a trebuchet with more to choose than the release: sample many designs, scan the release
    # of each, and start IPOPT from the best `starts` of them (and from the few that climbed)
    explore = r is not None and len(names) > 1
    sampled = max(count * SAMPLES_PER_START, MIN_SAMPLES_PER_VARIABLE * (len(names) - 1)) if explore else count
    points = [guess]
    if sampled > 1:
        finite = np.isfinite(ctx.lb) & np.isfinite(ctx.ub)
        for h in halton(sampled - 1, len(names)):
            spread = np.where(finite, ctx.lb + h * (ctx.ub - ctx.lb), guess * (0.5 + h))
            points.append(np.where(np.isfinite(spread), spread, guess))
    out = []
    if sampled > count:
        ranked = []
        for k, z in enumerate(points):
            found = _scan_candidates(ctx, None, z, r, 1)
            if found:
                ranked.append((found[0][1], k))
        # the throw jumps where a start rule changes branch, and the best design often sits
        # just beside such an edge: the best samples are also moved onto each edge, both sides
        best = [points[k] for _, k in sorted(ranked)[:BOUNDARY_SAMPLES]]
        for z in _boundary_points(ctx, best, r):
            found = _scan_candidates(ctx, None, z, r, 1)
            if found:
                points.append(z)
                ranked.append((found[0][1], len(points) - 1))
        order = [k for _, k in sorted(ranked)]
        # the best few climb the landscape of the best release first (Nelder-Mead on the
        # scanned optimum of the other variables): IPOPT alone follows the peak it starts on,
        # and the best design often lies on another peak, at a corner of the bounds. IPOPT
        # then polishes the best distinct tops the climbs reached (the guess climbs first).
        climbed = _climbs(ctx, points, order, max(EXPLORED, count), r)
        span = np.where(np.isfinite(ctx.ub - ctx.lb), ctx.ub - ctx.lb, 1.0)
        tops: list[tuple[np.ndarray, tuple]] = []
        for z, rank in sorted(climbed, key=lambda zr: zr[1]):
            if all(np.max(np.abs(z - y) / span) > SAME_TOP for y, _ in tops):
                tops.append((z, rank))
        # IPOPT moves a top by what the scan and the climb leave (a release spacing, a climb's
        # last step): a top ranked below the best by more than SCAN_MARGIN cannot overtake it
        near = [z for z, rank in tops if _within_margin(rank, tops[0][1])] if tops else []
        points = near[: max(count, POLISHED)]
    labels = [f"top {k + 1}" for k in range(len(points))] if explore and points else \
        ["guess"] + [f"start {k + 1}" for k in range(1, len(points))]
    points = points or [guess]
    for k, (z, label) in enumerate(zip(points, labels)):
        if r is not None:
            spacing = _scan_spacing(ctx, r)
            for value, _ in _scan_candidates(ctx, None, z, r, SCAN_CANDIDATES if k == 0 else 1):
                zc = z.copy()
                zc[r] = value
                nlp = ctx.nlp(branch_at(problem.definition, problem.inputs(zc)))
                if windowed(problem, nlp):  # its release window simulates the start itself
                    w0 = ctx.start_w(nlp, zc)
                else:
                    nlp, w0 = _start_nlp(ctx, zc)
                out.append(
                    (
                        f"{label}, scan {names[r]}={value:.4g}",
                        nlp,
                        w0,
                        _bracket(z, r, value, spacing),
                        None,
                    )
                )
            if out and out[-1][0].split(",")[0] == label:
                continue
        nlp, w0 = _start_nlp(ctx, z)
        out.append((label, nlp, w0, None, None))
    return out


def _start_nlp(ctx: _Context, z: np.ndarray, dips: bool = True) -> tuple[DesignNLP, np.ndarray]:
    """The NLP of a start at the design ``z`` and its initial variables, read off a
    simulation of it; with ``dips``, the path constraints whose extreme lies inside a meshed
    phase of that simulation are held there exactly from the first solve (:func:`_start_dips`)."""
    branch, durations, runs = ctx.guess_run(z)
    held = _start_dips(ctx, z, runs) if dips else ()
    nlp = ctx.nlp(branch, dips=held)
    return nlp, ctx.start_w(nlp, z, durations, runs)


def _start_dips(ctx: _Context, z: np.ndarray, runs) -> tuple[tuple[int, int], ...]:
    """(constraint, phase) of every path constraint whose history, in a start's simulation
    ``runs``, has its extreme inside (not at either end of) a phase that the NLP meshes.

    Such an extreme (the taut sling's tension in the whip) falls between mesh points: on the
    mesh alone, IPOPT crawled along the near-active mesh points (60 + 165 iterations on the
    taut HCW design) to a point the verification then found broken between them, and the dip
    was held exactly only after that (43 more). Held from the start, the same optimum took
    23 + 33 iterations. A closed-form phase is not meshed: its extremes are exact already."""
    problem = ctx.problem
    definition = problem.definition
    if runs is None or not problem.design.path_constraints:
        return ()
    P = problem.inputs(z)
    closed = ctx.options.flight == "exact"
    states = {k: X for k, (_, X) in enumerate(runs)}
    out, held = [], set()
    for j, con in enumerate(problem.design.path_constraints):
        sign = -1.0 if con.op == ">=" else 1.0
        found = []
        for k, _, values, at in _history_samples(definition, con, states, P):
            meshed = not (closed and definition.phases[k].exact is not None)
            found.append((float(sign * values[at]), k, meshed and 0 < at < len(values) - 1))
        if found:
            _, k, inside = max(found)
            if inside and k not in held:
                out.append((j, k))
                held.add(k)
    return tuple(out)


#: Sampled designs (the best by their scanned release) that climb by Nelder-Mead before IPOPT,
#: besides the guess, at least; the distinct tops they reach that IPOPT polishes (at most
#: ``max(starts, POLISHED)``); tops closer than SAME_TOP (a fraction of each variable's range)
#: are one. After EXPLORED climbs, the climbs stop once PATIENCE of them in a row reached no
#: better top (the samples climb best first).
EXPLORED, POLISHED, SAME_TOP, PATIENCE = 3, 2, 1e-2, 3


def _climbs(ctx: _Context, points: list[np.ndarray], order: list[int], count: int,
            r: int) -> list[tuple[np.ndarray, tuple]]:
    """The climbs (:func:`_climb`) of the guess ``points[0]`` and then of up to ``count``
    sampled designs, and their tops.

    The next start is, among the best ranked samples (a CANDIDATES fraction of ``order``, best
    first; distances in each variable's range, the release aside), in turn the best ranked
    one apart from every start so far (the best sits beside a start rule's edge, next to
    other good samples: HCW) and the one farthest from every start and top so far (the climbs
    spread over the landscape's basins instead of falling into the best ranked one again and
    again: M1's samples rank best around short slings, its optimum lies at the longest).
    After EXPLORED climbs besides the guess, they stop once PATIENCE in a row reached no top
    better than the best by more than SCAN_MARGIN."""
    lb, ub = ctx.lb, ctx.ub
    span = np.where(np.isfinite(ub - lb), ub - lb, 1.0)
    others = np.arange(len(span)) != r
    pool = [k for k in order if k != 0][: max(count + 1, int(math.ceil(CANDIDATES * len(order))))]
    seen: list[np.ndarray] = []  # the starts and tops so far

    def distance(k: int) -> float:
        return min(float(np.max(np.abs(points[k] - y)[others] / span[others])) for y in seen)

    climbed: list[tuple[np.ndarray, tuple]] = []
    stale, k, started = 0, 0, [0]
    while True:
        z, rank = _climb(ctx, points[k], r)
        best = min((rk for _, rk in climbed), default=None)
        stale = 0 if best is None or rank < best and not _within_margin(rank, best) else stale + 1
        climbed.append((z, rank))
        seen += [points[k], z]
        if k in pool:
            pool.remove(k)
        if not pool or len(climbed) > count or len(climbed) > EXPLORED and stale >= PATIENCE:
            return climbed
        if len(climbed) % 2:  # the best ranked apart from every start so far ...
            apart = [j for j in pool if min(np.max(np.abs(points[j] - points[i])[others] / span[others])
                                            for i in started) > DISTINCT]
            k = apart[0] if apart else pool[0]
        else:  # ... and the farthest from every start and top so far, in turn
            k = max(pool, key=distance)
        started.append(k)


#: The fraction of the ranked samples, best first, that the climbs start from; the starts are
#: in turn the best of them farther than DISTINCT (in each variable's range, the largest) from
#: every start so far, and the farthest from every start and top so far.
CANDIDATES, DISTINCT = 0.25, 0.15


def _within_margin(rank: tuple, best: tuple) -> bool:
    """Whether a scan's rank (infeasible?, primary, merit) is as feasible as ``best`` and its
    primary rank within SCAN_MARGIN of it (relative)."""
    return rank[0] == best[0] and rank[1] - best[1] <= SCAN_MARGIN * max(abs(best[1]), 1e-12)


#: The climb (Nelder-Mead): first step (fraction of each variable's range), last size, scans at most.
#: A climb only has to reach its peak's top to within what IPOPT's trust region takes in
#: (TRUST_REGION, 5 % of each range): ending at 5e-3 of the range instead of 2e-4 halved the HCW
#: designs and the M1 design, at 2e-2 M1 takes another 15 % less (same optima, for 1 to 24 starts).
CLIMB_STEP, CLIMB_MIN_STEP, CLIMB_EVALUATIONS = 0.05, 2e-2, 120


#: Best samples moved onto each edge of the start rules' branches, and how far beside the edge
#: (a fraction of the moved variable's range).
BOUNDARY_SAMPLES, BOUNDARY_OFFSET = 8, 2e-3


def _boundary_points(ctx: _Context, points: list[np.ndarray], r: int) -> list[np.ndarray]:
    """The designs ``points`` moved onto every edge of the start rules' branches (where a
    condition's margin is zero) along the variable that moves the margin most, then just
    beside it on both sides (the release ``r`` is scanned, not moved)."""
    problem = ctx.problem
    definition = problem.definition
    if definition.conditions.numel_out() == 0 or not points:
        return []
    P = definition.P
    margins = definition.conditions(P)
    fn = ca.Function("margins", [P], [margins, ca.jacobian(margins, P)[:, len(problem.named) :]])
    lb, ub = ctx.lb, ctx.ub
    span = np.where(np.isfinite(ub - lb), ub - lb, 1.0)
    out = []
    for z0 in points:
        for i in range(margins.numel()):
            z = np.asarray(z0, float).copy()
            m, J = (np.asarray(a) for a in fn(problem.inputs(z)))
            scaled = np.abs(J[i]) * span
            scaled[r] = 0
            if not np.any(scaled > 0):
                continue
            j = int(np.argmax(scaled))
            for _ in range(30):  # Newton along z_j onto the edge
                m, J = (np.asarray(a) for a in fn(problem.inputs(z)))
                if J[i, j] == 0 or not np.isfinite(m[i, 0]):
                    break
                z[j] = np.clip(z[j] - m[i, 0] / J[i, j], lb[j], ub[j])
                if abs(m[i, 0]) <= 1e-12 * max(1.0, abs(J[i, j]) * span[j]):
                    break
            for side in (1.0, -1.0):
                beside = z.copy()
                beside[j] = np.clip(z[j] + side * np.sign(J[i, j]) * BOUNDARY_OFFSET * span[j], lb[j], ub[j])
                out.append(beside)
    return out


def _climb(ctx: _Context, z0: np.ndarray, r: int) -> tuple[np.ndarray, tuple]:
    """A Nelder-Mead search over the design variables other than the release ``r``, on the
    best release the scan finds for each design, ranked as the scan ranks (feasible before
    infeasible, then the objective): it uses only comparisons, and follows ridges (a taut
    sling's boundary) that a coordinate search stalls on. Returns the best design found, with
    its scanned release, and its rank."""
    lb, ub = ctx.lb, ctx.ub
    others = [i for i in range(len(z0)) if i != r]
    span = np.where(np.isfinite(ub - lb), ub - lb, np.maximum(np.abs(z0), 1.0))[others]
    low, high = lb[others], ub[others]
    cache: dict[tuple, tuple] = {}

    def rank(y: np.ndarray):
        y = np.clip(y, low, high)
        key = tuple(np.round(y, 12))
        if key not in cache:
            z = np.asarray(z0, float).copy()
            z[others] = y
            found = _scan_candidates(ctx, None, z, r, 1)
            cache[key] = (found[0][1], found[0][0]) if found else ((True, math.inf, math.inf), z0[r])
        return cache[key][0]

    start = np.clip(np.asarray(z0, float)[others], low, high)
    simplex = [start] + [
        np.clip(
            start
            + CLIMB_STEP * span[i] * np.eye(len(others))[i] * (1 if start[i] + CLIMB_STEP * span[i] <= high[i] else -1),
            low,
            high,
        )
        for i in range(len(others))
    ]
    ranks = [rank(y) for y in simplex]
    for _ in range(CLIMB_EVALUATIONS):
        order = sorted(range(len(simplex)), key=lambda k: ranks[k])
        simplex, ranks = [simplex[k] for k in order], [ranks[k] for k in order]
        size = max(np.max(np.abs((y - simplex[0]) / span)) for y in simplex[1:])
        if size < CLIMB_MIN_STEP or len(cache) >= CLIMB_EVALUATIONS:
            break
        centre = np.mean(simplex[:-1], axis=0)
        reflected = centre + (centre - simplex[-1])
        r_rank = rank(reflected)
        if r_rank < ranks[0]:
            expanded = centre + 2 * (centre - simplex[-1])
            e_rank = rank(expanded)
            simplex[-1], ranks[-1] = (expanded, e_rank) if e_rank < r_rank else (reflected, r_rank)
        elif r_rank < ranks[-2]:
            simplex[-1], ranks[-1] = reflected, r_rank
        else:
            inner = (
                centre + 0.5 * (simplex[-1] - centre) if not r_rank < ranks[-1] else centre + 0.5 * (reflected - centre)
            )
            i_rank = rank(inner)
            if i_rank < min(ranks[-1], r_rank):
                simplex[-1], ranks[-1] = inner, i_rank
            else:  # shrink towards the best
                simplex = [simplex[0]] + [simplex[0] + 0.5 * (y - simplex[0]) for y in simplex[1:]]
                ranks = [ranks[0]] + [rank(y) for y in simplex[1:]]
    k = int(min(range(len(simplex)), key=lambda k: ranks[k]))
    best = np.clip(simplex[k], low, high)
    z = np.asarray(z0, float).copy()
    z[others] = best
    z[r] = cache[tuple(np.round(best, 12))][1]
    return z, ranks[k]


def _scan_candidates(ctx: _Context, nlp: DesignNLP | None, z, r: int, count: int):
    """The best local optima of the release scan at the design ``z``: (value, rank) pairs.

    A first scan over the bounds finds the peaks; a second, finer one around each of the
    best ``count`` reads its top to a tenth of the first's spacing (a climb compares designs
    by these tops)."""
    # the scan sets the release itself: a design is the other variables
    key = (tuple(np.delete(np.asarray(z, float), r)), r, count, ctx.backoffs) if nlp is None else None
    if key in ctx.scans:  # a climb starts at a sampled design, a start at a climb's top: scanned already
        return list(ctx.scans[key])
    found = _scanned_candidates(ctx, nlp, z, r, count)
    if key is not None:
        ctx.scans[key] = tuple(found)
    return found


def _scanned_candidates(ctx: _Context, nlp: DesignNLP | None, z, r: int, count: int):
    """:func:`_scan_candidates`, scanned."""
    scanned = _release_scan(ctx, nlp, z, r)
    if scanned is None:
        return []
    nlp, launch, scan, merit, feasible, primary = scanned
    lo, hi = _scan_bounds(ctx, r)
    event = ctx.problem.definition.phases[-2].end != "time"
    samples = min(ctx.options.scan, EVENT_LEVELS) if event else ctx.options.scan
    picks = local_optima(merit, count)
    if not picks:
        return []
    found = [(float(scan.values[k]), (not feasible[k], float(primary[k]), float(merit[k]))) for k in picks]
    if event and len(scan.values) > 1:  # the top of each peak, between the first scan's levels
        spacing = (hi - lo) / (samples - 1)
        tops = np.concatenate([np.linspace(v - spacing, v + spacing, 2 * PEAK_LEVELS + 1) for v, _ in found])
        tops = tops[(tops >= lo) & (tops <= hi)]
        try:
            fine = scan_at(launch, tops)
        except SimulationError:
            fine = None
        if fine is not None:
            fmerit, ffeasible, fprimary = _scan_merit(ctx, nlp, z, r, fine)
            for i, (v, rank) in enumerate(found):
                near = np.nonzero(np.abs(fine.values - v) <= spacing * (1 + 1e-9))[0]
                near = near[np.isfinite(fmerit[near])]
                if near.size:
                    k = near[np.argmin(fmerit[near])]
                    candidate = (not ffeasible[k], float(fprimary[k]), float(fmerit[k]))
                    if candidate <= rank:
                        found[i] = (float(fine.values[k]), candidate)
    best = min(rank for _, rank in found)
    found = [
        (v, rank)
        for v, rank in found
        if rank[0] == best[0] and rank[1] - best[1] <= SCAN_MARGIN * max(abs(best[1]), 1e-12)
    ]
    # the rank of a pick: feasible ones by objective, before infeasible ones by violation, then
    # by the scan's merit (the constraints' margin where the objective ignores the release)
    return sorted(found, key=lambda vr: vr[1])


#: Levels either side of a scanned peak, within one first-scan spacing, of the second scan.
PEAK_LEVELS = 5


def _scan_bounds(ctx: _Context, r: int) -> tuple[float, float]:
    """The range of releases a scan covers (a release time strictly after 0)."""
    lo, hi = ctx.lb[r], ctx.ub[r]
    return (max(lo, 1e-9) if ctx.problem.release_variable == "t_release" else lo), hi


def _release_scan(ctx: _Context, nlp: DesignNLP | None, z, r: int):
    """The first release scan at the design ``z`` over the release's bounds: (NLP, launch,
    scan, merit, feasible, primary) (see :func:`_scan_merit`), or None when the bounds are not
    finite or the launch fails."""
    ctx.check()
    problem = ctx.problem
    lo, hi = _scan_bounds(ctx, r)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return None
    event = problem.definition.phases[-2].end != "time"
    samples = min(ctx.options.scan, EVENT_LEVELS) if event else ctx.options.scan
    try:
        launch = scan_launch(problem, z, lo, hi, samples)
        scan = scan_at(launch, release_grid(launch, lo, hi, samples))
    except (SimulationError, InvalidThrow):
        return None
    if nlp is None:
        nlp = ctx.nlp(branch_at(problem.definition, problem.inputs(z)))
    merit, feasible, primary = _scan_merit(ctx, nlp, z, r, scan)
    return nlp, launch, scan, merit, feasible, primary


def _peak_basin(ctx: _Context, nlp: DesignNLP, z, r: int) -> tuple[float, float] | None:
    """The releases of the peak that the release of ``z`` sits on, at the design ``z``, from
    valley to valley of the scan's merit (descended from the sample nearest to it, then widened
    while the merit rises; None when the scan fails there). The other variables move the peak:
    a bracket widened to its basin follows it without crawling and without taking in another."""
    scanned = _release_scan(ctx, nlp, z, r)
    if scanned is None:
        return None
    values, merit = np.asarray(scanned[2].values), np.asarray(scanned[3], dtype=float)
    finite = np.isfinite(merit)
    distance = np.where(finite, np.abs(values - z[r]), np.inf)
    k = int(np.argmin(distance))  # an optimum on a constraint sits beside the infeasible samples
    if not distance[k] <= BRACKET * _scan_spacing(ctx, r):
        return None
    while True:
        nbrs = [j for j in (k - 1, k + 1) if 0 <= j < len(merit) and finite[j] and merit[j] < merit[k]]
        if not nbrs:
            break
        k = min(nbrs, key=lambda j: merit[j])
    left = right = k
    while left > 0 and finite[left - 1] and merit[left - 1] >= merit[left]:
        left -= 1
    while right < len(merit) - 1 and finite[right + 1] and merit[right + 1] >= merit[right]:
        right += 1
    return float(values[left]), float(values[right])


def _scan_spacing(ctx: _Context, r: int) -> float:
    """How finely the scan resolves the release ``r``: its samples' spacing (a release time),
    or that of the second scan around a peak (an event's level)."""
    width = ctx.ub[r] - ctx.lb[r]
    if ctx.problem.definition.phases[-2].end == "time":
        return width / ctx.options.scan
    return width / (min(ctx.options.scan, EVENT_LEVELS) - 1) / PEAK_LEVELS


def _scan_merit(ctx: _Context, nlp: DesignNLP, z, r: int, scan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The merit of every scanned release (smaller is better: the signed objective where the
    design is feasible, the violation elsewhere, inf where it does not land; where the
    objective ignores the release, the constraints' least margin, negated, picks it), its
    feasibility, and its primary rank: the signed objective where feasible, the violation
    elsewhere (what designs are compared by: the margin only breaks ties)."""
    problem = ctx.problem
    n = len(scan.values)
    q = scan.quantities
    Q = np.vstack([q[name] for name in nlp.quantity_names])
    Z = np.repeat(np.asarray(z, float)[:, None], n, axis=1)
    Z[r] = scan.values
    T = np.repeat(ctx.setting.theta[:, None], n, axis=1)
    f, g = mapped(nlp.criteria, n)(Q, Z, T)
    f, g = np.asarray(f).ravel(), np.asarray(g).reshape(-1, n)
    lbg, ubg = np.array(nlp.lbg_user)[:, None], np.array(nlp.ubg_user)[:, None]
    viol = np.sum(np.maximum(0, g - ubg) + np.maximum(0, lbg - g), axis=0) if g.size else np.zeros(n)
    margin = np.min(np.minimum(ubg - g, g - lbg), axis=0) if g.size else np.zeros(n)
    paths = problem.design.path_constraints
    if paths:
        bounds = np.asarray(mapped(nlp.path_bounds, n)(Q, Z, T)).reshape(-1, n)
        for i, con in enumerate(paths):
            over = [q.get(f"{con.quantity}@{phase}") for phase in con.phases]
            over = [v for v in over if v is not None]
            if over:  # the extreme over the constraint's own phases
                extreme = np.max(over, axis=0) if con.op == "<=" else np.min(over, axis=0)
            else:
                extreme = q.get(con.quantity, np.full(n, np.nan))
            gap = extreme - bounds[i] if con.op == ">=" else bounds[i] - extreme
            viol = viol + np.maximum(0, -np.nan_to_num(gap, nan=np.inf))
    lands = np.isfinite(q["flight_time"]) & np.isfinite(f)
    feasible = lands & (viol <= 1e-9)
    primary = np.where(feasible, ctx.sign * f, np.where(lands, viol, np.inf))
    if feasible.any():
        merit = np.where(feasible, ctx.sign * f, np.inf)
        if np.ptp(merit[feasible]) <= 1e-12 * max(1.0, np.abs(merit[feasible]).max()):
            merit = np.where(feasible, -margin, np.inf)  # the objective ignores the release
    else:
        merit = np.where(lands, viol, np.inf)
    return merit, feasible, primary


def _verify(ctx: _Context, nlp: DesignNLP, run: RawResult, histories: bool = True,
            options: SolverOptions | None = None) -> _Verified:
    verified = _resimulate(ctx, nlp, run, histories)
    ctx.verified = (nlp, run, verified, options or nlp.options)
    return verified


def _resimulate(ctx: _Context, nlp: DesignNLP, run: RawResult, histories: bool = True) -> _Verified:
    problem = ctx.problem
    design = problem.design
    P = problem.inputs(run.z)
    try:  # the NLP's flight time only sizes the first window: the landing is found independently
        traj = simulate(
            problem.definition,
            VERIFY_INTEGRATOR,
            flight_time=run.flight_time,
            histories=histories,
            inputs=P,
            refine_extremes=bool(design.path_constraints),
        )
    except (SimulationError, InvalidThrow, ValueError) as err:
        return _Verified(
            None, {}, {}, math.inf, math.nan, np.full(nlp.n_user, np.nan), message=f"re-simulation failed: {err}"
        )
    q = dict(traj.values)
    used = set(design.quantities_used(nlp.quantity_names)) | {"range", "flight_time"}
    deviation = {k: abs(run.quantities[k] - q[k]) for k in nlp.quantity_names if k in used}
    worst = max((d / max(1.0, abs(q[k])) for k, d in deviation.items()), default=0.0)
    qv = np.array([q[k] for k in nlp.quantity_names])
    f, g = numeric(nlp.criteria).values(qv, run.z, ctx.setting.theta)
    path_violation = 0.0
    gaps = np.zeros(len(design.path_constraints))
    phases, interior = {}, {}
    if design.path_constraints:
        bounds = numeric(nlp.path_bounds).values(qv, run.z, ctx.setting.theta)[0]
        for i, con in enumerate(design.path_constraints):
            extreme, magnitude, phases[i], interior[i] = _phase_extreme(problem, traj, P, con)
            q[f"{con.quantity} over {'/'.join(con.phases)}"] = extreme
            gap = extreme - bounds[i] if con.op == ">=" else bounds[i] - extreme
            gaps[i] = max(0.0, -gap) if math.isfinite(gap) else math.inf
            # relative to the history's own size (a tension of a thousand newtons, a height)
            path_violation = max(path_violation, -gap / max(1.0, abs(bounds[i]), magnitude))
    return _Verified(
        traj,
        q,
        deviation,
        worst,
        float(f[0]),
        g,
        path_violation,
        path_gaps=gaps,
        extreme_phase=phases,
        interior=interior,
    )


def _history_samples(definition, con, states: dict, P):
    """(phase, its states, the path constraint's history on them, the sample of its extreme)
    for every phase the constraint ``con`` covers that ``states`` (phase -> sampled states,
    one row per sample) holds with two samples or more."""
    sign = -1.0 if con.op == ">=" else 1.0
    for k, ph in enumerate(definition.phases):
        X = states.get(k)
        if ph.name not in con.phases or con.history not in ph.histories or X is None or X.shape[0] < 2:
            continue
        values = np.asarray(mapped(ph.histories[con.history], X.shape[0])(X.T, P)).ravel()
        yield k, X, values, int(np.argmax(sign * values))


def _phase_extreme(problem: DesignProblem, traj: Trajectory, P, con) -> tuple[float, float, int | None, bool]:
    """The extreme a path constraint bounds over its phases, refined between the samples; the
    largest magnitude of the history there (its scale); the phase of the extreme and whether
    it lies inside that phase (not at its first or last sample)."""
    from ..simulate.run import _refined_extreme, propagator

    definition = problem.definition
    sign = -1.0 if con.op == ">=" else 1.0
    found, magnitude = [], 0.0
    states = {k: np.hstack([phase.q, phase.qdot]) for k, phase in enumerate(traj.phases)}
    for k, X, values, at in _history_samples(definition, con, states, P):
        ph = definition.phases[k]
        magnitude = max(magnitude, float(np.max(np.abs(values))))
        prop = propagator(ph.ode, VERIFY_INTEGRATOR)
        extreme = _refined_extreme(prop, ph.histories[con.history], P, traj.phases[k].t, X, values, sign,
                                   prop.stiff(X[0], P))
        found.append((sign * extreme, extreme, k, 0 < at < len(values) - 1))
    if not found:
        return math.nan, magnitude, None, False
    _, extreme, k, inside = max(found)
    return extreme, magnitude, k, inside


def _constraint_reports(ctx: _Context, lhs: np.ndarray, multipliers: np.ndarray, rhs: list[float]):
    reports = []
    for i, con in enumerate(ctx.problem.design.constraints):
        value = float(lhs[i]) + rhs[i]
        scale = max(1.0, abs(rhs[i]))
        active = con.op == "==" or abs(float(lhs[i])) <= ACTIVE_TOL * scale
        reports.append(ConstraintReport(con.text, value, rhs[i], con.op, bool(active), float(multipliers[i])))
    return tuple(reports)


def _path_reports(ctx: _Context, nlp: DesignNLP, run: RawResult, q: dict) -> tuple:
    reports = []
    design = ctx.problem.design
    if not design.path_constraints:
        return ()
    qv = np.array([q.get(k, run.quantities.get(k, math.nan)) for k in nlp.quantity_names])
    bounds = np.asarray(nlp.path_bounds(qv, run.z, ctx.setting.theta)).ravel()
    for i, con in enumerate(design.path_constraints):
        value = q.get(f"{con.quantity} over {'/'.join(con.phases)}", math.nan)
        active = math.isfinite(value) and abs(value - bounds[i]) <= 1e-4 * max(1.0, abs(bounds[i]))
        reports.append(ConstraintReport(con.text, value, float(bounds[i]), con.op, bool(active), math.nan))
    return tuple(reports)


def _rhs_values(ctx: _Context, nlp: DesignNLP, run: RawResult, q) -> list[float]:
    """Numeric right sides of the constraints at the design (for the report)."""
    qv = np.array([q.get(k, run.quantities.get(k, math.nan)) for k in nlp.quantity_names])
    return [float(v) for v in numeric(nlp.sides).values(qv, run.z, ctx.setting.theta)[1]]


def _branch_record(branch: Branch | None) -> dict:
    """A branch as JSON-ready data (kept with a solution for warm starts)."""
    if branch is None:
        return {}
    return {"active": [bool(a) for a in branch.active], "signs": [int(s) for s in branch.signs]}


def _same_branch(record, branch: Branch) -> bool:
    """Whether a stored branch record is ``branch`` (a record without one is)."""
    if not record:
        return True
    return [bool(a) for a in record.get("active", [])] == list(branch.active) and [
        int(s) for s in record.get("signs", [])
    ] == list(branch.signs)


def _warm_record(best: RawResult, options: SolverOptions) -> dict:
    return {
        "w": best.w,
        "durations": best.durations,
        "flight_time": best.flight_time,
        "lam_g": best.lam_g,
        "lam_x": best.lam_x,
        "fscale": best.fscale,
        "mesh": {"steps": options.steps, "intervals": options.intervals},
        "branch": _branch_record(best.branch),
    }


def _report(
    ctx: _Context, nlp: DesignNLP, best: RawResult, verified: _Verified, solve_time, iterations, starts, options
) -> Solution:
    q = verified.quantities or best.quantities
    rhs = _rhs_values(ctx, nlp, best, q)
    lhs = verified.lhs if verified.trajectory is not None else best.lhs
    point = _constraint_reports(ctx, lhs, best.multipliers, rhs)
    constraints = point + _path_reports(ctx, nlp, best, q)
    # a path constraint's violation is relative to its history's size (the verification's)
    worst_violation = max((c.violation / max(1.0, abs(c.rhs)) for c in point if math.isfinite(c.lhs)), default=0.0)
    worst_violation = max(worst_violation, verified.path_violation)
    # a run that stopped short of IPOPT's tolerance says how far it got
    short = "" if best.success else f"IPOPT stopped short of tol {options.tol:g} ({best.status}) at a point " \
                                    f"meeting the KKT conditions to {best.kkt:.1e}; "
    if verified.trajectory is None:
        status = "failed"
        message = (short + "the design" if short else "IPOPT converged but the design") + \
            f" could not be verified ({verified.message})"
    elif verified.worst > options.verify_tol * 10 or worst_violation > FEASIBILITY_TOL:
        status = "failed"
        message = short + (
            f"verification failed: the re-simulation deviates by {verified.worst:.2e} (relative) and breaks "
            f"the constraints by {worst_violation:.2e}"
        )
    else:
        status = "optimal"
        message = short + f"verified: the CVODES re-simulation agrees to {verified.worst:.1e} (relative)"
    return Solution(
        status=status,
        message=message,
        objective=verified.objective if verified.trajectory is not None else best.objective,
        variables=dict(zip(ctx.problem.design.names, map(float, best.z))),
        quantities={k: float(v) for k, v in q.items()},
        verification=verified.deviation,
        constraints=constraints,
        iterations=iterations,
        ipopt_status=best.status,
        setup_time=ctx.setup_time,
        solve_time=solve_time - ctx.setup_time,
        transcription=_describe(options, ctx.problem.definition, best.start.endswith(WINDOW_LABEL)),
        starts=starts,
        trajectory=verified.trajectory,
        warm=_warm_record(best, options),
        parameters=dict(zip(ctx.problem.named, map(float, ctx.setting.theta))),
        resimulated=verified.trajectory is not None,
    )


def _no_solution(ctx: _Context, nlp: DesignNLP, runs, starts, t0, iterations, seeds: bool = True) -> Solution:
    """Tell an unreachable target from a solver failure (elastic NLP), with the best values.

    The elastic NLP starts from the failed run closest to feasible; when that cannot reach
    zero violation it also starts from every start of the global search (scanned releases,
    climbed designs: ranked by their violation when none is feasible), each in its release
    bracket, on the same mesh (``seeds``), and the least violation wins: the best achievable
    values are then the global search's, not the nearest local optimum's."""
    problem = ctx.problem
    names = problem.design.names
    seed = min(runs, key=lambda r: r.max_violation) if runs else None
    named = dict(zip(problem.named, map(float, ctx.setting.theta)))

    def plain(status, message, best, verified=None, cons=()) -> Solution:
        return Solution(
            status,
            message,
            math.nan,
            dict(zip(names, map(float, best.z))),
            verified.quantities if verified and verified.quantities else best.quantities,
            verified.deviation if verified else {},
            cons,
            iterations,
            best.status,
            ctx.setup_time,
            time.perf_counter() - t0 - ctx.setup_time,
            _describe(nlp.options, ctx.problem.definition),
            len(runs) + 1,
            verified.trajectory if verified else None,
            {"w": best.w, "durations": best.durations, "flight_time": best.flight_time},
            named,
            resimulated=bool(verified and verified.trajectory is not None),
        )

    if nlp.n_user == 0:  # nothing the design must reach: the solver itself failed
        return plain("failed", f"IPOPT failed ({_reached(seed)}) from every start", seed)
    w0 = seed.w if seed is not None else starts[0][2]
    elastic = _elastic(ctx, nlp, ctx.lb, ctx.ub, w0)
    iterations += elastic.iterations
    if seeds and not _elastic_reached(nlp, elastic):
        for _, other, w_start, box, _ in starts:
            if other.options != nlp.options or other.n_user != nlp.n_user:
                continue
            lo, hi = (ctx.lb, ctx.ub) if box is None else (np.maximum(ctx.lb, box[0]), np.minimum(ctx.ub, box[1]))
            found = _elastic(ctx, other, lo, hi, w_start)
            iterations += found.iterations
            if found.success and (not elastic.success or found.max_violation < elastic.max_violation):
                nlp, elastic = other, found
    if _elastic_reached(nlp, elastic):
        retry = ctx.solve(nlp, ctx.lb, ctx.ub, elastic.w, start="from the elastic solution")
        iterations += retry.iterations
        if retry.success:
            verified = _verify(ctx, nlp, retry)
            return _report(ctx, nlp, retry, verified, time.perf_counter() - t0, iterations, len(runs) + 2, nlp.options)
        best = retry
        message = f"IPOPT failed ({_reached(retry)}) although the constraints can be met"
        return plain(
            "failed",
            message,
            best,
            cons=_constraint_reports(ctx, best.lhs, np.zeros(nlp.n_user), _rhs_values(ctx, nlp, best, best.quantities)),
        )
    if elastic.success:
        verified = _verify(ctx, nlp, elastic)
        if verified.path_violation > FEASIBILITY_TOL and ctx.elastic_backoffs < BACKOFFS and verified.trajectory:
            ctx.elastic_backoffs += 1  # a path constraint broken between mesh points: hold it further inside
            ctx.back_off(verified.path_gaps)
            return _no_solution(ctx, nlp, [elastic], starts, t0, iterations, seeds=False)
        q = verified.quantities or elastic.quantities
        rhs = _rhs_values(ctx, nlp, elastic, q)
        lhs = verified.lhs if verified.trajectory is not None else elastic.lhs
        cons = _constraint_reports(ctx, lhs, np.zeros(nlp.n_user), rhs)
        # a miss is proven only where the mesh's error there is smaller than the miss itself
        unresolved = [c.text for i, c in enumerate(cons) if verified.trajectory is not None
                      and c.violation > FEASIBILITY_TOL * max(1, abs(c.rhs))
                      and not abs(float(elastic.lhs[i]) - float(verified.lhs[i])) < c.violation]
        if unresolved:
            return plain("failed", f"{'; '.join(unresolved)} looks out of reach, but the NLP's mesh does not resolve "
                         "the throw at the closest design it found (the CVODES re-simulation differs by more than "
                         f"the miss; {_describe(nlp.options, problem.definition)}): refine the mesh "
                         "(solver.steps or solver.intervals) "
                         "to decide", elastic, verified, cons)
        # the miss is proven; its best value only where the mesh follows the throw there (as
        # closely as an optimum's verification asks)
        resolved = verified.worst <= 10 * nlp.options.verify_tol
        best = "best achievable" if resolved else \
            f"best found on a mesh that deviates by {verified.worst:.1e} (relative) there"
        missed = [
            f"{c.text} ({best} {c.lhs:.8g})"
            for c in cons
            if c.violation > FEASIBILITY_TOL * max(1, abs(c.rhs))
        ]
        message = "out of reach within the bounds: " + "; ".join(missed)
        if not resolved:
            message += "; refine the mesh (solver.steps or solver.intervals) to find the best value"
        return plain("out_of_reach", message, elastic, verified, cons)
    best = seed or elastic
    message = f"IPOPT failed ({_reached(seed) if seed else elastic.status}); the elastic problem failed too"
    return plain(
        "failed",
        message,
        best,
        cons=_constraint_reports(ctx, best.lhs, np.zeros(nlp.n_user), _rhs_values(ctx, nlp, best, best.quantities)),
    )


def _elastic(ctx: _Context, nlp: DesignNLP, lb, ub, w0) -> RawResult:
    """The elastic NLP from ``w0`` in the bounds ``lb``, ``ub``, by the deadline."""
    ctx.check()
    elastic = nlp.solve_elastic(ctx.setting, lb, ub, w0, deadline=ctx.deadline)
    ctx.ipopt_time += elastic.solve_time
    if elastic.status == WALL_TIME_STATUS:
        raise TimeLimitReached
    return elastic


def _elastic_reached(nlp: DesignNLP, elastic: RawResult) -> bool:
    """Whether the elastic NLP met every constraint (to FEASIBILITY_TOL)."""
    total = float(sum(max(0.0, v) for v in _violations(nlp, elastic.lhs)))
    scale = max([1.0] + [abs(v) for v in elastic.lhs])
    return elastic.success and total <= FEASIBILITY_TOL * scale


def _reached(run: RawResult) -> str:
    """An IPOPT run's status, and how well its last iterate met the KKT conditions."""
    if not math.isfinite(run.kkt):
        return run.status
    return f"{run.status}; its last point met the KKT conditions to {run.kkt:.1e} " \
           f"(primal {run.inf_pr:.1e}, dual {run.inf_du:.1e})"


def _violations(nlp: DesignNLP, lhs: np.ndarray) -> list[float]:
    return [max(v - hi, lo - v, 0.0) for v, lo, hi in zip(lhs, nlp.lbg_user, nlp.ubg_user)]
