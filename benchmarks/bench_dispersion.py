"""Speed of a landing dispersion: 200,000 Monte-Carlo throws of the dumbbell.

Run: ``.venv/bin/python benchmarks/bench_dispersion.py`` (scipy for the first baseline:
``.venv/bin/pip install -e '.[bench]'``). The study is ``launchopt dispersion
problems/dumbbell_min_pulse.yaml --sigma K=0.5 --sigma J1=1% --sigma J2=1% --samples 200000``
at the optimum: the batched, compiled throws of ``launchopt.simulate.batch`` (the dumbbell's
flight under mass-split linear drag in closed form). Baselines, measured in the same process
on a subset of the same samples and extrapolated to 200,000:

* a Python loop of ``scipy.integrate.solve_ivp`` (DOP853, rtol = atol = 1e-10, a terminal
  landing event) on the throw's compiled right-hand side;
* a Python loop of launchopt's own CVODES simulation (rtol = atol = 1e-10).

The issue's target is at most 2 s for the 200,000 throws on the development machine (2 shared
cores); the line ``target`` says whether this run met it.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np

import launchopt
from launchopt.simulate import IntegratorOptions, simulate
from launchopt.study.dispersion import dispersion, parse_sigma

ROOT = Path(__file__).resolve().parents[1]
SAMPLES, SUBSET, TARGET = 200_000, 200, 2.0


def scipy_loop(definition, P: np.ndarray):
    """solve_ivp of the flight for each column of P (returns the ranges)."""
    from scipy.integrate import solve_ivp

    ph = definition.phases[-1]
    out = []
    for k in range(P.shape[1]):
        p = P[:, k]
        x0 = np.asarray(ph.start(p)).ravel()

        def landing(t, x, p=p):
            return float(ph.event(x, p)) if t > 0 else 1.0

        landing.terminal, landing.direction = True, -1
        sol = solve_ivp(lambda t, x, p=p: np.asarray(ph.ode(x, p)).ravel(), (0, 100), x0, method="DOP853",
                        rtol=1e-10, atol=1e-10, events=landing)
        xe = sol.y_events[0][0]
        out.append(float(ph.body(xe, p)[0]) - float(ph.body(x0, p)[0]))
    return np.array(out)


def main() -> None:
    problem = launchopt.load(ROOT / "problems" / "dumbbell_min_pulse.yaml")
    sol = problem.solve(trajectory=False, sensitivities=False)
    sigmas = [parse_sigma(s) for s in ("K=0.5", "J1=1%", "J2=1%")]
    design = dict(sol.variables)
    dispersion(problem, sigmas, design, 1000)  # warm-up: compiles (or loads) the batched throw
    totals, mcs = [], []
    for seed in range(5):
        t0 = time.perf_counter()
        d = dispersion(problem, sigmas, design, SAMPLES, radius=2.0, seed=seed)
        totals.append(time.perf_counter() - t0)
        mcs.append(d.seconds)
    total, mc = statistics.median(totals), statistics.median(mcs)
    dp = problem.design_problem()
    definition = dp.definition
    rng = np.random.default_rng(1)
    P0 = problem.input_values(design)
    P = np.repeat(P0[:, None], SUBSET, axis=1)
    P[definition.inputs.index("K")] += 0.5 * rng.standard_normal(SUBSET)
    for name in ("J1", "J2"):
        P[definition.inputs.index(name)] *= 1 + 0.01 * rng.standard_normal(SUBSET)
    rows = []
    try:
        t0 = time.perf_counter()
        scipy_loop(definition, P)
        rows.append(("scipy solve_ivp loop (DOP853)", (time.perf_counter() - t0) * SAMPLES / SUBSET))
    except ImportError:
        rows.append(("scipy solve_ivp loop (no scipy)", float("nan")))
    options = IntegratorOptions(rtol=1e-10, atol=1e-10)
    t0 = time.perf_counter()
    for k in range(SUBSET):
        simulate(definition, options, inputs=P[:, k], histories=False)
    rows.append(("launchopt CVODES simulate loop", (time.perf_counter() - t0) * SAMPLES / SUBSET))
    print(f"landing dispersion of the dumbbell, {SAMPLES} samples (median of 5 runs)")
    print(f"  {'launchopt dispersion (total)':36s} {total:9.3f} s   "
          f"(Monte Carlo {mc:.3f} s, the rest: linear propagation)")
    print(f"  std of range {d.std['range']:.5f} (linear {d.linear['range']:.5f}); within 2: {d.probability:.4f}")
    for name, t in rows:
        print(f"  {name:36s} {t:9.1f} s   extrapolated from {SUBSET}: launchopt is {t / total:8.0f}x faster")
    print(f"  target: {SAMPLES} samples in at most {TARGET:g} s: {'met' if total <= TARGET else 'MISSED'} "
          f"({total:.3f} s)")


if __name__ == "__main__":
    main()
