"""The global search before IPOPT polishes: the starts of a design solve.

A trebuchet's range is sharply peaked in its release and, through it, in every length: IPOPT
follows the peak it starts on. Every start's release therefore comes from a release scan
(:mod:`launchopt.optimize.scan`), and where the design has other variables too, many designs
are sampled (Halton points), each release-scanned, the best moved onto the edges of the start
rules' branches, and the best few climb (Nelder-Mead on the scanned optimum of the other
variables) before IPOPT polishes the best distinct tops (:func:`starts`). A solve keeps the
scans it made (:attr:`~launchopt.optimize.context.Context.scans`).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..codegen import hot, mapped
from ..errors import InvalidThrow, SimulationError
from .context import Context, windowed
from .nlp import Branch, DesignNLP, RawResult, branch_at
from .scan import EVENT_LEVELS, halton, local_optima, release_grid, scan_at, scan_launch, scannable
from .solution import Solution
from .verify import history_samples

#: Local optima of the release scan that seed IPOPT runs (first start), at most (see SCAN_MARGIN).
SCAN_CANDIDATES = 3

#: Half-width of the bracket around a scanned peak, in scan spacings.
BRACKET = 3

#: Designs sampled (and release-scanned) per IPOPT start on trebuchets with more variables,
#: and at least per design variable besides the release (a counterweight alone: 24; the
#: HCW's two: 48).
SAMPLES_PER_START = 16
MIN_SAMPLES_PER_VARIABLE = 24

#: Scanned peaks are candidates only where their merit is within this fraction of the best
#: one's (the scan's spacing resolves a peak's value far better than that; distinct peaks
#: differ by more).
SCAN_MARGIN = 0.01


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


def bracket(z: np.ndarray, r: int, value: float, spacing: float):
    """The box of a scanned peak: BRACKET scan spacings either side of the release ``value``
    in the release ``r``, unbounded in the other variables of ``z``."""
    n = len(z)
    return (np.where(np.arange(n) == r, value - BRACKET * spacing, -np.inf),
            np.where(np.arange(n) == r, value + BRACKET * spacing, np.inf))


def starts(ctx: Context, warm: Solution | None) -> list[tuple]:
    """(label, NLP, initial variable vector, box or None, warm run or None) of every IPOPT run.

    A warm start follows its own peak. Where the release is scanned and the design has more
    variables (a trebuchet's lengths), a change of the parameters may lower that peak below
    another one (the HCW design swept over its arm's mass: from 9 kg on, the peak at f = 0.64
    falls below the one at f = 0.59), so the global search runs too and the warm start is one
    start among its tops."""
    problem = ctx.problem
    names = list(problem.design.names)
    r = names.index(problem.release_variable) if problem.release_variable in names and scannable(problem) else None
    # a trebuchet with more to choose than the release: sample many designs, scan the release
    # of each, and start IPOPT from the best `starts` of them (and from the few that climbed)
    explore = r is not None and len(names) > 1
    if warm is not None and warm.variables:
        followed = _warm_start(ctx, warm)
        return followed + _global_starts(ctx, r, explore) if explore else followed
    return _global_starts(ctx, r, explore)


def _warm_start(ctx: Context, warm: Solution) -> list[tuple]:
    """The warm start (see :func:`starts`): the warm NLP's own variables where it is this
    NLP's, else a simulation of its design."""
    problem = ctx.problem
    names = list(problem.design.names)
    guess = np.clip(problem.guess, ctx.lb, ctx.ub)
    z = np.array([warm.variables.get(n, g) for n, g in zip(names, guess)])
    branch = branch_at(problem.definition, problem.inputs(z))
    nlp = ctx.nlp(branch, dips=tuple((int(j), int(k)) for j, k in warm.warm.get("dips", [])))
    w = np.asarray(warm.warm.get("w", []), dtype=float)
    if w.size == nlp.nw and _same_branch(warm.warm.get("branch"), branch):
        w = w.copy()  # the warm NLP's own variables: no simulation of the guess is needed
        w[: nlp.nz] = z / ctx.setting.scales
        if windowed(problem, nlp):  # the release window, bracketed around the warm release
            r = names.index(problem.release_variable)
            return [("warm", nlp, w, bracket(z, r, z[r], scan_spacing(ctx, r)), None)]
        return [("warm", nlp, w, None, _previous_run(warm, nlp))]
    branch, durations, runs = ctx.guess_run(z)
    nlp = ctx.nlp(branch)
    return [("warm", nlp, ctx.start_w(nlp, z, durations, runs), None, None)]


def _global_starts(ctx: Context, r: int | None, explore: bool) -> list[tuple]:
    """The starts of the global search (see :func:`starts`): the guess and Halton points, or,
    with ``explore``, the tops that the sampled designs' climbs reached; ``r``: the scanned
    release's index (None: none is scanned)."""
    problem = ctx.problem
    names = list(problem.design.names)
    guess = np.clip(problem.guess, ctx.lb, ctx.ub)
    count = ctx.options.starts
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
            found = scan_candidates(ctx, None, z, r, 1)
            if found:
                ranked.append((found[0][1], k))
        # the throw jumps where a start rule changes branch, and the best design often sits
        # just beside such an edge: the best samples are also moved onto each edge, both sides
        best = [points[k] for _, k in sorted(ranked)[:BOUNDARY_SAMPLES]]
        for z in _boundary_points(ctx, best, r):
            found = scan_candidates(ctx, None, z, r, 1)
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
            spacing = scan_spacing(ctx, r)
            for value, _ in scan_candidates(ctx, None, z, r, SCAN_CANDIDATES if k == 0 else 1):
                zc = z.copy()
                zc[r] = value
                nlp = ctx.nlp(branch_at(problem.definition, problem.inputs(zc)))
                if windowed(problem, nlp):  # its release window simulates the start itself
                    w0 = ctx.start_w(nlp, zc)
                else:
                    nlp, w0 = start_nlp(ctx, zc)
                out.append(
                    (
                        f"{label}, scan {names[r]}={value:.4g}",
                        nlp,
                        w0,
                        bracket(z, r, value, spacing),
                        None,
                    )
                )
            if out and out[-1][0].split(",")[0] == label:
                continue
        nlp, w0 = start_nlp(ctx, z)
        out.append((label, nlp, w0, None, None))
    return out


def start_nlp(ctx: Context, z: np.ndarray, dips: bool = True) -> tuple[DesignNLP, np.ndarray]:
    """The NLP of a start at the design ``z`` and its initial variables, read off a
    simulation of it; with ``dips``, the path constraints whose extreme lies inside a meshed
    phase of that simulation are held there exactly from the first solve (:func:`_start_dips`)."""
    branch, durations, runs = ctx.guess_run(z)
    held = _start_dips(ctx, z, runs) if dips else ()
    nlp = ctx.nlp(branch, dips=held)
    return nlp, ctx.start_w(nlp, z, durations, runs)


def _start_dips(ctx: Context, z: np.ndarray, runs) -> tuple[tuple[int, int], ...]:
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
        for k, _, values, at in history_samples(definition, con, states, P):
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


def _climbs(ctx: Context, points: list[np.ndarray], order: list[int], count: int,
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


def _boundary_points(ctx: Context, points: list[np.ndarray], r: int) -> list[np.ndarray]:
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


def _climb(ctx: Context, z0: np.ndarray, r: int) -> tuple[np.ndarray, tuple]:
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
            found = scan_candidates(ctx, None, z, r, 1)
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


def scan_candidates(ctx: Context, nlp: DesignNLP | None, z, r: int, count: int):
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


def _scanned_candidates(ctx: Context, nlp: DesignNLP | None, z, r: int, count: int):
    """:func:`scan_candidates`, scanned."""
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


def _scan_bounds(ctx: Context, r: int) -> tuple[float, float]:
    """The range of releases a scan covers (a release time strictly after 0)."""
    lo, hi = ctx.lb[r], ctx.ub[r]
    return (max(lo, 1e-9) if ctx.problem.release_variable == "t_release" else lo), hi


def _release_scan(ctx: Context, nlp: DesignNLP | None, z, r: int):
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


def peak_basin(ctx: Context, nlp: DesignNLP, z, r: int) -> tuple[float, float] | None:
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
    if not distance[k] <= BRACKET * scan_spacing(ctx, r):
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


def scan_spacing(ctx: Context, r: int) -> float:
    """How finely the scan resolves the release ``r``: its samples' spacing (a release time),
    or that of the second scan around a peak (an event's level)."""
    width = ctx.ub[r] - ctx.lb[r]
    if ctx.problem.definition.phases[-2].end == "time":
        return width / ctx.options.scan
    return width / (min(ctx.options.scan, EVENT_LEVELS) - 1) / PEAK_LEVELS


def _scan_merit(ctx: Context, nlp: DesignNLP, z, r: int, scan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
    f, g = mapped(hot(nlp.criteria), n)(Q, Z, T)  # every scan of every design: compiled once hot
    f, g = np.asarray(f).ravel(), np.asarray(g).reshape(-1, n)
    lbg, ubg = np.array(nlp.lbg_user)[:, None], np.array(nlp.ubg_user)[:, None]
    viol = np.sum(np.maximum(0, g - ubg) + np.maximum(0, lbg - g), axis=0) if g.size else np.zeros(n)
    margin = np.min(np.minimum(ubg - g, g - lbg), axis=0) if g.size else np.zeros(n)
    paths = problem.design.path_constraints
    if paths:
        bounds = np.asarray(mapped(hot(nlp.path_bounds), n)(Q, Z, T)).reshape(-1, n)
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


def _same_branch(record, branch: Branch) -> bool:
    """Whether a stored branch record is ``branch`` (a record without one is)."""
    if not record:
        return True
    return [bool(a) for a in record.get("active", [])] == list(branch.active) and [
        int(s) for s in record.get("signs", [])
    ] == list(branch.signs)
