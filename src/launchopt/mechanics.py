"""Lagrangian mechanics in CasADi SX: from massive points to equations of motion.

A planar mechanism is declared by its generalized coordinates ``q``, its parameters ``p``
and a set of named points whose positions and masses are SX expressions of ``q`` and ``p``
(plus optional extra kinetic and potential terms). Everything else is derived here:

* kinetic energy ``T = sum 0.5 m_i |dr_i/dq q'|^2 + T_extra`` and potential
  ``V = sum m_i g y_i + V_extra``, Lagrangian ``L = T - V``;
* the mass matrix ``M(q) = d2T/dq'2``;
* the equations of motion ``M q'' = dL/dq - (d2L/dq' dq) q' + Q`` with generalized forces
  ``Q = sum (dr_i/dq)^T F_i`` from point forces (drag), solved numerically with ``ca.solve``;
* the explicit first-order ODE ``x' = f(x, p, c)`` with ``x = [q; q']``;
* holonomic constraints ``c(q) = 0`` by Lagrange multipliers: the augmented system
  ``M q'' - J^T lambda = F``, ``J q'' = -J' q'`` (with Baumgarte stabilization against drift)
  solved symbolically; ``lambda`` is the constraint force (for a point held on a curve, the
  force along the curve's normal ``dc/dr``);
* point accelerations and the tension of a massless link that ends at a point mass;
* the total energy and the impulse map ``M(q0) dq = sum_k (dr_k/dq)^T J_k``.

Nothing is typed in by hand per model.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

#: Drag laws understood by :meth:`Mechanism.ode`.
DRAG_LAWS = ("none", "linear", "quadratic")

#: Prefix of the symbol of a coordinate's rate: the rate of ``u`` is ``Du`` (Maple's notation,
#: as in the seed paper's ``Du(0)``).
RATE_PREFIX = "D"


@dataclass(frozen=True)
class Point:
    """A point mass of a mechanism: position ``(x, y)`` and mass as SX expressions."""

    name: str
    position: ca.SX  # 2x1, function of q and p
    mass: ca.SX  # scalar, function of p


@dataclass(frozen=True)
class Constraint:
    """A holonomic constraint ``residual(q, p) = 0`` of a phase.

    Attributes
    ----------
    name
        Name of its multiplier (e.g. ``normal_force``).
    residual
        SX expression of the coordinates and parameters.
    point, normal
        When the constraint holds one point on a curve ``c(x, y) = 0`` (the ground, a rail):
        that point's name and ``dc/dr`` at it (a 2-vector), so that the multiplier times the
        normal is the force on that point. None for a constraint between coordinates.
    """

    name: str
    residual: ca.SX
    point: str | None = None
    normal: ca.SX | None = None


@dataclass(frozen=True)
class Dynamics:
    """The equations of motion of a mechanism under point forces and constraints.

    Attributes
    ----------
    qdd
        Generalized accelerations (SX of q, q', p and of whatever the forces use).
    multipliers
        One constraint force per constraint, in order (SX column, possibly empty).
    residuals, rates
        The constraints' values ``c(q)`` and rates ``J q'`` (to measure drift).
    """

    qdd: ca.SX
    multipliers: ca.SX
    residuals: ca.SX
    rates: ca.SX


class Symbols:
    """The SX symbols of a mechanism being declared: coordinates, rates and parameters.

    Parameters
    ----------
    coordinates
        Names of the generalized coordinates, e.g. ``("u", "v", "w")``.
    parameters
        Names of the parameters (lengths, masses, ...). ``g`` is always added.
    """

    def __init__(self, coordinates: Sequence[str], parameters: Sequence[str]):
        names = list(coordinates) + [RATE_PREFIX + c for c in coordinates] + list(parameters)
        if len(set(names)) != len(names):
            raise ValueError(f"coordinate, rate and parameter names must be distinct: {names}")
        self.coordinates = tuple(coordinates)
        self.parameters = tuple(p for p in parameters if p != "g") + ("g",)
        self.q = {c: ca.SX.sym(c) for c in self.coordinates}
        self.qdot = {c: ca.SX.sym(RATE_PREFIX + c) for c in self.coordinates}
        self.p = {n: ca.SX.sym(n) for n in self.parameters}

    def namespace(self) -> dict[str, ca.SX]:
        """All symbols by name: coordinates, rates (``Du``) and parameters."""
        rates = {RATE_PREFIX + c: s for c, s in self.qdot.items()}
        return {**self.q, **rates, **self.p}


class Mechanism:
    """A planar mechanism and everything derived from its Lagrangian.

    Parameters
    ----------
    name
        Name of the mechanism.
    symbols
        The coordinates, rates and parameters the expressions below are written in.
    points
        Massive points; each position is a 2-vector of SX expressions.
    kinetic_extra, potential_extra
        Extra terms added to T and V (e.g. the Floating-Arm Trebuchet's beam).
    markers
        Massless named points (pivots, arm ends) used only to draw the mechanism.
    gravity
        Include the points' weight ``sum m_i g y_i`` in V (turn off only to integrate a
        deliberately different potential, such as the seed's eq 8).
    """

    def __init__(
        self,
        name: str,
        symbols: Symbols,
        points: Sequence[Point],
        kinetic_extra: ca.SX | float = 0.0,
        potential_extra: ca.SX | float = 0.0,
        markers: Sequence[tuple[str, ca.SX]] = (),
        gravity: bool = True,
    ):
        if not points:
            raise ValueError(f"mechanism {name!r} has no points")
        self.name = name
        self.symbols = symbols
        self.points = tuple(points)
        self.markers = tuple(markers)
        self.coordinates = symbols.coordinates
        self.parameters = symbols.parameters
        self.q = ca.vertcat(*symbols.q.values())
        self.qdot = ca.vertcat(*symbols.qdot.values())
        self.p = ca.vertcat(*symbols.p.values())
        self.state = ca.vertcat(self.q, self.qdot)
        self.nq = self.q.numel()
        g = symbols.p["g"]

        self.jacobians = [ca.jacobian(pt.position, self.q) for pt in self.points]
        self.velocities = [jac @ self.qdot for jac in self.jacobians]
        self.total_mass = sum(pt.mass for pt in self.points)
        self.T = sum(0.5 * pt.mass * ca.dot(v, v) for pt, v in zip(self.points, self.velocities))
        self.T = self.T + kinetic_extra
        weight = sum(pt.mass * g * pt.position[1] for pt in self.points) if gravity else 0.0
        self.V = weight + potential_extra
        self.L = self.T - self.V
        # Jacobi integral q'.dL/dq' - L: conserved for any time-independent L (T + V when T is
        # quadratic in the rates, as for every point mass)
        self.E = ca.dot(self.qdot, ca.gradient(self.L, self.qdot)) - self.L
        self.mass_matrix = ca.hessian(self.T, self.qdot)[0]
        dL_dqdot = ca.gradient(self.L, self.qdot)
        # dL/dq - (d2L/dq'dq) q': the forcing of the free (force-free) equations
        self.forcing = ca.gradient(self.L, self.q) - ca.jacobian(dL_dqdot, self.q) @ self.qdot
        # One drag coefficient per point, used by the drag laws of ode().
        self.c = ca.SX.sym("c", len(self.points))
        self._ode_cache: dict[str, ca.Function] = {}
        self._maps: dict[tuple[str, int], ca.Function] = {}

    # -- derived symbolic quantities ------------------------------------------------------

    def point(self, name: str) -> int:
        """Index of the point called ``name``."""
        for i, pt in enumerate(self.points):
            if pt.name == name:
                return i
        raise KeyError(f"mechanism {self.name!r} has no point {name!r}")

    def generalized_force(self, forces: Sequence[ca.SX]) -> ca.SX:
        """``Q = sum (dr_i/dq)^T F_i`` for one 2-vector force per point."""
        return sum((jac.T @ f for jac, f in zip(self.jacobians, forces)), ca.SX.zeros(self.nq))

    def drag_forces(self, law: str) -> list[ca.SX]:
        """Drag force on each point in terms of the coefficients ``c`` (law: linear/quadratic)."""
        if law not in DRAG_LAWS:
            raise ValueError(f"unknown drag law {law!r}; expected one of {DRAG_LAWS}")
        if law == "none":
            return [ca.SX.zeros(2) for _ in self.points]
        if law == "linear":
            return [-self.c[i] * v for i, v in enumerate(self.velocities)]
        # |v| v, smoothed at v = 0 so that derivatives stay finite
        return [-self.c[i] * ca.sqrt(ca.dot(v, v) + 1e-30) * v for i, v in enumerate(self.velocities)]

    def accelerations(self, law: str = "none") -> ca.SX:
        """Generalized accelerations ``q'' = M^-1 (dL/dq - (d2L/dq'dq) q' + Q)``."""
        return self.dynamics(self.drag_forces(law)).qdd

    def dynamics(self, forces: Sequence[ca.SX] | None = None, constraints: Sequence[Constraint] = (),
                 stabilization: float = 0.0) -> Dynamics:
        """Accelerations and constraint forces under point ``forces`` (one 2-vector per point,
        None: no forces) and holonomic ``constraints``.

        The augmented system ``[M -J^T; J 0] [q''; lambda] = [F; -J' q' - 2 a c' - a^2 c]``
        is solved symbolically (``ca.solve``); ``a = stabilization`` (1 / time, Baumgarte)
        damps the drift of ``c`` critically without changing the exact solution, on which
        ``c = c' = 0``.
        """
        rhs = self.forcing + (self.generalized_force(forces) if forces is not None else 0)
        if not constraints:
            return Dynamics(ca.solve(self.mass_matrix, rhs), ca.SX(0, 1), ca.SX(0, 1), ca.SX(0, 1))
        c = ca.vertcat(*[con.residual for con in constraints])
        J = ca.jacobian(c, self.q)
        rates = J @ self.qdot
        drift = ca.jacobian(rates, self.q) @ self.qdot  # J' q'
        a = float(stabilization)
        m = c.numel()
        A = ca.blockcat([[self.mass_matrix, -J.T], [J, ca.SX.zeros(m, m)]])
        b = ca.vertcat(rhs, -drift - 2 * a * rates - a * a * c)
        solution = ca.solve(A, b)
        return Dynamics(solution[: self.nq], solution[self.nq:], c, rates)

    def acceleration_of(self, i: int, qdd: ca.SX) -> ca.SX:
        """Acceleration of point ``i`` for the generalized accelerations ``qdd``:
        ``J_i q'' + (d J_i / dt) q'``."""
        return self.jacobians[i] @ qdd + ca.jacobian(self.velocities[i], self.q) @ self.qdot

    # -- casadi Functions -----------------------------------------------------------------

    def ode(self, law: str = "none") -> ca.Function:
        """Explicit first-order ODE ``xdot = f(x, p, c)``, ``x = [q; q']``.

        ``c`` holds one drag coefficient per point (unused when ``law == "none"``).
        """
        if law not in self._ode_cache:
            xdot = ca.vertcat(self.qdot, self.accelerations(law))
            self._ode_cache[law] = ca.Function(
                f"{self.name}_ode_{law}", [self.state, self.p, self.c], [xdot], ["x", "p", "c"], ["xdot"]
            )
        return self._ode_cache[law]

    @cached_property
    def energy(self) -> ca.Function:
        """Total mechanical energy ``E(x, p)`` (the Jacobi integral: T + V for quadratic T)."""
        return ca.Function(f"{self.name}_energy", [self.state, self.p], [self.E], ["x", "p"], ["E"])

    @cached_property
    def kinetic_energy(self) -> ca.Function:
        """Kinetic energy ``T(x, p)``."""
        return ca.Function(f"{self.name}_kinetic", [self.state, self.p], [self.T], ["x", "p"], ["T"])

    @cached_property
    def mass_matrix_function(self) -> ca.Function:
        """Mass matrix ``M(q, p)``."""
        return ca.Function(f"{self.name}_M", [self.q, self.p], [self.mass_matrix], ["q", "p"], ["M"])

    @cached_property
    def kinematics(self) -> ca.Function:
        """Positions and velocities of all points, each a 2 x n_points matrix."""
        pos = ca.horzcat(*[pt.position for pt in self.points])
        vel = ca.horzcat(*self.velocities)
        return ca.Function(f"{self.name}_kinematics", [self.state, self.p], [pos, vel], ["x", "p"], ["r", "v"])

    @cached_property
    def drawing(self) -> ca.Function:
        """Positions of points then markers (2 x n), in the order of :attr:`drawing_names`."""
        pos = ca.horzcat(*[pt.position for pt in self.points], *[r for _, r in self.markers])
        return ca.Function(f"{self.name}_drawing", [self.q, self.p], [pos], ["q", "p"], ["r"])

    @property
    def drawing_names(self) -> tuple[str, ...]:
        """Names of the columns of :attr:`drawing`."""
        return tuple(pt.name for pt in self.points) + tuple(n for n, _ in self.markers)

    @cached_property
    def centre_of_mass(self) -> ca.Function:
        """Position and velocity of the centre of mass (2-vectors)."""
        rc = sum(pt.mass * pt.position for pt in self.points) / self.total_mass
        vc = sum(pt.mass * v for pt, v in zip(self.points, self.velocities)) / self.total_mass
        return ca.Function(f"{self.name}_com", [self.state, self.p], [rc, vc], ["x", "p"], ["rc", "vc"])

    @cached_property
    def impulse_map(self) -> ca.Function:
        """Change of rates from point impulses: ``dq = M(q)^-1 sum_k (dr_k/dq)^T J_k``.

        Inputs ``q``, ``p`` and ``J`` (2 x n_points, one impulse vector per point).
        """
        J = ca.SX.sym("J", 2, len(self.points))
        generalized = self.generalized_force([J[:, i] for i in range(len(self.points))])
        dq = ca.solve(self.mass_matrix, generalized)
        return ca.Function(f"{self.name}_impulse", [self.q, self.p, J], [dq], ["q", "p", "J"], ["dq"])

    @cached_property
    def masses(self) -> ca.Function:
        """Mass of every point ``m(p)`` (column)."""
        return ca.Function(f"{self.name}_masses", [self.p], [ca.vertcat(*[pt.mass for pt in self.points])])

    def point_masses(self, p: Sequence[float]) -> list[float]:
        """Numeric mass of every point for the parameter vector ``p``."""
        return [float(m) for m in np.asarray(self.masses(p)).ravel()]

    def mapped(self, function: ca.Function, n: int) -> ca.Function:
        """``function.map(n)``, built once per function and ``n``."""
        key = (function.name(), n)
        if key not in self._maps:
            self._maps[key] = function.map(n)
        return self._maps[key]

    def parameter_vector(self, values: Mapping[str, float]) -> list[float]:
        """Order a name -> value mapping as the parameter vector ``p``."""
        missing = [n for n in self.parameters if n not in values]
        if missing:
            raise KeyError(f"mechanism {self.name!r} needs values for {missing}")
        return [float(values[n]) for n in self.parameters]
