"""The design NLP: a throw's phases transcribed one after the other, each ended by its time or
by its event as a boundary condition on a free duration, objective and constraints over the
throw's quantities.

The throw is its definition (:mod:`launchopt.throw`): the same Functions of the state and
of the input vector ``P = [named parameters; design variables]`` that the simulator
integrates. Variables ``w = [z / scale; D; transcription variables]``: the design variables
(scaled), the durations of the phases that end at an event (lift-off, release by a
condition, landing), and whatever the transcription adds (shooting nodes, collocation
states). Parameters: the named parameters' values, the variables' scales and the
objective's scale, so one NLP (built and compiled once) serves every parameter value of a
study.

Constraints, in order: the transcription's defects (== 0); each event at the end of its
phase (== 0) and its direction (>= 0); the durations left to the phases that end at a time
(>= 0); the start rules' branches (the side of each comparison the start point is on);
the user's constraints; the path constraints at every mesh point of their phases.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..codegen import compiled_function, nlp_solver, numeric
from ..throw import ThrowDefinition
from .spec import Design, DesignProblem, SolverOptions
from .transcription import Collocation, Transcription, exact_phase, split_phase, transcription, window_phase

#: Bounds of a free phase duration.
MIN_DURATION, MAX_DURATION = 1e-6, 1e4

#: A split of a phase (a path constraint's dip) stays this far (normalized time) from its ends.
MIN_SPLIT = 1e-3

#: A run that stops short of IPOPT's tolerance still ends near a KKT point when its primal and
#: dual infeasibilities are below these (IPOPT's own "acceptable" level is 1e-6) ...
ACCEPTABLE_PRIMAL, ACCEPTABLE_KKT = 1e-8, 1e-6

#: ... unless it stopped for one of these reasons.
NOT_STALLED = ("Maximum_WallTime_Exceeded", "Infeasible_Problem_Detected", "Invalid_Number_Detected",
               "User_Requested_Stop", "Diverging_Iterates")

#: IPOPT's statuses of a run whose first step could not be computed.
STEP_FAILURES = ("Restoration_Failed", "Error_In_Step_Computation")

#: IPOPT's status of a run stopped by its wall-time limit (or by the clock of an NLP whose
#: solvers are expensive to build, :class:`_Clock`).
WALL_TIME_STATUS = "Maximum_WallTime_Exceeded"


class _Clock(ca.Callback):
    """IPOPT's iteration callback that stops it once ``deadline`` (a ``time.perf_counter()``
    instant, or None) has passed. A transcribed NLP's solver takes seconds to build (the HCW
    design's collocation: 6 s on 40 intervals, 25 s on 160, its expanded Hessian), so its
    deadline is not an option fixed when it is built (``max_wall_time``, a new solver each time
    the time left falls by a power of TIMED_STEP) but this clock, set before every run. It is
    consulted between iterations: one long iteration (a large KKT factorization) runs on."""

    def __init__(self, name: str, nx: int, ng: int, np_: int):
        ca.Callback.__init__(self)
        self.deadline: float | None = None
        self._sizes = {"x": nx, "f": 1, "g": ng, "lam_x": nx, "lam_g": ng, "lam_p": np_}
        self.construct(name, {"enable_fd": False})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "stop"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        return ca.Sparsity.dense(self._sizes[ca.nlpsol_out(i)], 1)

    def eval(self, arg) -> list:
        return [1.0 if self.deadline is not None and time.perf_counter() >= self.deadline else 0.0]

    def status(self, stats: dict) -> str:
        """IPOPT's status of a run, a stop by this clock reported as a wall-time limit's."""
        status = str(stats.get("return_status"))
        if status == "User_Requested_Stop" and self.deadline is not None and time.perf_counter() >= self.deadline:
            return WALL_TIME_STATUS
        return status


#: ``nlp_solver: auto`` solves an NLP whose phases are all closed forms, with at most this many
#: variables, by CasADi's SQP method first (IPOPT's fixed cost, about 0.3 ms an iteration here,
#: was most of a dumbbell solve) ...
SQP_MAX_VARIABLES = 8

#: ... within this many iterations (the dumbbells take 4-6); otherwise IPOPT solves it.
SQP_MAX_ITER = 30

#: IPOPT's wall-time limit under a deadline is the time left rounded up to a power of this
#: (one solver per power, not one per run).
TIMED_STEP = 1.5

#: Grading of the mesh of the phase that ends at the release, towards its end
#: (1 - (1 - k/n)**1.5): the sling whips just before release; on M1 and M2 this cuts RK4's
#: error 50-fold at the same step count.
LAUNCH_GRADING = 1.5


@dataclass(frozen=True)
class Branch:
    """Where a design sits among the throw's start rules: which phases take place, and on
    which side of each comparison of the start rules (``if`` in an initial state) it is. An
    NLP is built per branch and kept in it: the throw jumps where the branch changes."""

    active: tuple[bool, ...]
    signs: tuple[int, ...] = ()


def branch_at(definition: ThrowDefinition, P) -> Branch:
    """The branch of the throw at the inputs ``P`` (numbers)."""
    margins = numeric(definition.conditions).values(P)[0]
    return Branch(tuple(ph.takes_place(P) for ph in definition.phases), tuple(1 if m > 0 else -1 for m in margins))


@dataclass
class ThrowGraph:
    """A transcribed throw."""

    quantities: dict[str, ca.MX]          # point quantities (the definition's names)
    events: ca.MX                         # each free phase's event at its end (== 0)
    directions: ca.MX                     # each event's direction and guard at the phase's end (>= 0)
    durations: ca.MX                      # durations left to time-ended phases (>= 0)
    phase_defects: list[ca.MX]            # each phase's defects (== 0), in order (empty for a closed form)
    variables: list[ca.MX]
    taus: list[tuple[int, np.ndarray, str]]  # phase index, normalized times, segment of each variable block
    paths: dict[int, ca.MX]               # phase index -> states along it
    free: list[int]                       # indices of the phases with a free duration
    split_states: dict[int, ca.MX] = field(default_factory=dict)  # split phase index -> state at the split
    transcribed: list[int] = field(default_factory=list)  # phases transcribed on a mesh (not closed forms or windows)

    @property
    def defects(self) -> ca.MX:
        """Every phase's defects, stacked."""
        return ca.vertcat(*self.phase_defects) if self.phase_defects else ca.MX(0, 1)


def transcribe(definition: ThrowDefinition, tr: Transcription, P: ca.MX, D: ca.MX, branch: Branch,
               splits: dict[int, ca.MX] | None = None, exact: bool = False,
               anchor: tuple[ca.MX, ca.MX] | None = None) -> ThrowGraph:
    """The throw's phases transcribed with the free durations ``D`` (one per active phase
    that ends at an event, in order); the phases in ``splits`` (index -> normalized time, an
    NLP variable) as two segments split there. With ``exact``, a flight that has a closed
    form is written as it (:func:`exact_phase`) instead of being transcribed. With
    ``anchor`` (a time and the first phase's state then, simulated), the first phase, which
    ends at a time, is integrated from there to its end only (:func:`window_phase`)."""
    splits = splits or {}
    phases = definition.phases
    free = [k for k, ph in enumerate(phases) if branch.active[k] and ph.end == "event"]
    starts, ends, times = [], [], []
    events, directions, durations, defects, variables, taus, paths, split_states = [], [], [], [], [], [], {}, {}
    transcribed: list[int] = []
    t = ca.MX(0)
    last_launch = len(phases) - 2
    for k, ph in enumerate(phases):
        x0 = ph.start(P) if k == 0 else ph.start(ends[-1], P)
        starts.append(x0)
        if not branch.active[k]:
            ends.append(x0)
            times.append(t)
            paths[k] = x0
            continue
        if ph.end == "time":
            duration = ph.end_time(P) - t
            durations.append(duration)
        else:
            duration = D[free.index(k)]
        grading = LAUNCH_GRADING if k == last_launch else 1.0
        if anchor is not None and k == 0:
            res = window_phase(ph.ode, P, anchor[1], ph.end_time(P) - anchor[0])  # a few steps: not a mesh
        elif exact and ph.exact is not None and k not in splits:
            res = exact_phase(ph, P, x0, duration)
        elif k in splits:
            res, split_states[k] = split_phase(tr, ph.name, ph.ode, P, x0, duration, splits[k], grading)
            transcribed.append(k)
        else:
            res = tr.phase(ph.name, ph.ode, P, x0, duration, grading)
            transcribed.append(k)
        if ph.end == "event":
            events.append(ph.event(res.end, P))
            if ph.direction:
                directions.append(ph.direction * ph.event_rate(res.end, P))
            if ph.guard is not None:  # the guard holds where the phase ends
                directions.append(ph.guard(res.end, P))
        defects.append(res.defects)
        variables.extend(res.variables)
        taus.extend((k, tau, segment) for tau, segment in zip(res.taus, res.segments))
        paths[k] = res.path
        ends.append(res.end)
        t = t + duration
        times.append(t)
    q = definition.quantities(*starts, *ends, *times, P)
    quantities = {name: q[i] for i, name in enumerate(definition.point_quantity_names)}
    col = lambda parts: ca.vertcat(*parts) if parts else ca.MX(0, 1)  # noqa: E731
    return ThrowGraph(quantities, col(events), col(directions), col(durations), defects, variables, taus,
                      paths, free, split_states=split_states, transcribed=transcribed)


@dataclass
class RawResult:
    """What one NLP solve (IPOPT's, or the SQP method's) returned, before verification."""

    success: bool
    status: str
    iterations: int
    w: np.ndarray
    z: np.ndarray
    durations: np.ndarray
    objective: float
    quantities: dict[str, float]
    lhs: np.ndarray  # user constraints' left minus right sides
    multipliers: np.ndarray  # of the user constraints
    max_violation: float
    solve_time: float
    start: str = ""
    lam_g: np.ndarray | None = None  # multipliers of every constraint and bound, and the
    lam_x: np.ndarray | None = None  # objective scale they belong to: a warm start's
    fscale: float = 1.0
    branch: Branch | None = None
    inf_pr: float = math.nan  # IPOPT's primal and (scaled) dual infeasibility at its last iterate
    inf_du: float = math.nan

    @property
    def kkt(self) -> float:
        """How well the last iterate meets the KKT conditions (IPOPT's larger infeasibility)."""
        return max(self.inf_pr, self.inf_du)

    @property
    def stalled(self) -> bool:
        """IPOPT stopped short of its tolerance (its iteration limit, a too-small step...) at a
        feasible point that meets the KKT conditions to ACCEPTABLE_KKT: a candidate for
        verification, reported with the tolerance it reached."""
        return (not self.success and self.status not in NOT_STALLED and self.inf_pr <= ACCEPTABLE_PRIMAL
                and self.inf_du <= ACCEPTABLE_KKT)

    @property
    def flight_time(self) -> float:
        """The flight's duration."""
        return float(self.durations[-1]) if len(self.durations) else math.nan


@dataclass(frozen=True)
class Setting:
    """The numbers an NLP is solved at: the named parameters' values, the design variables'
    scales (typical magnitudes) and a backoff of each path constraint (held that much inside
    its bound at the mesh points, so that it also holds between them)."""

    theta: np.ndarray
    scales: np.ndarray
    backoff: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def parameters(self, fscale: float, n_path: int) -> np.ndarray:
        """The NLP's parameter vector."""
        backoff = self.backoff if self.backoff.size == n_path else np.zeros(n_path)
        return np.concatenate([self.theta, self.scales, [fscale], backoff])


@dataclass
class _Rows:
    """Where each kind of constraint sits in g."""

    defects: slice = field(default_factory=lambda: slice(0, 0))
    user: slice = field(default_factory=lambda: slice(0, 0))


#: Expand a collocation NLP to SX when its transcribed ODEs hold at most this many instructions
#: in all (collocation points x instructions of the phase's ODE): expanded, its Hessian costs
#: less per evaluation, but it takes about 1.7 us per instruction of the Hessian to build. The
#: floating arm on 40 intervals (23k): 0.5 s to build, then 0.05 s a solve (MX, differentiated
#: by parts: 0.1 s and 0.08 s); the HCW on 160 intervals (534k): 19 s to build, 48 ms a Hessian
#: (MX by parts: 0.5 s and 94 ms).
EXPAND_INSTRUCTIONS = 60_000


def mesh_options(options: SolverOptions, tr: Transcription) -> dict:
    """The options of an NLP's solver that depend on its transcription ``tr`` (after the throw
    is transcribed). Collocation: MUMPS without its own scaling of the KKT system (IPOPT scales
    the NLP already; with it, the first factorization of the HCW design's 160-interval KKT
    system asked for 16 times the memory its analysis had estimated and ran for minutes, and
    its iterations on 40 intervals cost 30 ms instead of 5); the NLP expanded to SX where it is
    small (EXPAND_INSTRUCTIONS), else left as MX (each phase's ODE one map over its collocation
    points, :class:`~launchopt.optimize.transcription.Collocation`) and differentiated by parts
    (:func:`jacobian_by_parts`, :func:`hessian_by_parts`, set by :class:`DesignNLP`)."""
    if not isinstance(tr, Collocation):
        return {}
    return {"ipopt.mumps_scaling": 0, "expand": tr.instructions <= EXPAND_INSTRUCTIONS}


def jacobian_by_parts(w: ca.MX, p: ca.MX, blocks: list[ca.MX]) -> ca.Function:
    """IPOPT's constraints ``g`` (the ``blocks`` stacked) and their Jacobian, block by block,
    each on its own graph (see :func:`hessian_by_parts`; the HCW's 160 intervals: 28 ms
    instead of 36)."""
    return ca.Function("nlp_jac_g", [w, p], [ca.vertcat(*blocks), ca.vertcat(*[ca.jacobian(b, w) for b in blocks])],
                       ["x", "p"], ["g", "jac_g_x"])


def hessian_by_parts(w: ca.MX, p: ca.MX, f: ca.MX, blocks: list[ca.MX], rest: list[ca.MX]) -> ca.Function:
    """IPOPT's Hessian of the Lagrangian ``f + lam_g . g`` (``g`` = the ``blocks``, then the
    ``rest``, stacked) as a sum of Hessians, one per block and one of ``f`` and the rest, each
    differentiated on its own graph. CasADi's own colours the whole Lagrangian at once, and
    each of its directions then sweeps every phase's mesh: on the HCW's 160 collocation
    intervals that cost 280 ms a Hessian, by parts (a block per phase) 94 ms."""
    ng = sum(b.numel() for b in blocks + rest)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
    H, o = ca.MX(w.numel(), w.numel()), 0
    for b in blocks:
        H += ca.hessian(ca.dot(lam_g[o:o + b.numel()], b), w)[0]
        o += b.numel()
    H += ca.hessian(lam_f * f + ca.dot(lam_g[o:], ca.vertcat(*rest)), w)[0]
    return ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [ca.triu(H)], ["x", "p", "lam_f", "lam_g"],
                       ["triu_hess_gamma_x_x"])


def hessian_of(options: SolverOptions, graphs: list[ThrowGraph]) -> str:
    """IPOPT's Hessian for these options and transcribed throws: ``auto`` is exact where no
    phase is transcribed on a mesh (every phase a closed form or a release window: a few
    variables, a cheap Hessian, fewer iterations) and in collocation (algebra expanded to SX:
    its Hessian is sparse and cheap, and L-BFGS on M1's 60 intervals ran out of iterations on
    one machine, converging on another), limited-memory in shooting on a mesh (an RK4
    launch's exact Hessian costs more than the iterations it saves)."""
    if options.hessian != "auto":
        return options.hessian
    if options.transcription == "collocation":
        return "exact"
    return "limited-memory" if any(g.transcribed for g in graphs) else "exact"


def state_guess(runs, k: int, taus: np.ndarray, nx: int) -> np.ndarray:
    """Phase ``k``'s states at the normalized times ``taus`` (nx x len(taus)), interpolated in
    a simulation's ``runs`` (a phase run to one state repeats it; no runs: zeros)."""
    if runs is not None and len(runs[k][0]) > 1:
        t, X = runs[k]
        s = (t - t[0]) / (t[-1] - t[0])
        return np.array([np.interp(taus, s, X[:, i]) for i in range(nx)])
    if runs is not None:
        return np.repeat(runs[k][1][:1].T, len(taus), axis=1)
    return np.zeros((nx, len(taus)))


class DesignNLP:
    """The NLP of one design problem for one set of solver options and one branch; built
    once, solved often.

    Parameters
    ----------
    problem
        The design problem (its definition, design block and named parameters).
    options
        Transcription and IPOPT options.
    branch
        The start rules' branch the NLP stays in.
    name
        Name of the solver (and of its compiled library).
    dips
        Path constraints held exactly at their extreme: (constraint index, phase index) pairs,
        one per phase. The phase is split at a normalized time ``sigma`` (an NLP variable) where
        the history is stationary (its rate == 0), and the bound is held there as well as at
        the mesh points: a sharp dip between mesh points (a sling's tension in the whip) is
        then held exactly rather than by a backoff.
    window
        The release window of a machine whose release time is the only design variable: the
        launch (the first phase, ended at that time) starts from ``anchor`` (its time, then
        the state then: a CVODES simulation, set before each solve) and is integrated only
        from there to the release (:func:`~launchopt.optimize.transcription.window_phase`).
        Same variables and constraints, in the same order, as the NLP without it.
    """

    def __init__(self, problem: DesignProblem, options: SolverOptions, branch: Branch, name: str = "design",
                 dips: tuple[tuple[int, int], ...] = (), window: bool = False):
        t0 = time.perf_counter()
        definition, design = problem.definition, problem.design
        self.definition, self.design, self.options, self.branch = definition, design, options, branch
        self.named = list(problem.named)
        nz = len(design.variables)
        self.nz = nz
        zhat = ca.MX.sym("z", nz)
        theta = ca.MX.sym("theta", len(self.named))
        scales = ca.MX.sym("scales", nz)
        fscale = ca.MX.sym("fscale")
        backoff = ca.MX.sym("backoff", len(design.path_constraints))
        z = zhat * scales
        P = ca.vertcat(theta, z)
        free = [k for k, ph in enumerate(definition.phases) if branch.active[k] and ph.end == "event"]
        self.free = free
        D = ca.MX.sym("D", len(free))
        self.dips = tuple(dips)
        S = ca.MX.sym("sigma", len(self.dips))
        tr = transcription(options)
        anchor = ca.MX.sym("anchor", 1 + definition.phases[0].nx) if window else ca.MX(0, 1)
        self.window = window
        self.anchor = np.zeros(anchor.numel())  # the window's time and state (set before a solve)
        graph = transcribe(definition, tr, P, D, branch, {k: S[i] for i, (_, k) in enumerate(self.dips)},
                           exact=options.flight == "exact", anchor=(anchor[0], anchor[1:]) if window else None)
        self.graph = graph
        stationary = [_history_rate(definition.phases[k], design.path_constraints[j].history)(graph.split_states[k], P)
                      for j, k in self.dips]
        self.quantity_names = definition.point_quantity_names
        qvec = ca.vertcat(*[graph.quantities[n] for n in self.quantity_names])

        # objective and constraints as a function of the quantities (shared with the scans)
        qsym = ca.MX.sym("q", len(self.quantity_names))
        zsym, tsym = ca.MX.sym("zc", nz), ca.MX.sym("tc", len(self.named))
        cenv = self._criteria_env(qsym, zsym, tsym)
        sign = 1.0 if design.sense == "minimize" else -1.0
        objective = _mx(design.objective.to_sx(cenv))
        lhs, self.lbg_user, self.ubg_user = [], [], []
        left, right = [], []
        for con in design.constraints:
            left.append(_mx(con.lhs.to_sx(cenv)))
            right.append(_mx(con.rhs.to_sx(cenv)))
            lhs.append(left[-1] - right[-1])
            self.lbg_user.append(-np.inf if con.op == "<=" else 0.0)
            self.ubg_user.append(np.inf if con.op == ">=" else 0.0)
        col = lambda parts: ca.vertcat(*parts) if parts else ca.MX(0, 1)  # noqa: E731
        self.criteria = ca.Function("criteria", [qsym, zsym, tsym], [objective, col(lhs)])
        self.sides = ca.Function("sides", [qsym, zsym, tsym], [col(left), col(right)])
        bounds = [_mx(c.bound.to_sx(cenv)) for c in design.path_constraints]
        self.path_bounds = ca.Function("path_bounds", [qsym, zsym, tsym], [col(bounds)])
        # the NLP's own objective and constraints, written on the transcribed quantities directly
        # so that their derivatives touch only what they use (J1**2 + J2**2 needs no trajectory)
        direct = {**graph.quantities, **self._parameter_env(P, theta, z)}
        f_raw = _mx(design.objective.to_sx(direct))
        g_user = col([_mx(c.lhs.to_sx(direct)) - _mx(c.rhs.to_sx(direct)) for c in design.constraints])
        path, owners = [], []
        for j, con in enumerate(design.path_constraints):  # every known state of the phases within the bound
            bound = _mx(con.bound.to_sx(direct)) + (backoff[j] if con.op == ">=" else -backoff[j])
            for k in definition.history_phases(con.history):
                if definition.phases[k].name not in con.phases or not branch.active[k]:
                    continue
                states = graph.paths[k]
                values = definition.phases[k].histories[con.history].map(states.size2())(states, P)
                path.append((values - bound).T if con.op == ">=" else (bound - values).T)
                owners.extend([j] * states.size2())
        path = col(path)
        self.path_owners = np.array(owners, dtype=int)
        margins = definition.conditions(P)
        region = col([margins[i] * s for i, s in enumerate(branch.signs)]) if branch.signs else ca.MX(0, 1)

        internal = col([ca.vec(v) for v in graph.variables])
        # shooting, an objective of the throw (its range, not m1): the objective is a variable
        # held to the throw's by a constraint (its epigraph), so that its gradient comes out of
        # the constraints' Jacobian, whose forward sweeps run anyway, instead of a reverse
        # sweep of the whole shooting chain of its own (the taut HCW: 41 ms for the Jacobian
        # with the objective's row, 41 without, 21 for the gradient alone, in CasADi's virtual
        # machine). A release window has it where its NLP has: it stands for it, variable for variable.
        self.sign = sign
        of_throw = bool(design.objective.names & set(self.quantity_names) - set(design.names))
        self.n_epigraph = int(options.transcription == "multiple_shooting" and of_throw
                              and (bool(graph.transcribed) or window))
        v = ca.MX.sym("v", self.n_epigraph)
        w = ca.vertcat(zhat, D, S, internal, v)
        epigraph = v - sign * f_raw / fscale if self.n_epigraph else ca.MX(0, 1)
        defects = ca.vertcat(graph.defects, *stationary)  # the split of a dip where its history is stationary
        parts = [defects, graph.events, graph.directions, graph.durations, region, g_user, path, epigraph]
        lower = [np.zeros(defects.numel()), np.zeros(graph.events.numel()),
                 np.zeros(graph.directions.numel()), np.zeros(graph.durations.numel()),
                 np.zeros(region.numel()), np.array(self.lbg_user), np.zeros(path.numel()), np.zeros(self.n_epigraph)]
        upper = [np.zeros(defects.numel()), np.zeros(graph.events.numel()),
                 np.full(graph.directions.numel(), np.inf), np.full(graph.durations.numel(), np.inf),
                 np.full(region.numel(), np.inf), np.array(self.ubg_user), np.full(path.numel(), np.inf),
                 np.zeros(self.n_epigraph)]
        offsets = np.cumsum([0] + [g.numel() for g in parts])
        self.rows = _Rows(slice(0, int(offsets[1])), slice(int(offsets[5]), int(offsets[6])))
        self.n_user = len(design.constraints)
        self.n_path = path.numel()
        g = ca.vertcat(*parts)
        self.lbg, self.ubg = np.concatenate(lower), np.concatenate(upper)
        self.nw = w.numel()
        self.nD = len(free)
        self.nS = len(self.dips)
        self.internal_sizes = [v.numel() for v in graph.variables]
        pvec = ca.vertcat(theta, scales, fscale, backoff, anchor)
        nlp = {"x": w, "p": pvec, "f": ca.sum1(v) if self.n_epigraph else sign * f_raw / fscale, "g": g}
        ipopt = {
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": options.tol,
            "ipopt.max_iter": options.max_iter, "ipopt.hessian_approximation": hessian_of(options, [graph]),
            "ipopt.constr_viol_tol": 1e-10, "ipopt.acceptable_iter": 0, "error_on_fail": False,
            # a polish, not a search: every start comes from a scan or a previous optimum, so
            # IPOPT starts near the central path and is not pushed off active bounds, which
            # made it wander into other peaks of the sharply peaked range (designer)
            "ipopt.mu_init": 1e-5, "ipopt.bound_push": 1e-8, "ipopt.bound_frac": 1e-8,
            "show_eval_warnings": False,  # IPOPT backs off from NaN trial points by itself
            "calc_lam_p": False,  # not used; its "failed to calculate" warnings were noise
            **mesh_options(options, tr),
        }
        if ipopt.get("expand") is False:  # a large collocation NLP: its derivatives by parts, in g's order
            meshes = [d for d in graph.phase_defects if d.numel()]
            rest = [col(stationary)] + parts[1:]
            ipopt["jac_g"] = jacobian_by_parts(w, pvec, meshes + rest)
            if ipopt["ipopt.hessian_approximation"] == "exact":
                ipopt["hess_lag"] = hessian_by_parts(w, pvec, nlp["f"], meshes, rest)
        # compiled: RK shooting. CVODES cannot be compiled, and collocation's expanded sparse
        # code compiles for longer than it saves
        shooting_rk = options.transcription == "multiple_shooting" and options.integrator == "rk"
        self._variants: dict[tuple, ca.Function] = {}  # IPOPT solvers by role and options (see _solver_of)
        self._library = None
        if options.jit and shooting_rk:  # compiled now: every solver of it loads the library
            self._variants["base", ()], self._library = nlp_solver(name, nlp, ipopt, jit=True)
        self.compiled = self._library is not None
        args = [w, theta, scales] + ([anchor] if window else [])
        self.quantity_fn = ca.Function(f"{name}_quantities", args, [qvec, f_raw, g_user])
        if self.compiled:  # evaluated around every solve: compiled too
            self.quantity_fn = compiled_function(self.quantity_fn)
        self.objective_fn = ca.Function("objective", args, [f_raw])
        self._nlp_parts = (w, pvec, g_user, parts, sign)
        self._path_rows: ca.Function | None = None  # the path constraints' rows (see path_shortfalls)
        self._nlp, self._ipopt_options = nlp, ipopt
        # tiny and algebraic (no mesh, no window): the SQP method first
        self.sqp_first = (options.nlp_solver == "auto" and not graph.transcribed and not window
                          and self.nw <= SQP_MAX_VARIABLES and ipopt["ipopt.hessian_approximation"] == "exact")
        self._sqp: ca.Function | None = None
        self._name, self._jit = name, options.jit and shooting_rk
        self._elastic: tuple[dict, dict] | None = None  # the elastic NLP and its IPOPT options
        self._clocks: dict[str, _Clock] = {}
        self.setup_time = time.perf_counter() - t0

    def _parameter_env(self, P, theta, z) -> dict:
        """Named parameters, design variables and model parameters as expressions of them."""
        definition = self.definition
        env = {n: theta[i] for i, n in enumerate(self.named)}
        env.update({v.name: z[i] for i, v in enumerate(self.design.variables)})
        values = definition.parameters(P)
        env.update({n: values[i] for i, n in enumerate(definition.parameter_names) if n not in env})
        return env

    def _criteria_env(self, qsym, zsym, tsym) -> dict:
        env = self._parameter_env(ca.vertcat(tsym, zsym), tsym, zsym)
        variables = set(self.design.names)  # a release angle variable is also that quantity
        env.update({n: qsym[i] for i, n in enumerate(self.quantity_names) if n not in variables})
        return env

    # -- guesses -------------------------------------------------------------------------

    def initial_w(self, setting: Setting, z: np.ndarray, durations: np.ndarray, runs=None) -> np.ndarray:
        """A full variable vector: design, free durations, splits and transcription variables
        read off a simulation of the same throw (``runs``: each phase's time grid and states;
        None: every node at zero, every split at the phase's middle)."""
        zhat = np.asarray(z, float) / setting.scales
        P = np.concatenate([setting.theta, np.asarray(z, float)])
        splits = {k: self._split_guess(j, k, runs, P) for j, k in self.dips}
        parts = [zhat, np.asarray(durations, float), np.array([splits[k] for _, k in self.dips])]
        for k, taus, segment in self.graph.taus:
            nx = self.definition.phases[k].nx
            if segment:
                sigma = splits[k]
                taus = sigma * taus if segment == "a" else sigma + (1 - sigma) * taus
            parts.append(state_guess(runs, k, taus, nx).ravel(order="F"))
        parts.append(np.zeros(self.n_epigraph))  # the objective's variable: set by each solve
        return np.concatenate([np.asarray(p, float).ravel() for p in parts])

    def _split_guess(self, j: int, k: int, runs, P: np.ndarray) -> float:
        """Where the history of path constraint ``j`` has its extreme in phase ``k`` of a
        simulation (normalized time), kept inside the split's bounds."""
        if runs is None or len(runs[k][0]) < 3:
            return 0.5
        con = self.design.path_constraints[j]
        t, X = runs[k]
        fn = self.definition.phases[k].histories[con.history]
        values = np.asarray(fn.map(X.shape[0])(X.T, P)).ravel()
        i = int(np.argmin(values) if con.op == ">=" else np.argmax(values))
        return float(np.clip((t[i] - t[0]) / (t[-1] - t[0]), MIN_SPLIT, 1 - MIN_SPLIT))

    # -- solving -------------------------------------------------------------------------

    @property
    def _anchored(self) -> tuple:
        """The release window's anchor as the last argument of the NLP's Functions (none without one)."""
        return (self.anchor,) if self.window else ()

    def _parameters(self, setting: Setting, fscale: float) -> np.ndarray:
        """The NLP's parameter vector: the setting's, then the window's anchor."""
        return np.concatenate([setting.parameters(fscale, len(self.design.path_constraints)), self.anchor])

    def path_shortfalls(self, setting: Setting, w: np.ndarray) -> np.ndarray:
        """How far each path constraint falls short of its bound (>= 0) at the mesh points of
        ``w``, its backoff included: the largest shortfall over its points."""
        out = np.zeros(len(self.design.path_constraints))
        if not self.n_path:
            return out
        if self._path_rows is None:
            w_sym, pvec, _, parts, _ = self._nlp_parts
            self._path_rows = ca.Function("path_rows", [w_sym, pvec], [parts[6]])
        rows = np.asarray(numeric(self._path_rows).values(w, self._parameters(setting, 1.0))[0]).ravel()
        np.maximum.at(out, self.path_owners, -rows)
        return out

    def evaluate(self, setting: Setting, w: np.ndarray) -> tuple[dict[str, float], float, np.ndarray]:
        """Quantities, objective and constraint sides at ``w``."""
        qv, f, g = numeric(self.quantity_fn).values(w, setting.theta, setting.scales, *self._anchored)
        q = dict(zip(self.quantity_names, map(float, qv)))
        return q, float(f[0]), g

    def _bounds(self, setting: Setting, lbz, ubz, durations=None) -> tuple[np.ndarray, np.ndarray]:
        n_internal = self.nw - self.nz - self.nD - self.nS  # the epigraph's variable among them: free
        lbd, ubd = durations if durations is not None else (np.full(self.nD, MIN_DURATION),
                                                            np.full(self.nD, MAX_DURATION))
        lbx = np.concatenate([lbz / setting.scales, np.maximum(lbd, MIN_DURATION), np.full(self.nS, MIN_SPLIT),
                              np.full(n_internal, -np.inf)])
        ubx = np.concatenate([ubz / setting.scales, np.minimum(ubd, MAX_DURATION), np.full(self.nS, 1 - MIN_SPLIT),
                              np.full(n_internal, np.inf)])
        return lbx, ubx

    def solve(self, setting: Setting, lbz: np.ndarray, ubz: np.ndarray, w0: np.ndarray,
              warm: RawResult | None = None, start: str = "", deadline: float | None = None,
              durations: tuple[np.ndarray, np.ndarray] | None = None) -> RawResult:
        """One solve from ``w0``: the SQP method's where :attr:`sqp_first` and it converges,
        else IPOPT's; with ``warm`` (a previous run of this NLP) IPOPT also
        starts from its multipliers; with ``deadline`` (a ``time.perf_counter()`` instant) it
        stops by then (``Maximum_WallTime_Exceeded``); ``durations``: bounds of the free
        durations (default MIN_DURATION, MAX_DURATION)."""
        if self.compiled:  # the compiled quantities hold the objective: no MX evaluation of the launch
            f0 = float(numeric(self.quantity_fn).values(w0, setting.theta, setting.scales, *self._anchored)[1][0])
        else:
            f0 = float(self.objective_fn(w0, setting.theta, setting.scales, *self._anchored))
        fscale = max(abs(f0), 1e-6) if math.isfinite(f0) else 1.0
        lbx, ubx = self._bounds(setting, lbz, ubz, durations)
        w0 = np.clip(w0, lbx, ubx)
        if self.n_epigraph:  # the objective's variable at the start's objective
            w0[-1] = self.sign * f0 / fscale if math.isfinite(f0) else 0.0
        args = dict(x0=w0, p=self._parameters(setting, fscale), lbx=lbx, ubx=ubx,
                    lbg=self.lbg, ubg=self.ubg)
        role = "base"
        if warm is not None and warm.lam_g is not None and warm.lam_g.size == self.lbg.size:
            ratio = warm.fscale / fscale  # multipliers scale with 1 / fscale ...
            lam_g0 = warm.lam_g * ratio
            epigraph = slice(lam_g0.size - self.n_epigraph, None)
            lam_g0[epigraph] = warm.lam_g[epigraph]  # ... the epigraph's is -1 whatever the scale
            args.update(lam_g0=lam_g0, lam_x0=warm.lam_x * ratio)
            role = "warm"
        t0 = time.perf_counter()
        if self.sqp_first:
            sqp = numeric(self._sqp_solver())
            res = sqp.named(**args)
            stats = sqp.stats()
            if stats.get("success") and self._complementary(res, lbx, ubx):
                return self._result(res, stats, setting, lbx, ubx, fscale, time.perf_counter() - t0, start,
                                    " (sqpmethod)")
        timed = numeric(self._solver_of(role, deadline=deadline))
        res = timed.named(**args)
        stats = timed.stats()
        if stats.get("return_status") in STEP_FAILURES and stats.get("iter_count", 0) <= 1:
            # MUMPS's automatic scaling (chosen by the matrix's size) failed on the first KKT
            # system (M2's collocation on 80 intervals): the same run without it
            timed = numeric(self._solver_of(role, {"ipopt.mumps_scaling": 0}, deadline))
            res = timed.named(**args)
            stats = timed.stats()
        stats = dict(stats, return_status=self._status(role, stats))
        return self._result(res, stats, setting, lbx, ubx, fscale, time.perf_counter() - t0, start)

    def _result(self, res: dict, stats: dict, setting: Setting, lbx: np.ndarray, ubx: np.ndarray, fscale: float,
                elapsed: float, start: str, solver: str = "") -> RawResult:
        """The RawResult of one solver run (``solver``: appended to its status, e.g. the SQP method's)."""
        inf_pr, inf_du = _last_infeasibilities(stats)
        w = np.asarray(res["x"]).ravel()
        w[: self.nz] = np.clip(w[: self.nz], lbx[: self.nz], ubx[: self.nz])  # IPOPT relaxes bounds by ~1e-8
        q, f, lhs = self.evaluate(setting, w)
        g = np.asarray(res["g"]).ravel()
        viol = float(np.max(np.concatenate([[0.0], self.lbg - g, g - self.ubg])))
        lam = np.asarray(res["lam_g"]).ravel()
        return RawResult(
            success=bool(stats.get("success")),
            status=str(stats.get("return_status")) + solver,
            iterations=int(stats.get("iter_count", 0)),
            w=w,
            z=w[: self.nz] * setting.scales,
            durations=w[self.nz:self.nz + self.nD].copy(),
            objective=f,
            quantities=q,
            lhs=lhs,
            multipliers=lam[self.rows.user] * fscale,
            max_violation=viol,
            solve_time=elapsed,
            start=start,
            lam_g=lam,
            lam_x=np.asarray(res["lam_x"]).ravel(),
            fscale=fscale,
            branch=self.branch,
            inf_pr=inf_pr,
            inf_du=inf_du,
        )

    def _complementary(self, res: dict, lbx: np.ndarray, ubx: np.ndarray) -> bool:
        """Whether every multiplier of a solve belongs to a constraint or bound that holds at its
        bound, to 10 ``tol`` in their product. The SQP method's test of convergence is
        stationarity and feasibility only: warm-started with the multipliers of an inequality
        the new parameters move off its bound, it stops at its start."""
        pairs = ((np.asarray(res["g"]).ravel(), np.asarray(res["lam_g"]).ravel(), self.lbg, self.ubg),
                 (np.asarray(res["x"]).ravel(), np.asarray(res["lam_x"]).ravel(), lbx, ubx))
        for value, lam, lower, upper in pairs:
            with np.errstate(invalid="ignore"):
                slack = np.where(lam < 0, value - lower, np.where(lam > 0, upper - value, 0.0))
            slack = np.where(np.isfinite(slack), slack, 1.0)  # an infinite bound: its multiplier must be 0
            if np.any(np.abs(lam) * slack > 10 * self.options.tol):
                return False
        return True

    def _sqp_solver(self) -> ca.Function:
        """This NLP for CasADi's SQP method: exact Hessian, convexified by reflecting its
        negative eigenvalues, QPs by qrqp; tolerances ``tol``, silent (compiled like IPOPT's)."""
        if self._sqp is None:
            quiet = {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False}
            opts = {"qpsol": "qrqp", "qpsol_options": quiet, "convexify_strategy": "eigen-reflect",
                    "tol_pr": self.options.tol, "tol_du": self.options.tol, "max_iter": SQP_MAX_ITER,
                    "print_time": False, "print_iteration": False, "print_header": False, "print_status": False,
                    "error_on_fail": False, "show_eval_warnings": False}  # its line search backs off from NaN
            self._sqp, _ = nlp_solver(f"{self._name}_sqp", self._nlp, opts, jit=self._jit, plugin="sqpmethod")
        return self._sqp

    @property
    def solver(self) -> ca.Function:
        """IPOPT on this NLP, without a wall-time limit."""
        return self._solver_of("base")

    def prepare(self, time_limit: float | None) -> None:
        """Build the solvers that a solve under ``time_limit`` (s) starts with: the SQP
        method's where it goes first, IPOPT's cold and warm-started ones (before a fork, so
        that every worker inherits them)."""
        deadline = None if time_limit is None else time.perf_counter() + time_limit
        if self.sqp_first:
            self._sqp_solver()
        for role in ("base", "warm"):
            self._solver_of(role, deadline=deadline)

    def _options_of(self, role: str) -> dict:
        """IPOPT's options for a role: ``base``; ``warm``, started from given multipliers (near
        the optimum: no gradient-based scaling pass, which costs a Jacobian per solve, except
        with an epigraph: unscaled, the M1 design's warm re-solves at tol 1e-12 stalled at a
        dual infeasibility of 2.5e-11, scaled they converge in 15-20 iterations); ``elastic``
        (:meth:`elastic_solver`)."""
        if role == "warm":
            warm = {"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-9,
                    "ipopt.warm_start_mult_bound_push": 1e-9}
            if not self.n_epigraph:
                warm["ipopt.nlp_scaling_method"] = "none"
            return dict(self._ipopt_options, **warm)
        return self._elastic_problem()[1] if role == "elastic" else self._ipopt_options

    def _solver_of(self, role: str, extra: dict | None = None, deadline: float | None = None) -> ca.Function:
        """This NLP's IPOPT for a role (see :meth:`_options_of`) with other IPOPT options
        ``extra``, stopping by ``deadline``: a transcribed NLP's by its clock (:class:`_Clock`,
        set here), any other's by the time left as its ``max_wall_time``, rounded up to a power
        of TIMED_STEP (so that a solve builds few of them).

        Each is built once, when it is first asked for, from the compiled library when there
        is one: an uncompiled collocation NLP takes seconds to build (its expanded Hessian),
        and a solve under a deadline never builds the untimed solver."""
        extra = dict(extra or {})
        clock = self._clock_of(role)
        if clock is not None:
            clock.deadline = deadline
        elif deadline is not None:
            left = max(deadline - time.perf_counter(), 1e-3)
            extra["ipopt.max_wall_time"] = TIMED_STEP ** math.ceil(math.log(left, TIMED_STEP))
        key = (role, tuple(sorted(extra.items())))
        if key not in self._variants:
            opts = dict(self._options_of(role), **extra)
            if clock is not None:
                opts["iteration_callback"] = clock
            if role == "elastic":
                built = nlp_solver(f"{self._name}_elastic", self._elastic_problem()[0], opts, jit=self._jit)
            else:
                built = nlp_solver(self._name, self._nlp, opts, jit=self._jit, library=self._library)
            self._variants[key] = built[0]
        return self._variants[key]

    def _clock_of(self, role: str) -> _Clock | None:
        """The clock of a role's solvers where they are expensive to build (an uncompiled
        transcribed NLP: collocation, CVODES shooting), else None (a wall-time option)."""
        if not self.graph.transcribed or (self._library is not None and role != "elastic"):
            return None
        if role not in self._clocks:
            nlp = self._elastic_problem()[0] if role == "elastic" else self._nlp
            self._clocks[role] = _Clock(f"clock_{role}", nlp["x"].numel(), nlp["g"].numel(), nlp["p"].numel())
        return self._clocks[role]

    def _status(self, role: str, stats: dict) -> str:
        """A run's IPOPT status (a stop by the role's clock reported as a wall-time limit's)."""
        clock = self._clocks.get(role)
        return clock.status(stats) if clock is not None else str(stats.get("return_status"))

    @property
    def n_elastic(self) -> int:
        """Slacks of the elastic NLP: two per user constraint, one per path constraint."""
        return 2 * self.n_user + len(self.design.path_constraints)

    def elastic_solver(self) -> ca.Function:
        """An NLP that keeps the dynamics, the events and the branch and minimizes the total
        violation of the user's constraints and path constraints (``out of reach``: how close
        can the design come?)."""
        return self._solver_of("elastic")

    def _elastic_problem(self) -> tuple[dict, dict]:
        """The elastic NLP (see :meth:`elastic_solver`) and its IPOPT options, built once."""
        if self._elastic is None:
            w, pvec, g_user, parts, _ = self._nlp_parts
            n, npath = self.n_user, len(self.design.path_constraints)
            s = ca.MX.sym("s", self.n_elastic)
            path = parts[6]
            if path.numel():  # one slack per path constraint, over all its mesh points
                path = path + ca.vec(s[2 * n:][self.path_owners.tolist()])
            users = g_user - s[:n] + s[n:2 * n] if n else g_user  # (path constraints only: no user slacks)
            g = ca.vertcat(*parts[:5], users, path, parts[7])
            weights = ca.vertcat(ca.DM.ones(2 * n), ca.DM.ones(npath))
            nlp = {"x": ca.vertcat(w, s), "p": pvec, "f": ca.dot(weights, s), "g": g}
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
                    "ipopt.max_iter": self.options.max_iter, "ipopt.hessian_approximation": "limited-memory",
                    "error_on_fail": False, "show_eval_warnings": False}
            self._elastic = (nlp, opts)
        return self._elastic

    def solve_elastic(self, setting: Setting, lbz: np.ndarray, ubz: np.ndarray, w0: np.ndarray,
                      deadline: float | None = None) -> RawResult:
        """Minimize the total violation of the user's constraints (see :meth:`elastic_solver`),
        by ``deadline`` if given."""
        solver = self._solver_of("elastic", deadline=deadline)
        n, m = self.n_user, self.n_elastic
        _, f0, lhs0 = self.evaluate(setting, w0)
        s0 = np.concatenate(
            [
                np.maximum(lhs0 - np.asarray(self.ubg_user), 0),
                np.maximum(np.asarray(self.lbg_user) - lhs0, 0),
                np.zeros(m - 2 * n),
            ]
        )
        lbx, ubx = self._bounds(setting, lbz, ubz)
        lbx, ubx = np.concatenate([lbx, np.zeros(m)]), np.concatenate([ubx, np.full(m, np.inf)])
        end = self.rows.user.start
        lbg = np.concatenate([self.lbg[:end], self.lbg_user, np.zeros(self.n_path + self.n_epigraph)])
        ubg = np.concatenate([self.ubg[:end], self.ubg_user, np.full(self.n_path, np.inf), np.zeros(self.n_epigraph)])
        if self.n_epigraph:  # the objective's variable (fscale 1) at the start's objective
            w0 = np.asarray(w0, float).copy()
            w0[-1] = self.sign * f0 if math.isfinite(f0) else 0.0
        t0 = time.perf_counter()
        res = solver(
            x0=np.clip(np.append(w0, s0), lbx, ubx),
            p=self._parameters(setting, 1.0),
            lbx=lbx,
            ubx=ubx,
            lbg=lbg,
            ubg=ubg,
        )
        stats = dict(solver.stats())
        stats["return_status"] = self._status("elastic", stats)
        w = np.asarray(res["x"]).ravel()[: self.nw]
        w[: self.nz] = np.clip(w[: self.nz], lbx[: self.nz], ubx[: self.nz])  # IPOPT relaxes bounds by ~1e-8
        q, f, lhs = self.evaluate(setting, w)
        return RawResult(
            bool(stats.get("success")),
            str(stats.get("return_status")),
            int(stats.get("iter_count", 0)),
            w,
            w[: self.nz] * setting.scales,
            w[self.nz : self.nz + self.nD].copy(),
            f,
            q,
            lhs,
            np.zeros(n),
            float(res["f"]),
            time.perf_counter() - t0,
            "elastic",
            branch=self.branch,
        )


_RATES: dict[tuple[int, str], ca.Function] = {}


def _last_infeasibilities(stats: dict) -> tuple[float, float]:
    """IPOPT's primal and dual infeasibility at its last iterate (nan when not recorded)."""
    history = stats.get("iterations") or {}
    pr, du = history.get("inf_pr") or [], history.get("inf_du") or []
    return (float(pr[-1]) if pr else math.nan), (float(du[-1]) if du else math.nan)


def _history_rate(phase, history: str) -> ca.Function:
    """d/dt of a phase's history along its ODE, a Function of (state, inputs)."""
    key = (id(phase.ode), history)
    if key not in _RATES:
        fn = phase.histories[history]
        x, P = ca.SX.sym("x", phase.nx), ca.SX.sym("P", fn.size1_in(1))
        rate = ca.jtimes(fn(x, P), x, phase.ode(x, P))
        _RATES[key] = (ca.Function(f"{history}_rate", [x, P], [rate]), phase.ode)
    return _RATES[key][0]


def _mx(value) -> ca.MX:
    """An expression as MX (a constant expression comes back from ``to_sx`` as SX)."""
    return value if isinstance(value, ca.MX) else ca.MX(ca.DM(ca.evalf(value)))


def nlp_key(problem: DesignProblem, options: SolverOptions, branch: Branch, dips: tuple = ()) -> str:
    """Everything an NLP depends on: the throw's structure, the design block, the named
    parameters' names, the solver options, the branch and the dips held exactly."""
    return repr((problem.definition.spec.key(), problem.design.key(), problem.named, options.untimed(), branch,
                 tuple(dips)))


def design_key(design: Design) -> str:
    """The design block's part of an NLP's key."""
    return design.key()
