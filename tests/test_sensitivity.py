"""Sensitivities of every shipped optimum against finite differences: d(optimal design)/d(named
parameter) from the KKT system against central differences of warm-started, tight re-solves;
d(quantity)/d(design variable) by differentiation of the throw against central differences
(Richardson-extrapolated) of tight CVODES re-simulations. Also the closed-form flight of a
rigid body and the batched throws against CVODES."""

from __future__ import annotations

import math

import numpy as np
import pytest

import launchopt
from conftest import PROBLEMS, TIGHT
from launchopt.optimize import Solution
from launchopt.sensitivities import explicit_parameters
from launchopt.simulate import simulate
from launchopt.simulate.batch import throws
from launchopt.simulate.sensitivity import throw_sensitivity

#: Every shipped design problem (problems/*.yaml).
SHIPPED = sorted(p.stem for p in PROBLEMS.glob("*.yaml") if "design:" in p.read_text())

#: Agreement asked for.
RTOL = 1e-5


def start_from_expect(problem) -> Solution | None:
    """A warm start at the file's pinned optimum (the M1 design needs 24 cold starts, a minute)."""
    case = problem.expect[0] if problem.expect else None
    if case is None or not set(problem.design.names) <= set(case.values):
        return None
    return Solution("optimal", "expect", math.nan, {n: case.values[n].value for n in problem.design.names}, {}, {},
                    (), 0, "", 0.0, 0.0, "")


_SOLVED: dict[str, tuple] = {}


def solved(name: str):
    if name not in _SOLVED:
        problem = launchopt.load(PROBLEMS / f"{name}.yaml")
        warm = start_from_expect(problem) if name == "vehicle_trebuchet_design" else None
        sol = problem.solve(warm=warm)
        assert sol.optimal, sol.message
        _SOLVED[name] = (problem, sol)
    return _SOLVED[name]


def agree(ad: float, fd: float, floor: float) -> bool:
    """``ad`` and ``fd`` agree to RTOL relative, or to RTOL * floor where both are tiny."""
    return abs(ad - fd) <= RTOL * max(abs(fd), floor)


def test_every_shipped_design_problem_is_covered():
    assert {"dumbbell_min_pulse", "dumbbell_robust", "vehicle_trebuchet_design"} <= set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_optimum_sensitivities_match_finite_differences_of_re_solves(name):
    """dz*/dNAME (KKT) against (z*(NAME + h) - z*(NAME - h)) / 2h, re-solved warm, tol 1e-12."""
    problem, sol = solved(name)
    params = sol.sensitivities["parameters"]
    fixed = {n for n, _ in problem.design.scenarios}
    names = [n for n in explicit_parameters(problem) if n not in fixed]
    assert names and set(params) == set(problem.design.names)
    mesh = {k: int(v) for k, v in sol.warm["mesh"].items()}
    values = problem.named_values()
    for name_ in names:
        h = 1e-4 * max(1.0, abs(values[name_]))
        moved = []
        for sign in (1, -1):
            case = problem.with_parameters({name_: repr(values[name_] + sign * h)})
            other = case.solve(warm=sol, trajectory=False, sensitivities=False, tol=1e-12, **mesh)
            assert other.optimal, (name_, other.message)
            moved.append(other)
        for var in problem.design.names:
            fd = (moved[0].variables[var] - moved[1].variables[var]) / (2 * h)
            ad = params[var][name_]
            # derivatives that move the design by less than 1e-7 of itself per unit are compared absolutely
            floor = 1e-2 * max(abs(sol.variables[var]), 1e-3) / max(1.0, abs(values[name_]))
            assert agree(ad, fd, floor), (var, name_, ad, fd)


def _richardson(f, x: float, h: float) -> float:
    d1 = (f(x + h) - f(x - h)) / (2 * h)
    d2 = (f(x + h / 2) - f(x - h / 2)) / h
    return (4 * d2 - d1) / 3


def _difference(f, x: float, h: float, levels: int = 5) -> float:
    """The Richardson-extrapolated central difference at the step (of h, h/4, h/16, ...) where
    it is most stable: the truncation error falls with the step and the integration's noise
    grows, so the estimate that changes least at the next step is the best one (the M1
    range's high derivatives in the release time need steps of 1e-5, a smooth flight 1e-3)."""
    estimates = [_richardson(f, x, h / 4**k) for k in range(levels)]
    changes = [abs(estimates[k + 1] - estimates[k]) for k in range(levels - 1)]
    return estimates[int(np.argmin(changes))]


@pytest.mark.parametrize("name", SHIPPED)
def test_throw_sensitivities_match_finite_differences_of_re_simulations(name):
    """d quantity / d design variable at the optimum, against Richardson-extrapolated central
    differences of CVODES re-simulations at rtol = atol = 1e-12."""
    problem, sol = solved(name)
    throw = sol.sensitivities["throw"]
    assert {"range", "flight_time"} <= set(throw)
    dp = problem.design_problem()
    z0 = np.array([sol.variables[n] for n in dp.design.names])
    lb, ub, _ = problem.variable_bounds()
    for i, var in enumerate(dp.design.names):
        span = ub[i] - lb[i] if math.isfinite(ub[i] - lb[i]) else max(abs(z0[i]), 1.0)
        h = 1e-3 * min(span, max(abs(z0[i]), 1e-3 * span))

        def quantities(x, i=i):
            z = z0.copy()
            z[i] = x
            return simulate(dp.definition, TIGHT, inputs=dp.inputs(z)).values

        cache = {}
        for q, row in throw.items():
            def f(x, q=q, cache=cache):
                if x not in cache:
                    cache[x] = quantities(x)
                return cache[x][q]

            fd = _difference(f, z0[i], h)
            # at a stationary point (d range / d t_release at the best release) the derivative is
            # zero to what differences of CVODES resolve: about 1e-6 of quantity / variable
            floor = 0.1 * max(abs(sol.quantities[q]), 1.0) / max(abs(z0[i]), 1e-3 * span)
            assert agree(row[var], fd, floor), (q, var, row[var], fd)


def test_throw_sensitivity_wrt_named_parameters_includes_the_drag():
    """d range / d K of the nominal dumbbell optimum, against the closed form's finite
    difference (numpy: eq 14 with the Lambert-W landing)."""
    from launchopt import flight

    problem, sol = solved("dumbbell_min_pulse")
    dp = problem.design_problem()
    z = [sol.variables[n] for n in dp.design.names]
    sens = throw_sensitivity(dp.definition, dp.inputs(z))
    J1, J2 = z
    M = 50.0

    def range_at(K):
        T = flight.linear_drag_landing_time(J2 / M, M, K)
        return J1 / K * -math.expm1(-K * T / M)

    fd = _richardson(range_at, 5.0, 1e-3)
    assert sens.derivative("range", "K") == pytest.approx(fd, rel=1e-7)


# -- the closed-form flight of a rigid body and batched throws ------------------------------

PENDULUM = (PROBLEMS / "dumbbell_min_pulse.yaml").read_text().replace("name: dumbbell", "name: pendulum_dumbbell") \
    .replace("initial: {x: 0, y: 0, w: pi/2}", "initial: {u: 0, v: 0, w: pi/2}") \
    .replace("split: mass}", "split: mass, wind: 3}")


@pytest.mark.parametrize("text", [(PROBLEMS / "dumbbell_min_pulse.yaml").read_text(), PENDULUM],
                         ids=["dumbbell", "pendulum_dumbbell_with_wind"])
def test_rigid_dumbbell_flight_closed_form_matches_cvodes(text):
    """The dumbbell (M4; M3 in flight, here with a wind) under mass-split linear drag flies in
    closed form: its landing state equals a CVODES integration of its equations of motion."""
    problem = launchopt.loads(text)
    dp = problem.design_problem()
    fl = dp.definition.phases[-1]
    assert fl.exact_landing is not None
    for K, z in ((5.0, (717.0, 845.0)), (0.0, (300.0, 900.0)), (12.0, (1500.0, 400.0))):
        theta = dict(zip(dp.named, dp.theta), K=K)
        P = np.array([theta[n] for n in dp.named] + list(z))
        traj = simulate(dp.definition, TIGHT, inputs=P)
        t, x, _ = (np.asarray(a).ravel() for a in fl.exact_landing(fl.start(P), P))
        assert t[0] == pytest.approx(traj.flight_time, rel=1e-10)
        np.testing.assert_allclose(x, np.concatenate([traj.flight.q[-1], traj.flight.qdot[-1]]), rtol=1e-9,
                                   atol=1e-9)


def test_equal_split_or_unequal_shapes_have_no_closed_form():
    """Only a rigid body with mass-split linear drag flies in closed form."""
    text = (PROBLEMS / "dumbbell_min_pulse.yaml").read_text()
    equal = launchopt.loads(text.replace("split: mass", "split: equal").replace("m2: 25", "m2: 40"))
    assert equal.design_problem().definition.phases[-1].exact_landing is None
    assert launchopt.loads(PENDULUM).design_problem().definition.phases[-1].exact_landing is not None


@pytest.mark.parametrize("name", ["dumbbell_min_pulse", "vehicle_trebuchet_release", "floating_arm_release"])
def test_batched_throws_match_cvodes(name):
    """Whole throws batched (RK4 launch, closed-form or RK4 flight) against CVODES, for
    scattered inputs."""
    problem = launchopt.load(PROBLEMS / f"{name}.yaml")
    dp = problem.design_problem()
    rng = np.random.default_rng(3)
    base = dp.inputs(dp.guess)
    P = base[:, None] * (1 + 0.01 * rng.standard_normal((base.size, 4)))
    q = throws(dp.definition, P)
    for k in range(P.shape[1]):
        ref = simulate(dp.definition, TIGHT, inputs=P[:, k]).values
        for name_ in ("range", "flight_time", "impact_speed"):
            assert q[name_][k] == pytest.approx(ref[name_], rel=1e-7, abs=1e-7), (name_, k)


def test_sensitivities_are_computed_when_first_read_and_pickle_as_a_dict(monkeypatch):
    """A solve does not pay for the KKT system until its sensitivities are read (a sweep or a
    benchmark never reads them); read once, they are kept; a pickled solution carries them as
    a plain dict equal to what was read."""
    import pickle

    import launchopt.optimize.sensitivity as kkt

    calls = []
    real = kkt.design_sensitivity
    monkeypatch.setattr(kkt, "design_sensitivity", lambda *a: calls.append(1) or real(*a))
    sol = launchopt.load(PROBLEMS / "dumbbell_min_pulse.yaml").solve(trajectory=False)
    assert sol.optimal and calls == []
    dJ1 = sol.sensitivities["parameters"]["J1"]["target"]
    assert calls == [1] and math.isfinite(dJ1) and dJ1 > 0  # a farther target asks for more pulse
    assert set(sol.sensitivities) == {"parameters", "throw"} and calls == [1]
    back = pickle.loads(pickle.dumps(sol))
    assert type(back.sensitivities) is dict and back.sensitivities == dict(sol.sensitivities)
