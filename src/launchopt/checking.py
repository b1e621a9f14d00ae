"""Regression checks of optimal values: a problem's ``expect`` block against a fresh solve.

``launchopt check`` and :func:`launchopt.testing.assert_optimum` both use
:func:`check_problem`; a row per pinned value says what was expected, what was found and
whether it holds.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from .designfile import ExpectCase
from .optimize.solution import Solution
from .problem import Problem, load
from .yamlfile import ProblemError, read_problem_text


@dataclass(frozen=True)
class CheckRow:
    """One pinned value: expected, found, tolerance, verdict, and where the value comes from."""

    problem: str
    name: str
    expected: float | str
    found: float | str
    tolerance: str
    ok: bool
    source: str = ""


@dataclass(frozen=True)
class CheckResult:
    """Every row of one problem, and the solution of each expected case."""

    problem: Problem
    solutions: tuple[Solution, ...]
    rows: tuple[CheckRow, ...]

    @property
    def ok(self) -> bool:
        """True when every pinned value holds."""
        return all(r.ok for r in self.rows)

    @property
    def statuses(self) -> tuple[str, ...]:
        """Status of each case's solution."""
        return tuple(s.status for s in self.solutions)


def found_value(solution: Solution, name: str) -> float:
    """The value of a design variable, quantity or ``objective`` in a solution."""
    if name == "objective":
        return solution.objective
    if name in solution.variables:
        return solution.variables[name]
    return solution.quantities.get(name, math.nan)


def check_problem(problem: Problem) -> CheckResult:
    """Solve every case of ``problem``'s ``expect`` block and compare."""
    if problem.design is None:
        raise ProblemError(f"{problem.path or problem.name}: has no design block to check")
    rows, solutions = [], []
    for case in problem.expect or (ExpectCase({}, {}),):
        solution = problem.with_parameters(case.overrides).solve() if case.overrides else problem.solve()
        solutions.append(solution)
        label = problem.name + "".join(f" {k}={v:g}" for k, v in case.overrides.items())
        rows.append(CheckRow(label, "status", case.status, solution.status, "equal", solution.status == case.status,
                             solution.message))
        for name, exp in case.values.items():
            value = found_value(solution, name)
            rows.append(CheckRow(label, name, exp.value, value, exp.tolerance_text, exp.holds(value), exp.source))
    return CheckResult(problem, tuple(solutions), tuple(rows))


def problem_files(paths: Iterable[str | Path]) -> list[Path]:
    """Problem files named directly, or found (recursively) under directories, that have an
    ``expect`` block (files named directly are always included)."""
    out: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            for f in sorted(path.rglob("*.yaml")):
                try:
                    text = read_problem_text(f)  # never blocks (a named pipe) or reads without end
                except ProblemError:
                    out.append(f)  # reported as bad input when loaded
                    continue
                if any(line.startswith("expect:") for line in text.splitlines()):
                    out.append(f)
        elif path.exists():
            out.append(path)
        else:
            raise ProblemError(f"{path}: no such file or directory")
    return out


def check_file(path: str | Path) -> CheckResult:
    """Load and check one problem file."""
    return check_problem(load(path))


def table(rows: Iterable[CheckRow]) -> str:
    """The rows as an aligned text table."""
    header = ("problem", "value", "expected", "found", "tolerance", "")
    body = []
    for r in rows:
        exp = f"{r.expected:.10g}" if isinstance(r.expected, float) else str(r.expected)
        got = f"{r.found:.10g}" if isinstance(r.found, float) else str(r.found)
        body.append((r.problem, r.name, exp, got, r.tolerance, "ok" if r.ok else "MISS"))
    widths = [max(len(str(x[i])) for x in [header, *body]) for i in range(len(header))]
    lines = ["  ".join(str(c).ljust(w) for c, w in zip(header, widths)).rstrip()]
    lines += ["  ".join(str(c).ljust(w) for c, w in zip(row, widths)).rstrip() for row in body]
    return "\n".join(lines)
