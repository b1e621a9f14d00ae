"""Robust designs: one design that meets every constraint in every scenario.

A scenario is a set of values of named parameters (``design.scenarios: {K: 4:6:5}``: five
drag coefficients). The NLP holds one transcribed throw per scenario — each with its own
named parameters ``theta_s``, free durations and transcription variables — and the design
variables once. Every user constraint is imposed in every scenario. The objective, when it
is the same in every scenario (it names neither a quantity nor a parameter that a scenario
sets), is kept as it is; otherwise scenarios combine it by ``design.combine``:

* ``worst`` (the default): minimize the largest scenario objective (maximize the smallest),
  written smoothly with a bound variable ``t``: minimize t subject to f_s <= t;
* ``mean``: minimize (maximize) the mean of the scenario objectives.

Solving: the nominal problem (the file's parameter values, no scenarios) is solved first
with the designer's whole strategy; its optimum starts the scenario NLP (IPOPT), whose
optimum is verified scenario by scenario by the same tight CVODES re-simulation as every
design. A deviation above ``verify_tol`` refines the mesh of every throw. When IPOPT fails,
an elastic NLP (slacks on every constraint of every scenario) tells an unreachable
requirement (``out_of_reach``, with the best achievable values) from a solver failure.

Not supported with scenarios: path constraints (refused where the file is read).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ..codegen import nlp_solver
from ..errors import InvalidThrow, SimulationError
from ..simulate.run import run_phases, simulate, validate
from .context import GUESS_INTEGRATOR, setting_of
from .designer import ACTIVE_TOL, _describe
from .nlp import MAX_DURATION, MIN_DURATION, Branch, _mx, branch_at, hessian_of, mesh_options, state_guess, transcribe
from .sensitivity import bound_derivatives, kkt_sensitivity
from .solution import ConstraintReport, Solution
from .spec import DesignProblem, SolverOptions
from .transcription import transcription
from .verify import FEASIBILITY_TOL, VERIFY_INTEGRATOR


def depends_on_scenario(problem: DesignProblem) -> bool:
    """Whether the objective differs between scenarios (names a quantity or a parameter a
    scenario sets)."""
    design = problem.design
    moving = set(problem.definition.quantity_names) | {n for n, _ in design.scenarios}
    # a named parameter computed from a scenario's parameter moves too: its value differs
    return bool(design.objective.names & (moving | set(problem.named)))


class ScenarioNLP:
    """The NLP of a robust design: one throw per scenario, shared design variables.

    Variables ``w = [z / scale; (D_s; transcription variables_s) for each s; t]`` (``t`` only
    for a worst-case objective); parameters ``[theta_1; ...; theta_S; scales; fscale]``.
    ``elastic``: the NLP that minimizes the total violation of the user constraints instead.
    """

    def __init__(self, problem: DesignProblem, options: SolverOptions, branches: list[Branch], elastic: bool = False):
        t0 = time.perf_counter()
        definition, design = problem.definition, problem.design
        self.problem, self.options, self.branches = problem, options, branches
        S, nz, nt = len(branches), len(design.variables), len(problem.named)
        self.S, self.nz, self.nt = S, nz, nt
        zhat, scales, fscale = ca.MX.sym("z", nz), ca.MX.sym("scales", nz), ca.MX.sym("fscale")
        thetas = ca.MX.sym("thetas", nt, S)
        z = zhat * scales
        tr = transcription(options)
        self.quantity_names = definition.point_quantity_names
        sign = 1.0 if design.sense == "minimize" else -1.0
        self.sign = sign
        n_user = len(design.constraints)
        self.n_user = n_user
        objectives, user, blocks, quantities, parts, lower, upper = [], [], [], [], [], [], []
        self.layout = []  # per scenario: (free phases, graph) for guesses
        for s in range(S):
            theta = thetas[:, s]
            P = ca.vertcat(theta, z)
            free = [k for k, ph in enumerate(definition.phases) if branches[s].active[k] and ph.end == "event"]
            D = ca.MX.sym(f"D{s}", len(free))
            graph = transcribe(definition, tr, P, D, branches[s], exact=options.flight == "exact")
            self.layout.append((free, graph))
            env = {**graph.quantities, **_parameter_env(definition, problem, P, theta, z)}
            objectives.append(_mx(design.objective.to_sx(env)))
            g_user = [_mx(c.lhs.to_sx(env)) - _mx(c.rhs.to_sx(env)) for c in design.constraints]
            user.append(ca.vertcat(*g_user) if g_user else ca.MX(0, 1))
            quantities.append(ca.vertcat(*[graph.quantities[n] for n in self.quantity_names]))
            margins = definition.conditions(P)
            region = ca.vertcat(*[margins[i] * sg for i, sg in enumerate(branches[s].signs)]) if branches[s].signs \
                else ca.MX(0, 1)
            blocks.append(ca.vertcat(D, *[ca.vec(v) for v in graph.variables]))
            fixed = [graph.defects, graph.events, graph.directions, graph.durations, region]
            parts += fixed
            lower += [np.zeros(graph.defects.numel()), np.zeros(graph.events.numel()),
                      np.zeros(graph.directions.numel()), np.zeros(graph.durations.numel()), np.zeros(region.numel())]
            upper += [np.zeros(graph.defects.numel()), np.zeros(graph.events.numel()),
                      np.full(graph.directions.numel(), np.inf), np.full(graph.durations.numel(), np.inf),
                      np.full(region.numel(), np.inf)]
        self.lbg_user = np.array([-np.inf if c.op == "<=" else 0.0 for c in design.constraints])
        self.ubg_user = np.array([np.inf if c.op == ">=" else 0.0 for c in design.constraints])
        self.combined = depends_on_scenario(problem)
        extra = []
        self.epigraph = self.combined and design.combine == "worst" and not elastic
        if elastic:  # slacks on every user constraint of every scenario: minimize their sum
            slack = ca.MX.sym("slack", 2 * n_user * S)
            f = ca.sum1(slack) if slack.numel() else ca.MX(0)
            users = ca.vertcat(*user) - slack[: n_user * S] + slack[n_user * S:]
            extra.append(slack)
        else:
            users = ca.vertcat(*user)
            if self.epigraph:
                t = ca.MX.sym("t")
                extra.append(t)
                f = t
                parts.append(ca.vertcat(*[sign * fs / fscale - t for fs in objectives]))
                lower.append(np.full(S, -np.inf))
                upper.append(np.zeros(S))
            elif self.combined:
                f = sign * sum(objectives) / (S * fscale)
            else:
                f = sign * objectives[0] / fscale
        self.user_rows = slice(sum(p.numel() for p in parts), sum(p.numel() for p in parts) + users.numel())
        parts.append(users)
        lower.append(np.tile(self.lbg_user, S))
        upper.append(np.tile(self.ubg_user, S))
        w = ca.vertcat(zhat, *blocks, *extra)
        p = ca.vertcat(ca.vec(thetas), scales, fscale)
        g = ca.vertcat(*parts)
        self.lbg, self.ubg = np.concatenate(lower), np.concatenate(upper)
        self.nw, self.n_extra = w.numel(), sum(e.numel() for e in extra)
        self.block_sizes = [b.numel() for b in blocks]
        self.nlp = {"x": w, "p": p, "f": f, "g": g}
        ipopt = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": options.tol,
                 "ipopt.max_iter": options.max_iter,
                 "ipopt.hessian_approximation": hessian_of(options, [graph for _, graph in self.layout]),
                 "ipopt.constr_viol_tol": 1e-10, "ipopt.acceptable_iter": 0, "error_on_fail": False,
                 "show_eval_warnings": False, "calc_lam_p": False,
                 **mesh_options(options, tr)}
        jit = options.jit and options.transcription == "multiple_shooting" and options.integrator == "rk"
        self.solver, _ = nlp_solver(f"robust_{_c_name(problem.name)}{'_elastic' if elastic else ''}", self.nlp, ipopt,
                                    jit=jit)
        self.evaluate_fn = ca.Function("scenario_values", [w, p], [ca.horzcat(*quantities), ca.horzcat(*user),
                                                                   ca.horzcat(*objectives)])
        self.setup_time = time.perf_counter() - t0

    def parameters(self, thetas: np.ndarray, scales: np.ndarray, fscale: float) -> np.ndarray:
        """The NLP's parameter vector (``thetas``: named parameters x scenarios)."""
        return np.concatenate([np.asarray(thetas, float).ravel(order="F"), scales, [fscale]])

    def bounds(self, lbz, ubz, scales) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the variables."""
        lo, hi = [np.asarray(lbz) / scales], [np.asarray(ubz) / scales]
        for (free, _), size in zip(self.layout, self.block_sizes):
            lo += [np.full(len(free), MIN_DURATION), np.full(size - len(free), -np.inf)]
            hi += [np.full(len(free), MAX_DURATION), np.full(size - len(free), np.inf)]
        lo.append(np.full(self.n_extra, -np.inf))
        hi.append(np.full(self.n_extra, np.inf))
        return np.concatenate(lo), np.concatenate(hi)

    def initial_w(self, z: np.ndarray, scales: np.ndarray, guesses: list) -> np.ndarray:
        """Variables from the design ``z`` and each scenario's (durations, runs) simulation."""
        parts = [np.asarray(z, float) / scales]
        for (free, graph), (durations, runs) in zip(self.layout, guesses):
            parts.append(np.maximum(np.asarray(durations, float), 1e-3) if durations is not None
                         else np.ones(len(free)))
            for k, taus, _ in graph.taus:
                parts.append(state_guess(runs, k, taus, self.problem.definition.phases[k].nx).ravel(order="F"))
        parts.append(np.zeros(self.n_extra))
        return np.concatenate(parts)

    def values(self, w: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Quantities (names x scenarios), user constraints' sides' differences (constraints x
        scenarios) and objectives (per scenario) at ``w``."""
        q, g, f = (np.asarray(a) for a in self.evaluate_fn(w, p))
        return q.reshape(len(self.quantity_names), self.S), g.reshape(self.n_user, self.S), f.ravel()


def _c_name(name: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in name)


def _parameter_env(definition, problem: DesignProblem, P, theta, z) -> dict:
    """Named parameters, design variables and model parameters as expressions."""
    env = {n: theta[i] for i, n in enumerate(problem.named)}
    env.update({v.name: z[i] for i, v in enumerate(problem.design.variables)})
    values = definition.parameters(P)
    env.update({n: values[i] for i, n in enumerate(definition.parameter_names) if n not in env})
    return env


_NLPS: dict[str, ScenarioNLP] = {}


def scenario_nlp(problem: DesignProblem, options: SolverOptions, branches: list[Branch],
                 elastic: bool = False) -> ScenarioNLP:
    """The robust NLP for these options and branches, built once per process."""
    key = repr((problem.definition.spec.key(), problem.design.key(), problem.named, options, branches, elastic))
    if key not in _NLPS:
        _NLPS[key] = ScenarioNLP(problem, options, branches, elastic)
    return _NLPS[key]


@dataclass
class _Run:
    success: bool
    status: str
    iterations: int
    w: np.ndarray
    z: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    fscale: float
    objective: float
    solve_time: float


def _guesses(problem: DesignProblem, thetas: np.ndarray, z: np.ndarray):
    """Per scenario: its branch, and (free durations, runs) of a simulation at ``z`` (Nones
    when it cannot be simulated)."""
    definition = problem.definition
    out = []
    for s in range(thetas.shape[1]):
        P = np.concatenate([thetas[:, s], z])
        branch = branch_at(definition, P)
        try:
            validate(definition, P)
            runs = run_phases(definition, P, GUESS_INTEGRATOR)
            durations = np.array([runs[k][0][-1] - runs[k][0][0] for k, ph in enumerate(definition.phases)
                                  if branch.active[k] and ph.end == "event"])
        except (SimulationError, InvalidThrow):
            runs, durations = None, None
        out.append((branch, durations, runs))
    return out


def _solve(nlp: ScenarioNLP, thetas, scales, lb, ub, w0, elastic: bool = False, warm=None) -> _Run:
    lbx, ubx = nlp.bounds(lb, ub, scales)
    if elastic:
        lbx[nlp.nw - nlp.n_extra:] = 0.0
    w0 = np.clip(w0, lbx, ubx)
    f0 = float(np.mean(np.abs(nlp.values(w0, nlp.parameters(thetas, scales, 1.0))[2])))
    fscale = max(f0, 1e-6) if math.isfinite(f0) and not elastic else 1.0
    if nlp.epigraph:  # the bound starts at the worst scenario
        _, _, f = nlp.values(w0, nlp.parameters(thetas, scales, 1.0))
        w0[-1] = float(np.max(nlp.sign * f) / fscale)
    args = dict(x0=w0, p=nlp.parameters(thetas, scales, fscale), lbx=lbx, ubx=ubx, lbg=nlp.lbg, ubg=nlp.ubg)
    if warm is not None and warm.get("lam_g") is not None and np.size(warm["lam_g"]) == nlp.lbg.size:
        ratio = float(warm.get("fscale", 1.0)) / fscale
        args.update(lam_g0=np.asarray(warm["lam_g"]) * ratio, lam_x0=np.asarray(warm["lam_x"]) * ratio)
    t0 = time.perf_counter()
    res = nlp.solver(**args)
    stats = nlp.solver.stats()
    w = np.asarray(res["x"]).ravel()
    z = np.clip(w[: nlp.nz] * scales, lb, ub)
    return _Run(bool(stats.get("success")), str(stats.get("return_status")), int(stats.get("iter_count", 0)), w, z,
                np.asarray(res["lam_g"]).ravel(), np.asarray(res["lam_x"]).ravel(), fscale, float(res["f"]) * fscale,
                time.perf_counter() - t0)


def _verify(problem: DesignProblem, nlp: ScenarioNLP, thetas, scales, run: _Run, histories: bool):
    """Each scenario re-simulated: (trajectories, quantities per scenario, worst relative
    deviation, deviation by quantity, constraint differences per scenario, objectives)."""
    q_nlp, _, _ = nlp.values(run.w, nlp.parameters(thetas, scales, 1.0))
    design = problem.design
    used = set(design.quantities_used(nlp.quantity_names)) | {"range", "flight_time"}
    trajectories, quantities, deviation, worst = [], [], {}, 0.0
    for s in range(nlp.S):
        P = np.concatenate([thetas[:, s], run.z])
        try:
            traj = simulate(problem.definition, VERIFY_INTEGRATOR, inputs=P, histories=histories)
        except (SimulationError, InvalidThrow, ValueError):
            return None
        trajectories.append(traj)
        q = dict(traj.values)
        quantities.append(q)
        for i, name in enumerate(nlp.quantity_names):
            if name in used:
                d = abs(q_nlp[i, s] - q[name])
                deviation[name] = max(deviation.get(name, 0.0), d)
                worst = max(worst, d / max(1.0, abs(q[name])))
    Q = np.array([[q[n] for q in quantities] for n in nlp.quantity_names])
    _, g, f = _criteria(problem, nlp, Q, run.z, thetas)
    return trajectories, quantities, worst, deviation, g, f


_CRITERIA: dict[int, tuple] = {}


def _criteria(problem: DesignProblem, nlp: ScenarioNLP, Q: np.ndarray, z, thetas):
    """Objective and constraint sides of each scenario from its quantities."""
    key = id(nlp)
    if key not in _CRITERIA:
        definition, design = problem.definition, problem.design
        q = ca.SX.sym("q", len(nlp.quantity_names))
        zs, ts = ca.SX.sym("z", nlp.nz), ca.SX.sym("theta", nlp.nt)
        env = _parameter_env(definition, problem, ca.vertcat(ts, zs), ts, zs)
        env.update({n: q[i] for i, n in enumerate(nlp.quantity_names) if n not in design.names})
        rhs = [ca.SX(c.rhs.to_sx(env)) for c in design.constraints]
        lhs = [ca.SX(c.lhs.to_sx(env)) for c in design.constraints]
        col = lambda parts: ca.vertcat(*parts) if parts else ca.SX(0, 1)  # noqa: E731
        fn = ca.Function("criteria", [q, zs, ts], [col(rhs), col([a - b for a, b in zip(lhs, rhs)]),
                                                   ca.SX(design.objective.to_sx(env))])
        _CRITERIA[key] = (nlp, fn.map(nlp.S))
    rhs, g, f = (np.asarray(a) for a in _CRITERIA[key][1](Q, np.repeat(np.asarray(z)[:, None], nlp.S, axis=1), thetas))
    return rhs.reshape(-1, nlp.S), g.reshape(-1, nlp.S), f.ravel()


def _combine(nlp: ScenarioNLP, f: np.ndarray) -> float:
    if not nlp.combined:
        return float(f[0])
    if nlp.problem.design.combine == "mean":
        return float(np.mean(f))
    return float(np.max(f) if nlp.sign > 0 else np.min(f))


def solve_scenarios(problem: DesignProblem, thetas: np.ndarray, labels: list[dict], warm: Solution | None = None,
                    trajectory: bool = True) -> Solution:
    """Solve a robust design (see the module docstring).

    Parameters
    ----------
    problem
        The design problem at the file's parameter values; its design has scenarios.
    thetas
        The named parameters of each scenario (named parameters x scenarios).
    labels
        Each scenario's values of the parameters it sets.
    warm
        A robust solution of the same problem to start from (no nominal solve).
    trajectory
        False leaves the throws' histories out.
    """
    from .designer import solve_design

    t0 = time.perf_counter()
    options = problem.options
    setting = setting_of(problem)
    scales = setting.scales
    lb, ub = np.asarray(problem.lower, float), np.asarray(problem.upper, float)
    iterations, setup = 0, 0.0
    start = "warm" if warm is not None and warm.variables else "nominal optimum"
    if start == "warm":
        z0 = np.array([warm.variables[n] for n in problem.design.names])
        mesh = warm.warm.get("mesh") or {}
        options = replace(options, **{k: int(v) for k, v in mesh.items()})
    else:
        nominal = solve_design(replace(problem, design=replace(problem.design, scenarios=())), trajectory=False)
        if nominal.message.startswith("time limit"):  # solver.time_limit ran out in the nominal solve
            return replace(nominal, message=f"{nominal.message} (in the nominal solve of the robust design)")
        iterations += nominal.iterations
        setup += nominal.setup_time
        z0 = np.array([nominal.variables[n] for n in problem.design.names]) if nominal.variables \
            else np.clip(problem.guess, lb, ub)
        if not nominal.optimal:
            start = f"guess (the nominal problem is {nominal.status})"
    ipopt_time, refinements = 0.0, 0
    while True:
        guesses = _guesses(problem, thetas, z0)
        branches = [b for b, _, _ in guesses]
        t1 = time.perf_counter()
        nlp = scenario_nlp(problem, options, branches)
        setup += time.perf_counter() - t1
        w0 = nlp.initial_w(z0, scales, [(d, r) for _, d, r in guesses])
        if warm is not None and start == "warm":
            previous = np.asarray(warm.warm.get("w", []), float)
            if previous.size == nlp.nw:
                w0 = previous.copy()
                w0[: nlp.nz] = z0 / scales
        run = _solve(nlp, thetas, scales, lb, ub, w0, warm=warm.warm if warm is not None and start == "warm" else None)
        iterations += run.iterations
        ipopt_time += run.solve_time
        if not run.success:
            return _unsolved(problem, nlp, thetas, labels, scales, lb, ub, run, options, iterations, setup,
                             time.perf_counter() - t0, ipopt_time, trajectory)
        verified = _verify(problem, nlp, thetas, scales, run, trajectory)
        if verified is None:
            break
        if verified[2] <= options.verify_tol or refinements == options.refinements:
            break
        refinements += 1
        options = options.refined(2)
        z0, warm, start = run.z, None, "refined"
    return _report(problem, nlp, thetas, labels, scales, run, verified, options, iterations, setup,
                   time.perf_counter() - t0, ipopt_time, trajectory)


def _reports(problem: DesignProblem, labels, rhs: np.ndarray, g: np.ndarray, multipliers: np.ndarray):
    """Constraint reports (each constraint in each scenario) and each scenario's active ones."""
    reports, active = [], []
    for s, label in enumerate(labels):
        tag = ", ".join(f"{k} = {v:g}" for k, v in label.items())
        active.append([])
        for i, con in enumerate(problem.design.constraints):
            scale = max(1.0, abs(rhs[i, s]))
            on = con.op == "==" or abs(g[i, s]) <= ACTIVE_TOL * scale
            if on:
                active[-1].append(con.text)
            reports.append(ConstraintReport(f"{con.text} [{tag}]", float(g[i, s] + rhs[i, s]), float(rhs[i, s]), con.op,
                                            bool(on), float(multipliers[i, s])))
    return tuple(reports), active


def _nominal(problem: DesignProblem, z, histories: bool):
    """The throw at the file's own parameter values."""
    try:
        return simulate(problem.definition, VERIFY_INTEGRATOR, inputs=problem.inputs(z), histories=histories)
    except (SimulationError, InvalidThrow, ValueError):
        return None


def _report(problem, nlp: ScenarioNLP, thetas, labels, scales, run: _Run, verified, options, iterations, setup,
            elapsed, ipopt_time, histories) -> Solution:
    names = problem.design.names
    if verified is None:
        status, message, quantities, deviation = "failed", "IPOPT converged but a scenario could not be " \
            "re-simulated", [{} for _ in labels], {}
        Q = nlp.values(run.w, nlp.parameters(thetas, scales, 1.0))[0]
        quantities = [dict(zip(nlp.quantity_names, map(float, Q[:, s]))) for s in range(nlp.S)]
        rhs, g, f = _criteria(problem, nlp, Q, run.z, thetas)
    else:
        _, quantities, worst, deviation, g, f = verified
        Q = np.array([[q[n] for q in quantities] for n in nlp.quantity_names])
        rhs, g, f = _criteria(problem, nlp, Q, run.z, thetas)
        violation = 0.0
        for i, con in enumerate(problem.design.constraints):
            d = g[i] / np.maximum(1.0, np.abs(rhs[i]))
            violation = max(violation, float(np.max(np.abs(d) if con.op == "==" else
                                                    (np.maximum(d, 0) if con.op == "<=" else np.maximum(-d, 0)))))
        if worst > 10 * options.verify_tol or violation > FEASIBILITY_TOL:
            status = "failed"
            message = (f"verification failed: a scenario's re-simulation deviates by {worst:.2e} (relative) and "
                       f"breaks the constraints by {violation:.2e}")
        else:
            status = "optimal"
            message = f"verified in all {nlp.S} scenarios: the CVODES re-simulations agree to {worst:.1e} (relative)"
    lam = run.lam_g[nlp.user_rows].reshape(nlp.S, nlp.n_user).T * run.fscale
    constraints, active = _reports(problem, labels, rhs, g, lam)
    binding = [s for s in range(nlp.S) if active[s]]
    if status == "optimal" and binding:
        message += "; binding: " + "; ".join(", ".join(f"{k} = {v:g}" for k, v in labels[s].items()) for s in binding)
    nominal = _nominal(problem, run.z, histories)
    scenarios = tuple({"values": dict(labels[s]), "quantities": {k: float(v) for k, v in quantities[s].items()},
                       "active": list(active[s]), "objective": float(f[s])} for s in range(nlp.S))
    return Solution(
        status=status, message=message, objective=_combine(nlp, f),
        variables=dict(zip(names, map(float, run.z))),
        quantities={k: float(v) for k, v in (nominal.values if nominal is not None else quantities[0]).items()},
        verification=deviation, constraints=constraints, iterations=iterations, ipopt_status=run.status,
        setup_time=setup, solve_time=elapsed - setup,
        transcription=_describe(options, problem.definition) + f", {nlp.S} scenarios",
        trajectory=nominal if histories else None,
        warm={"w": run.w, "lam_g": run.lam_g, "lam_x": run.lam_x, "fscale": run.fscale,
              "mesh": {"steps": options.steps, "intervals": options.intervals},
              "branches": [{"active": list(b.active), "signs": list(b.signs)} for b in nlp.branches]},
        parameters=dict(zip(problem.named, map(float, problem.theta))), ipopt_time=ipopt_time,
        resimulated=verified is not None, scenarios=scenarios)


def _unsolved(problem, nlp: ScenarioNLP, thetas, labels, scales, lb, ub, run: _Run, options, iterations, setup,
              elapsed, ipopt_time, histories) -> Solution:
    """IPOPT failed: out of reach (with the best achievable values) or a failure."""
    names = problem.design.names
    elastic = scenario_nlp(problem, options, nlp.branches, elastic=True)
    w0 = np.concatenate([run.w[: nlp.nw - nlp.n_extra], np.zeros(elastic.n_extra)])
    best = _solve(elastic, thetas, scales, lb, ub, w0, elastic=True)
    iterations += best.iterations
    ipopt_time += best.solve_time
    Q, g_nlp, _ = elastic.values(best.w, elastic.parameters(thetas, scales, 1.0))
    rhs, g, f = _criteria(problem, nlp, Q, best.z, thetas)
    total = float(best.objective) if best.success else math.inf
    if best.success and total <= FEASIBILITY_TOL * max(1.0, float(np.max(np.abs(rhs), initial=1.0))):
        w = np.concatenate([best.w[: nlp.nw - nlp.n_extra], np.zeros(nlp.n_extra)])
        retry = _solve(nlp, thetas, scales, lb, ub, w)
        iterations += retry.iterations
        if retry.success:
            verified = _verify(problem, nlp, thetas, scales, retry, histories)
            return _report(problem, nlp, thetas, labels, scales, retry, verified, options, iterations, setup, elapsed,
                           ipopt_time + retry.solve_time, histories)
        status = "failed"
        message = f"IPOPT failed ({retry.status}) although the constraints can be met in every scenario"
    elif best.success:
        status = "out_of_reach"
        missed = []
        for s, label in enumerate(labels):
            for i, con in enumerate(problem.design.constraints):
                d = g[i, s]
                bad = abs(d) if con.op == "==" else (max(d, 0) if con.op == "<=" else max(-d, 0))
                if bad > FEASIBILITY_TOL * max(1.0, abs(rhs[i, s])):
                    tag = ", ".join(f"{k} = {v:g}" for k, v in label.items())
                    missed.append(f"{con.text} at {tag} (best achievable {g[i, s] + rhs[i, s]:.8g})")
        message = "out of reach within the bounds: " + "; ".join(missed)
    else:
        status, message = "failed", f"IPOPT failed ({run.status}); the elastic problem failed too ({best.status})"
    constraints, active = _reports(problem, labels, rhs, g, np.zeros((nlp.n_user, nlp.S)))
    scenarios = tuple({"values": dict(labels[s]), "quantities": dict(zip(nlp.quantity_names, map(float, Q[:, s]))),
                       "active": list(active[s]), "objective": float(f[s])} for s in range(nlp.S))
    return Solution(status=status, message=message, objective=math.nan, variables=dict(zip(names, map(float, best.z))),
                    quantities=dict(zip(nlp.quantity_names, map(float, Q[:, 0]))), verification={},
                    constraints=constraints, iterations=iterations, ipopt_status=run.status, setup_time=setup,
                    solve_time=elapsed - setup,
                    transcription=_describe(options, problem.definition) + f", {nlp.S} scenarios",
                    warm={"w": best.w}, parameters=dict(zip(problem.named, map(float, problem.theta))),
                    ipopt_time=ipopt_time, scenarios=scenarios)


def scenario_sensitivity(problem: DesignProblem, thetas: np.ndarray, sol: Solution) -> np.ndarray:
    """d z* / d theta_s of a robust optimum: (design variables x named parameters x scenarios),
    from the KKT system of its NLP."""
    warm = sol.warm
    mesh = warm.get("mesh") or {}
    options = replace(problem.options, **{k: int(v) for k, v in mesh.items()})
    branches = [Branch(tuple(bool(a) for a in b["active"]), tuple(int(s) for s in b["signs"]))
                for b in warm["branches"]]
    nlp = scenario_nlp(problem, options, branches)
    setting = setting_of(problem)
    scales = setting.scales
    p = nlp.parameters(thetas, scales, float(warm["fscale"]))
    lbx, ubx = nlp.bounds(problem.lower, problem.upper, scales)
    nt, S = nlp.nt, nlp.S
    dlo, dhi = bound_derivatives(problem.design, problem.named, setting.theta)  # at the file's values
    dlbx, dubx = np.zeros((nlp.nw, p.size)), np.zeros((nlp.nw, p.size))
    for s in range(S):  # the bounds are the file's: each scenario's share of their derivative
        dlbx[: nlp.nz, s * nt:(s + 1) * nt] = dlo / scales[:, None] / S
        dubx[: nlp.nz, s * nt:(s + 1) * nt] = dhi / scales[:, None] / S
    result = kkt_sensitivity(nlp.nlp, np.asarray(warm["w"], float), p, np.asarray(warm["lam_g"], float),
                             np.asarray(warm["lam_x"], float), nlp.lbg, nlp.ubg, lbx, ubx, dlbx, dubx)
    dz = result.dw[: nlp.nz, : nt * S] * scales[:, None]
    return dz.reshape(nlp.nz, S, nt).transpose(0, 2, 1)
