"""Speed of optimal design: launchopt's solve against the way an engineer would do it without it.

For each shipped design problem (problems/*.yaml): set-up time (derivation + NLP; compiled
code loaded from the disk cache after the first run), the median solve time over repeated
cold solves in this process (scan + IPOPT + CVODES verification; and IPOPT alone), IPOPT
iterations; then the same problem the scipy way: ``solve_ivp`` (DOP853, rtol = atol =
1e-10, an event for the landing) inside ``scipy.optimize.minimize`` (SLSQP, finite
differences, ftol 1e-10) from the file's guess, timed in the same run and printed as a
ratio. The equations of motion are launchopt's (derived once, called from Python), so the
comparison is of the optimization machinery, not of the derivation.

Run: ``python benchmarks/bench_optimize.py [--repeat N] [--skip-scipy NAME ...]``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import minimize

import launchopt
from launchopt.simulate import _setup, landing_height, pulse_rates

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ["dumbbell_min_pulse", "dumbbell_min_pulse_paper", "vehicle_trebuchet_release", "floating_arm_release",
            "vehicle_trebuchet_counterweight", "vehicle_trebuchet_design"]
TOL = 1e-10


def scipy_throw(problem: launchopt.Problem, values: dict) -> dict:
    """One throw by solve_ivp (events for the landing): range, flight time, revolutions."""
    throw = problem.throw(values)
    model, mech = throw.model, throw.model.mechanism
    params, p, x0 = _setup(throw)
    masses = mech.point_masses(p)
    ground = landing_height(throw)
    if model.kind == "trebuchet":
        f = mech.ode("none")
        sol = solve_ivp(lambda t, x: np.asarray(f(x, p, [0.0] * len(masses))).ravel(), (0, throw.launch.t_release), x0,
                        method="DOP853", rtol=TOL, atol=TOL)
        i = mech.point(model.payload)
        r, v = (np.asarray(a) for a in mech.kinematics(sol.y[:, -1], p))
        m, K = masses[i], throw.drag.K
        y0 = np.array([r[0, i], r[1, i], v[0, i], v[1, i]])

        def rhs(t, y):
            return [y[2], y[3], -K / m * y[2], -params["g"] - K / m * y[3]]

        def land(t, y):
            return y[1] - ground

        land.terminal, land.direction = True, -1
        fl = solve_ivp(rhs, (0, 200), y0, method="DOP853", rtol=TOL, atol=TOL, events=land)
        if not fl.t_events[0].size:
            return {"range": -1e3, "flight_time": 0.0, "revolutions": 0.0}
        return {"range": float(fl.y_events[0][0][0]), "flight_time": float(fl.t_events[0][0]), "revolutions": 0.0}
    nq = mech.nq
    x0 = np.concatenate([x0[:nq], pulse_rates(model, x0[:nq], p, throw.launch)])
    c = throw.drag.coefficients(masses)
    f = mech.ode(throw.drag.ode_law)
    com = mech.centre_of_mass
    y0c = float(np.asarray(com(x0, p)[0])[1, 0])
    x0c = float(np.asarray(com(x0, p)[0])[0, 0])

    def land(t, x):  # zero at the start, then rising: only the descending crossing counts
        return float(np.asarray(com(x, p)[0])[1, 0]) - y0c

    land.terminal, land.direction = True, -1
    sol = solve_ivp(lambda t, x: np.asarray(f(x, p, c)).ravel(), (0, 200), x0, method="DOP853", rtol=TOL, atol=TOL,
                    events=land)
    if not sol.t_events[0].size:
        return {"range": -1e3, "flight_time": 0.0, "revolutions": 0.0}
    xe = sol.y_events[0][0]
    k = mech.coordinates.index(model.spin)
    return {"range": float(np.asarray(com(xe, p)[0])[0, 0]) - x0c, "flight_time": float(sol.t_events[0][0]),
            "revolutions": abs(xe[k] - x0[k]) / (2 * math.pi)}


def scipy_solve(problem: launchopt.Problem) -> tuple[float, dict, int]:
    """SLSQP with finite differences over solve_ivp throws, from the file's guess."""
    design = problem.design
    names = design.names
    named = problem.named_values()
    lb, ub, guess = problem.variable_bounds(named)
    sign = 1.0 if design.sense == "minimize" else -1.0
    scale = np.where(np.isfinite(ub), np.maximum(np.abs(ub), 1e-3), np.maximum(np.abs(guess), 1.0))
    evaluations = [0]

    def env(zs):
        values = dict(zip(names, zs * scale))
        q = scipy_throw(problem, values)
        evaluations[0] += 1
        model_values = problem.values(values)
        return {**model_values, **q}

    def raw_objective(zs):
        return sign * design.objective.evaluate(env(zs))

    fscale = max(abs(raw_objective(guess / scale)), 1e-6)  # scaled like launchopt's, or SLSQP stalls

    def objective(zs):
        return raw_objective(zs) / fscale

    cons = []
    for con in design.constraints:
        def side(zs, con=con):
            e = env(zs)
            d = con.lhs.evaluate(e) - con.rhs.evaluate(e)
            return -d if con.op == "<=" else d

        cons.append({"type": "eq" if con.op == "==" else "ineq", "fun": side})
    evaluations[0] = 0
    t0 = time.perf_counter()
    res = minimize(objective, guess / scale, method="SLSQP", bounds=list(zip(lb / scale, ub / scale)), constraints=cons,
                   options={"ftol": TOL, "maxiter": 200})
    return time.perf_counter() - t0, dict(zip(names, res.x * scale)), evaluations[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20)
    parser.add_argument("--skip-scipy", nargs="*", default=[])
    args = parser.parse_args()
    print(f"{'problem':<34} {'setup s':>8} {'solve ms':>9} {'ipopt ms':>9} {'iters':>6} {'scipy s':>8} {'ratio':>8}  "
          "launchopt vs scipy optimum")
    for name in PROBLEMS:
        problem = launchopt.load(ROOT / "problems" / f"{name}.yaml")
        t0 = time.perf_counter()
        first = problem.solve()
        setup = first.setup_time
        repeat = args.repeat if "design" not in name else max(1, args.repeat // 10)
        times, ipopt_times = [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            sol = problem.solve()
            times.append(time.perf_counter() - t0)
            ipopt_times.append(sol.ipopt_time)
        median = statistics.median(times)
        ipopt_times = statistics.median(ipopt_times)
        if name in args.skip_scipy:
            sp_time, sp_vars, ratio, agree = math.nan, {}, math.nan, "skipped"
        else:
            sp_time, sp_vars, evals = scipy_solve(problem)
            ratio = sp_time / median
            agree = ", ".join(f"{k} {sol.variables[k]:.7g} vs {sp_vars[k]:.7g}" for k in sol.variables)
        print(f"{name:<34} {setup:8.3f} {1e3 * median:9.2f} {1e3 * ipopt_times:9.2f} {sol.iterations:6d} "
              f"{sp_time:8.2f} {ratio:7.0f}x  {agree}", flush=True)


if __name__ == "__main__":
    main()
