"""Derivatives of a throw's quantities with respect to its inputs, by algorithmic
differentiation of the throw's own definition.

Each phase that takes place maps its start state to its end state over its duration ``T``:
by its closed form when it has one (a flight under linear drag), else by CVODES on the
normalized time s in [0, 1] (``dx/ds = T f(x, P)``), differentiated by CVODES's forward
sensitivities (Adams at rtol = atol = 1e-14: at 1e-12 the sensitivities of a trebuchet's whip
were good to only 1e-6; BDF when Adams fails). A phase that ends at a time has
``T = end_time(P) - t_start``; one that ends at an event has a free ``T`` fixed by
``event(x_end, P) = 0``. With the quantities ``q(P, D)``
and the events ``r(P, D) = 0`` of the free durations ``D``, the implicit function theorem
gives

    dq/dP = q_P - q_D r_D^-1 r_P,

evaluated at the durations of a tight-tolerance simulation (the event times it located).
Path quantities (extremes of histories, such as ``max_height``) are not differentiated.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .. import interrupts
from ..errors import SimulationError
from ..throw import ThrowDefinition
from .integrators import IntegratorOptions
from .run import run_phases, validate

#: Tolerances of the simulation that locates the events, and of the forward sensitivities.
SENSITIVITY_INTEGRATOR = IntegratorOptions(method="cvodes", rtol=1e-12, atol=1e-12)
SENSITIVITY_TOL = 1e-14


@dataclass(frozen=True)
class ThrowSensitivity:
    """Quantities of a throw and their derivatives.

    Attributes
    ----------
    names
        The point quantities (``range``, ``flight_time``, ...), in the definition's order.
    values
        Their values at the inputs.
    jacobian
        d value / d input (quantities x inputs), the inputs in the definition's order.
    inputs
        Names of the inputs.
    """

    names: tuple[str, ...]
    values: np.ndarray
    jacobian: np.ndarray
    inputs: tuple[str, ...]

    def derivative(self, quantity: str, name: str) -> float:
        """d quantity / d input ``name``."""
        return float(self.jacobian[self.names.index(quantity), self.inputs.index(name)])


_FUNCTIONS: dict[tuple, tuple] = {}


def _flow(definition: ThrowDefinition, k: int, stiff: bool) -> ca.Function:
    """``(x0, P, T) -> x(T)`` of phase ``k``: its closed form, or CVODES with sensitivities
    (BDF when ``stiff``, else Adams)."""
    ph = definition.phases[k]
    if ph.exact is not None:
        return ph.exact
    x, P, T = ca.MX.sym("x", ph.nx), ca.MX.sym("P", definition.P.numel()), ca.MX.sym("T")
    dae = {"x": x, "p": ca.vertcat(P, T), "ode": T * ph.ode(x, P)}
    opts = {"abstol": SENSITIVITY_TOL, "reltol": SENSITIVITY_TOL, "max_num_steps": 1000000, "fsens_err_con": True,
            "show_eval_warnings": False, "disable_internal_warnings": True}
    if not stiff:
        opts.update({"linear_multistep_method": "adams", "nonlinear_solver_iteration": "functional"})
    F = ca.integrator(f"sens_{ph.name}", "cvodes", dae, 0.0, 1.0, opts)
    return ca.Function(f"flow_{ph.name}", [x, P, T], [F(x0=x, p=ca.vertcat(P, T))["xf"]])


def _jacobians(definition: ThrowDefinition, active: tuple[bool, ...], stiff: bool) -> tuple[ca.Function, list[int]]:
    """``(P, D) -> (q, dq/dP, dq/dD, dr/dP, dr/dD)`` for the phases ``active``; and the
    indices of the phases with a free duration (D's order)."""
    key = (id(definition), active, stiff)
    if key in _FUNCTIONS:
        return _FUNCTIONS[key][1:]
    phases = definition.phases
    free = [k for k, ph in enumerate(phases) if active[k] and ph.end == "event"]
    P = ca.MX.sym("P", definition.P.numel())
    D = ca.MX.sym("D", len(free))
    starts, ends, times, residuals = [], [], [], []
    t = ca.MX(0)
    for k, ph in enumerate(phases):
        x0 = ph.start(P) if k == 0 else ph.start(ends[-1], P)
        starts.append(x0)
        if not active[k]:
            ends.append(x0)
            times.append(t)
            continue
        T = ph.end_time(P) - t if ph.end == "time" else D[free.index(k)]
        x1 = _flow(definition, k, stiff)(x0, P, T)
        if ph.end == "event":
            residuals.append(ph.event(x1, P))
        ends.append(x1)
        t = t + T
        times.append(t)
    q = definition.quantities(*starts, *ends, *times, P)
    r = ca.vertcat(*residuals) if residuals else ca.MX(0, 1)
    fn = ca.Function("throw_jacobians", [P, D], [q, ca.jacobian(q, P), ca.jacobian(q, D), ca.jacobian(r, P),
                                                 ca.jacobian(r, D)])
    _FUNCTIONS[key] = (definition, fn, free)
    return fn, free


def throw_sensitivity(definition: ThrowDefinition, P: np.ndarray) -> ThrowSensitivity:
    """The point quantities of the throw at the inputs ``P`` and their derivatives with
    respect to every input (see the module docstring)."""
    P = np.asarray(P, float)
    validate(definition, P)
    runs = run_phases(definition, P, SENSITIVITY_INTEGRATOR)
    active = tuple(ph.takes_place(P) for ph in definition.phases)
    for stiff in (False, True):
        fn, free = _jacobians(definition, active, stiff)
        D = np.array([runs[k][0][-1] - runs[k][0][0] for k in free])
        try:
            q, qP, qD, rP, rD = (np.asarray(a) for a in fn(P, D))
            break
        except RuntimeError:  # Adams failed (a stiff phase): BDF; or a Ctrl-C cut it short
            interrupts.check()
            if stiff:
                raise SimulationError("the forward sensitivities of the throw could not be integrated") from None
    jac = qP - qD @ np.linalg.solve(rD, rP) if len(free) else qP
    return ThrowSensitivity(definition.point_quantity_names, q.ravel(), jac, definition.inputs)
