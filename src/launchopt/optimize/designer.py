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
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from ..codegen import mapped
from ..errors import InvalidThrow, SimulationError
from ..simulate import IntegratorOptions, Trajectory
from ..simulate.run import run_phases, simulate, validate
from .nlp import Branch, DesignNLP, RawResult, Setting, branch_at, nlp_key
from .scan import halton, local_optima, release_scan, scannable
from .solution import ConstraintReport, Solution
from .spec import DesignProblem, SolverOptions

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

#: Designs sampled (and release-scanned) per IPOPT start on trebuchets with more variables.
SAMPLES_PER_START = 16

#: Release scans at a converged design (multi-variable trebuchet problems), at most.
RESCANS = 10

#: Half-width of the default trust region, as a fraction of each variable's range, and how
#: many times it may move.
TRUST_REGION = 0.05
TRUST_STEPS = 20

#: ... and only those whose scanned merit is within this fraction of the best one's (the scan's
#: spacing resolves a peak's value far better than that; distinct peaks differ by more).
SCAN_MARGIN = 0.01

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


def design_nlp(problem: DesignProblem, options: SolverOptions | None = None, branch: Branch | None = None) -> DesignNLP:
    """The problem's NLP for these options and branch (default: the guess's), built once per
    process and kept by everything it depends on."""
    options = options or problem.options
    if branch is None:
        branch = branch_at(problem.definition, problem.inputs(problem.guess))
    key = nlp_key(problem, options, branch)
    if key not in _NLPS:
        _NLPS[key] = DesignNLP(problem, options, branch, name=f"launchopt_{_c_name(problem.name)}")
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


def _describe(options: SolverOptions) -> str:
    if options.transcription == "collocation":
        return f"collocation degree={options.degree} intervals={options.intervals}"
    if options.integrator == "cvodes":
        return f"multiple_shooting/cvodes intervals={options.intervals}"
    return f"multiple_shooting/rk intervals={options.intervals} steps={options.steps}"


class _Context:
    """What one solve works with: the problem, its setting, its bounds, the NLPs it built."""

    def __init__(self, problem: DesignProblem, options: SolverOptions):
        self.problem, self.options = problem, options
        self.setting = setting_of(problem)
        self.lb, self.ub = np.asarray(problem.lower, float), np.asarray(problem.upper, float)
        self.setup_time = 0.0
        self.sign = 1.0 if problem.design.sense == "minimize" else -1.0
        self.elastic_refinements = 0

    def nlp(self, branch: Branch, options: SolverOptions | None = None) -> DesignNLP:
        t0 = time.perf_counter()
        nlp = design_nlp(self.problem, options or self.options, branch)
        self.setup_time += time.perf_counter() - t0
        return nlp

    def guess_run(self, z: np.ndarray):
        """A simulation of the design ``z`` for guesses: (branch, free durations, runs) or
        (branch, None, None) when it cannot be simulated."""
        P = self.problem.inputs(z)
        branch = branch_at(self.problem.definition, P)
        try:
            validate(self.problem.definition, P)
            runs = run_phases(self.problem.definition, P, GUESS_INTEGRATOR)
        except (SimulationError, InvalidThrow):
            return branch, None, None
        phases = self.problem.definition.phases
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
    sol = _solve_design(problem, warm, problem.options, trajectory)
    return sol if trajectory else replace(sol, trajectory=None)


def _solve_design(problem: DesignProblem, warm: Solution | None, options: SolverOptions, histories: bool) -> Solution:
    ctx = _Context(problem, options)
    t0 = time.perf_counter()
    starts = _starts(ctx, warm)
    runs = []
    follow = problem.design.names.index(problem.release_variable) if problem.release_variable else None
    for label, nlp, w0, bracket, previous in starts:
        runs.append((nlp, _polish(ctx, nlp, w0, label, bracket, previous, follow if bracket is not None else None)))
    if problem.release_variable in problem.design.names and (len(problem.design.names) > 1 or warm is not None) \
            and scannable(problem):
        # the range is multi-peaked in the release: a warm start follows its own peak, which
        # may no longer be the highest (a sweep over K): scan again at the optimum
        runs = [(nlp, _rescan(ctx, nlp, run) if run.success else run) for nlp, run in runs]
    good = [(nlp, r) for nlp, r in runs if r.success]
    iterations = sum(r.iterations for _, r in runs)
    ipopt_time = sum(r.solve_time for _, r in runs)
    if not good:
        nlp = runs[0][0] if runs else ctx.nlp(branch_at(problem.definition, problem.inputs(problem.guess)))
        sol = _no_solution(ctx, nlp, [r for _, r in runs], starts, t0, iterations)
        return replace(sol, ipopt_time=ipopt_time + sol.ipopt_time)
    nlp, best = min(good, key=lambda nr: ctx.sign * nr[1].objective)
    verified = _verify(ctx, nlp, best, histories)
    refinements = 0
    while _needs_refinement(verified, options) and refinements < options.refinements and verified.trajectory:
        refinements += 1
        options = options.refined(_refinement_factor(verified.worst, options, verified.path_violation))
        finer = ctx.nlp(best.branch, options)
        _, _, guess_runs = ctx.guess_run(best.z)
        run = _polish(ctx, finer, finer.initial_w(ctx.setting, best.z, best.durations, guess_runs),
                      f"refined {options.steps}", _trust_region(best.z, ctx.lb, ctx.ub))
        iterations += run.iterations
        ipopt_time += run.solve_time
        if not run.success:  # the coarse optimum is an artefact of its mesh (e.g. just beyond reach)
            sol = _no_solution(ctx, finer, [run], starts, t0, iterations)
            return replace(sol, ipopt_time=ipopt_time + sol.ipopt_time,
                           message=f"{sol.message} (on the refined mesh: {_describe(options)})")
        nlp, best = finer, run
        verified = _verify(ctx, nlp, best, histories)
    sol = _report(ctx, nlp, best, verified, time.perf_counter() - t0, iterations, len(runs) + refinements, options)
    return replace(sol, ipopt_time=ipopt_time)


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
    """Whether the mesh must be finer: the quantities deviate from the re-simulation, or a path
    constraint held at the mesh points is broken between them."""
    return verified.worst > options.verify_tol or verified.path_violation > FEASIBILITY_TOL


def _refinement_factor(worst: float, options: SolverOptions, path_violation: float = 0.0) -> int:
    """How much finer the mesh must be: RK4's and collocation's errors fall as h**4 (degree 3:
    h**(2d) at the mesh points), aimed at a third of the tolerance; a path constraint's excess
    between mesh points falls as h**2; as a power of 2 in [2, 16]."""
    order = 4 if options.transcription == "multiple_shooting" else 2 * options.degree
    need = (3 * worst / options.verify_tol) ** (1 / order) if math.isfinite(worst) else 2
    if path_violation > FEASIBILITY_TOL:
        need = max(need, (3 * path_violation / FEASIBILITY_TOL) ** 0.5 if math.isfinite(path_violation) else 2)
    return int(min(16, max(2, 2 ** math.ceil(math.log2(max(need, 1.0))))))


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
    A start whose box holds no feasible point is solved in the full bounds.
    """
    lb, ub, setting = ctx.lb, ctx.ub, ctx.setting
    z0 = np.clip(w0[: nlp.nz] * setting.scales, lb, ub)  # a predicted warm start may overshoot a bound
    w0 = np.concatenate([z0 / setting.scales, w0[nlp.nz:]])
    width = np.where(np.isfinite(ub - lb), TRUST_REGION * (ub - lb), TRUST_REGION * np.maximum(np.abs(z0), 1.0))
    low, high = z0 - width, z0 + width
    if box is not None:  # a given box where it is finite, the default elsewhere
        low = np.where(np.isfinite(box[0]), box[0], low)
        high = np.where(np.isfinite(box[1]), box[1], high)
    current: RawResult | None = None
    iterations = 0
    on_edge = np.zeros(len(z0), dtype=bool)
    for _ in range(TRUST_STEPS):
        blb, bub = np.maximum(lb, low), np.minimum(ub, high)
        run = nlp.solve(setting, blb, bub, w0, warm=warm, start=label)
        warm = None
        iterations += run.iterations
        if not run.success:
            if current is not None and on_edge.any():  # the last optimum was only the box's
                current = _beyond_box(ctx, nlp, current)
                iterations += current.iterations
            break
        if current is not None and ctx.sign * run.objective >= ctx.sign * current.objective:
            break
        current = run
        edge = 1e-9 * np.maximum(1.0, np.abs(run.z))
        on_edge = ((run.z - blb <= edge) & (blb > lb)) | ((bub - run.z <= edge) & (bub < ub))
        if not on_edge.any():
            break
        half = np.where(np.isfinite(high - low), high - low, np.inf)  # twice as wide, centred on the new point
        if follow is not None:  # the release's bracket moves with the peak, as wide as it was
            half[follow] = 0.5 * (high[follow] - low[follow])
        low, high = run.z - half, run.z + half
        w0 = run.w
    if current is None:  # no feasible point near the start: the full bounds
        current = nlp.solve(setting, lb, ub, w0, start=label + ", unboxed")
        iterations += current.iterations
    current.iterations = iterations
    return current


def _beyond_box(ctx: _Context, nlp: DesignNLP, edge: RawResult) -> RawResult:
    """A trust region's optimum on its edge, when the wider box failed: IPOPT in the full
    bounds from there. If that fails too the edge point is no optimum and the run fails."""
    full = nlp.solve(ctx.setting, ctx.lb, ctx.ub, edge.w, start=edge.start + ", unboxed")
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
    spacing = (ctx.ub[r] - ctx.lb[r]) / ctx.options.scan
    for _ in range(RESCANS):
        found = _scan_candidates(ctx, nlp, run.z, r, 1)
        if not found or abs(found[0][0] - run.z[r]) <= BRACKET * spacing:
            return run
        value = found[0][0]
        z = run.z.copy()
        z[r] = value
        branch, durations, runs = ctx.guess_run(z)
        target = ctx.nlp(branch)
        new = _polish(ctx, target, ctx.start_w(target, z, durations, runs), run.start + ", rescanned",
                      _bracket(z, r, value, spacing), follow=r)
        new.iterations += run.iterations
        if not (new.success and ctx.sign * new.objective < ctx.sign * run.objective - 1e-9 * max(1.0, abs(run.objective))):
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
        branch, durations, runs = ctx.guess_run(z)
        nlp = ctx.nlp(branch)
        w = np.asarray(warm.warm.get("w", []), dtype=float)
        if w.size == nlp.nw and _same_branch(warm.warm.get("branch"), branch):
            w = w.copy()
            w[: nlp.nz] = z / ctx.setting.scales
            return [("warm", nlp, w, None, _previous_run(warm, nlp))]
        return [("warm", nlp, ctx.start_w(nlp, z, durations, runs), None, None)]
    r = names.index(problem.release_variable) if problem.release_variable in names and scannable(problem) else None
    count = ctx.options.starts
    # a trebuchet with more to choose than the release: sample many designs, scan the release
    # of each, and start IPOPT from the best `starts` of them
    sampled = count * SAMPLES_PER_START if r is not None and len(names) > 1 and count > 1 else count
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
        order = [k for _, k in sorted(ranked)]
        keep = set(order[:count]) | {0}
        # the best few climb the landscape of the best release first (compass search on the
        # scanned optimum of the other variables): IPOPT alone follows the peak it starts on,
        # and the best design often lies on another peak, at a corner of the bounds
        climbed = [_compass(ctx, points[k], r) for k in order[:EXPLORED]]
        points = [z for k, z in enumerate(points) if k in keep] + climbed
    for k, z in enumerate(points):
        label = "guess" if k == 0 else f"start {k + 1}"
        if r is not None:
            spacing = (ctx.ub[r] - ctx.lb[r]) / ctx.options.scan
            for value, _ in _scan_candidates(ctx, None, z, r, SCAN_CANDIDATES if k == 0 else 1):
                zc = z.copy()
                zc[r] = value
                branch, durations, runs = ctx.guess_run(zc)
                nlp = ctx.nlp(branch)
                out.append((f"{label}, scan {names[r]}={value:.4g}", nlp, ctx.start_w(nlp, zc, durations, runs),
                            _bracket(z, r, value, spacing), None))
            if out and out[-1][0].split(",")[0] == label:
                continue
        branch, durations, runs = ctx.guess_run(z)
        nlp = ctx.nlp(branch)
        out.append((label, nlp, ctx.start_w(nlp, z, durations, runs), None, None))
    return out


#: Sampled designs (the best by their scanned release) that climb by compass search before IPOPT.
EXPLORED = 3

#: Compass search: first step (fraction of each variable's range), last step, evaluations at most.
COMPASS_STEP, COMPASS_MIN_STEP, COMPASS_EVALUATIONS = 0.1, 1e-3, 150


def _compass(ctx: _Context, z0: np.ndarray, r: int) -> np.ndarray:
    """A compass search over the design variables other than the release ``r``, on the best
    release the scan finds for each design (its rank: feasible before infeasible, then the
    objective). Returns the best design found, with its scanned release."""
    lb, ub = ctx.lb, ctx.ub
    span = np.where(np.isfinite(ub - lb), ub - lb, np.maximum(np.abs(z0), 1.0))
    step = COMPASS_STEP * span
    best = _scan_candidates(ctx, None, z0, r, 1)
    if not best:
        return z0
    z, (value, rank) = np.asarray(z0, float).copy(), best[0]
    z[r] = value
    evaluations = 0
    others = [i for i in range(len(z)) if i != r]
    while evaluations < COMPASS_EVALUATIONS and np.max(step[others] / span[others]) > COMPASS_MIN_STEP:
        improved = False
        for i in others:
            for sign in (1.0, -1.0):
                trial = z.copy()
                trial[i] = np.clip(trial[i] + sign * step[i], lb[i], ub[i])
                if trial[i] == z[i]:
                    continue
                evaluations += 1
                found = _scan_candidates(ctx, None, trial, r, 1)
                if found and found[0][1] < rank:
                    (value, rank), z = found[0], trial
                    z[r] = value
                    improved = True
                    break
            if improved:
                break
        if not improved:
            step = step / 2
    return z


def _scan_candidates(ctx: _Context, nlp: DesignNLP | None, z, r: int, count: int):
    """The best local optima of the release scan at the design ``z``: (value, rank) pairs."""
    problem = ctx.problem
    lo, hi = ctx.lb[r], ctx.ub[r]
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return []
    try:
        scan = release_scan(problem, z, max(lo, 1e-9) if problem.release_variable == "t_release" else lo, hi,
                            ctx.options.scan)
    except (SimulationError, InvalidThrow):
        return []
    if nlp is None:
        P = problem.inputs(z)
        nlp = ctx.nlp(branch_at(problem.definition, P))
    n = len(scan.values)
    if n == 0:
        return []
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
            extreme = q.get(con.quantity, np.full(n, np.nan))
            gap = extreme - bounds[i] if con.op == ">=" else bounds[i] - extreme
            viol = viol + np.maximum(0, -np.nan_to_num(gap, nan=np.inf))
    lands = np.isfinite(q["flight_time"]) & np.isfinite(f)
    feasible = lands & (viol <= 1e-9)
    if feasible.any():
        merit = np.where(feasible, ctx.sign * f, np.inf)
        if np.ptp(merit[feasible]) <= 1e-12 * max(1.0, np.abs(merit[feasible]).max()):
            merit = np.where(feasible, -margin, np.inf)  # the objective ignores the release
    else:
        merit = np.where(lands, viol, np.inf)
    picks = local_optima(merit, count)
    if picks:
        best = merit[picks[0]]
        picks = [k for k in picks if merit[k] - best <= SCAN_MARGIN * max(abs(best), 1e-12)]
    # the rank of a pick: feasible ones by objective, before infeasible ones by violation
    return [(float(scan.values[k]), (not feasible[k], float(merit[k]))) for k in picks]


def _verify(ctx: _Context, nlp: DesignNLP, run: RawResult, histories: bool = True) -> _Verified:
    problem = ctx.problem
    design = problem.design
    P = problem.inputs(run.z)
    try:  # the NLP's flight time only sizes the first window: the landing is found independently
        traj = simulate(problem.definition, VERIFY_INTEGRATOR, flight_time=run.flight_time, histories=histories,
                        inputs=P, refine_extremes=bool(design.path_constraints))
    except (SimulationError, InvalidThrow, ValueError) as err:
        return _Verified(None, {}, {}, math.inf, math.nan, np.full(nlp.n_user, np.nan), message=f"re-simulation failed: {err}")
    q = dict(traj.values)
    used = set(design.quantities_used(nlp.quantity_names)) | {"range", "flight_time"}
    deviation = {k: abs(run.quantities[k] - q[k]) for k in nlp.quantity_names if k in used}
    worst = max((d / max(1.0, abs(q[k])) for k, d in deviation.items()), default=0.0)
    qv = np.array([q[k] for k in nlp.quantity_names])
    f, g = nlp.criteria(qv, run.z, ctx.setting.theta)
    path_violation = 0.0
    if design.path_constraints:
        bounds = np.asarray(nlp.path_bounds(qv, run.z, ctx.setting.theta)).ravel()
        for i, con in enumerate(design.path_constraints):
            extreme = _phase_extreme(problem, traj, P, con)
            q[f"{con.quantity} over {'/'.join(con.phases)}"] = extreme
            gap = extreme - bounds[i] if con.op == ">=" else bounds[i] - extreme
            path_violation = max(path_violation, -gap / max(1.0, abs(bounds[i])))
    return _Verified(traj, q, deviation, worst, float(f), np.asarray(g).ravel(), path_violation)


def _phase_extreme(problem: DesignProblem, traj: Trajectory, P, con) -> float:
    """The extreme a path constraint bounds over its phases, refined between the samples."""
    from ..simulate.run import _refined_extreme, propagator

    definition = problem.definition
    sign = -1.0 if con.op == ">=" else 1.0
    found = []
    for k, ph in enumerate(definition.phases):
        if ph.name not in con.phases or con.history not in ph.histories:
            continue
        phase = traj.phases[k]
        X = np.hstack([phase.q, phase.qdot])
        if X.shape[0] < 2:
            continue
        fn = ph.histories[con.history]
        values = np.asarray(mapped(fn, X.shape[0])(X.T, P)).ravel()
        prop = propagator(ph.ode, VERIFY_INTEGRATOR)
        found.append(_refined_extreme(prop, fn, P, phase.t, X, values, sign, prop.stiff(X[0], P)))
    if not found:
        return math.nan
    return min(found) if sign < 0 else max(found)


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
    return [float(v) for v in np.asarray(nlp.sides(qv, run.z, ctx.setting.theta)[1]).ravel()]


def _branch_record(branch: Branch | None) -> dict:
    """A branch as JSON-ready data (kept with a solution for warm starts)."""
    if branch is None:
        return {}
    return {"active": [bool(a) for a in branch.active], "signs": [int(s) for s in branch.signs]}


def _same_branch(record, branch: Branch) -> bool:
    """Whether a stored branch record is ``branch`` (a record without one is)."""
    if not record:
        return True
    return [bool(a) for a in record.get("active", [])] == list(branch.active) and \
        [int(s) for s in record.get("signs", [])] == list(branch.signs)


def _warm_record(best: RawResult, options: SolverOptions) -> dict:
    return {"w": best.w, "durations": best.durations, "flight_time": best.flight_time, "lam_g": best.lam_g,
            "lam_x": best.lam_x, "fscale": best.fscale, "mesh": {"steps": options.steps, "intervals": options.intervals},
            "branch": _branch_record(best.branch)}


def _report(ctx: _Context, nlp: DesignNLP, best: RawResult, verified: _Verified, solve_time, iterations, starts,
            options) -> Solution:
    q = verified.quantities or best.quantities
    rhs = _rhs_values(ctx, nlp, best, q)
    lhs = verified.lhs if verified.trajectory is not None else best.lhs
    constraints = _constraint_reports(ctx, lhs, best.multipliers, rhs) + _path_reports(ctx, nlp, best, q)
    worst_violation = max((c.violation / max(1.0, abs(c.rhs)) for c in constraints if math.isfinite(c.lhs)),
                          default=0.0)
    worst_violation = max(worst_violation, verified.path_violation)
    if verified.trajectory is None:
        status, message = "failed", f"IPOPT converged but the design could not be verified ({verified.message})"
    elif verified.worst > options.verify_tol * 10 or worst_violation > FEASIBILITY_TOL:
        status = "failed"
        message = (f"verification failed: the re-simulation deviates by {verified.worst:.2e} (relative) and breaks "
                   f"the constraints by {worst_violation:.2e}")
    else:
        status = "optimal"
        message = f"verified: the CVODES re-simulation agrees to {verified.worst:.1e} (relative)"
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
        transcription=_describe(options),
        starts=starts,
        trajectory=verified.trajectory,
        warm=_warm_record(best, options),
        parameters=dict(zip(ctx.problem.named, map(float, ctx.setting.theta))),
        resimulated=verified.trajectory is not None,
    )


def _no_solution(ctx: _Context, nlp: DesignNLP, runs, starts, t0, iterations) -> Solution:
    """Tell an unreachable target from a solver failure (elastic NLP), with the best values."""
    problem = ctx.problem
    names = problem.design.names
    seed = min(runs, key=lambda r: r.max_violation) if runs else None
    named = dict(zip(problem.named, map(float, ctx.setting.theta)))

    def plain(status, message, best, verified=None, cons=()) -> Solution:
        return Solution(status, message, math.nan, dict(zip(names, map(float, best.z))),
                        verified.quantities if verified and verified.quantities else best.quantities,
                        verified.deviation if verified else {}, cons, iterations, best.status, ctx.setup_time,
                        time.perf_counter() - t0 - ctx.setup_time, _describe(nlp.options), len(runs) + 1,
                        verified.trajectory if verified else None,
                        {"w": best.w, "durations": best.durations, "flight_time": best.flight_time}, named,
                        resimulated=bool(verified and verified.trajectory is not None))

    if nlp.n_user == 0:  # nothing the design must reach: the solver itself failed
        return plain("failed", f"IPOPT failed ({seed.status}) from every start", seed)
    w0 = seed.w if seed is not None else starts[0][2]
    elastic = nlp.solve_elastic(ctx.setting, ctx.lb, ctx.ub, w0)
    iterations += elastic.iterations
    total = float(sum(max(0.0, v) for v in _violations(nlp, elastic.lhs)))
    scale = max([1.0] + [abs(v) for v in elastic.lhs])
    if elastic.success and total <= FEASIBILITY_TOL * scale:
        retry = nlp.solve(ctx.setting, ctx.lb, ctx.ub, elastic.w, start="from the elastic solution")
        iterations += retry.iterations
        if retry.success:
            verified = _verify(ctx, nlp, retry)
            return _report(ctx, nlp, retry, verified, time.perf_counter() - t0, iterations, len(runs) + 2, nlp.options)
        best = retry
        message = f"IPOPT failed ({retry.status}) although the constraints can be met"
        return plain("failed", message, best, cons=_constraint_reports(ctx, best.lhs, np.zeros(nlp.n_user),
                                                                       _rhs_values(ctx, nlp, best, best.quantities)))
    if elastic.success:
        verified = _verify(ctx, nlp, elastic)
        depth = ctx.elastic_refinements
        if verified.path_violation > FEASIBILITY_TOL and depth < nlp.options.refinements and verified.trajectory:
            ctx.elastic_refinements = depth + 1
            options = nlp.options.refined(_refinement_factor(0.0, nlp.options, verified.path_violation))
            finer = ctx.nlp(elastic.branch, options)
            _, _, guess_runs = ctx.guess_run(elastic.z)
            w = finer.initial_w(ctx.setting, elastic.z, elastic.durations, guess_runs)
            return _no_solution(ctx, finer, [replace(elastic, w=w)], starts, t0, iterations)
        q = verified.quantities or elastic.quantities
        rhs = _rhs_values(ctx, nlp, elastic, q)
        lhs = verified.lhs if verified.trajectory is not None else elastic.lhs
        cons = _constraint_reports(ctx, lhs, np.zeros(nlp.n_user), rhs)
        missed = [f"{c.text} (best achievable {c.lhs:.8g})" for c in cons if c.violation > FEASIBILITY_TOL * max(1, abs(c.rhs))]
        return plain("out_of_reach", "out of reach within the bounds: " + "; ".join(missed), elastic, verified, cons)
    best = seed or elastic
    message = f"IPOPT failed ({seed.status if seed else elastic.status}); the elastic problem failed too"
    return plain("failed", message, best, cons=_constraint_reports(ctx, best.lhs, np.zeros(nlp.n_user),
                                                                   _rhs_values(ctx, nlp, best, best.quantities)))


def _violations(nlp: DesignNLP, lhs: np.ndarray) -> list[float]:
    return [max(v - hi, lo - v, 0.0) for v, lo, hi in zip(lhs, nlp.lbg_user, nlp.ubg_user)]
