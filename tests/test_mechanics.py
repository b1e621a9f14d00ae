"""Tests of the derived mechanics: mass matrices, equations of motion, geometry, impulse map.

Every expected value here comes from physics computed independently of the library's
symbolic derivation: finite differences of the Lagrangian (evaluated numerically, never
differentiated by CasADi), the seed's eq 13 typed in by hand, hand expansions of the
kinetic and potential energies from the DESIGN.md geometry (numpy), and the momentum
balances of an impulsive start.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from conftest import TIGHT, pulse_rates
from launchopt import models
from launchopt.simulate import Drag, Pulses, Throw, simulate

ALL_MODELS = models.names()
FREE_BODIES = ("dumbbell", "pendulum_dumbbell")


# ---------------------------------------------------------------- helpers
def random_parameters(model, rng) -> dict[str, float]:
    """Model defaults with every parameter but g scaled by a random factor in [0.5, 2]."""
    values = model.parameters()
    return {k: (v if k == "g" else v * rng.uniform(0.5, 2.0)) for k, v in values.items()}


def random_state(mech, rng, rate_scale: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    q = rng.uniform(-3.0, 3.0, mech.nq)
    qd = rng.uniform(-rate_scale, rate_scale, mech.nq)
    return q, qd


class Numeric:
    """Plain numeric evaluations of a mechanism's L, positions; derivatives by differences."""

    def __init__(self, mech, p):
        self.mech, self.p = mech, list(p)
        self._L = ca.Function("L", [mech.q, mech.qdot, mech.p], [mech.T - mech.V])
        self._T = ca.Function("T", [mech.q, mech.qdot, mech.p], [mech.T])
        self._V = ca.Function("V", [mech.q, mech.qdot, mech.p], [mech.V])
        pos = ca.horzcat(*[pt.position for pt in mech.points])
        self._r = ca.Function("r", [mech.q, mech.p], [pos])
        self.masses = [float(ca.Function("m", [mech.p], [pt.mass])(self.p)) for pt in mech.points]

    def L(self, q, qd) -> float:
        return float(self._L(q, qd, self.p))

    def T(self, q, qd) -> float:
        return float(self._T(q, qd, self.p))

    def V(self, q, qd) -> float:
        return float(self._V(q, qd, self.p))

    def r(self, q) -> np.ndarray:
        """Positions, 2 x n_points."""
        return np.asarray(self._r(q, self.p))

    def momentum(self, q, qd) -> np.ndarray:
        """dL/dq' by central differences with a unit step: exact because L is quadratic in q'."""
        out = np.zeros(len(qd))
        for i in range(len(qd)):
            e = np.zeros(len(qd))
            e[i] = 1.0
            out[i] = 0.5 * (self.L(q, qd + e) - self.L(q, qd - e))
        return out

    @staticmethod
    def derivative(f, eps: float):
        """Richardson-extrapolated central difference of f(s) at s = 0 (error O(eps^4))."""
        d1 = (f(eps) - f(-eps)) / (2 * eps)
        d2 = (f(eps / 2) - f(-eps / 2)) / eps
        return (4 * d2 - d1) / 3

    def dL_dq(self, q, qd, eps=1e-3) -> np.ndarray:
        out = np.zeros(len(q))
        for i in range(len(q)):
            e = np.zeros(len(q))
            e[i] = 1.0
            out[i] = self.derivative(lambda s, e=e: self.L(q + s * e, qd), eps)
        return out

    def d_dt_momentum(self, q, qd, qdd) -> np.ndarray:
        """d/dt (dL/dq') along the motion: directional derivative along (q', q'')."""
        scale = 1.0 + np.max(np.abs(qd)) + math.sqrt(np.max(np.abs(qdd)))
        eps = 1e-3 / scale
        return self.derivative(lambda s: self.momentum(q + s * qd, qd + s * qdd), eps)

    def position_jacobian(self, q, eps=1e-4) -> list[np.ndarray]:
        """d r_i / dq for every point (2 x nq each), by differences of the positions."""
        cols = []
        for j in range(len(q)):
            e = np.zeros(len(q))
            e[j] = 1.0
            cols.append(self.derivative(lambda s, e=e: self.r(q + s * e), eps))  # 2 x n_points
        return [np.column_stack([c[:, i] for c in cols]) for i in range(len(self.masses))]


def ode_accelerations(mech, law, q, qd, p, c=None):
    c = np.zeros(len(mech.points)) if c is None else c
    xdot = np.asarray(mech.ode(law)(np.concatenate([q, qd]), p, c)).ravel()
    return xdot[mech.nq:]


# ---------------------------------------------------------------- mass matrix
@pytest.mark.parametrize("name", ALL_MODELS)
def test_mass_matrix_symmetric_positive_definite_and_is_the_kinetic_form(name):
    model = models.get(name)
    mech = model.mechanism
    rng = np.random.default_rng(11)
    for _ in range(10):
        params = random_parameters(model, rng)
        p = mech.parameter_vector(params)
        num = Numeric(mech, p)
        q, qd = random_state(mech, rng)
        M = np.asarray(mech.mass_matrix_function(q, p))
        assert M.shape == (mech.nq, mech.nq)
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())
        eig = np.linalg.eigvalsh(0.5 * (M + M.T))
        assert eig.min() > 1e-9 * eig.max(), (name, eig)
        # T is the quadratic form of M (T evaluated independently of M)
        assert num.T(q, qd) == pytest.approx(0.5 * qd @ M @ qd, rel=1e-12, abs=1e-12 * eig.max())


# ---------------------------------------------------------------- Lagrange's equations
@pytest.mark.parametrize("name", ALL_MODELS)
def test_ode_satisfies_lagrange_equations_by_finite_differences(name):
    """d/dt(dL/dq') - dL/dq = 0 along the ODE's accelerations, with L evaluated numerically."""
    model = models.get(name)
    mech = model.mechanism
    rng = np.random.default_rng(23)
    for _ in range(5):
        p = mech.parameter_vector(random_parameters(model, rng))
        num = Numeric(mech, p)
        q, qd = random_state(mech, rng)
        qdd = ode_accelerations(mech, "none", q, qd, p)
        lhs = num.d_dt_momentum(q, qd, qdd)
        rhs = num.dL_dq(q, qd)
        scale = max(np.abs(lhs).max(), np.abs(rhs).max(), 1.0)
        np.testing.assert_allclose(lhs - rhs, 0.0, atol=1e-9 * scale, err_msg=name)
        # the check is sharp: slightly wrong accelerations violate it far beyond the tolerance
        wrong = qdd + 1e-3 * (1 + np.abs(qdd))
        assert np.abs(num.d_dt_momentum(q, qd, wrong) - rhs).max() > 1e4 * 1e-9 * scale


@pytest.mark.parametrize("law", ["linear", "quadratic"])
@pytest.mark.parametrize("name", ALL_MODELS)
def test_drag_enters_as_generalized_force_by_virtual_work(name, law):
    """With drag, d/dt(dL/dq') - dL/dq = Q_j = sum_i F_i . dr_i/dq_j, F_i = -c_i v_i (|v_i|)."""
    model = models.get(name)
    mech = model.mechanism
    rng = np.random.default_rng(31)
    for _ in range(3):
        p = mech.parameter_vector(random_parameters(model, rng))
        num = Numeric(mech, p)
        q, qd = random_state(mech, rng)
        c = rng.uniform(0.5, 5.0, len(mech.points))
        qdd = ode_accelerations(mech, law, q, qd, p, c)
        residual = num.d_dt_momentum(q, qd, qdd) - num.dL_dq(q, qd)
        jacs = num.position_jacobian(q)
        Q = np.zeros(mech.nq)
        for i, jac in enumerate(jacs):
            v = jac @ qd
            F = -c[i] * v * (np.linalg.norm(v) if law == "quadratic" else 1.0)
            Q += jac.T @ F
        scale = max(np.abs(num.dL_dq(q, qd)).max(), np.abs(Q).max(), 1.0)
        np.testing.assert_allclose(residual, Q, rtol=0, atol=1e-9 * scale, err_msg=name)
        assert np.abs(Q).max() > 1e4 * 1e-9 * scale  # the drag term is far above the tolerance


# ---------------------------------------------------------------- M4 = seed eq 13
def eq13_accelerations(x, y, w, Dx, Dy, Dw, h, m1, m2, g):
    """Seed eq 13 as printed (second equation divided by m2 h), solved for (x'', y'', w'')."""
    M = m1 + m2
    A = np.array(
        [
            [M, 0.0, h * m2 * math.cos(w)],
            [math.cos(w), math.sin(w), h],
            [0.0, M, h * m2 * math.sin(w)],
        ]
    )
    b = np.array(
        [
            h * m2 * math.sin(w) * Dw**2,
            -g * math.sin(w),
            -M * g - h * m2 * math.cos(w) * Dw**2,
        ]
    )
    return np.linalg.solve(A, b)


def test_dumbbell_equations_equal_seed_eq13():
    model = models.get("dumbbell")
    mech = model.mechanism
    f = mech.ode("none")
    rng = np.random.default_rng(13)
    for _ in range(25):
        h, m1, m2 = rng.uniform(0.5, 10), rng.uniform(1, 100), rng.uniform(1, 100)
        g = 9.81
        p = mech.parameter_vector(dict(h=h, m1=m1, m2=m2, g=g))
        x, y, w = rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-2 * math.pi, 2 * math.pi)
        Dx, Dy, Dw = rng.uniform(-20, 20, 3)
        xdot = np.asarray(f([x, y, w, Dx, Dy, Dw], p, [0, 0])).ravel()
        np.testing.assert_allclose(xdot[:3], [Dx, Dy, Dw], rtol=0, atol=0)
        expected = eq13_accelerations(x, y, w, Dx, Dy, Dw, h, m1, m2, g)
        np.testing.assert_allclose(xdot[3:], expected, rtol=1e-10, atol=1e-10 * (1 + np.abs(expected).max()))


@pytest.mark.parametrize("law", ["none", "linear", "quadratic"])
def test_pendulum_dumbbell_with_correct_potential_is_the_dumbbell(law):
    m3 = models.get("pendulum_dumbbell").mechanism
    m4 = models.get("dumbbell").mechanism
    assert m3.nq == m4.nq == 3
    rng = np.random.default_rng(5)
    for _ in range(20):
        vals = dict(h=rng.uniform(0.5, 10), m1=rng.uniform(1, 100), m2=rng.uniform(1, 100), g=9.81)
        x = np.concatenate([rng.uniform(-5, 5, 2), rng.uniform(-4, 4, 1), rng.uniform(-20, 20, 3)])
        c = rng.uniform(0, 5, 2)
        a3 = np.asarray(m3.ode(law)(x, m3.parameter_vector(vals), c)).ravel()
        a4 = np.asarray(m4.ode(law)(x, m4.parameter_vector(vals), c)).ravel()
        np.testing.assert_allclose(a3, a4, rtol=1e-12, atol=1e-12 * (1 + np.abs(a4).max()))
        E3 = float(m3.energy(x, m3.parameter_vector(vals)))
        E4 = float(m4.energy(x, m4.parameter_vector(vals)))
        assert E3 == pytest.approx(E4, rel=1e-12, abs=1e-9)


# ---------------------------------------------------------------- geometry by hand
def hand_energies(name, q, qd, P):
    """T and V from DESIGN.md sec. 2 geometry, velocities by the chain rule, in numpy."""
    g = P["g"]
    if name == "vehicle_trebuchet":
        u, v, w = q
        Du, Dv, Dw = qd
        m1, m2, l1, l2, l3, l4 = (P[k] for k in ("m1", "m2", "l1", "l2", "l3", "l4"))
        y1 = l1 * math.cos(u) - l4 * math.cos(u + v)
        vx1 = -l1 * math.cos(u) * Du + l4 * math.cos(u + v) * (Du + Dv)
        vy1 = -l1 * math.sin(u) * Du + l4 * math.sin(u + v) * (Du + Dv)
        y2 = -l2 * math.cos(u) + l3 * math.cos(u - w)
        vx2 = l2 * math.cos(u) * Du - l3 * math.cos(u - w) * (Du - Dw)
        vy2 = l2 * math.sin(u) * Du - l3 * math.sin(u - w) * (Du - Dw)
        T = 0.5 * m1 * (vx1**2 + vy1**2) + 0.5 * m2 * (vx2**2 + vy2**2)
        V = g * (m1 * y1 + m2 * y2)
        return T, V
    if name == "floating_arm":
        u, v = q
        Du, Dv = qd
        m1, m3, l1, l2, l3 = (P[k] for k in ("m1", "m3", "l1", "l2", "l3"))
        l0 = l1 + l2
        yA = l1 * math.cos(u)
        vyA = -l1 * math.sin(u) * Du
        yP = -l2 * math.cos(u) - l3 * math.sin(v)
        vxP = -l0 * math.cos(u) * Du - l3 * math.sin(v) * Dv
        vyP = l2 * math.sin(u) * Du - l3 * math.cos(v) * Dv
        T = 0.5 * m1 * vyA**2 + 0.5 * m3 * (vxP**2 + vyP**2) + 0.5 * l0 * (l1**2 - l1 * l2 + l2**2) * Du**2
        V = g * (m1 * yA + m3 * yP) + g * l0 * (-0.5 * (l2 - l1) * math.cos(u))
        return T, V
    if name in ("dumbbell", "pendulum_dumbbell"):  # seed eqs 11-12
        x, y, w = q
        Dx, Dy, Dw = qd
        h, m1, m2 = P["h"], P["m1"], P["m2"]
        v2 = (Dx + h * math.cos(w) * Dw) ** 2 + (Dy + h * math.sin(w) * Dw) ** 2
        T = 0.5 * m1 * (Dx**2 + Dy**2) + 0.5 * m2 * v2
        V = m1 * y * g + m2 * g * (y - h * math.cos(w))
        return T, V
    if name == "point_mass":
        X, Y = q
        DX, DY = qd
        return 0.5 * P["m"] * (DX**2 + DY**2), P["m"] * g * Y
    raise NotImplementedError(name)


@pytest.mark.parametrize("name", ["vehicle_trebuchet", "floating_arm", "dumbbell", "pendulum_dumbbell", "point_mass"])
def test_kinetic_and_potential_energy_match_hand_expansion(name):
    model = models.get(name)
    mech = model.mechanism
    rng = np.random.default_rng(7)
    for _ in range(20):
        P = random_parameters(model, rng)
        p = mech.parameter_vector(P)
        num = Numeric(mech, p)
        q, qd = random_state(mech, rng)
        T, V = hand_energies(name, q, qd, P)
        scale = abs(T) + abs(V) + 1.0
        assert num.T(q, qd) == pytest.approx(T, rel=1e-12, abs=1e-12 * scale)
        assert num.V(q, qd) == pytest.approx(V, rel=1e-12, abs=1e-12 * scale)
        E = float(mech.energy(np.concatenate([q, qd]), p))
        assert E == pytest.approx(T + V, rel=1e-12, abs=1e-12 * scale)


def test_vehicle_trebuchet_paper_case_starts_long_arm_down_vehicle_raised():
    """DESIGN.md: the paper's case starts with the long arm down and the vehicle raised."""
    model = models.get("vehicle_trebuchet")
    mech = model.mechanism
    P = model.parameters()
    p = mech.parameter_vector(P)
    q0 = [model.initial[c] for c in mech.coordinates]
    num = Numeric(mech, p)
    r = num.r(q0)
    cw, container = r[:, mech.point("counterweight")], r[:, mech.point("container")]
    u, v, w = q0
    np.testing.assert_allclose(
        cw,
        [-P["l1"] * math.sin(u) + P["l4"] * math.sin(u + v), P["l1"] * math.cos(u) - P["l4"] * math.cos(u + v)],
        atol=1e-14,
    )
    np.testing.assert_allclose(
        container,
        [P["l2"] * math.sin(u) - P["l3"] * math.sin(u - w), -P["l2"] * math.cos(u) + P["l3"] * math.cos(u - w)],
        atol=1e-14,
    )
    assert cw[1] > 0  # vehicle raised above the pivot
    assert -P["l2"] * math.cos(u) < 0  # long arm end below the pivot


# ---------------------------------------------------------------- impulse map
def cross(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


@pytest.mark.parametrize("name", FREE_BODIES)
def test_impulse_map_conserves_linear_and_angular_momentum(name):
    model = models.get(name)
    mech = model.mechanism
    rng = np.random.default_rng(17)
    for _ in range(20):
        P = random_parameters(model, rng)
        p = mech.parameter_vector(P)
        masses = np.array([P["m1"], P["m2"]])
        q = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-math.pi, math.pi)])
        J = rng.uniform(-100, 100, (2, 2))  # column k: impulse on load k
        dq = np.asarray(mech.impulse_map(q, p, J)).ravel()
        r, v = (np.asarray(a) for a in mech.kinematics(np.concatenate([q, dq]), p))
        # positions from the geometry, not from the library
        r_hand = np.array([[q[0], q[0] + P["h"] * math.sin(q[2])], [q[1], q[1] - P["h"] * math.cos(q[2])]])
        np.testing.assert_allclose(r, r_hand, atol=1e-12)
        momentum = v @ masses
        np.testing.assert_allclose(momentum, J.sum(axis=1), rtol=1e-11, atol=1e-11 * np.abs(J).max())
        rc = r @ masses / masses.sum()
        L_c = sum(masses[k] * cross(r[:, k] - rc, v[:, k]) for k in range(2))
        moment = sum(cross(r[:, k] - rc, J[:, k]) for k in range(2))
        assert L_c == pytest.approx(moment, rel=1e-10, abs=1e-10 * np.abs(J).max() * P["h"])


@pytest.mark.parametrize("name", ALL_MODELS)
def test_impulse_map_generalized_momentum_equals_generalized_impulse(name):
    """From rest, dL/dq' after the blow = sum_k (dr_k/dq)^T J_k (Jacobians by differences)."""
    model = models.get(name)
    mech = model.mechanism
    rng = np.random.default_rng(19)
    for _ in range(5):
        p = mech.parameter_vector(random_parameters(model, rng))
        num = Numeric(mech, p)
        q, _ = random_state(mech, rng)
        J = rng.uniform(-50, 50, (2, len(mech.points)))
        dq = np.asarray(mech.impulse_map(q, p, J)).ravel()
        generalized = sum(jac.T @ J[:, k] for k, jac in enumerate(num.position_jacobian(q)))
        np.testing.assert_allclose(num.momentum(q, dq), generalized, rtol=1e-9, atol=1e-9 * np.abs(generalized).max())


# ---------------------------------------------------------------- pulse conventions
@pytest.mark.parametrize("name", FREE_BODIES)
def test_pulse_rates_in_both_conventions(name):
    """At w = pi/2: paper Dx = Px, Dy = 0, Dw = Py; impulse Dx = J1/(m1+m2), Dy = 0, Dw = J2/(m2 h).

    Derivation (impulse): M = [[m, 0, 0], [0, m, m2 h], [0, m2 h, m2 h^2]] at w = pi/2 with
    m = m1 + m2; generalized impulse (J1, J2, h J2); rows 2-3 give (m - m2) Dy = 0.
    """
    model = models.get(name)
    rng = np.random.default_rng(29)
    for _ in range(10):
        P = dict(h=rng.uniform(0.5, 10), m1=rng.uniform(1, 100), m2=rng.uniform(1, 100), g=9.81)
        q0 = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), math.pi / 2])
        Px, Py = rng.uniform(0.1, 30, 2)
        paper = pulse_rates(model, P, q0, Pulses("paper", dict(Px=Px, Py=Py)))
        np.testing.assert_allclose(paper, [Px, 0.0, Py], rtol=0, atol=0)
        J1, J2 = rng.uniform(1, 3000, 2)
        rates = pulse_rates(model, P, q0, Pulses("impulse", dict(J1=J1, J2=J2)))
        expected = [J1 / (P["m1"] + P["m2"]), 0.0, J2 / (P["m2"] * P["h"])]
        np.testing.assert_allclose(rates, expected, rtol=1e-12, atol=1e-12 * max(expected))


@pytest.mark.parametrize("K", [0.0, 5.0])
def test_impulse_throw_equals_paper_throw(K):
    model = models.get("dumbbell")
    P = dict(h=5.0, m1=25.0, m2=50.0)
    Px, Py = 16.0, 16.0
    J1, J2 = (P["m1"] + P["m2"]) * Px, P["m2"] * P["h"] * Py
    drag = Drag("linear", K)
    a = simulate(Throw(model, P, launch=Pulses("paper", dict(Px=Px, Py=Py)), drag=drag), TIGHT)
    b = simulate(Throw(model, P, launch=Pulses("impulse", dict(J1=J1, J2=J2)), drag=drag), TIGHT)
    for quantity in ("range", "flight_time", "revolutions"):
        assert getattr(b, quantity) == pytest.approx(getattr(a, quantity), rel=1e-9), quantity
    assert a.revolutions > 1 and a.range > 10  # a real throw, not a degenerate one


def test_impulse_directions_follow_the_launcher_geometry():
    """Both impulses along +x with the rod horizontal: they push along the rod, so the body
    translates without turning, xdot = (J1 + J2)/M; J2 turned to -y spins it the other way."""
    model = models.get("dumbbell")
    P = dict(m1=25.0, m2=50.0, h=5.0)
    q0 = np.array([0.0, 0.0, math.pi / 2])
    along = pulse_rates(model, P, q0, Pulses("impulse", {"J1": 300.0, "J2": 450.0}, {"J2": 0.0}))
    np.testing.assert_allclose(along, [750.0 / 75.0, 0.0, 0.0], atol=1e-12)
    down = pulse_rates(model, P, q0, Pulses("impulse", {"J1": 300.0, "J2": 450.0}, {"J2": -math.pi / 2}))
    up = pulse_rates(model, P, q0, Pulses("impulse", {"J1": 300.0, "J2": 450.0}))
    np.testing.assert_allclose(down, [up[0], -up[1], -up[2]], atol=1e-12)
    np.testing.assert_allclose(up, [300.0 / 75.0, 0.0, 450.0 / (50.0 * 5.0)], atol=1e-12)
