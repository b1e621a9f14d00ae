"""Parametric sensitivity of an optimum: how the optimal design moves with the named
parameters, from the NLP's KKT system at the solution (no re-solve).

At a solution w* of ``min f(w, p) s.t. g(w, p) in [lbg, ubg], w in [lbx(p), ubx(p)]`` with
multipliers (lam_g, lam_x), the active constraints (equalities, and inequalities whose
multiplier is not zero) and active bounds hold as equalities, and the stationarity of the
Lagrangian L = f + lam_g' g holds too. Differentiating both with respect to p gives the
linear system

    [ H    A' ] [ dw/dp   ]     [ d(grad_w L)/dp        ]
    [ A    0  ] [ dlam/dp ] = - [ dg_A/dp - d(bound)/dp ],

H the exact Hessian of the Lagrangian in w (IPOPT's own may be a quasi-Newton one: at the
solution only the exact one tells how it moves), A the Jacobian of the active constraints
and bounds. This holds where the active set does not change (strict complementarity); a
constraint that is active with a zero multiplier makes the derivative one-sided, and such
constraints are reported (``weak``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

#: A multiplier is nonzero above this, relative to the largest one (and 1).
MULTIPLIER_TOL = 1e-9

#: A constraint or bound is active within this of its bound, relative to max(1, |bound|).
ACTIVE_TOL = 1e-6


@dataclass(frozen=True)
class KKTSensitivity:
    """d w* / d p at a solution.

    Attributes
    ----------
    dw
        d w* / d p (variables x parameters).
    constraints, bounds
        Indices of the constraints and variable bounds held active.
    weak
        Indices of constraints active with a zero multiplier (the derivative is then valid
        on one side only).
    """

    dw: np.ndarray
    constraints: np.ndarray
    bounds: np.ndarray
    weak: np.ndarray = field(default_factory=lambda: np.zeros(0, int))


_PARTS: dict[int, tuple] = {}


def kkt_parts(nlp: dict) -> ca.Function:
    """``(w, p, lam_g) -> (g, H, dg/dw, d(grad_w L)/dp, dg/dp)`` of an NLP ``{x, p, f, g}``,
    built once per NLP."""
    key = id(nlp)
    if key not in _PARTS:
        w, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        lam = ca.MX.sym("lam_g", g.numel())
        grad = ca.gradient(f + ca.dot(lam, g), w)
        fn = ca.Function("kkt_parts", [w, p, lam], [g, ca.jacobian(grad, w), ca.jacobian(g, w),
                                                   ca.jacobian(grad, p), ca.jacobian(g, p)])
        _PARTS[key] = (nlp, fn)
    return _PARTS[key][1]


def kkt_sensitivity(nlp: dict, w: np.ndarray, p: np.ndarray, lam_g: np.ndarray, lam_x: np.ndarray,
                    lbg: np.ndarray, ubg: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
                    dlbx: np.ndarray | None = None, dubx: np.ndarray | None = None) -> KKTSensitivity:
    """d w* / d p of the NLP ``nlp`` at its solution ``w`` (parameters ``p``, IPOPT's
    multipliers ``lam_g``, ``lam_x``); ``dlbx``, ``dubx`` are the derivatives of the variable
    bounds with respect to p (variables x parameters; default none)."""
    g, H, Jg, Lwp, gp = (np.asarray(a) for a in kkt_parts(nlp)(w, p, lam_g))
    g = g.ravel()
    nw, npar = H.shape[0], Lwp.shape[1]
    dlbx = np.zeros((nw, npar)) if dlbx is None else dlbx
    dubx = np.zeros((nw, npar)) if dubx is None else dubx
    scale = max(1.0, float(np.max(np.abs(np.concatenate([lam_g, lam_x])), initial=0.0)))
    equality = lbg == ubg
    near = (np.abs(g - lbg) <= ACTIVE_TOL * np.maximum(1, np.abs(lbg))) | \
        (np.abs(g - ubg) <= ACTIVE_TOL * np.maximum(1, np.abs(ubg)))
    strong = np.abs(lam_g) > MULTIPLIER_TOL * scale
    active = equality | (strong & near)
    weak = np.nonzero(near & ~strong & ~equality)[0]
    # a bound holds where its multiplier says so and the variable is on it (a run inside a
    # trust region leaves small multipliers of the region's walls, not of the bounds)
    at = np.asarray(w, dtype=float).ravel()
    on_lower = np.abs(at - lbx) <= ACTIVE_TOL * np.maximum(1, np.abs(np.where(np.isfinite(lbx), lbx, 0)))
    on_upper = np.abs(at - ubx) <= ACTIVE_TOL * np.maximum(1, np.abs(np.where(np.isfinite(ubx), ubx, 0)))
    at_lower = (lam_x < -MULTIPLIER_TOL * scale) & np.isfinite(lbx) & on_lower
    at_upper = (lam_x > MULTIPLIER_TOL * scale) & np.isfinite(ubx) & on_upper
    bounds = np.nonzero(at_lower | at_upper)[0]
    rows = np.nonzero(active)[0]
    E = np.eye(nw)[bounds]
    A = np.vstack([Jg[rows], E])
    m = A.shape[0]
    K = np.block([[H, A.T], [A, np.zeros((m, m))]])
    dbound = np.where(at_lower[bounds, None], dlbx[bounds], dubx[bounds])
    rhs = -np.vstack([Lwp, gp[rows], -dbound])
    try:
        solution = np.linalg.solve(K, rhs)
    except np.linalg.LinAlgError:  # dependent active constraints: the least-squares solution
        solution = np.linalg.lstsq(K, rhs, rcond=None)[0]
    return KKTSensitivity(solution[:nw], rows, bounds, weak)


def bound_derivatives(design, named: tuple[str, ...], theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """d(lower bound) / d theta and d(upper bound) / d theta of the design variables (their
    bounds are expressions of the named parameters ``named``)."""
    sym = ca.SX.sym("theta", len(named))
    env = {n: sym[i] for i, n in enumerate(named)}
    out = []
    for side in ("lower", "upper"):
        rows = []
        for v in design.variables:
            expr = getattr(v, side)
            row = np.zeros(len(named))
            if expr is not None and expr.names & set(named):
                value = expr.to_sx(env)
                row = np.asarray(ca.Function("dbound", [sym], [ca.jacobian(ca.SX(value), sym)])(theta)).ravel()
            rows.append(row)
        out.append(np.array(rows).reshape(len(design.variables), len(named)))
    return out[0], out[1]


def design_sensitivity(problem, sol) -> np.ndarray:
    """d z* / d theta (design variables x the problem's named inputs) of the optimum ``sol``
    of ``problem`` (a :class:`~launchopt.optimize.spec.DesignProblem`), from the KKT system
    of the NLP that produced it (its mesh and branch are in ``sol.warm``)."""
    from dataclasses import replace

    from .context import design_nlp, setting_of
    from .nlp import Branch

    warm = sol.warm
    mesh = warm.get("mesh") or {}
    options = replace(problem.options, **{k: int(v) for k, v in mesh.items()})
    record = warm.get("branch") or {}
    branch = Branch(tuple(bool(a) for a in record["active"]), tuple(int(s) for s in record["signs"])) if record \
        else None
    dips = tuple((int(j), int(k)) for j, k in warm.get("dips", []))  # the split phases of its NLP
    nlp = design_nlp(problem, options, branch, dips)
    setting = setting_of(problem)
    w = np.asarray(warm["w"], float)
    lam_g, lam_x = np.asarray(warm["lam_g"], float), np.asarray(warm["lam_x"], float)
    p = setting.parameters(float(warm.get("fscale", 1.0)), len(problem.design.path_constraints))
    lbx, ubx = nlp._bounds(setting, problem.lower, problem.upper)
    nt = len(problem.named)
    dlo, dhi = bound_derivatives(problem.design, problem.named, setting.theta)
    pad = lambda d: np.vstack([d / setting.scales[:, None], np.zeros((nlp.nw - nlp.nz, nt))])  # noqa: E731
    npar = p.size
    dlbx, dubx = (np.hstack([pad(d), np.zeros((nlp.nw, npar - nt))]) for d in (dlo, dhi))
    result = kkt_sensitivity(nlp._nlp, w, p, lam_g, lam_x, nlp.lbg, nlp.ubg, lbx, ubx, dlbx, dubx)
    return result.dw[: nlp.nz, :nt] * setting.scales[:, None]
