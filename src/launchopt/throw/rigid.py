"""The closed-form flight of a rigid planar body under mass-split linear drag.

With F_i = -c_i (v_i - W) on each point, c_i = K m_i / M and W the wind, the centre of mass
feels -K (v_c - W) (seed eq 14, the point-mass flight) and the torque about it is
-sum c_i r_i' x (v_c + omega x r_i' - W) = -(K / M) I omega, because sum m_i r_i' = 0: the
spin decays as exp(-K t / M) whatever the wind, and gravity exerts no torque. So the body's
whole state at any time follows from its centre of mass's closed form and the spin's.

:func:`rigid_flight` checks that a mechanism is such a body, with coordinates that split into
two that translate it and (optionally) one that turns it at unit rate:

* every point's position has the same, constant Jacobian ``A`` with respect to the two
  translating coordinates (so r_c = A q_T + c(s), A invertible);
* the spin coordinate ``s`` turns every point about every other at unit rate:
  d(r_i - r_1)/ds = sigma R (r_i - r_1), R the quarter turn, sigma = +1 or -1;
* the Lagrangian is that of the points alone (no extra kinetic or potential terms, the
  weight sum m_i g y_i).

The first condition is checked symbolically; the identities are checked at random states and
parameter values (analytic functions that agree at random points agree everywhere, up to a
set of measure zero). The state at time t is then q_T = A^-1 (r_c - c(s)),
q_T' = A^-1 (v_c - c'(s) s').
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..mechanics import Mechanism

#: Random states and parameter vectors at which the identities are checked.
CHECKS = 6


def decay_terms(k: ca.SX, t: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``((1 - e^{-kt}) / k, e^{-kt})``, by a series for small ``kt`` (k = 0 is the vacuum)."""
    u = k * t
    phi = ca.if_else(u < 1e-2, 1 - u / 2 + u**2 / 6 - u**3 / 24 + u**4 / 120, -ca.expm1(-u) / u)
    return t * phi, 1 - u * phi


def _identity(expr: ca.SX, mech: Mechanism, samples: list[np.ndarray], rng: np.random.Generator) -> bool:
    """Whether ``expr`` (of the state and the mechanism's parameters) vanishes at random states
    for each parameter vector of ``samples``."""
    fn = ca.Function("identity", [mech.state, mech.p], [expr])
    for p in samples:
        x = rng.uniform(-2.0, 2.0, mech.state.numel())
        value = np.asarray(fn(x, p)).ravel()
        if value.size and not np.max(np.abs(value)) <= 1e-9 * (1 + np.max(np.abs(p))) ** 3:
            return False
    return True


def is_rigid(mech: Mechanism, spin: str | None, defaults: np.ndarray) -> bool:
    """Whether the mechanism is a rigid planar body translated by its other two coordinates
    and turned by ``spin`` (see the module docstring); ``defaults`` is a parameter vector
    near which the parameters are sampled."""
    q = mech.q
    s = mech.coordinates.index(spin) if spin is not None else None
    trans = [i for i in range(mech.nq) if i != s]
    if len(trans) != 2 or (s is not None and len(mech.points) < 2):
        return False
    rng = np.random.default_rng(12)
    samples = [np.abs(defaults) * rng.uniform(0.5, 1.5, defaults.size) + 0.1 for _ in range(CHECKS)]
    A = ca.jacobian(mech.points[0].position, q[trans])
    if ca.depends_on(A, q):
        return False
    checks = [ca.jacobian(pt.position, q[trans]) - A for pt in mech.points[1:]]
    weight = sum(pt.mass * mech.symbols.p["g"] * pt.position[1] for pt in mech.points)
    kinetic = sum(0.5 * pt.mass * ca.dot(v, v) for pt, v in zip(mech.points, mech.velocities))
    checks += [mech.T - kinetic, mech.V - weight]
    if s is not None:
        r1 = mech.points[0].position
        offsets = [pt.position - r1 for pt in mech.points[1:]]
        turned = [ca.vertcat(-d[1], d[0]) for d in offsets]
        same = [ca.jacobian(d, q[s]) - t for d, t in zip(offsets, turned)]
        opposite = [ca.jacobian(d, q[s]) + t for d, t in zip(offsets, turned)]
        nonzero = ca.Function("offsets", [mech.state, mech.p], [ca.vertcat(*offsets)])
        x = rng.uniform(-2.0, 2.0, mech.state.numel())
        if np.max(np.abs(np.asarray(nonzero(x, samples[0])))) <= 1e-12:
            return False
        turning = _identity(ca.vertcat(*same), mech, samples, rng) or \
            _identity(ca.vertcat(*opposite), mech, samples, rng)
        if not turning:
            return False
    A_value = ca.Function("A", [mech.p], [A])
    if any(abs(np.linalg.det(np.asarray(A_value(p)))) < 1e-12 for p in samples):
        return False
    return all(_identity(c, mech, samples, rng) for c in checks)


def rigid_flight(mech: Mechanism, spin: str | None, pvec: ca.SX, P: ca.SX, point_exact: ca.Function,
                 k: ca.SX) -> ca.Function:
    """``state(x0, P, t)`` of a rigid body (see :func:`is_rigid`) whose centre of mass flies
    as ``point_exact(c0, P, t)`` (c = [X, Y, VX, VY]) and whose spin decays at the rate ``k``;
    ``pvec`` are the mechanism's parameters as expressions of the inputs ``P``."""
    q = mech.q
    s = mech.coordinates.index(spin) if spin is not None else None
    trans = [i for i in range(mech.nq) if i != s]
    rc = sum(pt.mass * pt.position for pt in mech.points) / mech.total_mass
    vc = sum(pt.mass * v for pt, v in zip(mech.points, mech.velocities)) / mech.total_mass
    A = ca.jacobian(rc, q[trans])
    offset = rc - A @ q[trans]  # c(s): depends on the spin only
    x0, t = ca.SX.sym("x0", mech.state.numel()), ca.SX.sym("t")
    sub = lambda e: ca.substitute(ca.substitute(e, mech.p, pvec), mech.state, x0)  # noqa: E731
    c = point_exact(ca.vertcat(sub(rc), sub(vc)), P, t)
    q_new, qd_new = [None] * mech.nq, [None] * mech.nq
    if s is not None:
        span, decay = decay_terms(k, t)
        s_t, sd_t = x0[s] + x0[mech.nq + s] * span, x0[mech.nq + s] * decay
        q_new[s], qd_new[s] = s_t, sd_t
        c_t = ca.substitute(sub(offset), x0[s], s_t)
        dc_t = ca.substitute(sub(ca.jacobian(offset, q[s])), x0[s], s_t)
    else:
        c_t, dc_t, sd_t = sub(offset), ca.SX.zeros(2), ca.SX(0)
    A_t = sub(A)
    qT = ca.solve(A_t, c[0:2] - c_t)
    qTd = ca.solve(A_t, c[2:4] - dc_t * sd_t)
    for j, i in enumerate(trans):
        q_new[i], qd_new[i] = qT[j], qTd[j]
    return ca.Function("flight_exact", [x0, P, t], [ca.vertcat(*q_new, *qd_new)])
