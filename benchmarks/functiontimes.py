"""Where a run's time goes, Function by Function: the wall time inside each CasADi Function.

Both ways numbers reach a Function are timed: ``casadi.Function.__call__`` and the buffered
calls of :class:`launchopt.codegen.Evaluator` (``values``, ``__call__``); only the outermost
call counts (an Evaluator that falls back to CasADi's own call is one call). By name:
``mapN_...`` is a Function mapped over N samples, ``cvodes_N`` an integration to N output
points, ``solver``/``sqp`` an NLP solve (with its own evaluations inside).
"""

from __future__ import annotations

import collections
import contextlib
import time
from collections.abc import Iterator

import casadi as ca

from launchopt.codegen import Evaluator


class FunctionTimes:
    """Seconds and calls per Function name, filled while :func:`function_times` is active."""

    def __init__(self) -> None:
        self.spent: dict[str, float] = collections.defaultdict(float)
        self.calls: collections.Counter = collections.Counter()

    def report(self, what: str, total: float, runs: int, top: int = 12) -> None:
        """Print the time per run inside the Functions against ``total`` (s, for ``runs`` runs)."""
        inside = sum(self.spent.values()) / runs
        print(f"CasADi Function calls per {what}: {1e3 * inside:.1f} of {1e3 * total / runs:.1f} ms "
              f"(the rest is Python); the {top} largest:")
        for name, t in sorted(self.spent.items(), key=lambda kv: -kv[1])[:top]:
            print(f"  {name:58s} {1e3 * t / runs:8.2f} ms  {self.calls[name] / runs:7.1f} calls")


@contextlib.contextmanager
def function_times() -> Iterator[FunctionTimes]:
    """Time every Function call inside the block."""
    times = FunctionTimes()
    depth = [0]

    def timing(original, name_of):
        def timed(self, *args, **kwargs):
            if depth[0]:
                return original(self, *args, **kwargs)
            depth[0] += 1
            t0 = time.perf_counter()
            try:
                return original(self, *args, **kwargs)
            finally:
                depth[0] -= 1
                times.spent[name_of(self)] += time.perf_counter() - t0
                times.calls[name_of(self)] += 1

        return timed

    wrapped = [(ca.Function, "__call__", lambda f: f.name()), (Evaluator, "__call__", lambda e: e.function.name()),
               (Evaluator, "values", lambda e: e.function.name())]
    originals = [getattr(cls, attr) for cls, attr, _ in wrapped]
    for (cls, attr, name_of), original in zip(wrapped, originals):
        setattr(cls, attr, timing(original, name_of))
    try:
        yield times
    finally:
        for (cls, attr, _), original in zip(wrapped, originals):
            setattr(cls, attr, original)
