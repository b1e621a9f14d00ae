"""Speed of a simulated throw: launchopt's CVODES and RK4 against the scipy way.

For each problem file below, the median wall time of ``--repeat`` runs (after one warm-up
run that builds and caches the definition and the integrators) of ``problem.simulate()``
(CVODES, the file's integrator options: rtol = atol = 1e-12 by default) and of
``problem.simulate(options=IntegratorOptions(method="rk", step=1e-3))``, against the scipy
way (:mod:`scipy_way`: solve_ivp DOP853 at rtol = atol = 1e-10 with terminal events, the
phases' CasADi right-hand sides called from Python), measured in the same process; the
ratio is scipy's time over launchopt's. The last column is the agreement of the scipy way
with launchopt's CVODES throw (largest deviation of a quantity relative to max(1, |value|)).

``--profile`` then profiles the HCW simulation (pytrebuchet_hcw.yaml, CVODES) with cProfile
(the 15 most expensive calls by cumulative time) and prints the time spent in each CasADi
Function per run.

Where the time of the HCW simulation goes (``--profile``; 15-16 ms per run measured here on
the shared 2-core machine, against the issue tracker's target of 20 ms): about 11 ms inside
CasADi Functions, the rest in Python around them.

- CVODES at 1e-12: about 8 ms in 13 calls, through the phases' compiled right-hand sides
  (:func:`launchopt.codegen.hot`). The largest are the first windows of the two launch phases
  (1000 and 500 output points, 2.6 and 2.3 ms): each is integrated past its event (lift-off
  comes 0.68 s after the start, the release 0.97 s after lift-off), then the event is located
  inside its step by Newton (one-step advances, 0.5 ms of RK4 nudges).
- The phases' records (energies, drawing points, forces on the 677 and 976 output samples)
  are compiled too: 0.4 ms each; the event and its guard on the windows' samples 0.3 ms.
- ``validate``, the stiffness checks (a 6x6 Jacobian's eigenvalues per phase) and the
  definition's cache look-up are below 1 ms together.

Run: ``python benchmarks/bench_simulate.py [--repeat N] [--profile]``.
"""

from __future__ import annotations

import argparse
import cProfile
import functools
import io
import os
import pstats
import statistics
import time
from pathlib import Path

import scipy_way
from functiontimes import function_times

import launchopt
from launchopt.simulate import IntegratorOptions

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = scipy_way.SIMULATED
HCW = "peers/pytrebuchet_hcw.yaml"
TARGET_MS = 20.0  # the HCW simulation, from the issue tracker
RK = IntegratorOptions(method="rk", step=1e-3)


def median_time(fn, repeat: int) -> float:
    """Median wall time (s) of ``repeat`` calls of ``fn`` after one warm-up call."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def profile_hcw(repeat: int) -> None:
    """cProfile of ``repeat`` HCW simulations (after a warm-up), top 15 by cumulative time."""
    problem = launchopt.load(ROOT / "problems" / HCW)
    problem.simulate()
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(repeat):
        problem.simulate()
    profiler.disable()
    text = io.StringIO()
    pstats.Stats(profiler, stream=text).sort_stats("cumulative").print_stats(15)
    print(f"\ncProfile of {repeat} simulations of {HCW} (CVODES), top 15 by cumulative time:")
    print(text.getvalue())


def function_breakdown(repeat: int, top: int = 12) -> None:
    """Wall time per HCW simulation spent in each CasADi Function (see
    :func:`functiontimes.function_times`) over ``repeat`` runs."""
    problem = launchopt.load(ROOT / "problems" / HCW)
    problem.simulate()
    with function_times() as times:
        t0 = time.perf_counter()
        for _ in range(repeat):
            problem.simulate()
        total = time.perf_counter() - t0
    times.report("HCW simulation", total, repeat, top)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20, help="timed runs per variant (median), after a warm-up")
    parser.add_argument("--profile", action="store_true", help="profile the HCW simulation with cProfile")
    args = parser.parse_args()
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    print(f"median of {args.repeat} runs after a warm-up; launchopt CVODES at the file's tolerances "
          "(default rtol = atol = 1e-12), RK4 step 1e-3; scipy: solve_ivp DOP853 rtol = atol = 1e-10\n")
    print(f"| {'problem':32s} | CVODES ms | RK4 ms | scipy ms | scipy/CVODES | scipy/RK4 | agreement |")
    print(f"| {'-' * 32} | --- | --- | --- | --- | --- | --- |")
    hcw_ms = None
    for rel in PROBLEMS:
        problem = launchopt.load(ROOT / "problems" / rel)
        definition, P = problem.definition(), problem.input_values()
        cvodes = median_time(problem.simulate, args.repeat)
        rk = median_time(functools.partial(problem.simulate, options=RK), args.repeat)
        scipy = median_time(functools.partial(scipy_way.simulate, definition, P, 1e-10), args.repeat)
        deviation, _ = scipy_way.deviation(scipy_way.simulate(definition, P, 1e-10).quantities,
                                           problem.simulate(histories=False).values)
        if rel == HCW:
            hcw_ms = 1e3 * cvodes
        print(f"| {rel:32s} | {1e3 * cvodes:9.2f} | {1e3 * rk:6.2f} | {1e3 * scipy:8.2f} | {scipy / cvodes:11.2f}x "
              f"| {scipy / rk:8.2f}x | {deviation:9.1e} |", flush=True)
    print(f"\ntarget (issue tracker): the HCW simulation <= {TARGET_MS:g} ms: {hcw_ms:.1f} ms, "
          f"{'met' if hcw_ms <= TARGET_MS else 'NOT met'}")
    if args.profile:
        profile_hcw(args.repeat)
        function_breakdown(args.repeat)


if __name__ == "__main__":
    main()
