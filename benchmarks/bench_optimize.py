"""Speed of optimal design: launchopt's solve against the scipy way, in the same run.

For every design problem (the top-level problems/*.yaml with a design block, and
problems/peers/pytrebuchet_hcw_design.yaml and _design_taut.yaml):

- launchopt: the set-up time of the first ``problem.solve()`` in this process (deriving the
  throw and building the NLP; compiled code is loaded from the disk cache after the first run
  on a machine), then the median over ``--repeat`` further solves of the wall time (scan,
  IPOPT, CVODES verification), of ``sol.ipopt_time`` (IPOPT alone, as the solution reports
  it), of the wall time of every ``DesignNLP.solve`` call measured from outside ("NLP
  calls": IPOPT with the NLP evaluations just before and after it; ``sol.ipopt_time`` counts
  every IPOPT run, the trust-region polishes' and the elastic ones), the IPOPT iterations, the status and the
  objective; "agreement" is the scipy way's throw at launchopt's optimum against launchopt's
  verified quantities (largest deviation relative to max(1, |value|));
- the scipy way: ``scipy.optimize.minimize`` with finite differences over the scipy-way
  simulator (:mod:`scipy_way`: solve_ivp DOP853 at rtol = atol = 1e-10, the phases' CasADi
  right-hand sides called from Python) from the file's guess: its wall time, the number of
  simulations and the objective it reached, re-simulated. The last simulation is cached (as
  pytrebuchet's DesignOptimizer does), so an objective and its constraints at the same point
  cost one throw; a throw that fails is a penalty (objective 1e6 worse, constraints -1e6).

  - the paper's problems: SLSQP (ftol 1e-10, at most 200 iterations) on variables scaled by
    their bounds and the objective scaled by its value at the guess, the file's constraints
    as SLSQP constraints;
  - a release time that is the only design variable, where SLSQP from the guess stops on a
    lower peak (M1's release): also a grid over the release, then SLSQP from its best point,
    the coarsest grid of 10, 20, 40, ... points whose polish reaches launchopt's optimum (the
    scipy way at its cheapest there; each grid timed on its own);
  - the HCW designs as pytrebuchet's DesignOptimizer does it: ``minimize(-range)``, unscaled,
    scipy's default options; the plain design by L-BFGS-B (scipy's choice for bounds alone)
    and by SLSQP; the taut one by SLSQP with the physical tension constraint: the minimum
    over the sling phase of ``sling_tension`` (the phase's ``forces['sling_tension']``
    Function on solve_ivp's dense output every 1 ms, the phase's ends included) >= 0
    (L-BFGS-B cannot take a constraint).

The table gives the ratio scipy time / launchopt time and the objectives side by side. A
local method from the guess may stop on a lower peak than launchopt's scanned, multi-start
solve (the release-timed trebuchets have several): the last column says so, and says when
the scipy way ends infeasible.

``--transcription collocation`` (or ``cvodes``) solves launchopt's side in that
transcription, its other options their defaults (the scipy way does not change).

``--profile NAME`` instead profiles one solve of that problem (after a first one) with
cProfile and prints the top calls by cumulative time, then times another solve Function by
Function (:mod:`functiontimes`).

Run: ``python benchmarks/bench_optimize.py [--repeat N] [--only NAME ...] [--skip-scipy]
[--profile NAME]``.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import math
import os
import pstats
import statistics
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy_way
from functiontimes import function_times
from scipy.optimize import minimize

import launchopt
from launchopt.errors import LaunchoptError
from launchopt.optimize.nlp import DesignNLP
from launchopt.sensitivities import scenario_problems

ROOT = Path(__file__).resolve().parents[1]
PEERS = ("peers/pytrebuchet_hcw_design.yaml", "peers/pytrebuchet_hcw_design_taut.yaml")
TOL = 1e-10
PENALTY = 1e6


def design_problems() -> list[str]:
    """Problem files (relative to problems/) with a design block: the top-level ones, then the
    HCW designs."""
    top = [p.name for p in sorted((ROOT / "problems").glob("*.yaml")) if launchopt.load(p).design is not None]
    return top + list(PEERS)


def stem(rel: str) -> str:
    return Path(rel).stem


# -- the scipy way -----------------------------------------------------------------------------

class ScipyWay:
    """A problem file's design evaluated through the scipy-way simulator, the last throw cached.

    A design with ``scenarios`` is evaluated in every scenario (one throw each): every
    constraint must hold in each, and the objective combines them as the file says (the
    worst or the mean), as launchopt's robust NLP does."""

    def __init__(self, problem: launchopt.Problem, rtol: float = TOL):
        self.problem, self.rtol = problem, rtol
        self.cases = scenario_problems(problem) if problem.design.scenarios else [problem]
        self.definitions = [case.definition() for case in self.cases]
        self.design = problem.design
        self.names = self.design.names
        self.lower, self.upper, self.guess = problem.variable_bounds()
        self.simulations = 0
        self._key, self._env = None, None

    def env(self, x) -> list[dict[str, float]] | None:
        """Per scenario: named parameters, design variables, model parameters and quantities
        at the design ``x`` (None where a throw fails)."""
        key = tuple(float(v) for v in x)
        if key == self._key:
            return self._env
        values = dict(zip(self.names, key))
        envs = []
        try:
            for case, definition in zip(self.cases, self.definitions):
                self.simulations += 1
                P = case.input_values(values)
                throw = scipy_way.simulate(definition, P, self.rtol)
                q = dict(throw.quantities)
                for pc in self.design.path_constraints:
                    _, h = throw.history(definition, P, pc.history, pc.phases)
                    q[pc.quantity] = float(h.min() if pc.op == ">=" else h.max())
                envs.append({**case.values(values), **q})
        except (scipy_way.ScipyWayError, LaunchoptError, ValueError):
            envs = None
        self._key, self._env = key, envs
        return envs

    def objective(self, envs) -> float:
        """The file's objective, as a value to minimize (scenarios: the worst or the mean)."""
        sign = 1.0 if self.design.sense == "minimize" else -1.0
        values = [sign * self.design.objective.evaluate(env) for env in envs]
        return float(np.mean(values)) if self.design.combine == "mean" else max(values)

    def value(self, envs) -> float:
        """The objective in the file's sense (not negated)."""
        sign = 1.0 if self.design.sense == "minimize" else -1.0
        return sign * self.objective(envs)

    def margins(self, envs) -> list[tuple[str, float]]:
        """Every constraint in every scenario as (type, margin): 'eq' margins are 0 where they
        hold, 'ineq' ones >= 0."""
        out = []
        for env in envs:
            for con in self.design.constraints:
                d = con.lhs.evaluate(env) - con.rhs.evaluate(env)
                out.append(("eq" if con.op == "==" else "ineq", -d if con.op == "<=" else d))
            for pc in self.design.path_constraints:
                d = env[pc.quantity] - pc.bound.evaluate(env)
                out.append(("ineq", d if pc.op == ">=" else -d))
        return out

    def violation(self, envs) -> float:
        """Largest violation of a constraint in any scenario, relative to max(1, |right side|)."""
        worst = 0.0
        for env in envs:
            for con in self.design.constraints:
                rhs = con.rhs.evaluate(env)
                d = con.lhs.evaluate(env) - rhs
                v = abs(d) if con.op == "==" else max(0.0, d if con.op == "<=" else -d)
                worst = max(worst, v / max(1.0, abs(rhs)))
            for pc in self.design.path_constraints:
                bound = pc.bound.evaluate(env)
                d = env[pc.quantity] - bound
                worst = max(worst, max(0.0, -d if pc.op == ">=" else d) / max(1.0, abs(bound)))
        return worst


@dataclass
class ScipyResult:
    method: str
    time: float
    simulations: int
    objective: float
    violation: float
    variables: dict[str, float]
    message: str


def _result(way: ScipyWay, method: str, elapsed: float, x, message: str) -> ScipyResult:
    sims = way.simulations
    env = way.env(x)
    if env is None:
        return ScipyResult(method, elapsed, sims, math.nan, math.inf, dict(zip(way.names, x)), message)
    variables = dict(zip(way.names, map(float, x)))
    violation = max(way.violation(env), path_violation(way.problem, variables))
    return ScipyResult(method, elapsed, sims, way.value(env), violation, variables, message)


def path_violation(problem: launchopt.Problem, variables: dict[str, float]) -> float:
    """How far the design breaks its path constraints by launchopt's dense check, its extremes
    refined between the samples, relative to max(1, |bound|, the history's size) as the
    verification measures it: the scipy way samples a
    history every 1 ms, and a sharp dip of the sling's tension between samples passes it (the
    taut HCW design once reached 150.8413, 4e-5 above the optimum, with a tension of -0.10 N)."""
    dp = problem.design_problem()
    if not dp.design.path_constraints:
        return 0.0
    from launchopt.optimize import design_nlp

    traj = problem.simulate(variables, launchopt.IntegratorOptions(rtol=1e-12, atol=1e-12), refine_extremes=True)
    nlp = design_nlp(dp)
    qv = np.array([traj.values.get(k, math.nan) for k in nlp.quantity_names])
    z = np.array([variables[n] for n in dp.design.names])
    bounds = np.asarray(nlp.path_bounds(qv, z, dp.theta)).ravel()
    worst = 0.0
    for con, bound in zip(dp.design.path_constraints, bounds):
        value = traj.values[con.quantity]
        gap = value - bound if con.op == ">=" else bound - value
        size = max((float(np.max(np.abs(ph.forces[con.history]))) for ph in traj.phases
                    if ph.name in con.phases and con.history in ph.forces), default=1.0)
        worst = max(worst, -gap / max(1.0, abs(bound), size))
    return worst


def scipy_slsqp_scaled(problem: launchopt.Problem) -> ScipyResult:
    """SLSQP with finite differences from the file's guess, variables scaled by their bounds
    and the objective by its value at the guess (unscaled, SLSQP stalls on J1^2 + J2^2 ~ 1e6)."""
    way = ScipyWay(problem)
    lb, ub, guess = way.lower, way.upper, way.guess
    scale = np.where(np.isfinite(ub), np.maximum(np.abs(ub), 1e-3), np.maximum(np.abs(guess), 1.0))
    env0 = way.env(guess)
    fscale = max(abs(way.objective(env0)), 1e-6) if env0 is not None else 1.0
    n_cons = (len(problem.design.constraints) + len(problem.design.path_constraints)) * len(way.cases)

    def objective(z):
        env = way.env(z * scale)
        return PENALTY if env is None else way.objective(env) / fscale

    def constraint(z, i):
        env = way.env(z * scale)
        return -PENALTY if env is None else way.margins(env)[i][1]

    kinds = [k for k, _ in way.margins(env0)] if env0 is not None else ["ineq"] * n_cons
    cons = [{"type": kinds[i], "fun": constraint, "args": (i,)} for i in range(n_cons)]
    way.simulations, way._key = 0, None
    t0 = time.perf_counter()
    res = minimize(objective, guess / scale, method="SLSQP", bounds=list(zip(lb / scale, ub / scale)),
                   constraints=cons, options={"ftol": TOL, "maxiter": 200})
    elapsed = time.perf_counter() - t0
    return _result(way, "SLSQP", elapsed, res.x * scale, res.message)


def scipy_pytrebuchet(problem: launchopt.Problem, method: str) -> ScipyResult:
    """pytrebuchet's DesignOptimizer: minimize(-range) unscaled from the guess, scipy's defaults,
    the tension constraint (if the file has one) as an SLSQP inequality."""
    way = ScipyWay(problem)

    def objective(x):
        env = way.env(x)
        return PENALTY if env is None else way.objective(env)

    def tension(x):
        env = way.env(x)
        return -PENALTY if env is None else way.margins(env)[0][1]

    cons = [{"type": "ineq", "fun": tension}] if problem.design.path_constraints else []
    t0 = time.perf_counter()
    res = minimize(objective, way.guess, method=method, bounds=list(zip(way.lower, way.upper)), constraints=cons)
    elapsed = time.perf_counter() - t0
    return _result(way, method, elapsed, res.x, res.message)


#: Grids over the release that the scipy way tries, coarsest first (see :func:`scipy_grid_slsqp`).
GRIDS = (10, 20, 40, 80, 160, 320)


def scipy_grid_slsqp(problem: launchopt.Problem, optimum: float) -> ScipyResult:
    """The scipy way for a release time that is the only design variable, where SLSQP from the
    guess stops on a lower peak: a grid over the release's bounds, then SLSQP (as
    :func:`scipy_slsqp_scaled`) from the grid's best point. Each grid of GRIDS is run on its own,
    coarsest first, and the first whose polish reaches launchopt's ``optimum`` (to 1e-6) is
    reported: the scipy way at its cheapest for this problem (a finer grid may still miss the
    peak that a coarser one hit)."""
    for n in GRIDS:
        last = _grid_run(problem, n)
        if reaches(last, optimum):
            break
    return last


def _grid_run(problem: launchopt.Problem, n: int) -> ScipyResult:
    """A grid of ``n`` release times, then SLSQP from its best point (see :func:`scipy_grid_slsqp`)."""
    way = ScipyWay(problem)
    lb, ub = way.lower, way.upper
    t0 = time.perf_counter()
    grid = np.linspace(lb[0], ub[0], n)
    values = [(PENALTY if env is None else way.objective(env)) for env in (way.env(np.array([t])) for t in grid)]
    start = np.array([grid[int(np.argmin(values))]])
    scale, fscale = ub, max(abs(min(values)), 1e-6)

    def objective(z):
        env = way.env(z * scale)
        return PENALTY if env is None else way.objective(env) / fscale

    res = minimize(objective, start / scale, method="SLSQP", bounds=list(zip(lb / scale, ub / scale)),
                   options={"ftol": TOL, "maxiter": 200})
    return _result(way, f"grid of {n} + SLSQP", time.perf_counter() - t0, res.x * scale, res.message)


def reaches(result: ScipyResult, optimum: float) -> bool:
    """Whether a scipy-way run ends feasible at launchopt's optimum (to 1e-6, relative)."""
    return result.violation <= 1e-6 and abs(result.objective - optimum) <= 1e-6 * max(1.0, abs(optimum))


def scipy_runs(rel: str, problem: launchopt.Problem, optimum: float) -> list[ScipyResult]:
    if rel in PEERS:
        methods = ["SLSQP"] if problem.design.path_constraints else ["L-BFGS-B", "SLSQP"]
        return [scipy_pytrebuchet(problem, m) for m in methods]
    runs = [scipy_slsqp_scaled(problem)]
    only_release = list(problem.design.names) == ["t_release"] and not problem.design.constraints
    if only_release and not reaches(runs[0], optimum):  # SLSQP from the guess stopped on a lower peak
        runs.append(scipy_grid_slsqp(problem, optimum))
    return runs


# -- launchopt ---------------------------------------------------------------------------------

@dataclass
class LaunchoptResult:
    setup: float
    first: float
    wall: float
    ipopt: float
    nlp_calls: float
    iterations: int
    status: str
    objective: float
    variables: dict[str, float]
    quantities: dict[str, float]


class _NLPClock:
    """Wall time of every ``DesignNLP.solve`` / ``solve_elastic`` call (IPOPT with the NLP's
    evaluations before and after it), by wrapping the methods while it is entered."""

    def __enter__(self):
        self.elapsed = 0.0
        self._saved = {name: getattr(DesignNLP, name) for name in ("solve", "solve_elastic")}
        for name, method in self._saved.items():
            setattr(DesignNLP, name, self._timed(method))
        return self

    def _timed(self, method):
        def timed(nlp, *args, **kwargs):
            t0 = time.perf_counter()
            try:
                return method(nlp, *args, **kwargs)
            finally:
                self.elapsed += time.perf_counter() - t0
        return timed

    def __exit__(self, *exc):
        for name, method in self._saved.items():
            setattr(DesignNLP, name, method)


#: ``--transcription``: the solver options of each way of transcribing (their defaults otherwise).
TRANSCRIPTIONS = {"default": {}, "collocation": {"transcription": "collocation"}, "cvodes": {"integrator": "cvodes"}}


def launchopt_runs(problem: launchopt.Problem, repeat: int, options: dict | None = None) -> LaunchoptResult:
    options = options or {}
    t0 = time.perf_counter()
    first = problem.solve(**options)
    first_wall = time.perf_counter() - t0
    walls, ipopts, calls, sols = [], [], [], []
    for _ in range(repeat):
        with _NLPClock() as clock:
            t0 = time.perf_counter()
            sol = problem.solve(**options)
            walls.append(time.perf_counter() - t0)
        calls.append(clock.elapsed)
        ipopts.append(sol.ipopt_time)
        sols.append(sol)
    sol = sols[-1] if sols else first
    return LaunchoptResult(first.setup_time, first_wall, statistics.median(walls) if walls else first_wall,
                           statistics.median(ipopts) if ipopts else first.ipopt_time,
                           statistics.median(calls) if calls else math.nan,
                           int(statistics.median(s.iterations for s in sols)) if sols else first.iterations,
                           sol.status, sol.objective, dict(sol.variables), dict(sol.quantities))


def agreement(problem: launchopt.Problem, mine: LaunchoptResult) -> str:
    """The scipy way's throw at launchopt's optimum against launchopt's verified quantities."""
    try:
        throw = scipy_way.simulate_problem(problem, mine.variables)
    except (scipy_way.ScipyWayError, LaunchoptError) as err:
        return f"scipy way fails at launchopt's optimum: {err}"
    d, _ = scipy_way.deviation(throw.quantities, mine.quantities)
    return f"{d:.0e}"


def verdict(problem: launchopt.Problem, mine: LaunchoptResult, theirs: ScipyResult) -> str:
    if not math.isfinite(theirs.objective):
        return "scipy way ends on a failed throw"
    notes = []
    if theirs.violation > 1e-6:
        notes.append(f"infeasible (violation {theirs.violation:.1e})")
    sign = 1.0 if problem.design.sense == "maximize" else -1.0
    gap = sign * (theirs.objective - mine.objective) / max(1.0, abs(mine.objective))
    if gap < -1e-6:
        notes.append(f"lower peak ({gap:+.1e})" if sign > 0 else f"worse ({gap:+.1e})")
    elif gap > 1e-6:
        notes.append(f"better than launchopt ({gap:+.1e})")
    else:
        notes.append(f"same optimum ({gap:+.0e})")
    return ", ".join(notes)


#: Functions whose cumulative time the profile reports, and what they stand for.
BREAKDOWN = {
    ("search", "starts"): "starts: release scans, sampled designs, climbs",
    ("search", "scan_candidates"): "  release scans of candidate designs",
    ("search", "_climb"): "  Nelder-Mead climb on the scanned range",
    ("scan", "scan_launch"): "  launch phases integrated for a scan",
    ("designer", "_polish"): "IPOPT polishes (NLP evaluations included)",
    ("nlp", "solve"): "  IPOPT calls",
    ("designer", "_rescan"): "release scans at converged designs",
    ("verify", "verify"): "CVODES verification",
    ("designer", "_report"): "report",
    ("run", "run_phases"): "simulations (run_phases, anywhere)",
}


def profile(rel: str, top: int = 25) -> None:
    """cProfile of one solve (after a first one that builds the NLP)."""
    problem = launchopt.load(ROOT / "problems" / rel)
    problem.solve()
    profiler = cProfile.Profile()
    t0 = time.perf_counter()
    profiler.enable()
    sol = problem.solve()
    profiler.disable()
    print(f"cProfile of one solve of {rel} ({time.perf_counter() - t0:.2f} s under the profiler, "
          f"ipopt_time {sol.ipopt_time:.2f} s, {sol.iterations} iterations, {sol.starts} starts), "
          f"top {top} by cumulative time:")
    text = io.StringIO()
    stats = pstats.Stats(profiler, stream=text)
    stats.sort_stats("cumulative").print_stats(top)
    print(text.getvalue())
    print("where the time goes (cumulative s; nested: the scans run inside the starts and the climb):")
    for (path, _, name), (_, calls, _, cumulative, _) in sorted(stats.stats.items(), key=lambda kv: -kv[1][3]):
        module = Path(path).stem
        if (module, name) in BREAKDOWN:
            print(f"  {BREAKDOWN[module, name]:58s} {cumulative:7.2f} s  ({calls} calls of {module}.{name})")
    with function_times() as times:
        t0 = time.perf_counter()
        problem.solve()
        total = time.perf_counter() - t0
    print()
    times.report("solve (without the profiler)", total, 1, top=15)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="timed solves after the first one (median)")
    parser.add_argument("--only", action="append", metavar="NAME", help="only this problem (its file's stem)")
    parser.add_argument("--skip-scipy", action="store_true", help="leave out the scipy way")
    parser.add_argument("--profile", metavar="NAME", help="profile one solve of this problem instead")
    parser.add_argument("--transcription", choices=sorted(TRANSCRIPTIONS), default="default",
                        help="launchopt's transcription (its other options their defaults): the default (RK4 "
                             "shooting), collocation, or CVODES shooting")
    args = parser.parse_args()
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()), flush=True)
    problems = design_problems()
    if args.profile:
        matches = [rel for rel in problems if stem(rel) == args.profile]
        if not matches:
            parser.error(f"--profile {args.profile}: no such design problem; known: {', '.join(map(stem, problems))}")
        profile(matches[0])
        return
    if args.only:
        unknown = sorted(set(args.only) - set(map(stem, problems)))
        if unknown:
            parser.error(f"--only {', '.join(unknown)}: no such design problem; "
                         f"known: {', '.join(map(stem, problems))}")
        problems = [rel for rel in problems if stem(rel) in args.only]
    options = TRANSCRIPTIONS[args.transcription]
    print(f"launchopt ({args.transcription} transcription): set-up of the first solve, then medians of "
          f"{args.repeat} solves; scipy way: minimize with "
          "finite differences over solve_ivp DOP853 (rtol = atol = 1e-10) from the file's guess, timed once\n")
    print("| problem | setup s | solve s | ipopt_time s | NLP calls s | iters | status | objective | agreement | "
          "scipy method | scipy s | simulations | scipy objective | scipy / launchopt | scipy way |")
    print("| --- " * 15 + "|", flush=True)
    for rel in problems:
        problem = launchopt.load(ROOT / "problems" / rel)
        mine = launchopt_runs(problem, args.repeat, options)
        head = (f"| {stem(rel)} | {mine.setup:.3f} | {mine.wall:.3f} | {mine.ipopt:.3f} | {mine.nlp_calls:.3f} | "
                f"{mine.iterations} | {mine.status} | {mine.objective:.10g} |")
        if args.skip_scipy:
            print(head + " | skipped | | | | | |", flush=True)
            continue
        head += f" {agreement(problem, mine)} |"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # finite differences across a failing throw, bounds at the edge
            results = scipy_runs(rel, problem, mine.objective)
        for k, r in enumerate(results):
            row = head if k == 0 else "|" + " |" * 9
            print(f"{row} {r.method} | {r.time:.2f} | {r.simulations} | {r.objective:.10g} | "
                  f"{r.time / mine.wall:.1f}x | {verdict(problem, mine, r)} |", flush=True)


if __name__ == "__main__":
    main()
