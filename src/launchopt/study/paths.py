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
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from ..errors import InvalidThrow, SimulationError
from ..optimize.solution import Solution
from ..problem import Problem, loads
from ..yamlfile import ProblemError
from .grid import Path

#: Problems rebuilt in this process, by :attr:`ProblemRef.key`.
_PROBLEMS: dict[str, Problem] = {}


@dataclass(frozen=True)
class ProblemRef:
    """What a worker needs to rebuild a problem: its file's text and the overrides."""

    source: str
    filename: str
    name: str
    overrides: tuple[tuple[str, str], ...] = ()

    @property
    def content_hash(self) -> str:
        """SHA-256 of the problem file's text."""
        return hashlib.sha256(self.source.encode()).hexdigest()

    @property
    def key(self) -> str:
        """Identifies the problem and its overrides."""
        return hashlib.sha256(json.dumps([self.source, self.filename, list(self.overrides)]).encode()).hexdigest()


def problem_ref(problem: Problem, overrides: Mapping[str, str] | None = None) -> ProblemRef:
    """The reference of a loaded problem (keeps it in this process's cache too)."""
    ref = ProblemRef(problem.source, str(problem.path or problem.name), problem.name,
                     tuple(sorted((k, str(v)) for k, v in (overrides or {}).items())))
    _PROBLEMS.setdefault(ref.key, problem)
    return ref


def problem_of(ref: ProblemRef) -> Problem:
    """The problem of a reference, rebuilt once per process."""
    if ref.key not in _PROBLEMS:
        problem = loads(ref.source, filename=ref.filename, name=ref.name)
        _PROBLEMS[ref.key] = problem.with_parameters(dict(ref.overrides)) if ref.overrides else problem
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
        sol = case.solve(warm=warm, trajectory=False)
        if sol.optimal:
            return sol, "warm"
        first = sol.status
        return case.solve(trajectory=False), f"cold retry ({first} from the warm start)"
    return case.solve(trajectory=False), "cold"


def error_row(case, err: Exception, start: str, elapsed: float) -> dict[str, Any]:
    """The row of a case that raised (bad parameter values, a throw that cannot be simulated)."""
    return {"case": case.index, "parameters": dict(case.values), "status": "error", "objective": math.nan,
            "variables": {}, "iterations": 0, "wall_time": elapsed, "deviation": math.nan, "warm_from": start,
            "message": f"{type(err).__name__}: {err}", "quantities": {}, "warm": {}, "worker": worker_name()}


def solve_path(ref: ProblemRef, path: Path, warm_row: Mapping[str, Any] | None = None,
               emit: Callable[[dict], None] | None = None) -> list[dict[str, Any]]:
    """Solve a path's cases in order; returns (and passes each to ``emit``) their rows.

    ``warm_row`` is the stored row the first case warm-starts from (None: cold).
    """
    problem = problem_of(ref)
    warm = warm_solution(warm_row) if warm_row else None
    warm_case = warm_row["case"] if warm and warm_row else None
    rows = []
    for case in path.cases:
        t0 = time.perf_counter()
        start = f"case {warm_case}" if warm is not None else "cold"
        try:
            sol, how = solve_case(problem, case.values, warm)
        except (ProblemError, InvalidThrow, SimulationError, ValueError, ArithmeticError) as err:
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
            if sol.optimal:
                warm, warm_case = warm_solution(row), case.index
        rows.append(row)
        if emit is not None:
            emit(row)
    return rows
