"""Every shipped design problem solved in every transcription, with the default options.

Run from the repository root::

    python scripts/transcriptions.py                    # every problem, every method
    python scripts/transcriptions.py --problems dumbbell_min_pulse floating_arm_release
    python scripts/transcriptions.py --methods collocation cvodes --cases all

A row per (problem, expect case, method): the status, the objective, whether every pinned
value of the case holds (its own tolerance), the largest relative miss of a pinned value, the
wall time of ``load(file).solve(**method)`` and the IPOPT iterations. A problem without an
``expect`` block is compared with the default method's optimum. The methods are the default
(multiple shooting with RK4), ``transcription="collocation"`` and ``integrator="cvodes"``,
each with the intervals it takes by default.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

import launchopt  # noqa: E402
from launchopt.checking import found_value  # noqa: E402

METHODS = {
    "default": {},
    "collocation": {"transcription": "collocation"},
    "cvodes": {"integrator": "cvodes"},
}


def design_files() -> list[Path]:
    """The shipped problem files with a design block, and the peers' HCW design files."""
    files = [f for f in sorted((ROOT / "problems").glob("*.yaml")) if "\ndesign:" in "\n" + f.read_text()]
    return files + sorted((ROOT / "problems" / "peers").glob("pytrebuchet_hcw_design*.yaml"))


def cases(problem: launchopt.Problem, which: str) -> list:
    """The expect cases to run: those reached with status optimal; ``own``: only the one at
    the file's own parameters (or the first), ``all``: every one."""
    optimal = [c for c in problem.expect if c.status == "optimal"]
    if not optimal:
        return [None]
    if which == "all":
        return optimal
    named = problem.named_values()
    own = [c for c in optimal if all(abs(named.get(k, math.nan) - v) <= 1e-12 for k, v in c.overrides.items())]
    return own[:1] or optimal[:1]


def run(path: Path, case, method: str, time_limit: float | None) -> dict:
    """One cell: solve and compare."""
    problem = launchopt.load(path)
    if case is not None and case.overrides:
        problem = problem.with_parameters(case.overrides)
    options = dict(METHODS[method])
    if time_limit is not None:
        options["time_limit"] = time_limit
    t0 = time.perf_counter()
    try:
        sol = problem.solve(sensitivities=False, **options)
    except launchopt.LaunchoptError as err:
        return {"status": "error", "message": str(err), "time": time.perf_counter() - t0}
    elapsed = time.perf_counter() - t0
    miss, holds = 0.0, True
    if case is not None:
        for name, exp in case.values.items():
            value = found_value(sol, name)
            holds = holds and exp.holds(value)
            miss = max(miss, abs(value - exp.value) / max(abs(exp.value), 1e-300) if value == value else math.inf)
    return {"status": sol.status, "objective": sol.objective, "holds": holds, "miss": miss, "time": elapsed,
            "iterations": sol.iterations, "message": sol.message, "transcription": sol.transcription,
            "solution": sol}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--problems", nargs="*", help="file stems (default: every design problem)")
    parser.add_argument("--methods", nargs="*", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--cases", choices=("own", "all"), default="own",
                        help="expect cases: the one at the file's parameters, or every one")
    parser.add_argument("--time-limit", type=float, default=None, help="solver.time_limit of every solve (s)")
    parser.add_argument("--messages", action="store_true", help="print each cell's message")
    args = parser.parse_args(argv)
    files = design_files()
    if args.problems:
        files = [f for f in files if f.stem in args.problems]
    header = f"{'problem':<34} {'method':<12} {'status':<13} {'objective':>16} {'pinned':>7} {'miss':>8} " \
             f"{'time':>8} {'iter':>6}  transcription"
    print(header)
    print("-" * len(header))
    bad = 0
    for path in files:
        problem = launchopt.load(path)
        reference = None
        for case in cases(problem, args.cases):
            label = path.stem + ("".join(f" {k}={v:g}" for k, v in case.overrides.items()) if case else "")
            for method in args.methods:
                cell = run(path, case, method, args.time_limit)
                if case is None and cell["status"] == "optimal":
                    if reference is None:
                        reference = cell["solution"]
                    else:  # no pinned values: compared with the first method's optimum
                        miss = abs(cell["objective"] - reference.objective) / max(abs(reference.objective), 1e-300)
                        cell.update(miss=miss, holds=miss <= 1e-6)
                pinned = "-" if cell["status"] == "error" else "ok" if cell.get("holds") else "MISS"
                ok = cell["status"] == "optimal" and cell.get("holds")
                bad += not ok
                objective = cell.get("objective", math.nan)
                print(f"{label:<34} {method:<12} {cell['status']:<13} {objective:>16.10g} {pinned:>7} "
                      f"{cell.get('miss', math.nan):>8.1e} {cell['time']:>7.2f}s {cell.get('iterations', 0):>6}  "
                      f"{cell.get('transcription', '')}", flush=True)
                if args.messages or not ok:
                    print(f"{'':<34} {cell['message'][:200]}", flush=True)
    print(f"\n{bad} cell(s) not optimal at the pinned values")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
