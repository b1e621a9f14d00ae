"""Solve a design problem: scan, IPOPT from the best starts, verify, refine, report.

Strategy (global before local):

1. Starts: a warm start when one is given; otherwise the guess and ``starts - 1`` Halton
   points in the bounds. When the release time is a design variable, each start's release
   time comes from a dense release-time scan (:mod:`launchopt.optimize.scan`): the best
   local optima of the scan (up to three for the first start) each seed an IPOPT run. With
   other variables too, 16 designs per start are sampled and release-scanned and the best
   ``starts`` kept; the release time is scanned again at each converged design (and after a
   warm start, which follows its own peak), and IPOPT climbs again from a higher peak until
   there is none.
2. IPOPT polishes every start inside a moving trust region (:func:`_polish`); the best
   successful run wins.
3. Verification: the design is re-simulated by tight-tolerance CVODES, independently of the
   transcription. Each quantity the objective or a constraint names is compared; a
   deviation above ``verify_tol`` (relative to max(1, |value|)) refines the mesh (by the
   factor the method's order asks for, polished in a small trust region) up to
   ``refinements`` times. A design whose re-simulation breaks a constraint is not reported
   as optimal.
4. No successful run: an elastic NLP minimizes the total violation of the constraints. If
   it cannot reach zero the target is ``out_of_reach`` and the constraints report the best
   achievable values; otherwise IPOPT restarts from the feasible point, and a second
   failure is ``failed``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Mapping, Protocol

import numpy as np

from ..errors import SimulationError
from ..integrators import IntegratorOptions
from ..simulate import Throw, simulate
from ..trajectory import Trajectory
from .nlp import DesignNLP, RawResult, SymbolicThrow
from .scan import halton, local_optima, release_scan
from .solution import ConstraintReport, Solution
from .spec import QUANTITY_NAMES, Design, SolverOptions

#: Options of the verification re-simulation (the landing is located exactly whatever the
#: output grid; 0.05 is fine enough for pictures of the flight).
VERIFY_INTEGRATOR = IntegratorOptions(method="cvodes", rtol=1e-12, atol=1e-12, output_step=0.05)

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

#: Release-time scans at a converged design (multi-variable trebuchet problems), at most.
RESCANS = 10

#: Half-width of the default trust region, as a fraction of each variable's range, and how
#: many times it may move.
TRUST_REGION = 0.05
TRUST_STEPS = 20

#: ... and only those whose scanned merit is within this fraction of the best one's (the scan's
#: spacing resolves a peak's value far better than that; distinct peaks differ by more).
SCAN_MARGIN = 0.01


class DesignSource(Protocol):
    """What the designer needs from a problem (see :class:`launchopt.problem.Problem`)."""

    name: str
    design: Design
    solver_options: SolverOptions
    release_variable: str | None

    def named_values(self) -> dict[str, float]: ...

    def symbolic_throw(self, env: dict) -> SymbolicThrow: ...

    def design_throw(self, values: Mapping[str, float]) -> Throw: ...

    def variable_bounds(self, named: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...

    def nlp_cache(self) -> dict: ...


@dataclass
class _Verified:
    trajectory: Trajectory | None
    quantities: dict[str, float]
    deviation: dict[str, float]
    worst: float
    objective: float
    lhs: np.ndarray
    message: str = ""


def design_nlp(src: DesignSource, options: SolverOptions, named: Mapping[str, float] | None = None) -> DesignNLP:
    """The problem's NLP for these options, built once per problem and options."""
    cache = src.nlp_cache()
    if options not in cache:
        named = dict(named or src.named_values())
        lb, ub, guess = src.variable_bounds(named)
        scales = np.array([_scale(lo, hi, g) for lo, hi, g in zip(lb, ub, guess)])
        cache[options] = DesignNLP(src.design, list(named), src.symbolic_throw, scales, options,
                                   name=f"launchopt_{_c_name(src.name)}")
    return cache[options]


def _c_name(name: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in name)


def _scale(lo: float, hi: float, guess: float) -> float:
    finite = [abs(v) for v in (lo, hi) if math.isfinite(v)]
    return max(finite + [abs(guess), 1e-3]) if finite else max(abs(guess), 1.0)


def _describe(options: SolverOptions) -> str:
    if options.transcription == "collocation":
        return f"collocation degree={options.degree} intervals={options.intervals}"
    if options.integrator == "cvodes":
        return f"multiple_shooting/cvodes intervals={options.intervals}"
    return f"multiple_shooting/rk intervals={options.intervals} steps={options.steps}"


def solve_design(src: DesignSource, warm: Solution | None = None, options: SolverOptions | None = None,
                 trajectory: bool = True) -> Solution:
    """Solve the problem's design block (see the module docstring for the strategy).

    ``trajectory=False`` leaves the verified throw's histories out of the solution (studies
    keep only its quantities).
    """
    sol = _solve_design(src, warm, options or src.solver_options, trajectory)
    return sol if trajectory else replace(sol, trajectory=None)


def _solve_design(src: DesignSource, warm: Solution | None, options: SolverOptions, histories: bool) -> Solution:
    t_setup = time.perf_counter()
    named = src.named_values()
    nlp = design_nlp(src, options, named)
    setup_time = time.perf_counter() - t_setup
    t0 = time.perf_counter()
    theta = np.array([named[n] for n in nlp.named], dtype=float)
    lb, ub, guess = src.variable_bounds(named)
    starts = _starts(src, nlp, theta, lb, ub, guess, warm, options)
    previous = _previous_run(warm, nlp)
    runs = [_polish(nlp, theta, lb, ub, w0, label, bracket, previous if label == "warm" else None)
            for label, w0, bracket in starts]
    if src.release_variable in src.design.names and (len(src.design.names) > 1 or warm is not None):
        # the range is multi-peaked in the release time: a warm start follows its own peak,
        # which may no longer be the highest (a sweep over K): scan again at the optimum
        runs = [_rescan(src, nlp, theta, lb, ub, run, options) if run.success else run for run in runs]
    best = _best(runs, src.design.sense)
    iterations = sum(r.iterations for r in runs)
    ipopt_time = sum(r.solve_time for r in runs)
    if best is None:
        sol = _no_solution(src, nlp, theta, lb, ub, runs, starts, named, setup_time, t0, iterations)
        return replace(sol, ipopt_time=ipopt_time)
    verified = _verify(src, nlp, best, theta, histories)
    refinements = 0
    while verified.worst > options.verify_tol and refinements < options.refinements and verified.trajectory:
        refinements += 1
        options = options.refined(_refinement_factor(verified.worst, options))
        t_build = time.perf_counter()
        finer = design_nlp(src, options, named)
        setup_time += time.perf_counter() - t_build
        run = _polish(finer, theta, lb, ub, finer.initial_w(best.z, theta, best.flight_time), f"refined {options.steps}",
                      _trust_region(best.z, lb, ub))
        iterations += run.iterations
        ipopt_time += run.solve_time
        if not run.success:  # the coarse optimum is an artefact of its mesh (e.g. just beyond reach)
            sol = _no_solution(src, finer, theta, lb, ub, [run], starts, named, setup_time, t0, iterations)
            return replace(sol, ipopt_time=ipopt_time,
                           message=f"{sol.message} (on the refined mesh: {_describe(options)})")
        nlp, best = finer, run
        verified = _verify(src, nlp, best, theta, histories)
    sol = _report(src, nlp, best, verified, theta, named, setup_time, time.perf_counter() - t0, iterations,
                  len(runs) + refinements, options)
    return replace(sol, ipopt_time=ipopt_time)


def _previous_run(warm: Solution | None, nlp: DesignNLP) -> RawResult | None:
    """The multipliers of a warm start's solution, when they belong to this NLP."""
    if warm is None or "lam_g" not in warm.warm:
        return None
    lam_g, lam_x = (np.asarray(warm.warm.get(k, []), dtype=float) for k in ("lam_g", "lam_x"))
    if lam_g.size != nlp.lbg.size or lam_x.size != nlp.nw:
        return None
    w = np.asarray(warm.warm["w"], dtype=float)
    return RawResult(True, "warm", 0, w, w[: nlp.nz] * nlp.scales, float(warm.warm["flight_time"]), warm.objective,
                     {}, np.zeros(0), np.zeros(0), 0.0, 0.0, "warm", lam_g, lam_x, float(warm.warm.get("fscale", 1.0)))


def _refinement_factor(worst: float, options: SolverOptions) -> int:
    """How much finer the mesh must be: RK4's and collocation's errors fall as h**4 (degree 3:
    h**(2d) at the mesh points), aimed at a third of the tolerance, as a power of 2 in [2, 16]."""
    order = 4 if options.transcription == "multiple_shooting" else 2 * options.degree
    need = (3 * worst / options.verify_tol) ** (1 / order) if math.isfinite(worst) else 2
    return int(min(16, max(2, 2 ** math.ceil(math.log2(max(need, 1.0))))))


def _polish(nlp: DesignNLP, theta, lb, ub, w0, label: str, box=None, warm: RawResult | None = None) -> RawResult:
    """IPOPT from a start, inside a trust region that moves.

    The range of a trebuchet is sharply peaked (in the release time, and through it in every
    length), and IPOPT's first quasi-Newton steps can leap from one peak to another, lower
    one. So IPOPT runs in a box around the start (``box``: the bracket of a scanned peak or a
    refinement's trust region; by default TRUST_REGION of each variable's range); a solution
    on the box's edge recentres a box twice as wide, and only an improvement is accepted.
    A start whose box holds no feasible point is solved in the full bounds.
    """
    z0 = np.clip(w0[: nlp.nz] * nlp.scales, lb, ub)  # a predicted warm start may overshoot a bound
    w0 = np.concatenate([z0 / nlp.scales, w0[nlp.nz:]])
    width = np.where(np.isfinite(ub - lb), TRUST_REGION * (ub - lb), TRUST_REGION * np.maximum(np.abs(z0), 1.0))
    low, high = z0 - width, z0 + width
    if box is not None:  # a given box where it is finite, the default elsewhere
        low = np.where(np.isfinite(box[0]), box[0], low)
        high = np.where(np.isfinite(box[1]), box[1], high)
    sign = 1.0 if nlp.design.sense == "minimize" else -1.0
    current: RawResult | None = None
    iterations = 0
    on_edge = np.zeros(len(z0), dtype=bool)
    for _ in range(TRUST_STEPS):
        blb, bub = np.maximum(lb, low), np.minimum(ub, high)
        run = nlp.solve(theta, blb, bub, w0, warm=warm, start=label)
        warm = None
        iterations += run.iterations
        if not run.success:
            if current is not None and on_edge.any():  # the last optimum was only the box's
                current = _beyond_box(nlp, theta, lb, ub, current, sign)
                iterations += current.iterations
            break
        if current is not None and sign * run.objective >= sign * current.objective:
            break
        current = run
        edge = 1e-9 * np.maximum(1.0, np.abs(run.z))
        on_edge = ((run.z - blb <= edge) & (blb > lb)) | ((bub - run.z <= edge) & (bub < ub))
        if not on_edge.any():
            break
        half = np.where(np.isfinite(high - low), high - low, np.inf)  # twice as wide, centred on the new point
        low, high = run.z - half, run.z + half
        w0 = run.w
    if current is None:  # no feasible point near the start: the full bounds
        current = nlp.solve(theta, lb, ub, w0, start=label + ", unboxed")
        iterations += current.iterations
    current.iterations = iterations
    return current


def _beyond_box(nlp: DesignNLP, theta, lb, ub, edge: RawResult, sign: float) -> RawResult:
    """A trust region's optimum on its edge, when the wider box failed: IPOPT in the full
    bounds from there. If that fails too the edge point is no optimum and the run fails."""
    full = nlp.solve(theta, lb, ub, edge.w, start=edge.start + ", unboxed")
    if full.success and sign * full.objective <= sign * edge.objective:
        return full
    failed = replace(edge, success=False, status=f"{full.status} (beyond the trust region at {edge.z})")
    failed.iterations = full.iterations
    return failed


def _rescan(src, nlp: DesignNLP, theta, lb, ub, run: RawResult, options: SolverOptions) -> RawResult:
    """Once the other variables have moved, another peak of the release time may be the
    higher one: scan again at the converged design and climb from a better peak, until the
    scan finds none (IPOPT alone follows the peak it started on)."""
    names = list(src.design.names)
    r = names.index(src.release_variable)
    sign = 1.0 if src.design.sense == "minimize" else -1.0
    spacing = (ub[r] - lb[r]) / options.scan
    for _ in range(RESCANS):
        found = _scan_candidates(src, nlp, theta, run.z, r, lb[r], ub[r], 1, options.scan)
        if not found or abs(found[0][0] - run.z[r]) <= BRACKET * spacing:
            return run
        t_rel, D, _ = found[0]
        z = run.z.copy()
        z[r] = t_rel
        box = (np.where(np.arange(len(z)) == r, t_rel - BRACKET * spacing, -np.inf),
               np.where(np.arange(len(z)) == r, t_rel + BRACKET * spacing, np.inf))
        new = _polish(nlp, theta, lb, ub, nlp.initial_w(z, theta, D), run.start + ", rescanned", box)
        new.iterations += run.iterations
        if not (new.success and sign * new.objective < sign * run.objective - 1e-9 * max(1.0, abs(run.objective))):
            return run
        run = new
    return run


def _trust_region(z: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A small box around ``z``: a finer mesh moves the optimum by its discretization error."""
    width = np.where(np.isfinite(ub - lb), 1e-3 * (ub - lb), 1e-3 * np.maximum(np.abs(z), 1.0))
    width = np.maximum(width, 1e-3 * np.abs(z))
    return z - width, z + width


def _starts(src, nlp: DesignNLP, theta, lb, ub, guess, warm: Solution | None, options: SolverOptions) -> list[tuple]:
    """(label, initial variable vector, box or None) of every IPOPT run to make."""
    names = list(src.design.names)
    if warm is not None and warm.variables:
        z = np.array([warm.variables.get(n, g) for n, g in zip(names, guess)])
        w = np.asarray(warm.warm.get("w", []), dtype=float)
        if w.size == nlp.nw:
            w = w.copy()
            w[: nlp.nz] = z / nlp.scales
            return [("warm", w, None)]
        D = float(warm.warm.get("flight_time", warm.quantities.get("flight_time", nlp.flight_time_guess(z, theta))))
        return [("warm", nlp.initial_w(z, theta, D), None)]
    r = names.index(src.release_variable) if src.release_variable in names else None
    count = options.starts
    # a trebuchet with more to choose than the release time: sample many designs, scan the
    # release time of each, and start IPOPT from the best `starts` of them
    sampled = count * SAMPLES_PER_START if r is not None and len(names) > 1 and count > 1 else count
    points = [np.clip(guess, lb, ub)]
    if sampled > 1:
        for h in halton(sampled - 1, len(names)):
            finite = np.isfinite(lb) & np.isfinite(ub)
            spread = np.where(finite, lb + h * (ub - lb), guess * (0.5 + h))
            points.append(np.where(np.isfinite(spread), spread, guess))
    out = []
    if sampled > count:
        ranked = []
        for k, z in enumerate(points):
            found = _scan_candidates(src, nlp, theta, z, r, lb[r], ub[r], 1, options.scan)
            if found:
                ranked.append((found[0][2], k))
        keep = {k for _, k in sorted(ranked)[:count]} | {0}
        points = [z for k, z in enumerate(points) if k in keep]
    for k, z in enumerate(points):
        label = "guess" if k == 0 else f"start {k + 1}"
        if r is None:
            out.append((label, nlp.initial_w(z, theta, nlp.flight_time_guess(z, theta)), None))
            continue
        spacing = (ub[r] - lb[r]) / options.scan
        for t_rel, D, _ in _scan_candidates(src, nlp, theta, z, r, lb[r], ub[r], SCAN_CANDIDATES if k == 0 else 1,
                                            options.scan):
            zc = z.copy()
            zc[r] = t_rel
            bracket = (np.where(np.arange(len(z)) == r, t_rel - BRACKET * spacing, -np.inf),
                       np.where(np.arange(len(z)) == r, t_rel + BRACKET * spacing, np.inf))
            out.append((f"{label}, scan t={t_rel:.4g}", nlp.initial_w(zc, theta, D), bracket))
        if not out or out[-1][0].split(",")[0] != label:  # the scan found nothing that lands
            out.append((label, nlp.initial_w(z, theta, nlp.flight_time_guess(z, theta)), None))
    return out


def _scan_candidates(src, nlp: DesignNLP, theta, z, r: int, t_low: float, t_high: float, count: int, samples: int):
    names = list(src.design.names)
    if not (math.isfinite(t_low) and math.isfinite(t_high)):
        return []
    throw = src.design_throw(dict(zip(names, z)) | {names[r]: t_high})
    try:
        times, q = release_scan(throw, max(t_low, 1e-9), t_high, samples)
    except SimulationError:
        return []
    n = len(times)
    Q = np.vstack([q[name] for name in QUANTITY_NAMES])
    Z = np.repeat(np.asarray(z, float)[:, None], n, axis=1)
    Z[r] = times
    f, g = nlp.criteria.map(n)(Q, Z, np.repeat(theta[:, None], n, axis=1))
    f, g = np.asarray(f).ravel(), np.asarray(g).reshape(-1, n)
    sign = 1.0 if src.design.sense == "minimize" else -1.0
    lbg, ubg = np.array(nlp.lbg_user)[:, None], np.array(nlp.ubg_user)[:, None]
    viol = np.sum(np.maximum(0, g - ubg) + np.maximum(0, lbg - g), axis=0) if g.size else np.zeros(n)
    margin = np.min(np.minimum(ubg - g, g - lbg), axis=0) if g.size else np.zeros(n)
    lands = np.isfinite(q["flight_time"]) & np.isfinite(f)
    feasible = lands & (viol <= 1e-9)
    if feasible.any():
        merit = np.where(feasible, sign * f, np.inf)
        if np.ptp(merit[feasible]) <= 1e-12 * max(1.0, np.abs(merit[feasible]).max()):
            merit = np.where(feasible, -margin, np.inf)  # the objective ignores the release time
    else:
        merit = np.where(lands, viol, np.inf)
    picks = local_optima(merit, count)
    if picks:
        best = merit[picks[0]]
        picks = [k for k in picks if merit[k] - best <= SCAN_MARGIN * max(abs(best), 1e-12)]
    # the rank of a pick: feasible ones by objective, before infeasible ones by violation
    return [(float(times[k]), float(q["flight_time"][k]), (not feasible[k], float(merit[k]))) for k in picks]


def _best(runs: list[RawResult], sense: str) -> RawResult | None:
    """The successful run with the best objective."""
    good = [r for r in runs if r.success]
    if not good:
        return None
    sign = 1.0 if sense == "minimize" else -1.0
    return min(good, key=lambda r: sign * r.objective)


def _simulated_quantities(traj: Trajectory) -> dict[str, float]:
    return {
        "range": traj.range,
        "flight_time": traj.flight_time,
        "revolutions": traj.revolutions,
        "release_time": traj.release.t if traj.release else 0.0,
        "release_speed": traj.departure_speed,
        "release_angle": traj.departure_angle,
        "impact_speed": traj.impact_speed,
        "spin_rate": traj.spin_rate,
        "max_height": traj.max_height,
        "landing_x": traj.landing.x,
        "landing_y": traj.landing.y,
    }


def _verify(src, nlp: DesignNLP, run: RawResult, theta, histories: bool = True) -> _Verified:
    values = dict(zip(src.design.names, run.z))
    try:  # the NLP's flight time only sizes the first window: the landing is found independently
        traj = simulate(src.design_throw(values), VERIFY_INTEGRATOR, flight_time=run.flight_time, histories=histories)
    except (SimulationError, ValueError) as err:
        return _Verified(None, {}, {}, math.inf, math.nan, np.full(nlp.n_user, np.nan), f"re-simulation failed: {err}")
    q = _simulated_quantities(traj)
    used = set(src.design.quantities_used()) | {"range", "flight_time"}
    deviation = {k: abs(run.quantities[k] - q[k]) for k in QUANTITY_NAMES if k in used}
    worst = max((d / max(1.0, abs(q[k])) for k, d in deviation.items()), default=0.0)
    f, g = nlp.criteria(np.array([q[k] for k in QUANTITY_NAMES]), run.z, theta)
    return _Verified(traj, q, deviation, worst, float(f), np.asarray(g).ravel())


def _constraint_reports(src, nlp: DesignNLP, lhs: np.ndarray, multipliers: np.ndarray, rhs: list[float]):
    reports = []
    for i, con in enumerate(src.design.constraints):
        value = float(lhs[i]) + rhs[i]
        scale = max(1.0, abs(rhs[i]))
        active = con.op == "==" or abs(float(lhs[i])) <= ACTIVE_TOL * scale
        reports.append(ConstraintReport(con.text, value, rhs[i], con.op, bool(active), float(multipliers[i])))
    return tuple(reports)


def _rhs_values(src, nlp: DesignNLP, run: RawResult, theta, q: Mapping[str, float]) -> list[float]:
    """Numeric right sides of the constraints at the design (for the report)."""
    qv = np.array([q.get(k, run.quantities[k]) for k in QUANTITY_NAMES])
    return [float(v) for v in np.asarray(nlp.sides(qv, run.z, theta)[1]).ravel()]


def _report(src, nlp, best: RawResult, verified: _Verified, theta, named, setup_time, solve_time, iterations,
            starts, options) -> Solution:
    q = verified.quantities or best.quantities
    rhs = _rhs_values(src, nlp, best, theta, q)
    lhs = verified.lhs if verified.trajectory is not None else best.lhs
    constraints = _constraint_reports(src, nlp, lhs, best.multipliers, rhs)
    worst_violation = max((c.violation / max(1.0, abs(c.rhs)) for c in constraints), default=0.0)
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
        variables=dict(zip(src.design.names, map(float, best.z))),
        quantities=q,
        verification=verified.deviation,
        constraints=constraints,
        iterations=iterations,
        ipopt_status=best.status,
        setup_time=setup_time,
        solve_time=solve_time,
        transcription=_describe(options),
        starts=starts,
        trajectory=verified.trajectory,
        warm={"w": best.w, "flight_time": best.flight_time, "lam_g": best.lam_g, "lam_x": best.lam_x,
              "fscale": best.fscale, "mesh": {"steps": options.steps, "intervals": options.intervals}},
        parameters=dict(named),
    )


def _no_solution(src, nlp: DesignNLP, theta, lb, ub, runs, starts, named, setup_time, t0, iterations) -> Solution:
    """Tell an unreachable target from a solver failure (elastic NLP), with the best values."""
    seed = min(runs, key=lambda r: r.max_violation) if runs else None
    if nlp.n_user == 0:  # nothing the design must reach: the solver itself failed
        best = seed
        return Solution("failed", f"IPOPT failed ({best.status}) from every start", math.nan,
                        dict(zip(src.design.names, map(float, best.z))), best.quantities, {}, (), iterations,
                        best.status, setup_time, time.perf_counter() - t0, _describe(nlp.options), len(runs), None,
                        {"w": best.w, "flight_time": best.flight_time}, dict(named))
    w0 = seed.w if seed is not None else starts[0][1]  # (label, w0, bracket)
    elastic = nlp.solve_elastic(theta, lb, ub, w0)
    iterations += elastic.iterations
    total = float(sum(max(0.0, v) for v in _violations(nlp, elastic.lhs)))
    scale = max([1.0] + [abs(v) for v in elastic.lhs])
    if elastic.success and total <= FEASIBILITY_TOL * scale:
        retry = nlp.solve(theta, lb, ub, elastic.w, start="from the elastic solution")
        iterations += retry.iterations
        if retry.success:
            verified = _verify(src, nlp, retry, theta)
            return _report(src, nlp, retry, verified, theta, named, setup_time, time.perf_counter() - t0, iterations,
                           len(runs) + 2, nlp.options)
        best, status = retry, "failed"
        message = f"IPOPT failed ({retry.status}) although the constraints can be met"
    elif elastic.success:
        best, status = elastic, "out_of_reach"
        verified = _verify(src, nlp, elastic, theta)
        q = verified.quantities or elastic.quantities
        rhs = _rhs_values(src, nlp, elastic, theta, q)
        lhs = verified.lhs if verified.trajectory is not None else elastic.lhs
        cons = _constraint_reports(src, nlp, lhs, np.zeros(nlp.n_user), rhs)
        missed = [f"{c.text} (best achievable {c.lhs:.8g})" for c in cons if c.violation > FEASIBILITY_TOL * max(1, abs(c.rhs))]
        message = "out of reach within the bounds: " + "; ".join(missed)
        return Solution(status, message, math.nan, dict(zip(src.design.names, map(float, elastic.z))), q,
                        verified.deviation, cons, iterations, elastic.status, setup_time, time.perf_counter() - t0,
                        _describe(nlp.options), len(runs) + 1, verified.trajectory,
                        {"w": elastic.w, "flight_time": elastic.flight_time}, dict(named))
    else:
        best, status = seed or elastic, "failed"
        message = f"IPOPT failed ({seed.status if seed else elastic.status}); the elastic problem failed too"
    rhs = _rhs_values(src, nlp, best, theta, best.quantities)
    return Solution(status, message, math.nan, dict(zip(src.design.names, map(float, best.z))), best.quantities, {},
                    _constraint_reports(src, nlp, best.lhs, np.zeros(nlp.n_user), rhs), iterations, best.status,
                    setup_time, time.perf_counter() - t0, _describe(nlp.options), len(runs) + 1, None,
                    {"w": best.w, "flight_time": best.flight_time}, dict(named))


def _violations(nlp: DesignNLP, lhs: np.ndarray) -> list[float]:
    return [max(v - hi, lo - v, 0.0) for v, lo, hi in zip(lhs, nlp.lbg_user, nlp.ubg_user)]
