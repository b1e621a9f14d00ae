"""Solve a design problem: scan, IPOPT from the best starts, verify, refine, report.

Strategy (global before local):

1. Starts (:mod:`launchopt.optimize.search`): a warm start when one is given; otherwise the
   guess and ``starts - 1`` Halton points in the bounds. When the release (its time, or the
   level of its event) is a design variable, each start's release comes from a dense
   release scan (:mod:`launchopt.optimize.scan`): the best local optima of the scan (up to
   three for the first start) each seed an IPOPT run. With other variables too, 16 designs
   per start are sampled and release-scanned, the best climb, and the best distinct tops
   are polished; the release is scanned again at each converged design (and after a warm
   start, which follows its own peak), and IPOPT climbs again from a higher peak until
   there is none.
2. IPOPT polishes every start inside a moving trust region (:func:`_polish`), in the NLP of
   the start's branch (which phases take place, which side of each start rule); the best
   successful run wins.
3. Verification (:mod:`launchopt.optimize.verify`): the design is re-simulated by
   tight-tolerance CVODES, independently of the transcription. Each quantity the objective
   or a constraint names is compared; a deviation above ``verify_tol`` (relative to
   max(1, |value|)) refines the mesh (by the factor the method's order asks for, polished in
   a small trust region) up to ``refinements`` times. Path constraints are checked densely
   (the extremes refined between the output samples). A design whose re-simulation breaks a
   constraint is not reported as optimal.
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
from dataclasses import replace

import numpy as np

from ..codegen import numeric
from ..errors import InvalidThrow, SimulationError
from ..simulate.run import run_phases, validate
from . import search
from .context import BACKOFFS, Context, TimeLimitReached, windowed
from .nlp import WALL_TIME_STATUS, Branch, DesignNLP, RawResult, branch_at
from .scan import scannable
from .solution import ConstraintReport, Solution
from .spec import DesignProblem, SolverOptions
from .transcription import WINDOW_STEPS
from .verify import FEASIBILITY_TOL, VERIFY_INTEGRATOR, Verified, verify

#: A constraint is active when its slack is below this, relative to max(1, |right side|).
ACTIVE_TOL = 1e-6

#: Release scans at a converged design (multi-variable trebuchet problems), at most.
RESCANS = 10

#: Half-width of the default trust region, as a fraction of each variable's range, and how
#: many times it may move.
TRUST_REGION = 0.05
TRUST_STEPS = 20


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


def solve_design(problem: DesignProblem, warm: Solution | None = None, trajectory: bool = True) -> Solution:
    """Solve a design problem (see the module docstring for the strategy).

    ``trajectory=False`` leaves the verified throw's histories out of the solution (studies
    keep only its quantities).
    """
    ctx = Context(problem, problem.options)
    try:
        sol = _solve_design(ctx, warm, problem.options, trajectory)
    except TimeLimitReached:
        sol = _timed_out(ctx)
    return sol if trajectory else replace(sol, trajectory=None)


def _timed_out(ctx: Context) -> Solution:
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


def _solve_design(ctx: Context, warm: Solution | None, options: SolverOptions, histories: bool) -> Solution:
    problem = ctx.problem
    t0 = ctx.t0
    starts = search.starts(ctx, warm)
    runs = []
    follow = problem.design.names.index(problem.release_variable) if problem.release_variable else None
    origins = {}  # a run's start: (design, bracket), for its refinement (see _refined)
    for label, nlp, w0, bracket, previous in starts:
        z0 = np.clip(w0[: nlp.nz] * ctx.setting.scales, ctx.lb, ctx.ub)
        origins[label] = (z0, bracket)
        run = _polish(ctx, nlp, w0, label, bracket, previous, follow if bracket is not None else None)
        if nlp.dips and not (run.success or run.stalled):  # the dip the start showed did not hold: the mesh alone
            nlp, w_plain = search.start_nlp(ctx, z0, dips=False)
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
    verified = verify(ctx, nlp, best, histories)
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
                        verified = verify(ctx, nlp, best, histories)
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
            verified = verify(ctx, nlp, best, histories)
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
        verified = verify(ctx, nlp, best, histories)
    sol = _report(ctx, nlp, best, verified, time.perf_counter() - t0, iterations, len(runs) + refinements, options)
    return replace(sol, ipopt_time=ctx.ipopt_time)  # every IPOPT run's time


#: A coarse mesh whose quantities deviate from the re-simulation by more than this (relative)
#: may have moved a design's optimum to another peak: the M1 design's peaks lie 2e-5 apart.
PEAK_SEPARATION = 1e-5


def _refined(ctx: Context, finer: DesignNLP, best: RawResult, worst: float, origin, follow: int | None,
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


def _dips(ctx: Context, nlp: DesignNLP, verified: Verified) -> tuple[tuple[int, int], ...]:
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


def _needs_refinement(verified: Verified, options: SolverOptions) -> bool:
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


def _polish(ctx: Context, nlp: DesignNLP, w0, label: str, box=None, warm: RawResult | None = None,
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
                basin = search.peak_basin(ctx, nlp, run.z, follow)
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


#: The end of the label of a run on a release window.
WINDOW_LABEL = ", release window"


def _window_polish(ctx: Context, nlp: DesignNLP, w0, label: str, box) -> tuple[np.ndarray, RawResult | None]:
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


def _launch_durations(ctx: Context, nlp: DesignNLP) -> np.ndarray:
    """Which of the NLP's free durations are launch phases' (the flight's is not boxed)."""
    last = len(ctx.problem.definition.phases) - 1
    return np.array([k != last for k in nlp.free], dtype=bool)


def _duration_box(durations: np.ndarray, boxed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the free durations around ``durations`` (DURATION_BOX where ``boxed``)."""
    d = np.asarray(durations, float)
    return np.where(boxed, d * (1 - DURATION_BOX), -np.inf), np.where(boxed, d * (1 + DURATION_BOX), np.inf)


def _beyond_box(ctx: Context, nlp: DesignNLP, edge: RawResult) -> RawResult:
    """A trust region's optimum on its edge, when the wider box failed: IPOPT in the full
    bounds from there. If that fails too the edge point is no optimum and the run fails."""
    full = ctx.solve(nlp, ctx.lb, ctx.ub, edge.w, start=edge.start + ", unboxed")
    if full.success and ctx.sign * full.objective <= ctx.sign * edge.objective:
        return full
    failed = replace(edge, success=False, status=f"{full.status} (beyond the trust region at {edge.z})")
    failed.iterations = full.iterations
    return failed


def _rescan(ctx: Context, nlp: DesignNLP, run: RawResult) -> RawResult:
    """Once the other variables have moved, another peak of the release may be the higher
    one: scan again at the converged design and climb from a better peak, until the scan
    finds none (IPOPT alone follows the peak it started on)."""
    problem = ctx.problem
    r = problem.design.names.index(problem.release_variable)
    spacing = search.scan_spacing(ctx, r)
    for _ in range(RESCANS):
        found = search.scan_candidates(ctx, nlp, run.z, r, 1)
        if not found or abs(found[0][0] - run.z[r]) <= search.BRACKET * spacing:
            return run
        infeasible, primary, _ = found[0][1]
        if infeasible or primary >= ctx.sign * run.objective:  # no higher peak (only lower feasible ones)
            return run
        value = found[0][0]
        z = run.z.copy()
        z[r] = value
        target, w0 = search.start_nlp(ctx, z)
        new = _polish(ctx, target, w0, run.start + ", rescanned",
                      search.bracket(z, r, value, spacing), follow=r)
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


def _constraint_reports(ctx: Context, lhs: np.ndarray, multipliers: np.ndarray, rhs: list[float]):
    reports = []
    for i, con in enumerate(ctx.problem.design.constraints):
        value = float(lhs[i]) + rhs[i]
        scale = max(1.0, abs(rhs[i]))
        active = con.op == "==" or abs(float(lhs[i])) <= ACTIVE_TOL * scale
        reports.append(ConstraintReport(con.text, value, rhs[i], con.op, bool(active), float(multipliers[i])))
    return tuple(reports)


def _path_reports(ctx: Context, nlp: DesignNLP, run: RawResult, q: dict) -> tuple:
    reports = []
    design = ctx.problem.design
    if not design.path_constraints:
        return ()
    bounds = _path_bounds(ctx, nlp, run, q)
    for i, con in enumerate(design.path_constraints):
        value = q.get(f"{con.quantity} over {'/'.join(con.phases)}", math.nan)
        active = math.isfinite(value) and abs(value - bounds[i]) <= 1e-4 * max(1.0, abs(bounds[i]))
        reports.append(ConstraintReport(con.text, value, float(bounds[i]), con.op, bool(active), math.nan))
    return tuple(reports)


def _rhs_values(ctx: Context, nlp: DesignNLP, run: RawResult, q) -> list[float]:
    """Numeric right sides of the constraints at the design (for the report)."""
    qv = np.array([q.get(k, run.quantities.get(k, math.nan)) for k in nlp.quantity_names])
    return [float(v) for v in numeric(nlp.sides).values(qv, run.z, ctx.setting.theta)[1]]


def _branch_record(branch: Branch | None) -> dict:
    """A branch as JSON-ready data (kept with a solution for warm starts)."""
    if branch is None:
        return {}
    return {"active": [bool(a) for a in branch.active], "signs": [int(s) for s in branch.signs]}


def _warm_record(best: RawResult, options: SolverOptions, dips: tuple = ()) -> dict:
    """What a warm start, a sensitivity or a reload needs of the optimum's NLP run (``dips``:
    the path constraints its NLP held exactly, by constraint and phase)."""
    return {
        "w": best.w,
        "durations": best.durations,
        "flight_time": best.flight_time,
        "lam_g": best.lam_g,
        "lam_x": best.lam_x,
        "fscale": best.fscale,
        "mesh": {"steps": options.steps, "intervals": options.intervals},
        "branch": _branch_record(best.branch),
        "dips": [[int(j), int(k)] for j, k in dips],
    }


def _report(
    ctx: Context, nlp: DesignNLP, best: RawResult, verified: Verified, solve_time, iterations, starts, options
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
        warm=_warm_record(best, options, nlp.dips),
        parameters=dict(zip(ctx.problem.named, map(float, ctx.setting.theta))),
        resimulated=verified.trajectory is not None,
    )


def _no_solution(ctx: Context, nlp: DesignNLP, runs, starts, t0, iterations, seeds: bool = True) -> Solution:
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

    if nlp.n_elastic == 0:  # nothing the design must reach: the solver itself failed
        return plain("failed", f"IPOPT failed ({_reached(seed)}) from every start", seed)
    w0 = seed.w if seed is not None else starts[0][2]
    elastic = _elastic(ctx, nlp, ctx.lb, ctx.ub, w0)
    iterations += elastic.iterations
    if seeds and not _elastic_reached(ctx, nlp, elastic):
        for _, other, w_start, box, _ in starts:
            if other.options != nlp.options or other.n_user != nlp.n_user:
                continue
            lo, hi = (ctx.lb, ctx.ub) if box is None else (np.maximum(ctx.lb, box[0]), np.minimum(ctx.ub, box[1]))
            found = _elastic(ctx, other, lo, hi, w_start)
            iterations += found.iterations
            if found.success and (not elastic.success or found.max_violation < elastic.max_violation):
                nlp, elastic = other, found
    if _elastic_reached(ctx, nlp, elastic):
        retry = ctx.solve(nlp, ctx.lb, ctx.ub, elastic.w, start="from the elastic solution")
        iterations += retry.iterations
        if retry.success:
            verified = verify(ctx, nlp, retry)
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
        verified = verify(ctx, nlp, elastic)
        on_mesh = nlp.path_shortfalls(ctx.setting, elastic.w)
        scales = _path_scales(ctx, nlp, elastic)
        met_on_mesh = bool(np.all(on_mesh <= FEASIBILITY_TOL * scales))
        if verified.path_violation > FEASIBILITY_TOL and met_on_mesh and ctx.elastic_backoffs < BACKOFFS \
                and verified.trajectory:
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
        paths = _path_reports(ctx, nlp, elastic, q)
        gaps = verified.path_gaps if verified.path_gaps is not None else on_mesh  # (no re-simulation: the mesh's)
        path_missed = [i for i, gap in enumerate(gaps) if not gap <= FEASIBILITY_TOL * scales[i]]
        unresolved += [paths[i].text for i in path_missed if verified.trajectory is not None
                       and not abs(on_mesh[i] - gaps[i]) < gaps[i]]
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
        ] + [f"{paths[i].text} ({best} {paths[i].lhs:.8g} over {'/'.join(con.phases)})"
             for i, con in enumerate(problem.design.path_constraints) if i in path_missed]
        message = "out of reach within the bounds: " + "; ".join(missed)
        if not resolved:
            message += "; refine the mesh (solver.steps or solver.intervals) to find the best value"
        return plain("out_of_reach", message, elastic, verified, cons + paths)
    best = seed or elastic
    message = f"IPOPT failed ({_reached(seed) if seed else elastic.status}); the elastic problem failed too"
    return plain(
        "failed",
        message,
        best,
        cons=_constraint_reports(ctx, best.lhs, np.zeros(nlp.n_user), _rhs_values(ctx, nlp, best, best.quantities)),
    )


def _elastic(ctx: Context, nlp: DesignNLP, lb, ub, w0) -> RawResult:
    """The elastic NLP from ``w0`` in the bounds ``lb``, ``ub``, by the deadline."""
    ctx.check()
    elastic = nlp.solve_elastic(ctx.setting, lb, ub, w0, deadline=ctx.deadline)
    ctx.ipopt_time += elastic.solve_time
    if elastic.status == WALL_TIME_STATUS:
        raise TimeLimitReached
    return elastic


def _elastic_reached(ctx: Context, nlp: DesignNLP, elastic: RawResult) -> bool:
    """Whether the elastic NLP met every constraint (to FEASIBILITY_TOL), its path constraints
    at the mesh points."""
    total = float(sum(max(0.0, v) for v in _violations(nlp, elastic.lhs)))
    scale = max([1.0] + [abs(v) for v in elastic.lhs])
    paths = nlp.path_shortfalls(ctx.setting, elastic.w) <= FEASIBILITY_TOL * _path_scales(ctx, nlp, elastic)
    return elastic.success and total <= FEASIBILITY_TOL * scale and bool(np.all(paths))


def _path_scales(ctx: Context, nlp: DesignNLP, run: RawResult) -> np.ndarray:
    """max(1, |bound|) of each path constraint at the run's design (what its shortfall is
    measured against)."""
    if not ctx.problem.design.path_constraints:
        return np.zeros(0)
    return np.maximum(1.0, np.abs(np.nan_to_num(_path_bounds(ctx, nlp, run, {}), nan=0.0)))


def _path_bounds(ctx: Context, nlp: DesignNLP, run: RawResult, q: dict) -> np.ndarray:
    """Each path constraint's bound at the run's design, its quantities read from ``q`` where
    it has them (a re-simulation's), else the run's."""
    qv = np.array([q.get(k, run.quantities.get(k, math.nan)) for k in nlp.quantity_names])
    return np.asarray(numeric(nlp.path_bounds).values(qv, run.z, ctx.setting.theta)[0]).ravel()


def _reached(run: RawResult) -> str:
    """An IPOPT run's status, and how well its last iterate met the KKT conditions."""
    if not math.isfinite(run.kkt):
        return run.status
    return f"{run.status}; its last point met the KKT conditions to {run.kkt:.1e} " \
           f"(primal {run.inf_pr:.1e}, dual {run.inf_du:.1e})"


def _violations(nlp: DesignNLP, lhs: np.ndarray) -> list[float]:
    return [max(v - hi, lo - v, 0.0) for v, lo, hi in zip(lhs, nlp.lbg_user, nlp.ubg_user)]
