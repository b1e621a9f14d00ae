"""Sensitivities of a problem file's optimum, in the file's own names.

* ``parameters``: d (optimal design variable) / d (named parameter), from the KKT system of
  the NLP at its solution (:mod:`launchopt.optimize.sensitivity`), no re-solve. A named
  parameter is perturbed as ``--set NAME=...`` would: the parameters whose expressions use it
  move with it.
* ``throw``: d (quantity of the re-simulated throw) / d (design variable), by algorithmic
  differentiation of the throw's definition (:mod:`launchopt.simulate.sensitivity`).

Both are derivatives at the optimum: valid while the set of active constraints does not
change (a constraint that becomes active, or stops being so, bends the curve).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from . import interrupts
from .errors import InvalidThrow, SimulationError
from .simulate.sensitivity import throw_sensitivity


def parameter_jacobian(problem, names: Sequence[str], of: Sequence[str]) -> np.ndarray:
    """d (named parameter ``of[i]``) / d (named parameter ``names[j]`` set on its own), through
    the parameters' expressions (each may use those before it)."""
    values = problem.named_values()
    out = np.zeros((len(of), len(names)))
    for j, name in enumerate(names):
        sym = ca.SX.sym(name)
        env: dict[str, ca.SX] = {}
        for key, expr in problem.parameters.items():  # in order: each may use those before it
            env[key] = sym if key == name else ca.SX(expr.to_sx({k: env[k] for k in expr.names if k in env}))
        for i, key in enumerate(of):
            if key in env:
                out[i, j] = float(ca.evalf(ca.substitute(ca.jacobian(env[key], sym), sym, ca.SX(values[name]))))
    return out


def explicit_parameters(problem) -> tuple[str, ...]:
    """The named parameters the file (or ``--set``) gives, in order (not the model's
    defaults that are named parameters too)."""
    return tuple(k for k in problem.parameters if f"parameters.{k}" in problem.locations)


def throw_table(design_problem, z: Sequence[float], quantities: Sequence[str]) -> dict[str, dict[str, float]]:
    """{quantity: {design variable: derivative}} of the throw at the design ``z``."""
    sens = throw_sensitivity(design_problem.definition, design_problem.inputs(z))
    offset = len(design_problem.named)
    names = design_problem.design.names
    return {q: {v: float(sens.jacobian[sens.names.index(q), offset + i]) for i, v in enumerate(names)}
            for q in quantities if q in sens.names}


def reported_quantities(design, names: Sequence[str], spin: bool) -> tuple[str, ...]:
    """The quantities whose derivatives are reported: range, flight time, the revolutions of a
    spinning body, and every quantity the objective or a constraint names."""
    used = set(design.quantities_used(tuple(names)))
    base = {"range", "flight_time"} | ({"revolutions"} if spin else set())
    return tuple(q for q in names if q in used | base)


def solution_sensitivities(problem, design_problem, sol, kkt) -> dict[str, Any]:
    """``{"parameters": {VAR: {PARAM: value}}, "throw": {QUANTITY: {VAR: value}}}`` of the
    optimum ``sol``; ``kkt`` is d z* / d theta (variables x the design problem's named
    inputs), or None for no parameter part. Empty when ``sol`` is not optimal."""
    if not sol.optimal:
        return {}
    names = [n for n in problem.parameters if n in design_problem.named]
    out: dict[str, Any] = {}
    if kkt is not None:
        chain = parameter_jacobian(problem, names, design_problem.named)
        total = np.asarray(kkt) @ chain
        out["parameters"] = {v: {n: float(total[i, j]) for j, n in enumerate(names)}
                             for i, v in enumerate(design_problem.design.names)}
    quantities = reported_quantities(design_problem.design, design_problem.definition.point_quantity_names,
                                     bool(problem.model.spin))
    z = [sol.variables[n] for n in design_problem.design.names]
    try:
        out["throw"] = throw_table(design_problem, z, quantities)
    except (SimulationError, InvalidThrow, np.linalg.LinAlgError):
        out["throw"] = {}
    return out


def _clean(value: float, row: Mapping[str, float]) -> float:
    """0 for a derivative that is rounding noise beside the others of its row (1e-12 of the largest)."""
    largest = max((abs(v) for v in row.values() if math.isfinite(v)), default=0.0)
    return 0.0 if abs(value) <= 1e-12 * largest else value


def sensitivity_text(sensitivities: Mapping[str, Any], shown: Sequence[str] | None = None) -> list[str]:
    """The sensitivities as a few lines of ``solve``'s output (``shown``: the named
    parameters to list, default all)."""
    lines = []
    params = sensitivities.get("parameters") or {}
    for i, (var, row) in enumerate(params.items()):
        cells = [f"d/d{n} {_clean(v, row):+.6g}" for n, v in row.items() if shown is None or n in shown]
        if cells:
            lines.append(f"  {'sensitivity' if i == 0 else '':<17} {var}*: " + ", ".join(cells))
    for i, (q, row) in enumerate((sensitivities.get("throw") or {}).items()):
        cells = [f"d/d{v} {_clean(d, row):+.6g}" for v, d in row.items()]
        label = "throw" if i == 0 else ""
        lines.append(f"  {label:<17} {q}: " + ", ".join(cells))
    return lines


class LazySensitivities(Mapping):
    """The sensitivities of an optimum, computed when first read (the exact Hessian of the
    NLP costs more than a small solve: a sweep or a benchmark that never reads them does not
    pay for them). A mapping like the dict it stands for; pickled as that dict."""

    def __init__(self, compute):
        self._compute = compute
        self._value: dict[str, Any] | None = None

    def _get(self) -> dict[str, Any]:
        if self._value is None:
            self._value, self._compute = self._compute(), None
        return self._value

    def __getitem__(self, key):
        return self._get()[key]

    def __iter__(self):
        return iter(self._get())

    def __len__(self) -> int:
        return len(self._get())

    def __repr__(self) -> str:
        return repr(self._get()) if self._value is not None else "LazySensitivities(<not computed yet>)"

    def __reduce__(self):
        return dict, (dict(self._get()),)


def with_sensitivities(problem, design_problem, sol):
    """``sol`` with its sensitivities (unchanged when it is not optimal), computed when first
    read (:class:`LazySensitivities`)."""
    from dataclasses import replace

    if not sol.optimal:
        return sol

    def compute() -> dict[str, Any]:
        from .optimize.sensitivity import design_sensitivity

        try:
            kkt = design_sensitivity(design_problem, sol)
        except (KeyError, np.linalg.LinAlgError, RuntimeError):
            interrupts.check()  # a Ctrl-C that CasADi turned into a failure is not a missing derivative
            kkt = None
        return solution_sensitivities(problem, design_problem, sol, kkt)

    return replace(sol, sensitivities=LazySensitivities(compute))


def scenario_problems(problem) -> list:
    """The problem once per scenario of its design (each scenario's values set as ``--set``
    would set them)."""
    return [problem.with_parameters({k: repr(float(v)) for k, v in values.items()}, "scenario")
            for values in problem.design.scenario_values()]


def solve_robust(problem, design_problem, warm, trajectory: bool, sensitivities: bool):
    """Solve a design with scenarios (:mod:`launchopt.optimize.scenarios`), with its
    sensitivities to the named parameters that no scenario sets."""
    from dataclasses import replace

    from .optimize.scenarios import scenario_sensitivity, solve_scenarios

    cases = scenario_problems(problem)
    thetas = np.column_stack([case.design_problem(design_problem.options).theta for case in cases])
    labels = problem.design.scenario_values()
    sol = solve_scenarios(design_problem, thetas, labels, warm=warm, trajectory=trajectory)
    if not (sensitivities and sol.optimal):
        return sol
    fixed = {n for n, _ in problem.design.scenarios}
    names = [n for n in problem.parameters if n in design_problem.named and n not in fixed]

    def compute() -> dict[str, Any]:
        try:
            dz = scenario_sensitivity(design_problem, thetas, sol)  # variables x named x scenarios
            kkt = sum(dz[:, :, s] @ parameter_jacobian(case, names, design_problem.named)
                      for s, case in enumerate(cases))
        except (KeyError, np.linalg.LinAlgError, RuntimeError):
            interrupts.check()  # a Ctrl-C that CasADi turned into a failure is not a missing derivative
            kkt = None
        out = solution_sensitivities(problem, design_problem, sol, None)
        if kkt is not None:
            out["parameters"] = {v: {n: float(kkt[i, j]) for j, n in enumerate(names)}
                                 for i, v in enumerate(design_problem.design.names)}
        return out

    return replace(sol, sensitivities=LazySensitivities(compute))


#: Scenarios listed one per line by ``solve`` (more are summarized).
SHOWN_SCENARIOS = 12


def solution_lines(problem, sol) -> list[str]:
    """``solve``'s lines on the scenarios (which bind) and the sensitivities of an optimum."""
    lines = []
    if sol.scenarios:
        used = [q for q in ("range", "revolutions", "flight_time") if q in sol.scenarios[0]["quantities"]
                and (q != "revolutions" or problem.model.spin)]
        binding = [s for s in sol.scenarios if s["active"]]
        label = lambda s: ", ".join(f"{k} = {v:g}" for k, v in s["values"].items())  # noqa: E731
        lines.append(f"  {'scenarios':<17} {len(sol.scenarios)}, combined by {problem.design.combine}; binding: "
                     + ("; ".join(label(s) for s in binding) if binding else "none"))
        for s in sol.scenarios[:SHOWN_SCENARIOS]:
            q = ", ".join(f"{k} {s['quantities'].get(k, math.nan):.8g}" for k in used)
            active = f"   active: {', '.join(s['active'])}" if s["active"] else ""
            lines.append(f"  {'':<17} {label(s)}: {q}{active}")
        if len(sol.scenarios) > SHOWN_SCENARIOS:
            lines.append(f"  {'':<17} ... {len(sol.scenarios) - SHOWN_SCENARIOS} more (solve --json has them all)")
    if sol.sensitivities:
        lines += sensitivity_text(sol.sensitivities, explicit_parameters(problem))
    return lines
