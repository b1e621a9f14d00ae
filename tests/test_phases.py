"""Throws as phases: the hinged-counterweight trebuchet of the peer tools (ground contact by a
Lagrange multiplier, release by a condition, sling tension, Cd(Re) drag), wind, events.

Reference values of the peers come from running their own code here to convergence
(pytrebuchet v1.0.0 with solve_ivp at rtol = atol = 1e-12 and its event located to 1e-12;
Virtual Trebuchet's simulator.js physics in a tight adaptive integration), beside the figures
they publish at their own tolerances. launchopt's numbers are compared with both: to ~1e-9
with the converged ones, to the digits their tolerances support with the published ones.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import launchopt
from conftest import PEERS, PROBLEMS, TIGHT, G, run_cli
from launchopt import Drag, Throw, models, simulate

PYTREBUCHET = PEERS / "pytrebuchet_hcw.yaml"
VIRTUAL = PEERS / "virtual_trebuchet.yaml"

#: pytrebuchet's tests/test_simulation.py case, its own code run to convergence.
PYTREBUCHET_CONVERGED = dict(lift_off=0.67515381242656, release=1.6497695249937, landing=6.002542911071,
                             range=65.81143602100, release_speed=25.44804447858803)
#: ... and as it publishes them (solve_ivp, rtol 1e-5, atol 1e-6).
PYTREBUCHET_PUBLISHED = dict(lift_off=0.67515055, release=1.64976696, landing=6.00256730, range=65.8126262)

#: Virtual Trebuchet's default machine, its physics run to convergence: release angle (degrees)
#: -> (distance, release time, landing time).
VIRTUAL_CONVERGED = {35: (92.7703889166, 0.70663975118186, 5.0960322603928),
                     45: (86.2524274880, 0.69386594634525, 5.7309522076680),
                     55: (73.1015255874, 0.68032441595252, 6.1789954605542)}
#: ... and the distance of its saved default link (its coarse RK5/RK4 integration).
VIRTUAL_PUBLISHED = 86.2409882590288


@pytest.fixture(scope="module")
def pytrebuchet():
    return launchopt.load(PYTREBUCHET).simulate()


def test_pytrebuchet_case_matches_its_converged_run(pytrebuchet):
    traj = pytrebuchet
    assert set(traj.events) == {"lift_off", "release", "landing"}
    for name in ("lift_off", "release", "landing"):
        assert traj.events[name] == pytest.approx(PYTREBUCHET_CONVERGED[name], rel=1e-9, abs=1e-10)
    assert traj.range == pytest.approx(PYTREBUCHET_CONVERGED["range"], rel=1e-9)
    assert traj.release.speed == pytest.approx(PYTREBUCHET_CONVERGED["release_speed"], rel=1e-9)
    assert traj.release.angle == pytest.approx(math.pi / 4, abs=1e-10)


def test_pytrebuchet_published_figures_to_the_digits_its_tolerance_supports(pytrebuchet):
    # rtol 1e-5 / atol 1e-6 on a 6 s integration: about five digits are meaningful
    traj = pytrebuchet
    for name in ("lift_off", "release", "landing"):
        assert traj.events[name] == pytest.approx(PYTREBUCHET_PUBLISHED[name], rel=2e-5)
    assert traj.range == pytest.approx(PYTREBUCHET_PUBLISHED["range"], rel=3e-5)
    assert abs(traj.range - PYTREBUCHET_PUBLISHED["range"]) > 1e-4  # theirs is not converged


@pytest.mark.parametrize("degrees", [35, 45, 55])
def test_virtual_trebuchet_matches_its_converged_physics(degrees):
    problem = launchopt.load(VIRTUAL).with_parameters({"release_angle": math.radians(degrees)})
    traj = problem.simulate()
    distance, release, landing = VIRTUAL_CONVERGED[degrees]
    assert traj.range == pytest.approx(distance, rel=1e-8)
    assert traj.events["release"] == pytest.approx(release, rel=1e-8)
    assert traj.events["landing"] == pytest.approx(landing, rel=1e-8)
    if degrees == 45:  # its saved figure, to about four digits (coarse steps and event location)
        assert traj.range == pytest.approx(VIRTUAL_PUBLISHED, rel=3e-4)


def _finite_difference_acceleration(phase, point: str) -> tuple[np.ndarray, np.ndarray]:
    """Interior times and the second central difference of a point's path."""
    t, r = phase.t, phase.points[point]
    k = np.arange(1, len(t) - 1)
    h1, h2 = t[k] - t[k - 1], t[k + 1] - t[k]
    a = 2 * (h1[:, None] * r[k + 1] - (h1 + h2)[:, None] * r[k] + h2[:, None] * r[k - 1]) / \
        (h1 * h2 * (h1 + h2))[:, None]
    return k, a


def test_normal_force_and_tension_balance_the_projectile(pytrebuchet):
    """Newton's law on the projectile, from its path alone: m a = m g + N y_hat - T e, with
    e the unit vector from the arm's tip to the projectile; N and T are the phase's outputs
    (the multiplier of the ground contact and the sling's tension)."""
    m2 = 4.0
    for name in ("ground", "sling"):
        phase = pytrebuchet.phase(name)
        k, a = _finite_difference_acceleration(phase, "projectile")
        keep = (phase.t[k] - phase.t[0] > 0.02) & (phase.t[-1] - phase.t[k] > 0.02)
        k, a = k[keep], a[keep]
        e = phase.points["projectile"][k] - phase.points["long_end"][k]
        e /= np.linalg.norm(e, axis=1)[:, None]
        T = phase.forces["sling_tension"][k]
        N = phase.forces["normal_force"][k] if name == "ground" else 0.0
        force = np.column_stack([-T * e[:, 0], -m2 * G + N - T * e[:, 1]])
        scale = np.max(np.abs(force))
        assert np.max(np.abs(m2 * a - force)) < 1e-3 * scale, name


def test_ground_phase_starts_with_the_projectile_weight_and_ends_at_lift_off(pytrebuchet):
    ground = pytrebuchet.phase("ground")
    # at rest, the sling flat on the ground: it pulls horizontally, the ground carries the weight
    assert ground.forces["normal_force"][0] == pytest.approx(4.0 * G, rel=1e-12)
    assert ground.forces["normal_force"][-1] == pytest.approx(0.0, abs=1e-8)
    assert np.all(ground.forces["normal_force"][:-1] > 0)
    assert np.max(np.abs(ground.points["projectile"][:, 1])) < 1e-9  # held on y = 0
    # the sling's least tension on the ground: pytrebuchet reports 45.8473814131 N
    assert np.min(ground.forces["sling_tension"]) == pytest.approx(45.8473814131, rel=1e-6)


def test_energy_is_conserved_through_the_constrained_phases(pytrebuchet):
    """The frictionless ground does no work (its force is normal to the motion): the
    mechanical energy of the machine stays constant over the ground and sling phases."""
    e0 = pytrebuchet.phase("ground").energy[0]
    for name in ("ground", "sling"):
        energy = pytrebuchet.phase(name).energy
        assert np.max(np.abs(energy - e0)) < 1e-8 * max(1.0, np.max(np.abs(pytrebuchet.phase(name).kinetic)))


def test_machine_declared_in_a_file_throws_as_the_builtin(pytrebuchet):
    traj = launchopt.load(PEERS / "pytrebuchet_hcw_custom.yaml").simulate()
    for name in ("lift_off", "release", "landing"):
        assert traj.events[name] == pytest.approx(pytrebuchet.events[name], rel=1e-10)
    assert traj.range == pytest.approx(pytrebuchet.range, rel=1e-10)
    np.testing.assert_allclose(traj.phase("ground").forces["normal_force"][:50],
                               pytrebuchet.phase("ground").forces["normal_force"][:50], rtol=1e-8, atol=1e-8)


def test_release_at_the_event_time_is_the_same_throw(pytrebuchet, tmp_path):
    text = PYTREBUCHET.read_text() + f"launch: {{release: {{time: {pytrebuchet.events['release']!r}}}}}\n"
    path = tmp_path / "by_time.yaml"
    path.write_text(text)
    traj = launchopt.load(path).simulate()
    assert traj.range == pytest.approx(pytrebuchet.range, rel=1e-9)
    assert traj.release.angle == pytest.approx(math.pi / 4, abs=1e-9)


def test_release_angle_never_reached_names_the_event_and_phase(capsys):
    code, out, err = run_cli(capsys, "simulate", PYTREBUCHET, "--set", "release_angle=95*pi/180")
    assert code == 4
    assert "release" in err and "sling" in err
    assert "Traceback" not in err


def test_initial_state_off_the_ground_contact_is_bad_input(tmp_path, capsys):
    text = (PEERS / "pytrebuchet_hcw_custom.yaml").read_text().replace(
        "initial: {u: asin(h/l2) - pi/2, v: pi/2 - asin(h/l2), w: asin(h/l2)}",
        "initial: {u: asin(h/l2) - pi/2 + 0.1, v: pi/2 - asin(h/l2), w: asin(h/l2)}")
    path = tmp_path / "off.yaml"
    path.write_text(text)
    code, _, err = run_cli(capsys, "simulate", path)
    assert code == 2
    assert "normal_force" in err and "Traceback" not in err


def test_contact_on_an_unknown_point_is_bad_input(tmp_path, capsys):
    text = (PEERS / "pytrebuchet_hcw_custom.yaml").read_text().replace(
        "contacts: {normal_force: {point: projectile, curve: y}}",
        "contacts: {normal_force: {point: stone, curve: y}}")
    path = tmp_path / "unknown.yaml"
    path.write_text(text)
    code, _, err = run_cli(capsys, "simulate", path)
    assert code == 2
    assert "stone" in err and "Traceback" not in err


def _linear_drag_landing(x0, y0, vx0, vy0, K, m, wind):
    """The closed form of a point under F = -K (v - w) and gravity, landing where y = y0 on
    the way down (bisection on the closed form, independent of launchopt)."""
    tau = m / K

    def y(t):
        return y0 + (vy0 + G * tau) * tau * (1 - math.exp(-t / tau)) - G * tau * t

    lo, hi = 1e-6, 1.0
    while y(hi) > y0:
        lo, hi = hi, 2 * hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if y(mid) > y0 else (lo, mid)
    t = 0.5 * (lo + hi)
    return t, x0 + wind * t + (vx0 - wind) * tau * (1 - math.exp(-t / tau))


@pytest.mark.parametrize("wind", [-6.0, 0.0, 4.0])
def test_wind_shifts_a_linear_drag_flight_as_the_closed_form(wind):
    m, K, V0, angle = 50.0, 5.0, 24.0, 1.2
    throw = Throw(models.get("point_mass"), {"m": m},
                  {"DX": V0 * math.cos(angle), "DY": V0 * math.sin(angle)}, drag=Drag(K=K, wind=wind))
    traj = simulate(throw, TIGHT)
    t, x = _linear_drag_landing(0.0, 0.0, V0 * math.cos(angle), V0 * math.sin(angle), K, m, wind)
    assert traj.flight_time == pytest.approx(t, rel=1e-9)
    assert traj.range == pytest.approx(x, rel=1e-9)


def test_wind_enters_quadratic_drag_relative_to_the_air(tmp_path):
    """With a constant Cd a tail wind carries the projectile further and a head wind less far,
    and the launch does not feel the air. (With pytrebuchet's Clift-Grace-Weber Cd a 5 m/s
    tail wind shortens the throw: the slower relative flow falls below the drag crisis, Re
    about 6e5 for this 0.35 m sphere, and Cd rises from about 0.1 to about 0.5.)"""
    text = PYTREBUCHET.read_text().replace("Cd: clift_grace_weber(Re)", "Cd: 0.47")
    path = tmp_path / "constant_cd.yaml"
    path.write_text(text)
    problem = launchopt.load(path)
    calm, tail, head = (problem.with_parameters({"wind": w}).simulate() for w in (0.0, 5.0, -5.0))
    assert tail.events["release"] == calm.events["release"] == head.events["release"]
    assert head.range < calm.range < tail.range
    cgw = launchopt.load(PYTREBUCHET)
    assert cgw.with_parameters({"wind": 5.0}).simulate().range < cgw.simulate().range  # the drag crisis


def test_payload_below_the_ground_in_the_launch_is_a_warning(tmp_path, capsys):
    # the machine of the issue: pytrebuchet's trebuchet from rest without its ground phase
    text = (PEERS / "pytrebuchet_hcw_custom.yaml").read_text()
    start = text.index("    phases:")
    end = text.index("    release: angle")
    path = tmp_path / "no_ground.yaml"
    path.write_text(text[:start] + text[end:])
    code, out, _ = run_cli(capsys, "simulate", path)
    assert code == 0
    assert "below the ground" in out


def test_simulate_json_has_events_and_force_histories(tmp_path, capsys):
    path = tmp_path / "hcw.json"
    code, _, _ = run_cli(capsys, "simulate", PYTREBUCHET, "--json", path)
    assert code == 0
    data = json.loads(path.read_text())
    assert set(data["events"]) == {"lift_off", "release", "landing"}
    phases = {p["name"]: p for p in data["phases"]}
    assert set(phases["ground"]["forces"]) == {"normal_force", "sling_tension"}
    assert set(phases["sling"]["forces"]) == {"sling_tension"}
    for p in phases.values():
        for values in p["forces"].values():
            assert len(values) == len(p["t"])


# -- the design problems of pytrebuchet's optimizer -----------------------------------------

DESIGN = PEERS / "pytrebuchet_hcw_design.yaml"
TAUT = PEERS / "pytrebuchet_hcw_design_taut.yaml"


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """Each design file solved once through the command line, with its --json."""
    out = {}
    for path in (DESIGN, TAUT):
        target = tmp_path_factory.mktemp("design") / f"{path.stem}.json"
        code = launchopt.cli.main(["solve", str(path), "--json", str(target)])
        out[path.stem] = (code, json.loads(target.read_text()))
    return out


@pytest.mark.parametrize("path", [DESIGN, TAUT], ids=["free", "taut"])
def test_design_files_reach_their_global_optima(path, solved):
    """The expect blocks hold the independent global search's optima (a grid over the three
    variables and Nelder-Mead polishes beside pytrebuchet's physics), not launchopt's own."""
    from launchopt.checking import found_value

    code, data = solved[path.stem]
    assert code == 0 and data["status"] == "optimal"
    solution = launchopt.optimize.Solution.from_dict(data)
    (case,) = launchopt.load(path).expect
    for name, expected in case.values.items():
        assert expected.holds(found_value(solution, name)), (name, found_value(solution, name), expected.value)


def test_a_warm_start_does_not_keep_the_design_on_a_peak_that_fell_behind():
    """Swept over its arm's mass, the HCW design's best peak changes: at 8 kg it lies at
    f = 0.64, at 10 kg at the file's pinned optimum (f = 0.59, from the independent global
    search), where the peak at f = 0.64 has fallen to 161.078 (where pytrebuchet's L-BFGS-B
    also stops). A warm start from the 8 kg optimum follows its own peak; the global search
    runs beside it, and the 10 kg solve reaches the pinned optimum (a sweep once reported
    161.078 there, 'optimal')."""
    from launchopt.checking import found_value

    problem = launchopt.load(DESIGN)
    light = problem.with_parameters({"arm_mass": "8"}).solve(trajectory=False, sensitivities=False)
    assert light.status == "optimal" and light.variables["f"] > 0.62, light.variables
    sol = problem.solve(warm=light, trajectory=False, sensitivities=False)
    assert sol.status == "optimal", sol.message
    (case,) = problem.expect
    for name, expected in case.values.items():
        assert expected.holds(found_value(sol, name)), (name, found_value(sol, name), expected.value)


def test_the_taut_optimum_has_sensitivities_that_match_re_solves():
    """The taut HCW's NLP splits the sling phase at its tension's dip: its sensitivities are
    those of that NLP (the split kept with the optimum; rebuilt without it, the KKT system did
    not fit the optimum's variables and the sensitivities were missing). d z* / d arm_mass
    against (z*(m + h) - z*(m - h)) / 2h, re-solved warm at tol 1e-12 on the same mesh."""
    problem = launchopt.load(TAUT)
    sol = problem.solve()
    assert sol.status == "optimal" and sol.warm["dips"], sol.message
    derivatives = sol.sensitivities["parameters"]
    mesh = {k: int(v) for k, v in sol.warm["mesh"].items()}
    m, h = problem.named_values()["arm_mass"], 1e-3
    moved = [problem.with_parameters({"arm_mass": repr(m + side * h)}).solve(
        warm=sol, trajectory=False, sensitivities=False, tol=1e-12, **mesh) for side in (1, -1)]
    assert all(other.status == "optimal" for other in moved), [other.message for other in moved]
    for var in problem.design.names:
        fd = (moved[0].variables[var] - moved[1].variables[var]) / (2 * h)
        assert abs(derivatives[var]["arm_mass"] - fd) <= 1e-5 * abs(fd), (var, derivatives[var]["arm_mass"], fd)


def test_solve_json_reports_lift_off_and_the_least_sling_tension(solved):
    for stem in ("pytrebuchet_hcw_design", "pytrebuchet_hcw_design_taut"):
        q = solved[stem][1]["quantities"]
        assert 0 < q["lift_off_time"] < q["release_time"]
        assert math.isfinite(q["min_sling_tension"])
    # the free optimum would need a sling that pushes; the taut one just stays taut
    assert solved["pytrebuchet_hcw_design"][1]["quantities"]["min_sling_tension"] < -100
    assert solved["pytrebuchet_hcw_design_taut"][1]["quantities"]["min_sling_tension"] > -1e-3


def test_taut_optimum_keeps_the_sling_taut_in_a_dense_independent_simulation(solved):
    """Re-simulated at 0.1 ms output (ten times the verification's grid) with RK4 at a fixed
    1e-5 step, an integrator the solve never used: the tension stays >= 0 to within 1e-7 of
    its size through the sling phase, and its dip is sharp and in the whip before release."""
    from launchopt import IntegratorOptions

    data = solved["pytrebuchet_hcw_design_taut"][1]
    traj = launchopt.load(TAUT).simulate(data["variables"], IntegratorOptions(method="rk", step=1e-5,
                                                                                output_step=1e-4))
    sling = traj.phase("sling")
    tension = sling.forces["sling_tension"]
    assert np.min(tension) > -1e-7 * np.max(np.abs(tension))
    k = int(np.argmin(tension))
    assert 0 < k < len(tension) - 1 and sling.t[-1] - sling.t[k] < 0.5
    assert traj.range == pytest.approx(data["quantities"]["range"], rel=1e-8)


def test_a_start_holds_the_dip_of_its_simulation_exactly_from_the_first_solve():
    """At the taut HCW design's pinned optimum, simulated, the least sling tension lies inside
    the sling phase (in the whip, not at either end): a start there splits the sling phase
    and holds the tension's minimum exactly from the first solve, the split starting at the
    simulated dip. At the file's guess the least tension is at the phase's start: no split.
    A ceiling on a closed-form flight is exact already: the dumbbell's NLP is not split."""
    from launchopt.optimize import context, search

    problem = launchopt.load(TAUT)
    dp = problem.design_problem()
    ctx = context.Context(dp, dp.options)
    names = [ph.name for ph in dp.definition.phases]
    (case,) = problem.expect
    optimum = np.array([case.values[n].value for n in dp.design.names])
    for z, interior in ((optimum, True), (dp.guess, False)):
        sling = problem.simulate(dict(zip(dp.design.names, z)), TIGHT).phase("sling")
        k = int(np.argmin(sling.forces["sling_tension"]))
        assert (0 < k < len(sling.t) - 1) == interior  # by an independent simulation
        nlp, w0 = search.start_nlp(ctx, z)
        assert nlp.dips == (((0, names.index("sling")),) if interior else ())
        if interior:
            sigma = w0[nlp.nz + nlp.nD]  # the split, in the sling phase's normalized time
            at = sling.t[0] + sigma * (sling.t[-1] - sling.t[0])
            assert abs(at - sling.t[k]) < (sling.t[-1] - sling.t[0]) / 100, (at, sling.t[k])
            assert search.start_nlp(ctx, z, dips=False)[0].dips == ()

    text = (PROBLEMS / "dumbbell_min_pulse.yaml").read_text().split("expect:")[0]
    ceiling = launchopt.loads(text.replace("revolutions >= turns]", "revolutions >= turns, {path: height <= 12}]"))
    cp = ceiling.design_problem()
    assert cp.design.path_constraints
    nlp, _ = search.start_nlp(context.Context(cp, cp.options), cp.guess)
    assert nlp.dips == () and not nlp.graph.transcribed


def test_a_polish_ends_each_launch_phase_at_the_first_crossing_of_its_event():
    """An event is only a boundary condition in the NLP: from this start (a climbed top of the
    HCW design, its release bracket, the durations of its simulation), an unboxed IPOPT once
    kept the ball on the ground through its lift-off (2.89 s instead of 1.78 s), a throw of
    191.7 that no simulation makes. Each launch phase's duration now stays near the start's
    first crossing: the polished design's phases last what its CVODES simulation's last, and
    its range is the simulation's."""
    from launchopt.optimize import context
    from launchopt.optimize import designer as d

    problem = launchopt.load(PEERS / "pytrebuchet_hcw_design.yaml")
    dp = problem.design_problem()
    ctx = context.Context(dp, dp.options)
    z = np.array([0.5864659690856937, 5.376506299442724, 0.678078981732265])
    box = (np.array([-np.inf, -np.inf, 0.6702807020956946]), np.array([np.inf, np.inf, 0.6858772613688354]))
    branch, durations, runs = ctx.guess_run(z)
    nlp = ctx.nlp(branch)
    run = d._polish(ctx, nlp, ctx.start_w(nlp, z, durations, runs), "top 1", box, follow=2)
    assert run.success, run.status
    traj = problem.simulate(dict(zip(dp.design.names, run.z)), TIGHT)
    simulated = np.array([ph.t[-1] - ph.t[0] for ph in traj.phases])
    assert np.allclose(run.durations, simulated, rtol=1e-6), (run.durations, simulated)
    assert abs(run.objective - traj.range) < 1e-6 * traj.range, (run.objective, traj.range)
