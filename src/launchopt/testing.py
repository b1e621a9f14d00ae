"""Pin optimal values in a user's own test suite, one line per problem::

    from launchopt.testing import assert_optimum

    def test_min_pulse():
        assert_optimum("problems/dumbbell_min_pulse.yaml")            # its expect block
        assert_optimum("problems/dumbbell_min_pulse.yaml", {"K": 10}, J1=(812.3, 1e-6))  # or values given here
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path

from .checking import CheckRow, check_problem, table
from .designfile import Expectation, ExpectCase
from .optimize.solution import Solution
from .problem import load


def assert_optimum(path: str | Path, overrides: Mapping[str, float] | None = None,
                   **expected: tuple[float, float]) -> Solution:
    """Solve a problem file and assert its ``expect`` block (and ``name=(value, rtol)`` extras).

    Returns the (first case's) solution, so a test can look further; raises AssertionError with the table of
    expected against found values on any miss.
    """
    problem = load(path, overrides)
    if overrides or expected:  # the file's own cases hold at its own parameters: check only the extras
        extra = {name: Expectation(name, float(v), float(rtol), None, "assert_optimum", "test")
                 for name, (v, rtol) in expected.items()}
        problem = replace(problem, expect=(ExpectCase({}, extra),))
    result = check_problem(problem)
    misses: list[CheckRow] = [r for r in result.rows if not r.ok]
    if misses:
        messages = "; ".join(s.message for s in result.solutions)
        raise AssertionError(f"{path}: {len(misses)} pinned value(s) missed ({messages})\n" + table(result.rows))
    return result.solutions[0]
