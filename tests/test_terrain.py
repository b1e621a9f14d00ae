"""Terrain and targets off the ground: ``flight.ground`` as an expression of the distance x.

Expected values come from the closed form of the centre of mass under mass-split linear drag
(seed eq 14: with k = K / M, x(t) = x0 + vx0 (1 - e^{-kt}) / k and
y(t) = y0 + (vy0 + g / k)(1 - e^{-kt}) / k - g t / k), the impulses turned into the centre of
mass's velocity by momentum alone (v = (J1, J2) / M), and the landing found here by bisection
on that closed form: the first time the height comes down through the terrain's.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from conftest import G, run_cli
from launchopt import models
from launchopt.expr import parse
from launchopt.problem import loads
from launchopt.simulate import Drag, simulate
from launchopt.simulate.run import landing_height
from test_physics import generic_throw

M_LOAD, H_ROD, K_DRAG = 25.0, 5.0, 5.0
M = 2 * M_LOAD
X_COM0 = H_ROD * M_LOAD / M  # the centre of mass starts between the loads, rod horizontal

DUMBBELL = """
model: {{name: dumbbell, params: {{h: 5, m1: 25, m2: 25}}, initial: {{x: 0, y: 0, w: pi/2}}}}
parameters: {{K: 5, J1: {J1}, J2: {J2}, H: {H}, X0: {X0}, s: {s}}}
launch: {{pulses: impulse}}
flight: {{drag: {{law: linear, K: K, split: mass}}, ground: "{ground}"}}
"""


def com(t, vx0, vy0, k=K_DRAG / M):
    """Closed-form centre of mass (relative to its start) under linear drag k = K / M."""
    decay = -np.expm1(-k * np.asarray(t, dtype=float))
    return vx0 * decay / k, (vy0 + G / k) * decay / k - G * np.asarray(t) / k


def first_descent(f, t0: float, t1: float) -> float:
    """The root of f in [t0, t1] (f(t0) > 0 > f(t1)), by bisection."""
    assert f(t0) > 0 > f(t1)
    for _ in range(200):
        m = 0.5 * (t0 + t1)
        t0, t1 = (m, t1) if f(m) > 0 else (t0, m)
    return 0.5 * (t0 + t1)


def apex_time(vy0: float, k: float = K_DRAG / M) -> float:
    return math.log1p(k * vy0 / G) / k


def dumbbell(J1=717.37, J2=845.14, H=4.0, X0=30.0, s=0.0, ground="H*step(x - X0)"):
    return loads(DUMBBELL.format(J1=J1, J2=J2, H=H, X0=X0, s=s, ground=ground), name="terrain")


@pytest.mark.parametrize("H, X0", [(4.0, 30.0), (9.0, 25.0)])
def test_roof_landing_matches_the_closed_form_of_the_centre_of_mass(H, X0):
    """Landing on a roof of height H from distance X0: where the closed-form height comes
    down through H, past the roof's edge (the body clears the wall)."""
    J1, J2 = 717.37, 845.14
    traj = dumbbell(J1, J2, H, X0).simulate()
    vx0, vy0 = J1 / M, J2 / M
    ta = apex_time(vy0)
    t = first_descent(lambda t: com(t, vx0, vy0)[1] - H, ta, 30.0)
    x, _ = com(t, vx0, vy0)
    assert x > X0  # on the roof ...
    t_wall = first_descent(lambda t: X0 - com(t, vx0, vy0)[0], 0.0, t)
    assert com(t_wall, vx0, vy0)[1] > H  # ... over the wall
    assert traj.flight_time == pytest.approx(t, rel=1e-9)
    assert traj.range == pytest.approx(float(x), rel=1e-9)
    assert traj.landing.y == pytest.approx(H, abs=1e-9)
    assert traj.landing.vy < 0  # reached descending
    assert traj.landing.x == pytest.approx(X_COM0 + float(x), rel=1e-9)


def test_a_roof_beyond_reach_of_the_descent_is_hit_at_its_wall():
    """A roof the body cannot clear: it lands where the wall stands (the first crossing)."""
    traj = dumbbell(H=12.0, X0=34.0).simulate()
    assert traj.range == pytest.approx(34.0, abs=1e-9)
    assert traj.landing.y < 12.0


@pytest.mark.parametrize("s", [-0.25, 0.1])
def test_slope_landing_matches_the_closed_form_crossing(s):
    """A slope y = s x (downhill and uphill): the first descending crossing of the closed
    form with the line, solved here by bisection."""
    J1, J2 = 700.0, 900.0
    traj = dumbbell(J1, J2, s=s, ground="s*x").simulate()
    vx0, vy0 = J1 / M, J2 / M

    def above(t):
        x, y = com(t, vx0, vy0)
        return y - s * x

    t = first_descent(above, apex_time(vy0), 40.0)
    x, y = com(t, vx0, vy0)
    assert traj.flight_time == pytest.approx(t, rel=1e-9)
    assert traj.range == pytest.approx(float(x), rel=1e-9)
    assert traj.landing.y == pytest.approx(float(y), rel=1e-9, abs=1e-9)
    assert traj.terrain is not None and traj.ground_at(traj.landing.x) == pytest.approx(traj.landing.y, rel=1e-6)


def test_design_lands_on_the_roof_target_by_the_closed_form():
    """A design constraint on a roof target: the smallest impulses landing 40 away on a roof
    of height 6 from 30 (with >= 3 turns); the closed form with the optimal impulses comes
    down through the roof's height at the target distance."""
    text = DUMBBELL.format(J1=0, J2=0, H=6, X0=30, s=0, ground="H*step(x - X0)").replace(
        "J1: 0, J2: 0, ", "target: 40, turns: 3, ") + """
design:
  variables: {J1: {lower: 0, upper: 5000, guess: 700}, J2: {lower: 0, upper: 5000, guess: 700}}
  minimize: J1**2 + J2**2
  subject_to: [range == target, revolutions >= turns]
"""
    sol = loads(text, name="roof_design").solve(trajectory=False)
    assert sol.status == "optimal"
    vx0, vy0 = sol.variables["J1"] / M, sol.variables["J2"] / M
    t = first_descent(lambda t: com(t, vx0, vy0)[1] - 6.0, apex_time(vy0), 30.0)
    assert float(com(t, vx0, vy0)[0]) == pytest.approx(40.0, rel=1e-6)
    assert sol.quantities["landing_y"] == pytest.approx(6.0, abs=1e-6)
    # the roof asks for more than level ground (the design differs from the level one)
    assert sol.variables["J2"] > 845.2


def test_trebuchet_roof_landing_matches_the_closed_form_from_release():
    """M1 released at a fixed time onto a roof: from the release state the container flies
    as a point under F = -K v (k = K / m2); the landing is where that closed form comes down
    through the roof's height."""
    K, H, X0 = 5.0, 10.0, 100.0
    text = f"""
model: {{name: vehicle_trebuchet, preset: paper}}
parameters: {{K: {K}, H: {H}, X0: {X0}, t_release: 0.87}}
flight: {{drag: {{law: linear, K: K}}, ground: -l2 + H*step(x - X0)}}
"""
    traj = loads(text, name="treb_roof").simulate()
    r, k = traj.release, K / traj.parameters["m2"]
    ground = -traj.parameters["l2"] + H

    def point(t):
        decay = -math.expm1(-k * t)
        return r.x + r.vx * decay / k, r.y + (r.vy + G / k) * decay / k - G * t / k

    t = first_descent(lambda t: point(t)[1] - ground, math.log1p(k * r.vy / G) / k, 20.0)
    assert point(t)[0] > X0
    assert traj.flight_time == pytest.approx(t, rel=1e-9)
    assert traj.range == pytest.approx(point(t)[0], rel=1e-9)  # M1's range is measured from the pivot


def test_terrain_is_saved_and_drawn(tmp_path, capsys):
    """The trajectory JSON carries the terrain's samples (the wall kept vertical) and the
    picture is written."""
    path = tmp_path / "roof.yaml"
    path.write_text(DUMBBELL.format(J1=717.37, J2=845.14, H=4, X0=30, s=0, ground="H*step(x - X0)"))
    code, out, _ = run_cli(capsys, "simulate", path, "--json", tmp_path / "roof.json", "--plot", tmp_path / "roof.png")
    assert code == 0 and (tmp_path / "roof.png").stat().st_size > 10_000
    terrain = np.array(json.loads((tmp_path / "roof.json").read_text())["terrain"])
    wall = X_COM0 + 30.0  # the roof's edge, in world x (the range is measured from the centre of mass)
    below, above = terrain[terrain[:, 0] < wall], terrain[terrain[:, 0] >= wall]
    assert np.all(below[:, 1] == 0) and np.all(above[:, 1] == 4)
    assert above[0, 0] - below[-1, 0] < 1e-9


@pytest.mark.parametrize("ground, expected", [
    ("H*step(x - X0) + zz", "flight.ground"),
    ("H*stepp(x - X0)", "flight.ground"),
])
def test_bad_ground_expressions_are_one_line_exit_2(tmp_path, capsys, ground, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(DUMBBELL.format(J1=700, J2=800, H=4, X0=30, s=0, ground=ground))
    code, out, err = run_cli(capsys, "simulate", path)
    assert code == 2 and expected in err and len(err.strip().splitlines()) == 1


def test_a_parameter_named_x_and_a_terrain_conflict(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text(DUMBBELL.format(J1=700, J2=800, H=4, X0=30, s=0, ground="H*step(x - X0)").replace(
        "s: 0}", "s: 0, x: 1}"))
    code, _, err = run_cli(capsys, "simulate", path)
    assert code == 2 and "flight.ground" in err and "rename" in err


@pytest.mark.parametrize("name", models.names())
def test_every_model_lands_on_a_terrain_as_on_the_level_ground_it_equals_there(name):
    """Every built-in model, with a terrain that is its level ground up to a step far beyond
    the landing: the same landing as on level ground (the terrain's own code path: the
    event of x, no closed-form shortcut)."""
    throw = generic_throw(name, Drag(K=2.0))
    level = landing_height(throw)
    traj = simulate(throw)
    far = simulate(dataclasses.replace(throw, ground=parse(f"{level!r} + 3*step(x - 1e6)")))
    assert far.terrain is not None and traj.terrain is None
    assert far.range == pytest.approx(traj.range, rel=1e-9, abs=1e-9)
    assert far.flight_time == pytest.approx(traj.flight_time, rel=1e-9)
