"""Solving one continuation path, inside whatever process runs it.

This is the only code a worker runs. It rebuilds the problem from its source text (once per
process: CasADi / IPOPT solvers are not thread-safe and do not travel between processes),
then solves the path's cases in order, each warm-started from the last optimum before it. A
case that fails from a warm start is retried cold; failing again, it is recorded with its
status. Exceptions of one case are recorded too: nothing stops the path.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import socket
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..optimize.solution import Solution
from ..optimize.spec import SolverOptions
from ..problem import Problem, loads
from ..yamlfile import ProblemError
from .grid import Path

#: Problems rebuilt in this process, by :attr:`ProblemRef.key`.
_PROBLEMS: dict[str, Problem] = {}


@dataclass(frozen=True)
class ProblemRef:
    """What a worker needs to rebuild a problem: its file's text, the named parameters that
    differ from the file's (``--set``, ``with_parameters``) and the solver options."""

    source: str
    filename: str
    name: str
    overrides: tuple[tuple[str, str], ...] = ()
    solver_options: SolverOptions | None = None

    @property
    def content_hash(self) -> str:
        """SHA-256 of the problem file's text."""
        return hashlib.sha256(self.source.encode()).hexdigest()

    @property
    def key(self) -> str:
        """Identifies the problem as it is solved: the file's text, overrides and solver
        options (not where the file is: the same study from another path is the same)."""
        text = json.dumps([self.source, list(self.overrides), repr(self.solver_options)])
        return hashlib.sha256(text.encode()).hexdigest()


def problem_ref(problem: Problem) -> ProblemRef:
    """The reference of a loaded problem, as it is now (keeps it in this process's cache)."""
    filename = str(problem.path or problem.name)
    if not problem.source.strip():
        raise ProblemError(f"{filename}: a study needs a problem read from a file or text (load / loads)")
    file = loads(problem.source, filename=filename, name=problem.name)
    overrides = tuple(sorted((k, e.text) for k, e in problem.parameters.items()
                             if k not in file.parameters or file.parameters[k].text != e.text))
    ref = ProblemRef(problem.source, filename, problem.name, overrides, problem.solver_options)
    _PROBLEMS.setdefault(ref.key, problem)
    return ref


def problem_of(ref: ProblemRef) -> Problem:
    """The problem of a reference, rebuilt once per process."""
    if ref.key not in _PROBLEMS:
        problem = loads(ref.source, filename=ref.filename, name=ref.name)
        if ref.overrides:
            problem = problem.with_parameters(dict(ref.overrides))
        if ref.solver_options is not None:
            problem = replace(problem, solver_options=ref.solver_options)
        _PROBLEMS[ref.key] = problem
    return _PROBLEMS[ref.key]


def worker_name() -> str:
    """host:pid of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def warm_record(sol: Solution) -> dict[str, Any]:
    """What a later case needs to warm-start from ``sol`` (JSON-ready)."""
    if not sol.optimal:
        return {}
    out = {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in sol.warm.items()}
    out["quantities"] = {k: v for k, v in sol.quantities.items() if math.isfinite(v)}
    return out


def warm_solution(row: Mapping[str, Any]) -> Solution | None:
    """A :class:`Solution` to warm-start from, rebuilt from a stored row (None if it has none)."""
    warm = dict(row.get("warm") or {})
    if row.get("status") != "optimal" or "w" not in warm:
        return None
    quantities = warm.pop("quantities", row.get("quantities", {}))
    return Solution(status="optimal", message="stored", objective=float(row["objective"]),
                    variables=dict(row["variables"]), quantities=dict(quantities), verification={}, constraints=(),
                    iterations=0, ipopt_status="stored", setup_time=0.0, solve_time=0.0, transcription="",
                    warm={k: (np.asarray(v, dtype=float) if isinstance(v, list) else v) for k, v in warm.items()})


def solve_case(problem: Problem, values: Mapping[str, float], warm: Solution | None) -> tuple[Solution, str]:
    """One case: warm-started when ``warm`` is given, retried cold when that fails.

    Returns the solution and how it was started (``warm``, ``cold``, ``cold retry``).
    """
    case = problem.with_parameters({k: repr(float(v)) for k, v in values.items()})
    if warm is not None:
        sol = case.solve(warm=warm, trajectory=False, sensitivities=False, **carried_mesh(problem, warm))
        if sol.optimal:
            return sol, "warm"
        first = sol.status
        return case.solve(trajectory=False, sensitivities=False), f"cold retry ({first} from the warm start)"
    return case.solve(trajectory=False, sensitivities=False), "cold"


def carried_mesh(problem: Problem, warm: Solution) -> dict[str, int]:
    """The mesh a warm start's solution needed when it is finer than the file's: neighbours
    need about the same, and starting there saves the refinements (see the designer)."""
    mesh = warm.warm.get("mesh") or {}
    opts = problem.solver_options
    if int(mesh.get("steps", 0)) > opts.steps and int(mesh.get("intervals", opts.intervals)) == opts.intervals:
        return {"steps": int(mesh["steps"])}
    return {}


#: A secant step is used only this far beyond the last optimum (in units of the last step).
MAX_SECANT_RATIO = 2.0


def secant(a: tuple[Mapping, Solution], b: tuple[Mapping, Solution], values: Mapping[str, float]) -> Solution | None:
    """The predictor of continuation: the warm start extrapolated linearly from the optima at
    ``a`` and ``b`` (parameter values, solution) to ``values``, when all three lie on one line
    of one swept parameter (None otherwise)."""
    (va, sa), (vb, sb) = a, b
    moved = [k for k in values if va.get(k) != vb.get(k) or vb.get(k) != values[k]]
    if len(moved) != 1 or va[moved[0]] == vb[moved[0]]:
        return None
    k = moved[0]
    r = (values[k] - vb[k]) / (vb[k] - va[k])
    if not 0 < r <= MAX_SECANT_RATIO:
        return None
    return along(sa, sb, r)


#: IPOPT's multipliers in a warm start, scaled by 1 / fscale (see the NLP's objective).
MULTIPLIERS = ("lam_g", "lam_x")


def along(sa: Solution, sb: Solution, t: float) -> Solution | None:
    """The warm start at ``b + t (b - a)`` on the line through two optima (``t`` in [-1, 0]
    interpolates, ``t`` > 0 extrapolates): design, objective, quantities, IPOPT's variables and
    multipliers (unscaled by each one's fscale, rescaled by b's); the rest is b's. None when
    the two do not have the same variables."""
    if set(sa.variables) != set(sb.variables):
        return None
    line = lambda x, y: y + t * (y - x)  # noqa: E731
    fa, fb = float(sa.warm.get("fscale", 1.0)), float(sb.warm.get("fscale", 1.0))
    warm = {}
    for key, wb in sb.warm.items():
        wa = sa.warm.get(key)
        if isinstance(wb, np.ndarray) and isinstance(wa, np.ndarray) and wa.shape == wb.shape:
            warm[key] = line(wa * fa, wb * fb) / fb if key in MULTIPLIERS else line(wa, wb)
        elif isinstance(wb, float) and isinstance(wa, float) and key != "fscale":
            warm[key] = line(wa, wb)
        else:
            warm[key] = wb
    return replace(sb, variables={n: line(sa.variables[n], sb.variables[n]) for n in sb.variables},
                   objective=line(sa.objective, sb.objective), warm=warm,
                   quantities={q: line(sa.quantities[q], v) for q, v in sb.quantities.items() if q in sa.quantities})


def error_row(case, err: Exception, start: str, elapsed: float) -> dict[str, Any]:
    """The row of a case that raised (bad parameter values, a throw that cannot be simulated)."""
    return {"case": case.index, "parameters": dict(case.values), "status": "error", "objective": math.nan,
            "variables": {}, "iterations": 0, "wall_time": elapsed, "deviation": math.nan, "warm_from": start,
            "message": f"{type(err).__name__}: {err}", "quantities": {}, "warm": {}, "worker": worker_name()}


def solve_path(ref: ProblemRef, path: Path, warm_rows: Sequence[Mapping[str, Any]] = (),
               emit: Callable[[dict], None] | None = None, warm_starts: bool = True) -> list[dict[str, Any]]:
    """Solve a path's cases in order; returns (and passes each to ``emit``) their rows.

    ``warm_rows`` are the stored optima before the first case along the continuation (the
    last one, or the last two for a secant; none: cold); ``warm_starts=False`` solves every
    case cold (for comparisons).
    """
    problem = problem_of(ref)
    # the last optima of the chain: (case number, parameter values, solution)
    history = [(row["case"], dict(row["parameters"]), warm_solution(row)) for row in warm_rows] if warm_starts else []
    history = [h for h in history if h[2] is not None][-2:]
    rows = []
    for case in path.cases:
        t0 = time.perf_counter()
        start, guess = "cold", None
        if history:
            start, guess = f"case {history[-1][0]}", history[-1][2]
            if len(history) >= 2:
                predicted = secant(history[-2][1:], history[-1][1:], case.values)
                if predicted is not None:
                    start, guess = f"case {history[-1][0]} + secant from case {history[-2][0]}", predicted
        try:
            sol, how = solve_case(problem, case.values, guess)
        except Exception as err:  # noqa: BLE001 - one case's failure (even the solver's) never stops the path
            row = error_row(case, err, start, time.perf_counter() - t0)
        else:
            if how != "warm":
                start = how
            row = {
                "case": case.index,
                "parameters": dict(case.values),
                "status": sol.status,
                "objective": sol.objective,
                "variables": dict(sol.variables),
                "iterations": sol.iterations,
                "wall_time": time.perf_counter() - t0,
                "deviation": max((d / max(1.0, abs(sol.quantities.get(k, 0.0))) for k, d in sol.verification.items()),
                                 default=math.nan),
                "warm_from": start,
                "message": sol.message,
                "quantities": dict(sol.quantities),
                "warm": warm_record(sol),
                "worker": worker_name(),
            }
            if sol.optimal and warm_starts:
                history = (history + [(case.index, dict(case.values), warm_solution(row))])[-2:]
        rows.append(row)
        if emit is not None:
            emit(row)
    return rows
