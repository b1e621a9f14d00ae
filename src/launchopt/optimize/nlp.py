"""The design NLP: a throw as phases joined at a free release time, landing as a boundary
condition on a free flight time, objective and constraints over the throw's quantities.

Variables ``w = [z / scale; D; transcription variables]``: the design variables (scaled),
the flight duration ``D`` and whatever the transcription adds (shooting nodes, collocation
states). Parameters: the named parameters of the problem and the objective's scale, so
one NLP (built and compiled once) serves every parameter value of a study.

Constraints, in order: the transcription's defects (== 0), the landing (height of the
payload / centre of mass minus the ground == 0, its vertical velocity <= 0), then the
user's constraints, then the path constraints of ``max_height <= ...``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import casadi as ca
import numpy as np

from .. import models
from ..flight import linear_drag_landing_time
from ..mechanics import RATE_PREFIX
from ..models import Model
from .compiled import compiled_function, nlp_solver
from .spec import QUANTITY_NAMES, Design, SolverOptions
from .transcription import RKShooting, Transcription, graded, transcription

#: Bounds of the free flight time.
MIN_FLIGHT_TIME, MAX_FLIGHT_TIME = 1e-6, 1e4

#: RK4 steps per phase of the forward run that makes guesses for the transcription's variables.
GUESS_STEPS = 400

#: Grading of a trebuchet's launch mesh towards release (1 - (1 - k/n)**1.5): the sling whips
#: just before release; on M1 and M2 this cuts RK4's error 50-fold at the same step count.
LAUNCH_GRADING = 1.5


@dataclass(frozen=True)
class SymbolicThrow:
    """A throw whose values are CasADi expressions of the design variables and parameters.

    Attributes
    ----------
    model
        The mechanism.
    parameters
        Every model parameter (name -> expression or number).
    initial
        Overrides of the initial coordinates and rates (``u``, ``Du``, ...).
    t_release
        Release time (trebuchets).
    convention, pulses, directions
        Pulse launch of a free body (``convention`` None: the initial rates start it).
    drag_law, drag_split, K
        Drag in flight.
    ground
        Landing height, or None for the model's rule.
    """

    model: Model
    parameters: Mapping[str, Any]
    initial: Mapping[str, Any] = field(default_factory=dict)
    t_release: Any = None
    convention: str | None = None
    pulses: Mapping[str, Any] = field(default_factory=dict)
    directions: Mapping[str, Any] = field(default_factory=dict)
    drag_law: str = "linear"
    drag_split: str = "mass"
    K: Any = 0.0
    ground: Any = None


@dataclass
class ThrowGraph:
    """A transcribed throw: quantities, landing residuals, path heights, defects, variables."""

    quantities: dict[str, ca.MX]
    landing: ca.MX  # [height - ground, vertical velocity] at the end of the flight
    heights: ca.MX  # heights of the flying body along the flight (row)
    defects: ca.MX
    variables: list[ca.MX]
    taus: list[tuple[str, np.ndarray]]  # phase name and normalized times of each variable block
    paths: dict[str, ca.MX]  # phase name -> states along it
    departure: ca.MX  # [height above ground, vertical speed, mass, K, g] when flight starts
    parameters: dict[str, Any]


def _mx(value) -> ca.MX:
    """An expression as MX (a constant expression comes back from ``to_sx`` as SX)."""
    return value if isinstance(value, ca.MX) else ca.MX(ca.DM(ca.evalf(value)))


def _initial_state(st: SymbolicThrow) -> ca.MX:
    mech = st.model.mechanism
    values = {**st.model.initial, **st.initial}
    q = [values.get(c, 0.0) for c in mech.coordinates]
    rates = [values.get(RATE_PREFIX + c, 0.0) for c in mech.coordinates]
    return ca.vertcat(*[ca.MX(v) if not isinstance(v, ca.MX) else v for v in q + rates])


def _pulse_rates(st: SymbolicThrow, q0: ca.MX, p: ca.MX) -> ca.MX:
    mech, scheme = st.model.mechanism, st.model.pulses
    if st.convention == "paper":
        rates = [ca.MX(0)] * mech.nq
        for name, coordinate in scheme.paper.items():
            rates[mech.coordinates.index(coordinate)] = st.pulses[name]
        return ca.vertcat(*rates)
    columns = [ca.MX.zeros(2) for _ in mech.points]
    for name, (point, angle) in scheme.impulse.items():
        angle = st.directions.get(name, angle)
        i = mech.point(point)
        columns[i] = columns[i] + st.pulses[name] * ca.vertcat(ca.cos(angle), ca.sin(angle))
    return mech.impulse_map(q0, p, ca.horzcat(*columns))


def _coefficients(st: SymbolicThrow, masses: list) -> ca.MX:
    if st.drag_law == "none":
        return ca.MX.zeros(len(masses))
    if st.drag_split == "equal":
        return ca.vertcat(*[st.K / len(masses)] * len(masses))
    total = sum(masses)
    return ca.vertcat(*[st.K * m / total for m in masses])


def throw_graph(st: SymbolicThrow, tr: Transcription, D: ca.MX) -> ThrowGraph:
    """Transcribe the throw with flight duration ``D``."""
    model, mech = st.model, st.model.mechanism
    p = ca.vertcat(*[st.parameters[n] for n in mech.parameters])
    x0 = _initial_state(st)
    law = "none" if st.drag_law == "none" else st.drag_law
    q = dict.fromkeys(QUANTITY_NAMES, ca.MX(0))
    paths, defects, variables, taus = {}, [], [], []

    def add(name, res):
        paths[name] = res.path
        defects.append(res.defects)
        variables.extend(res.variables)
        taus.extend((name, t) for t in res.taus)

    mass_fn = ca.Function("masses", [mech.p], [ca.vertcat(*[pt.mass for pt in mech.points])])
    masses = mass_fn(p)
    masses = [masses[i] for i in range(len(mech.points))]
    if model.kind == "trebuchet":
        zeros = ca.MX.zeros(len(mech.points))
        launch = tr.phase("launch", mech.ode("none"), p, zeros, x0, st.t_release, grading=LAUNCH_GRADING)
        add("launch", launch)
        i = mech.point(model.payload)
        r, v = mech.kinematics(launch.end, p)
        start = ca.vertcat(r[:, i], v[:, i])
        payload = models.get("point_mass").mechanism
        pm = ca.vertcat(*[masses[i] if n == "m" else st.parameters["g"] for n in payload.parameters])
        c = _coefficients(st, [masses[i]])
        flight = tr.phase("flight", payload.ode(law), pm, c, start, D)
        add("flight", flight)
        if st.ground is not None:
            ground = st.ground
        elif model.ground is not None:
            ground = model.ground(st.parameters)
        else:
            ground = mech.kinematics(x0, p)[0][1, i]
        origin = 0.0 if model.range_from == "origin" else mech.kinematics(x0, p)[0][0, i]
        end = flight.end
        heights = flight.path[1, :]
        q.update(release_time=st.t_release, release_speed=ca.norm_2(start[2:4]),
                 release_angle=ca.atan2(start[3], start[2]))
        land_xy, land_v = end[0:2], end[2:4]
        departure = ca.vertcat(start[1] - ground, start[3], masses[i], st.K if st.drag_law != "none" else 0,
                               st.parameters["g"])
    else:
        nq = mech.nq
        if st.convention is not None:
            x0 = ca.vertcat(x0[:nq], _pulse_rates(st, x0[:nq], p))
        c = _coefficients(st, masses)
        flight = tr.phase("flight", mech.ode(law), p, c, x0, D)
        add("flight", flight)
        rc0, vc0 = mech.centre_of_mass(x0, p)
        if st.ground is not None:
            ground = st.ground
        elif model.ground is not None:
            ground = model.ground(st.parameters)
        else:
            ground = rc0[1]
        origin = rc0[0] if model.range_from == "launch" else 0.0
        rc, vc = mech.centre_of_mass(flight.end, p)
        n_path = flight.path.size2()
        com_path = mech.centre_of_mass.map(n_path)(flight.path, ca.repmat(p, 1, n_path))[0]
        heights = com_path[1, :]
        land_xy, land_v = rc, vc
        q.update(release_speed=ca.norm_2(vc0), release_angle=ca.atan2(vc0[1], vc0[0]))
        if model.spin:
            k = mech.coordinates.index(model.spin)
            q.update(revolutions=ca.fabs(flight.end[k] - x0[k]) / (2 * math.pi), spin_rate=flight.end[nq + k])
        departure = ca.vertcat(rc0[1] - ground, vc0[1], sum(masses), st.K if st.drag_law != "none" else 0,
                               st.parameters["g"])
    q.update(range=land_xy[0] - origin, flight_time=D, impact_speed=ca.norm_2(land_v), max_height=ca.mmax(heights),
             landing_x=land_xy[0], landing_y=land_xy[1])
    return ThrowGraph(
        quantities=q,
        landing=ca.vertcat(land_xy[1] - ground, land_v[1]),
        heights=heights,
        defects=ca.vertcat(*defects),
        variables=variables,
        taus=taus,
        paths=paths,
        departure=departure,
        parameters=dict(st.parameters),
    )


@dataclass
class RawResult:
    """What one IPOPT run returned, before verification."""

    success: bool
    status: str
    iterations: int
    w: np.ndarray
    z: np.ndarray
    flight_time: float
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


class DesignNLP:
    """The NLP of one design problem for one set of solver options; built once, solved often.

    Parameters
    ----------
    design
        Variables, objective, constraints.
    named
        Names of the named parameters (the NLP's parameters), in order.
    build_throw
        ``env -> SymbolicThrow`` for an environment of MX symbols (named parameters and
        design variables).
    scales
        Typical magnitude of each design variable.
    options
        Transcription and IPOPT options.
    name
        Name of the solver (and of its compiled library).
    """

    def __init__(self, design: Design, named: list[str], build_throw: Callable[[dict], SymbolicThrow],
                 scales: np.ndarray, options: SolverOptions, name: str = "design"):
        t0 = time.perf_counter()
        self.design, self.named, self.options = design, list(named), options
        self.scales = np.asarray(scales, dtype=float)
        nz = len(design.variables)
        zhat = ca.MX.sym("z", nz)
        theta = ca.MX.sym("theta", len(self.named))
        fscale = ca.MX.sym("fscale")
        z = zhat * self.scales
        D = ca.MX.sym("D")
        env = {n: theta[i] for i, n in enumerate(self.named)}
        env.update({v.name: z[i] for i, v in enumerate(design.variables)})
        st = build_throw(env)
        tr = transcription(options)
        graph = throw_graph(st, tr, D)
        self.graph = graph
        qvec = ca.vertcat(*[graph.quantities[n] for n in QUANTITY_NAMES])

        # objective and constraints as a function of the quantities (shared with the scans)
        qsym = ca.MX.sym("q", len(QUANTITY_NAMES))
        zsym, tsym = ca.MX.sym("zc", nz), ca.MX.sym("tc", len(self.named))
        cenv = self._criteria_env(build_throw, qsym, zsym, tsym)
        sign = 1.0 if design.sense == "minimize" else -1.0
        objective = _mx(design.objective.to_sx(cenv))
        lhs, self.lbg_user, self.ubg_user, self.path_rows = [], [], [], []
        left, right = [], []
        for i, con in enumerate(design.constraints):
            left.append(_mx(con.lhs.to_sx(cenv)))
            right.append(_mx(con.rhs.to_sx(cenv)))
            lhs.append(left[-1] - right[-1])
            self.lbg_user.append(-np.inf if con.op == "<=" else 0.0)
            self.ubg_user.append(np.inf if con.op == ">=" else 0.0)
            if "max_height" in con.lhs.names | con.rhs.names:
                bound = right[-1] if "max_height" in con.lhs.names else left[-1]
                self.path_rows.append((i, bound))
        self.criteria = ca.Function("criteria", [qsym, zsym, tsym], [objective, ca.vertcat(*lhs) if lhs else ca.MX(0, 1)])
        self.sides = ca.Function("sides", [qsym, zsym, tsym], [ca.vertcat(*left) if left else ca.MX(0, 1),
                                                              ca.vertcat(*right) if right else ca.MX(0, 1)])
        # the NLP's own objective and constraints, written on the transcribed quantities directly
        # so that their derivatives touch only what they use (J1**2 + J2**2 needs no trajectory)
        direct = {**graph.parameters, **env, **graph.quantities}
        f_raw = _mx(design.objective.to_sx(direct))
        g_user = ca.vertcat(*[_mx(c.lhs.to_sx(direct)) - _mx(c.rhs.to_sx(direct)) for c in design.constraints]) \
            if design.constraints else ca.MX(0, 1)
        path = []
        for _, rhs in self.path_rows:  # every known height of the flight below the bound
            bound = ca.Function("bound", [qsym, zsym, tsym], [rhs])(qvec, z, theta)
            path.append((graph.heights - bound).T)
        path = ca.vertcat(*path) if path else ca.MX(0, 1)

        internal = ca.vertcat(*[ca.vec(v) for v in graph.variables]) if graph.variables else ca.MX(0, 1)
        w = ca.vertcat(zhat, D, internal)
        self.n_defects = graph.defects.numel()
        self.n_user = len(design.constraints)
        self.n_path = path.numel()
        g = ca.vertcat(graph.defects, graph.landing, g_user, path)
        self.lbg = np.concatenate([np.zeros(self.n_defects), [0.0, -np.inf], self.lbg_user, -np.inf * np.ones(self.n_path)])
        self.ubg = np.concatenate([np.zeros(self.n_defects), [0.0, 0.0], self.ubg_user, np.zeros(self.n_path)])
        self.nw = w.numel()
        self.nz = nz
        self.internal_sizes = [v.numel() for v in graph.variables]
        pvec = ca.vertcat(theta, fscale)
        nlp = {"x": w, "p": pvec, "f": sign * f_raw / fscale, "g": g}
        hessian = options.hessian
        ipopt = {
            "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": options.tol,
            "ipopt.max_iter": options.max_iter, "ipopt.hessian_approximation": hessian,
            "ipopt.constr_viol_tol": 1e-10, "ipopt.acceptable_iter": 0, "error_on_fail": False,
            # a polish, not a search: every start comes from a scan or a previous optimum, so
            # IPOPT starts near the central path and is not pushed off active bounds, which
            # made it wander into other peaks of the sharply peaked range (designer)
            "ipopt.mu_init": 1e-5, "ipopt.bound_push": 1e-8, "ipopt.bound_frac": 1e-8,
            "show_eval_warnings": False,  # IPOPT backs off from NaN trial points by itself
            "calc_lam_p": False,  # not used; its "failed to calculate" warnings were noise
            # collocation is algebra only: expanded to SX, its sparse derivatives are cheap
            "expand": options.transcription == "collocation",
        }
        # compiled: RK shooting. CVODES cannot be compiled, and collocation's expanded sparse
        # code compiles for longer than it saves
        shooting_rk = options.transcription == "multiple_shooting" and options.integrator == "rk"
        self.solver, self._library = nlp_solver(name, nlp, ipopt, jit=options.jit and shooting_rk)
        self.compiled = self._library is not None
        self.quantity_fn = ca.Function("quantities", [w, theta], [qvec, f_raw, g_user])
        self.objective_fn = ca.Function("objective", [w, theta], [f_raw])
        if self.compiled:  # evaluated around every solve: compiled too
            self.quantity_fn = compiled_function(ca.Function(f"{name}_quantities", [w, theta], [qvec, f_raw, g_user]))
        self._forward = None
        self._departure = ca.Function("departure", [zhat, theta], [graph.departure]) if not graph.variables else None
        self._build_throw = build_throw
        self._elastic = None
        self._nlp_parts = (w, pvec, g_user, graph, sign)
        self._nlp, self._ipopt_options, self._warm = nlp, ipopt, None
        self._name, self._jit = name, options.jit and shooting_rk
        self.setup_time = time.perf_counter() - t0

    def _criteria_env(self, build_throw, qsym, zsym, tsym) -> dict:
        env = {n: tsym[i] for i, n in enumerate(self.named)}
        env.update({v.name: zsym[i] for i, v in enumerate(self.design.variables)})
        params = build_throw(dict(env)).parameters
        out = {k: v for k, v in params.items()}
        out.update(env)
        out.update({n: qsym[i] for i, n in enumerate(QUANTITY_NAMES)})
        return out

    # -- guesses -------------------------------------------------------------------------

    def flight_time_guess(self, z: np.ndarray, theta: np.ndarray) -> float:
        """Landing time of the departing payload / centre of mass as a point mass with linear drag."""
        if self._departure is None:  # the departure depends on transcription variables: run forward
            self._forward_fn()
        dh, vy, mass, K, g = (float(v) for v in np.asarray(self._departure(z / self.scales, theta)).ravel())
        try:
            t = linear_drag_landing_time(vy, mass, max(K, 0.0), drop=dh, g=g)
        except (ValueError, OverflowError, ZeroDivisionError):
            return 1.0
        return t if math.isfinite(t) and t > MIN_FLIGHT_TIME else 1.0

    def _forward_fn(self) -> ca.Function:
        """(zhat, theta, D) -> states of each phase on a fine uniform grid (single shooting)."""
        if self._forward is None:
            nz = self.nz
            zhat, theta, D = ca.MX.sym("z", nz), ca.MX.sym("theta", len(self.named)), ca.MX.sym("D")
            env = {n: theta[i] for i, n in enumerate(self.named)}
            env.update({v.name: zhat[i] * self.scales[i] for i, v in enumerate(self.design.variables)})
            opts = SolverOptions(steps=GUESS_STEPS, intervals=1)
            graph = throw_graph(self._build_throw(env), RKShooting(opts), D)
            names = list(graph.paths)
            self._forward = (names, ca.Function("forward", [zhat, theta, D], [graph.paths[n] for n in names]))
            if self._departure is None:
                self._departure = ca.Function("departure", [zhat, theta], [graph.departure])
        return self._forward

    def initial_w(self, z: np.ndarray, theta: np.ndarray, D: float) -> np.ndarray:
        """A full variable vector: design, flight time, and transcription variables read off a
        forward simulation of the same throw."""
        zhat = np.asarray(z, float) / self.scales
        parts = [zhat, [D]]
        if self.graph.variables:
            names, fwd = self._forward_fn()
            paths = {n: np.asarray(a) for n, a in zip(names, fwd.call([zhat, theta, D]))}
            for var, (phase, taus) in zip(self.graph.variables, self.graph.taus):
                grid = graded(paths[phase].shape[1] - 1, LAUNCH_GRADING if phase == "launch" else 1.0)
                block = np.array([np.interp(taus, grid, row) for row in paths[phase]])
                parts.append(block.ravel(order="F"))
        return np.concatenate([np.asarray(p, float).ravel() for p in parts])

    # -- solving -------------------------------------------------------------------------

    def evaluate(self, w: np.ndarray, theta: np.ndarray) -> tuple[dict[str, float], float, np.ndarray]:
        """Quantities, objective and constraint sides at ``w``."""
        qv, f, g = self.quantity_fn(w, theta)
        q = dict(zip(QUANTITY_NAMES, (float(v) for v in np.asarray(qv).ravel())))
        return q, float(f), np.asarray(g).ravel()

    def solve(self, theta: np.ndarray, lbz: np.ndarray, ubz: np.ndarray, w0: np.ndarray,
              warm: RawResult | None = None, start: str = "") -> RawResult:
        """One IPOPT run from ``w0``; with ``warm`` (a previous run of this NLP) IPOPT also
        starts from its multipliers."""
        f0 = float(self.objective_fn(w0, theta))
        fscale = max(abs(f0), 1e-6) if math.isfinite(f0) else 1.0
        lbx = np.concatenate([lbz / self.scales, [MIN_FLIGHT_TIME], -np.inf * np.ones(self.nw - self.nz - 1)])
        ubx = np.concatenate([ubz / self.scales, [MAX_FLIGHT_TIME], np.inf * np.ones(self.nw - self.nz - 1)])
        w0 = np.clip(w0, lbx, ubx)
        args = dict(x0=w0, p=np.append(theta, fscale), lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg)
        solver = self.solver
        if warm is not None and warm.lam_g is not None and warm.lam_g.size == self.lbg.size:
            ratio = warm.fscale / fscale  # multipliers scale with 1 / fscale
            args.update(lam_g0=warm.lam_g * ratio, lam_x0=warm.lam_x * ratio)
            solver = self._warm_solver()
        t0 = time.perf_counter()
        res = solver(**args)
        elapsed = time.perf_counter() - t0
        stats = solver.stats()
        w = np.asarray(res["x"]).ravel()
        w[: self.nz] = np.clip(w[: self.nz], lbx[: self.nz], ubx[: self.nz])  # IPOPT relaxes bounds by ~1e-8
        q, f, lhs = self.evaluate(w, theta)
        g = np.asarray(res["g"]).ravel()
        viol = float(np.max(np.concatenate([[0.0], self.lbg - g, g - self.ubg])))
        lam = np.asarray(res["lam_g"]).ravel()
        user = slice(self.n_defects + 2, self.n_defects + 2 + self.n_user)
        return RawResult(
            success=bool(stats.get("success")),
            status=str(stats.get("return_status")),
            iterations=int(stats.get("iter_count", 0)),
            w=w,
            z=w[: self.nz] * self.scales,
            flight_time=float(w[self.nz]),
            objective=f,
            quantities=q,
            lhs=lhs,
            multipliers=lam[user] * fscale,
            max_violation=viol,
            solve_time=elapsed,
            start=start,
            lam_g=lam,
            lam_x=np.asarray(res["lam_x"]).ravel(),
            fscale=fscale,
        )

    def _warm_solver(self) -> ca.Function:
        """The same NLP with IPOPT told to start from the given multipliers (its compiled code
        is the same, so the cached library is reused)."""
        if self._warm is None:
            # near the optimum: no gradient-based scaling pass (it costs a Jacobian per solve)
            opts = dict(self._ipopt_options, **{"ipopt.warm_start_init_point": "yes",
                                               "ipopt.nlp_scaling_method": "none",
                                               "ipopt.warm_start_bound_push": 1e-9,
                                               "ipopt.warm_start_mult_bound_push": 1e-9})
            self._warm, _ = nlp_solver(self._name, self._nlp, opts, jit=self._jit, library=self._library)
        return self._warm

    def elastic_solver(self) -> ca.Function:
        """An NLP that keeps the dynamics and the landing and minimizes the total violation of
        the user's constraints (``out of reach``: how close can the design come?)."""
        if self._elastic is None:
            w, pvec, g_user, graph, _ = self._nlp_parts
            n = self.n_user
            s = ca.MX.sym("s", 2 * n)
            g = ca.vertcat(graph.defects, graph.landing, g_user - s[:n] + s[n:])
            nlp = {"x": ca.vertcat(w, s), "p": pvec, "f": ca.sum1(s), "g": g}
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
                    "ipopt.max_iter": self.options.max_iter, "ipopt.hessian_approximation": "limited-memory",
                    "error_on_fail": False, "show_eval_warnings": False}
            self._elastic, _ = nlp_solver("elastic", nlp, opts, jit=False)
        return self._elastic

    def solve_elastic(self, theta: np.ndarray, lbz: np.ndarray, ubz: np.ndarray, w0: np.ndarray) -> RawResult:
        """Minimize the total violation of the user's constraints (see :meth:`elastic_solver`)."""
        solver = self.elastic_solver()
        n = self.n_user
        _, _, lhs0 = self.evaluate(w0, theta)
        s0 = np.concatenate([np.maximum(lhs0 - np.asarray(self.ubg_user), 0), np.maximum(np.asarray(self.lbg_user) - lhs0, 0)])
        lbx = np.concatenate([lbz / self.scales, [MIN_FLIGHT_TIME], -np.inf * np.ones(self.nw - self.nz - 1), np.zeros(2 * n)])
        ubx = np.concatenate([ubz / self.scales, [MAX_FLIGHT_TIME], np.inf * np.ones(self.nw - self.nz - 1 + 2 * n)])
        lbg = np.concatenate([np.zeros(self.n_defects), [0.0, -np.inf], self.lbg_user])
        ubg = np.concatenate([np.zeros(self.n_defects), [0.0, 0.0], self.ubg_user])
        t0 = time.perf_counter()
        res = solver(x0=np.clip(np.append(w0, s0), lbx, ubx), p=np.append(theta, 1.0), lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        stats = solver.stats()
        w = np.asarray(res["x"]).ravel()[: self.nw]
        q, f, lhs = self.evaluate(w, theta)
        return RawResult(bool(stats.get("success")), str(stats.get("return_status")), int(stats.get("iter_count", 0)),
                         w, w[: self.nz] * self.scales, float(w[self.nz]), f, q, lhs, np.zeros(n),
                         float(res["f"]), time.perf_counter() - t0, "elastic")
