"""Robust designs over scenarios of named parameters, checked against closed forms: with
mass-split linear drag the dumbbell's centre of mass obeys eq 14 (landing by Lambert W) and
its spin decays as exp(-K t / M), so range and revolutions of any design follow in numpy."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import launchopt
from conftest import PROBLEMS, G, run_cli
from launchopt import flight

ROBUST = PROBLEMS / "dumbbell_robust.yaml"
M, H, M2 = 50.0, 5.0, 25.0


def closed_form(J1: float, J2: float, K: float) -> tuple[float, float]:
    """Range and revolutions of the dumbbell thrown by impulses J1 (load 1, +x) and J2 (load 2,
    +y) with the rod horizontal: the centre of mass starts at (J1, J2) / M, the spin at
    J2 / (m2 h) (angular impulse J2 m1 h / M over I = m1 m2 h^2 / M)."""
    T = flight.linear_drag_landing_time(J2 / M, M, K, 0.0, G)
    decay = -math.expm1(-K * T / M) * M / K if K > 0 else T
    return J1 / M * decay, J2 / (M2 * H) * decay / (2 * math.pi)


def bisect(f, lo: float, hi: float) -> float:
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.fixture(scope="module")
def robust():
    problem = launchopt.load(ROBUST)
    return problem, problem.solve()


def test_robust_example_is_the_closed_form_corner_of_the_worst_scenario(robust):
    """The heaviest drag K = 6 binds both the shortest range (38) and the turns (3): J2 from
    revolutions(J2, K=6) = 3, then J1 from range(J1, J2, K=6) = 38, by bisection on the closed
    form; along range(K=6) = 38 the objective only grows with J2, so that corner is the optimum;
    every other scenario meets every constraint there."""
    problem, sol = robust
    assert sol.status == "optimal", sol.message
    J2 = bisect(lambda j: closed_form(1.0, j, 6.0)[1] - 3.0, 1.0, 5000.0)
    J1 = bisect(lambda j: closed_form(j, J2, 6.0)[0] - 38.0, 1.0, 5000.0)
    assert sol.variables["J1"] == pytest.approx(J1, rel=2e-6)
    assert sol.variables["J2"] == pytest.approx(J2, rel=2e-6)
    along = [bisect(lambda j, j2=j2: closed_form(j, j2, 6.0)[0] - 38.0, 1.0, 5000.0) ** 2 + j2**2
             for j2 in np.linspace(J2, 1.5 * J2, 20)]
    assert np.all(np.diff(along) > 0)
    for s in sol.scenarios:
        r, n = closed_form(J1, J2, s["values"]["K"])
        assert s["quantities"]["range"] == pytest.approx(r, rel=1e-6)
        assert s["quantities"]["revolutions"] == pytest.approx(n, rel=1e-6)
        assert 38 - 1e-5 <= r <= 42 and n >= 3 - 1e-6
        assert s["active"] == (["range >= target - tol", "revolutions >= turns"] if s["values"]["K"] == 6 else [])
    assert [s["values"]["K"] for s in sol.scenarios] == [4.0, 4.5, 5.0, 5.5, 6.0]
    assert sol.objective == pytest.approx(J1**2 + J2**2, rel=5e-6)


def test_robust_solve_json_and_text_report_the_scenarios(tmp_path, capsys):
    code, out, _ = run_cli(capsys, "solve", ROBUST, "--json", tmp_path / "r.json")
    assert code == 0, out
    assert "binding: K = 6" in out and "scenarios         5, combined by worst" in out
    d = json.loads((tmp_path / "r.json").read_text())
    assert len(d["scenarios"]) == 5
    worst = d["scenarios"][-1]
    assert worst["values"] == {"K": 6.0}
    assert set(worst["active"]) == {"range >= target - tol", "revolutions >= turns"}
    assert {"range", "revolutions", "flight_time"} <= set(worst["quantities"])
    assert set(d["sensitivities"]["parameters"]["J1"]) >= {"target", "tol", "turns"}
    assert "K" not in d["sensitivities"]["parameters"]["J1"]  # a scenario sets K
    back = launchopt.optimize.Solution.load(tmp_path / "r.json")
    assert back.scenarios[-1]["active"] == worst["active"]


COMBINE = """
model: {name: dumbbell, params: {h: 5, m1: 25, m2: 25}, initial: {x: 0, y: 0, w: pi/2}}
parameters: {K: 5, J2: 845}
launch: {pulses: impulse}
flight: {drag: {law: linear, K: K, split: mass}}
design:
  variables: {J1: {lower: 0, upper: 5000, guess: 700}}
  minimize: (range - 40)**2
  scenarios: {K: [4, 6]}
"""


@pytest.mark.parametrize("combine", ["worst", "mean"])
def test_worst_and_mean_combine_an_objective_of_quantities(combine):
    """With J2 fixed the range is a_K J1 (closed form): the worst case balances the misses,
    a_4 J1 - 40 = 40 - a_6 J1; the mean of squares has J1 = 40 (a_4 + a_6) / (a_4^2 + a_6^2)."""
    text = COMBINE + (f"  combine: {combine}\n" if combine == "mean" else "")
    sol = launchopt.loads(text).solve()
    assert sol.status == "optimal", sol.message
    a4, a6 = closed_form(1.0, 845.0, 4.0)[0], closed_form(1.0, 845.0, 6.0)[0]
    expected = 80 / (a4 + a6) if combine == "worst" else 40 * (a4 + a6) / (a4**2 + a6**2)
    assert sol.variables["J1"] == pytest.approx(expected, rel=1e-6)
    misses = [(a * expected - 40) ** 2 for a in (a4, a6)]
    assert sol.objective == pytest.approx(max(misses) if combine == "worst" else np.mean(misses), rel=1e-5)


def test_robust_target_out_of_reach_names_the_scenario(capsys):
    code, out, _ = run_cli(capsys, "solve", ROBUST, "--set", "target=2000")
    assert code == 3, out
    assert "out of reach" in out and "K = 6" in out and "best achievable" in out


BASE = (PROBLEMS / "dumbbell_robust.yaml").read_text()


@pytest.mark.parametrize("old, new, message", [
    ("scenarios: {K: 4:6:5}", "scenarios: {Q: 4:6:5}", r"design.scenarios.Q: not a named parameter"),
    ("scenarios: {K: 4:6:5}", "scenarios: {J1: 4:6:5}", r"design.scenarios.J1: 'J1' is a design variable"),
    ("scenarios: {K: 4:6:5}", "scenarios: 5", r"design.scenarios: expected \{NAME: START:STOP:COUNT"),
    ("scenarios: {K: 4:6:5}", "scenarios: {K: 4:6}", r"design.scenarios.K: expected START:STOP:COUNT"),
    ("scenarios: {K: 4:6:5}", "scenarios: {K: [4, x]}", r"design.scenarios.K: expected START:STOP:COUNT or a list"),
    ("scenarios: {K: 4:6:5}", "scenarios: {K: 1:9:9, tol: 1:3:9}", r"more than 64 scenarios"),
    ("scenarios: {K: 4:6:5}", "scenarios: {K: 4:6:5}\n  combine: best", r"design.combine: .*worst"),
    ("  scenarios: {K: 4:6:5}", "  combine: mean", r"design.combine: combine says how scenarios combine"),
])
def test_bad_scenarios_are_one_line_exit_2(tmp_path, capsys, old, new, message):
    bad = tmp_path / "bad.yaml"
    bad.write_text(BASE.replace(old, new))
    assert bad.read_text() != BASE
    code, _, err = run_cli(capsys, "solve", bad)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    import re

    assert re.search(message, err), err
