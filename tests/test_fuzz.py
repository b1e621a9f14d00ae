"""Seeded fuzz test: mutated problem files end in exit 0, 2, 3 or 4, with one line on stderr
when they fail, never a traceback or an internal error, within a time bound per case.

The cases (``tests/fuzzcases.py``) are mutations of the shipped ``problems/`` files: values
(huge, tiny, negative, not-a-number strings, long strings, deep nesting, other types, or a
plausible scaling), structure (keys dropped, duplicated, renamed, sections swapped or moved)
and raw bytes. Most run ``launchopt simulate`` in this process through
:func:`launchopt.cli.main`; a tenth run ``launchopt solve`` with ``max_iter: 20``, one start
and no compilation. ``scripts/fuzz.py`` runs thousands of them, each in its own process.
"""

from __future__ import annotations

import signal
import time

import pytest

from fuzzcases import cases, verdict
from launchopt.cli import main

SEED = 20261215

#: Cases run by the test (about 30 s on two cores).
COUNT = 400

#: Wall time one case may take in this process (s).
CASE_LIMIT = 20.0

#: Cases of this seed that hit open bugs of the numeric core (scripts/FUZZ_FINDINGS.md): not run, so
#: that the test stays fast; remove an entry when its bug is fixed.
KNOWN: dict[int, str] = {}


class _CaseTimeout(BaseException):
    """Raised by the alarm in a case that runs too long (not an Exception: main must not catch it)."""


def _alarm(signum, frame):
    raise _CaseTimeout


@pytest.fixture
def alarm():
    previous = signal.signal(signal.SIGALRM, _alarm)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


@pytest.mark.parametrize("start", range(0, COUNT, 50))
def test_mutated_problem_files(start, tmp_path, capsys, alarm):
    bad = []
    for case in cases(50, SEED, start):
        if case.index in KNOWN:
            continue
        path = tmp_path / case.name
        path.write_bytes(case.data)
        t0 = time.perf_counter()
        signal.alarm(int(CASE_LIMIT) + 5)  # a hard stop a little after the limit checked below
        try:
            code = main(case.argv(path))
        except _CaseTimeout:
            code = None
        finally:
            signal.alarm(0)
        elapsed = time.perf_counter() - t0
        err = capsys.readouterr().err
        problem = verdict(code, err, elapsed, CASE_LIMIT)
        if problem:
            bad.append(f"case {case.index} ({case.base}, {case.command}; {'; '.join(case.mutations)}): "
                       f"{problem}: {err[-300:]!r}")
    assert not bad, "\n".join(bad)


def test_cases_are_reproducible_and_varied():
    first = list(cases(COUNT, SEED))
    assert [c.data for c in first[:20]] == [c.data for c in cases(20, SEED)]
    assert len({c.data for c in first}) > 0.95 * COUNT  # hardly two alike
    assert 0.05 < sum(c.command == "solve" for c in first) / COUNT < 0.2
    kinds = " ".join(m for c in first for m in c.mutations)
    for kind in ("value", "perturbed", "dropped", "renamed", "swapped", "moved", "flipped", "cut", "tag", "--set"):
        assert kind in kinds, kind
    assert len({c.base for c in first}) >= 15  # built from (almost) every shipped file
