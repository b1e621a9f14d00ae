"""Speed of a simulated throw: launchopt CVODES and RK4 against scipy's solve_ivp.

Run: ``.venv/bin/python benchmarks/bench_simulate.py`` (needs scipy for the baseline:
``.venv/bin/pip install scipy``). Prints medians of repeated runs in one process and their
ratio to the baseline measured in the same run: the same dumbbell throw (seed 5.2, K = 5)
integrated by ``scipy.integrate.solve_ivp`` (DOP853, rtol = atol = 1e-10, a terminal event
for the landing) on the model's compiled CasADi right-hand side.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np

import launchopt
from launchopt.integrators import IntegratorOptions

ROOT = Path(__file__).resolve().parents[1]


def median_time(fn, repeats: int = 15) -> float:
    fn()  # warm-up (builds and caches integrators)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def scipy_baseline(problem: launchopt.Problem):
    from scipy.integrate import solve_ivp

    throw = problem.throw()
    model, mech = throw.model, throw.model.mechanism
    params = model.parameters(throw.parameters)
    p = mech.parameter_vector(params)
    from launchopt.simulate import initial_state, pulse_rates

    x0 = initial_state(model, throw.initial)
    nq = mech.nq
    x0[nq:] = pulse_rates(model, x0[:nq], p, throw.launch)
    c = throw.drag.coefficients(mech.point_masses(p))
    f = mech.ode(throw.drag.ode_law)
    com = mech.centre_of_mass
    y0 = float(np.asarray(com(x0, p)[0])[1, 0])

    def rhs(t, x):
        return np.asarray(f(x, p, c)).ravel()

    def landing(t, x):
        return float(np.asarray(com(x, p)[0])[1, 0]) - y0 if t > 0 else 1.0

    landing.terminal, landing.direction = True, -1

    def run():
        sol = solve_ivp(rhs, (0, 100), x0, method="DOP853", rtol=1e-10, atol=1e-10, events=landing)
        return sol.t_events[0][0]

    return run


def main() -> None:
    problem = launchopt.load(ROOT / "problems" / "paper" / "dumbbell.yaml")
    cvodes = lambda: problem.simulate()  # noqa: E731
    rk = lambda: launchopt.simulate(problem.throw(), IntegratorOptions(method="rk", step=1e-3))  # noqa: E731
    rows = [("launchopt cvodes (rtol 1e-10)", median_time(cvodes)), ("launchopt rk4 (step 1e-3)", median_time(rk))]
    try:
        baseline = median_time(scipy_baseline(problem))
    except ImportError:
        baseline = None
    print(f"{'dumbbell throw, seed 5.2, K = 5':34s} {'median':>10s} {'vs scipy':>9s}")
    for name, t in rows:
        ratio = f"{baseline / t:8.2f}x" if baseline else "   (no scipy)"
        print(f"{name:34s} {t * 1e3:8.2f} ms {ratio}")
    if baseline:
        print(f"{'scipy solve_ivp DOP853 + event':34s} {baseline * 1e3:8.2f} ms {1.0:8.2f}x")
    build = median_time(lambda: launchopt.models._FACTORIES["vehicle_trebuchet"](), repeats=5)
    print(f"{'derive M1 (Lagrangian -> ODE)':34s} {build * 1e3:8.2f} ms")


if __name__ == "__main__":
    main()
