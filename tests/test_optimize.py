"""Optimal design: closed forms, agreement of transcriptions, verification, local optimality,
out-of-reach targets, warm starts and NLP reuse.

Expected values come from physics or from independent routes (closed forms, brute-force
scans through the simulator, a different transcription), never from the optimizer itself.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import launchopt
from conftest import PROBLEMS, G
from launchopt import flight
from launchopt.optimize import Solution, design_nlp
from launchopt.optimize.spec import SolverOptions


def load(name: str, **overrides) -> launchopt.Problem:
    return launchopt.load(PROBLEMS / f"{name}.yaml", overrides or None)


def rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


# -- closed forms ---------------------------------------------------------------------------

DUMBBELL_K0 = """
model: {name: dumbbell, params: {h: 5, m1: 25, m2: 25}, initial: {x: 0, y: 0, w: pi/2}}
parameters: {target: 40}
launch: {pulses: impulse}
flight: {drag: {law: none}}
design:
  variables:
    J1: {lower: 0, upper: 5000, guess: 400}
    J2: {lower: 0, upper: 5000, guess: 900}
  minimize: J1**2 + J2**2
  subject_to: [range == target, revolutions >= 0.2]
"""


@pytest.mark.parametrize("target", [20.0, 40.0, 75.0])
def test_drag_free_min_impulses_match_the_closed_form(target):
    """K = 0, spin constraint inactive: the centre of mass leaves with (J1, J2) / M, so range =
    2 J1 J2 / (M^2 g); minimizing J1^2 + J2^2 on that hyperbola gives J1 = J2 = M sqrt(R g / 2)."""
    sol = launchopt.loads(DUMBBELL_K0).with_parameters({"target": target}).solve()
    assert sol.status == "optimal", sol.message
    expected = 50.0 * math.sqrt(target * G / 2)
    assert rel(sol.variables["J1"], expected) < 1e-6
    assert rel(sol.variables["J2"], expected) < 1e-6
    assert sol.active == ("range == target",)


POINT_MASS_ANGLE = """
model: {name: point_mass, params: {m: 50}, initial: {X: 0, Y: 0, DX: V0 * cos(theta), DY: V0 * sin(theta)}}
parameters: {V0: 24, K: 5}
flight: {drag: {law: linear, K: K}}
design:
  variables:
    theta: {lower: 0.1, upper: 1.5, guess: 0.6}
  maximize: range
"""


def _closed_form_range(theta: float, V0: float, M: float, K: float) -> float:
    vx, vy = V0 * math.cos(theta), V0 * math.sin(theta)
    T = flight.linear_drag_landing_time(vy, M, K, 0.0, G)
    return float(flight.linear_drag_position(T, 0.0, 0.0, vx, vy, M, K, G)[0])


def _golden_max(f, a: float, b: float, tol: float = 1e-12) -> float:
    phi = (math.sqrt(5) - 1) / 2
    c, d = b - phi * (b - a), a + phi * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tol:
        if fc > fd:
            b, d, fd = d, c, fc
            c = b - phi * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + phi * (b - a)
            fd = f(d)
    return 0.5 * (a + b)


@pytest.mark.parametrize("K", [0.5, 5.0, 20.0])
def test_point_mass_best_angle_matches_the_lambert_w_closed_form(K):
    """Maximize range over the launch angle under linear drag: golden-section search on the
    closed form (eq 14 with the Lambert-W landing time) is the reference."""
    sol = launchopt.loads(POINT_MASS_ANGLE).with_parameters({"K": K}).solve()
    assert sol.status == "optimal", sol.message
    best = _golden_max(lambda t: _closed_form_range(t, 24.0, 50.0, K), 0.1, 1.5)
    assert abs(sol.variables["theta"] - best) < 1e-6
    assert rel(sol.quantities["range"], _closed_form_range(best, 24.0, 50.0, K)) < 1e-9
    assert best < math.pi / 4  # drag lowers the best angle below 45 degrees


# -- shipped problems: transcriptions agree, verification agrees --------------------------

# the defaults write a flight that has a closed form as it: the other transcriptions here
# transcribe the flight too, so that they are an independent route to the same optimum
TRANSCRIPTIONS = {
    "collocation": dict(transcription="collocation", intervals=60, flight="transcribed"),
    "multiple_shooting_rk": dict(intervals=4, flight="transcribed"),
    "cvodes": dict(integrator="cvodes", intervals=2, flight="transcribed"),
    "collocation_exact": dict(transcription="collocation", intervals=60, hessian="exact", flight="transcribed"),
}


def test_a_large_collocation_nlp_differentiated_by_parts_has_the_whole_lagrangians_derivatives():
    """A collocation NLP kept as MX (the HCW's three phases on 20 intervals, and the taut
    design's path constraint and split) gives IPOPT its Jacobian and Hessian part by part,
    each on its own graph: at random points (random multipliers) they equal CasADi's own
    derivatives of the whole constraint vector and Lagrangian."""
    import casadi as ca

    rng = np.random.default_rng(7)
    for stem in ("pytrebuchet_hcw_design", "pytrebuchet_hcw_design_taut"):
        problem = launchopt.load(PROBLEMS / "peers" / f"{stem}.yaml")
        options = SolverOptions(transcription="collocation", intervals=20)
        nlp = design_nlp(problem.design_problem(options), options, dips=((0, 1),) if "taut" in stem else ())
        assert nlp._ipopt_options["expand"] is False
        x, p, f, g = (nlp._nlp[k] for k in ("x", "p", "f", "g"))
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
        whole_jac = ca.Function("J", [x, p], [g, ca.jacobian(g, x)])
        whole_hess = ca.Function("H", [x, p, lam_f, lam_g], [ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), x)[0])])
        for _ in range(2):
            xv, pv = rng.uniform(0.2, 1.0, x.numel()), rng.uniform(0.5, 1.5, p.numel())
            lv = [rng.normal(), rng.normal(size=g.numel())]
            for mine, theirs in ((nlp._ipopt_options["jac_g"](xv, pv), whole_jac(xv, pv)),
                                 ([nlp._ipopt_options["hess_lag"](xv, pv, *lv)], [whole_hess(xv, pv, *lv)])):
                for a, b in zip(mine, theirs):
                    a, b = np.asarray(ca.densify(a)), np.asarray(ca.densify(b))
                    assert np.max(np.abs(a - b)) <= 1e-12 * max(1.0, np.max(np.abs(b))), stem


def test_auto_hessian_is_exact_only_where_every_phase_is_a_closed_form():
    """``hessian: auto``: the dumbbell (its flight its only phase, in closed form) and any
    collocation are solved with the exact Hessian, a trebuchet's shooting (its launch
    transcribed) with L-BFGS; the exact and
    the limited-memory Hessians reach the same optimum."""
    dumbbell = load("dumbbell_min_pulse").design_problem()
    trebuchet = load("vehicle_trebuchet_release").design_problem()
    assert design_nlp(dumbbell)._ipopt_options["ipopt.hessian_approximation"] == "exact"
    assert design_nlp(trebuchet)._ipopt_options["ipopt.hessian_approximation"] == "limited-memory"
    transcribed = dataclasses.replace(dumbbell.options, flight="transcribed")
    assert design_nlp(dumbbell, transcribed)._ipopt_options["ipopt.hessian_approximation"] == "limited-memory"
    collocated = dataclasses.replace(trebuchet.options, transcription="collocation", intervals=10)
    assert design_nlp(trebuchet, collocated)._ipopt_options["ipopt.hessian_approximation"] == "exact"
    # a small collocation NLP is expanded to SX (cheap to build, its Hessian cheaper), a large
    # one kept as MX and differentiated by parts (expanded, the HCW's 160 intervals took 19 s)
    assert design_nlp(trebuchet, collocated)._ipopt_options["expand"] is True
    fine = dataclasses.replace(collocated, intervals=200)
    assert design_nlp(trebuchet, fine)._ipopt_options["expand"] is False
    auto = load("dumbbell_min_pulse").solve(sensitivities=False)
    lbfgs = load("dumbbell_min_pulse").solve(sensitivities=False, hessian="limited-memory")
    assert auto.status == lbfgs.status == "optimal"
    for v in ("J1", "J2"):
        assert rel(auto.variables[v], lbfgs.variables[v]) < 1e-7


@pytest.mark.parametrize("name, settings", [
    ("dumbbell_min_pulse", [{}, {"K": 0}, {"K": 15, "target": 20}, {"K": 2, "target": 60, "turns": 1}]),
    ("dumbbell_min_pulse_paper", [{}, {"K": 10}]),
])
def test_the_sqp_method_and_ipopt_reach_the_same_verified_optimum(name, settings):
    """``nlp_solver: auto`` solves the closed-form dumbbells by CasADi's SQP method first (the
    status says when it did: at the files' own settings), IPOPT when it does not converge
    (its QP stalls at a point far from feasible on the paper dumbbell at K = 10), and reaches
    the optimum IPOPT alone reaches, each verified by its own CVODES re-simulation; the
    trebuchets' transcribed launches stay with IPOPT."""
    assert design_nlp(load(name).design_problem()).sqp_first
    assert not design_nlp(load("vehicle_trebuchet_release").design_problem()).sqp_first
    assert load(name).solve(sensitivities=False).ipopt_status.endswith("(sqpmethod)")
    for overrides in settings:
        problem = load(name).with_parameters(overrides) if overrides else load(name)
        sqp = problem.solve(sensitivities=False)
        ipopt = problem.solve(sensitivities=False, nlp_solver="ipopt")
        assert sqp.status == ipopt.status == "optimal", (overrides, sqp.message, ipopt.message)
        assert "sqpmethod" not in ipopt.ipopt_status
        assert sqp.message.startswith("verified") and ipopt.message.startswith("verified")
        for v in sqp.variables:
            assert rel(sqp.variables[v], ipopt.variables[v]) < 1e-8, (overrides, v)


def test_ipopt_takes_over_where_the_sqp_method_does_not_converge(monkeypatch):
    """An SQP method cut to one iteration cannot converge: IPOPT then solves the same NLP from
    the same start, to the same optimum."""
    from launchopt.optimize import nlp as nlp_module

    problem = load("dumbbell_min_pulse")
    reference = problem.solve(sensitivities=False)
    nlp = design_nlp(problem.design_problem())
    monkeypatch.setattr(nlp_module, "SQP_MAX_ITER", 1)
    monkeypatch.setattr(nlp, "_sqp", None)
    fallback = problem.solve(sensitivities=False)
    assert reference.ipopt_status.endswith("(sqpmethod)")
    assert fallback.status == "optimal" and "sqpmethod" not in fallback.ipopt_status
    for v in reference.variables:
        assert rel(fallback.variables[v], reference.variables[v]) < 1e-8


@pytest.mark.parametrize("name", ["dumbbell_min_pulse", "vehicle_trebuchet_release"])
def test_a_closed_form_flight_adds_no_variables_and_matches_its_transcription(name):
    """With ``flight: exact`` the flight (linear drag, level ground) is its closed form: the
    NLP has no shooting variables or defects for it, and its range and flight time at the
    guess equal those of the transcribed flight on a fine RK4 mesh and of CVODES."""
    problem = load(name)
    dp = problem.design_problem()
    shot = dataclasses.replace(dp.options, steps=400, intervals=8)  # multiple shooting
    exact, shooting = design_nlp(dp, shot), design_nlp(dp, dataclasses.replace(shot, flight="transcribed"))
    flight_nodes = 7 * dp.definition.phases[-1].nx
    assert shooting.nw - exact.nw == flight_nodes
    if len(dp.definition.phases) == 1:  # the dumbbell: nothing but the design and the flight time
        assert exact.nw == exact.nz + exact.nD
    exact = design_nlp(dp, dataclasses.replace(shot, intervals=1))  # single shooting: a throw of (z, D)
    fine = design_nlp(dp, dataclasses.replace(shot, intervals=1, flight="transcribed"))
    z = np.clip(dp.guess, dp.lower, dp.upper)
    traj = problem.simulate(dict(zip(dp.design.names, z)), launchopt.IntegratorOptions(rtol=1e-12, atol=1e-12))
    from launchopt.optimize.context import Context, setting_of

    ctx = Context(dp, dp.options)
    _, durations, runs = ctx.guess_run(z)  # the closed-form landing, with no flight integration
    assert rel(durations[-1], traj.flight_time) < 1e-7  # (the launch integrated to 1e-9)
    setting = setting_of(dp)
    for nlp, tol in ((exact, 1e-6), (fine, 1e-6)):
        w = nlp.initial_w(setting, z, durations, runs)
        q, _, _ = nlp.evaluate(setting, w)
        assert rel(q["range"], traj.range) < tol, (nlp.options.flight, q["range"], traj.range)


@pytest.mark.parametrize("name, variables, others", [
    ("dumbbell_min_pulse", ("J1", "J2"), ("collocation", "cvodes")),
    ("dumbbell_min_pulse_paper", ("Px", "Py"), ("collocation", "multiple_shooting_rk")),
    ("vehicle_trebuchet_release", ("t_release",), ("collocation",)),
    ("floating_arm_release", ("t_release",), ("collocation",)),
])
def test_transcriptions_reach_the_same_verified_optimum(name, variables, others):
    problem = load(name)
    base = problem.solve()
    assert base.status == "optimal", base.message
    for other in others:
        sol = problem.solve(**TRANSCRIPTIONS[other])  # cold: its own scan and starts
        assert sol.status == "optimal", f"{other}: {sol.message}"
        for v in variables:
            assert rel(sol.variables[v], base.variables[v]) < 1e-6, (other, v, sol.variables[v], base.variables[v])
        assert rel(sol.objective, base.objective) < 1e-7


@pytest.mark.parametrize("name", ["vehicle_trebuchet_release", "floating_arm_release"])
def test_the_release_window_reaches_the_whole_launch_optimum_more_exactly(name):
    """M1's and M2's release problems are solved on the release window (the launch simulated
    by CVODES, the NLP integrating only the last milliseconds to its release time): the same
    optimum as the whole launch on a 300-step RK4 mesh (the single-shooting NLP, and 4-interval
    multiple shooting), its quantities closer to the CVODES re-simulation than that mesh's,
    and the window's NLP at an anchor moved within the bracket gives the same throw."""
    from launchopt.optimize.context import Context, design_nlp, setting_of, windowed
    from launchopt.optimize.verify import VERIFY_INTEGRATOR
    from launchopt.simulate.run import run_phases

    problem = load(name)
    sol = problem.solve(sensitivities=False)
    assert sol.status == "optimal", sol.message
    assert sol.transcription.startswith("release window"), sol.transcription
    dp = problem.design_problem()
    whole = design_nlp(dp)
    assert windowed(dp, whole) and not windowed(dp, design_nlp(dp, dataclasses.replace(dp.options, intervals=4)))
    ctx = Context(dp, dp.options)
    setting = setting_of(dp)
    t = sol.variables["t_release"]
    w = np.concatenate([[t / setting.scales[0], sol.quantities["flight_time"]], np.zeros(whole.n_epigraph)])
    boxed = (np.array([t - 5e-3]), np.array([t + 5e-3]))
    run = ctx.solve(whole, *boxed, w)  # the whole launch, started at the window's optimum
    assert run.success
    assert rel(run.z[0], t) < 1e-6
    assert rel(run.objective, sol.objective) < 1e-7
    shooting = problem.solve(sensitivities=False, **TRANSCRIPTIONS["multiple_shooting_rk"])
    assert rel(shooting.variables["t_release"], t) < 1e-6
    assert sol.max_deviation < 0.1 * shooting.max_deviation  # the window integrates more exactly
    window = design_nlp(dp, window=True)
    for moved in (-4e-3, 4e-3):  # anchored elsewhere in the bracket: the same throw at t
        times, states = run_phases(dp.definition, dp.inputs(np.array([t + moved])), VERIFY_INTEGRATOR, upto=1)[0]
        window.anchor = np.concatenate([[times[-1]], states[-1]])
        q, _, _ = window.evaluate(setting, w)
        assert rel(q["range"], sol.quantities["range"]) < 1e-9, (moved, q["range"], sol.quantities["range"])


@pytest.mark.parametrize("name", ["vehicle_trebuchet_counterweight", "vehicle_trebuchet_design"])
def test_multi_variable_optimum_is_an_optimum_of_the_other_transcriptions(name, design_optimum):
    """Started from the single-shooting optimum, collocation and CVODES shooting stay there
    (their own KKT points coincide), and each is verified by re-simulation."""
    problem, base = design_optimum if name == "vehicle_trebuchet_design" else (load(name), load(name).solve())
    assert base.status == "optimal", base.message
    # (collocation on 60 intervals misses the design's late whip by 3e-5 and its refinement fails
    # there; the counterweight's is checked in collocation)
    design = name == "vehicle_trebuchet_design"
    others = ("cvodes", "multiple_shooting_rk") if design else ("collocation_exact", "cvodes")
    for other in others:
        sol = problem.solve(warm=base, **TRANSCRIPTIONS[other])
        assert sol.status == "optimal", f"{other}: {sol.message}"
        for v, value in base.variables.items():
            assert abs(sol.variables[v] - value) <= 1e-6 * max(abs(value), 1e-3), (other, v)
        assert rel(sol.objective, base.objective) < 1e-7


@pytest.mark.parametrize("name", ["dumbbell_min_pulse", "vehicle_trebuchet_release", "floating_arm_release"])
def test_reported_quantities_are_an_independent_resimulation(name):
    """The solution's quantities are those of a fresh simulation of the optimal design."""
    problem = load(name)
    sol = problem.solve()
    traj = problem.simulate(sol.variables, launchopt.IntegratorOptions(rtol=1e-12, atol=1e-12))
    assert rel(sol.quantities["range"], traj.range) < 1e-9
    assert rel(sol.quantities["flight_time"], traj.flight_time) < 1e-9
    assert sol.max_deviation / max(1.0, abs(traj.range)) < 1e-6
    assert set(sol.verification) >= {"range", "flight_time"}


# -- the optimum is a local optimum in fact -----------------------------------------------


@pytest.mark.parametrize(
    "name, K", [("vehicle_trebuchet_release", 0), ("vehicle_trebuchet_release", 10), ("floating_arm_release", 5)]
)
def test_release_optimum_beats_its_neighbours_and_a_brute_force_scan(name, K):
    problem = load(name, K=K)
    sol = problem.solve()
    t = sol.variables["t_release"]

    def range_at(tr: float) -> float:
        try:
            return problem.simulate({"t_release": tr}).range
        except launchopt.SimulationError:
            return -math.inf

    for dt in (-1e-3, -1e-4, 1e-4, 1e-3):
        assert range_at(t + dt) < sol.quantities["range"]
    grid = np.linspace(0.05, 2.0, 400)  # a brute-force scan over the bounds, independent of the NLP
    assert max(range_at(tr) for tr in grid) <= sol.quantities["range"] + 1e-9


def test_min_pulse_feasible_perturbations_do_not_improve():
    """Move J1 a little, pick J2 so that the range stays on target (secant on the simulator):
    every such feasible neighbour costs more, or breaks the spin requirement."""
    problem = load("dumbbell_min_pulse")
    sol = problem.solve()
    J1, J2 = sol.variables["J1"], sol.variables["J2"]

    def throw(j1, j2):
        return problem.simulate({"J1": j1, "J2": j2})

    for eps in (-2e-3, -5e-4, 5e-4, 2e-3):
        j1 = J1 * (1 + eps)
        a, b = J2 * 0.98, J2 * 1.02
        fa, fb = throw(j1, a).range - 40, throw(j1, b).range - 40
        for _ in range(40):
            c = b - fb * (b - a) / (fb - fa)
            fc = throw(j1, c).range - 40
            a, fa, b, fb = b, fb, c, fc
            if abs(fc) < 1e-10:
                break
        traj = throw(j1, b)
        feasible = traj.revolutions >= 3 - 1e-12
        assert not feasible or j1**2 + b**2 > J1**2 + J2**2


def test_paper_and_impulse_conventions_describe_the_same_throws():
    """J1 = (m1 + m2) Px and J2 = m2 h Py start the same motion (rod horizontal), so the
    paper-convention optimum, mapped to impulses, is a feasible throw of the impulse problem."""
    paper = load("dumbbell_min_pulse_paper").solve()
    impulse = load("dumbbell_min_pulse")
    J1, J2 = 50 * paper.variables["Px"], 25 * 5 * paper.variables["Py"]
    traj = impulse.simulate({"J1": J1, "J2": J2})
    assert rel(traj.range, paper.quantities["range"]) < 1e-9
    assert rel(traj.revolutions, paper.quantities["revolutions"]) < 1e-9
    assert J1**2 + J2**2 >= impulse.solve().objective  # the impulse optimum is no worse


# -- out of reach ------------------------------------------------------------------------


def test_unreachable_range_is_out_of_reach_with_the_best_achievable_value():
    problem = load("dumbbell_min_pulse", target=2000)
    sol = problem.solve()
    assert sol.status == "out_of_reach"
    assert "best achievable" in sol.message
    (rng,) = [c for c in sol.constraints if c.text == "range == target"]
    at_bounds = problem.simulate({"J1": 5000, "J2": 5000}).range
    assert rng.lhs < 2000
    assert rel(rng.lhs, at_bounds) < 1e-4  # the largest range in the box is at the strongest pulses


def test_unreachable_spin_is_out_of_reach():
    """A spin count the bounded pulses cannot reach while landing 40 away."""
    text = (PROBLEMS / "dumbbell_min_pulse.yaml").read_text().replace("upper: 5000", "upper: 1000")
    sol = launchopt.loads(text).with_parameters({"turns": 8}).solve()
    assert sol.status == "out_of_reach", sol.message
    assert "revolutions >= turns" in sol.message


# -- warm starts and NLP reuse -------------------------------------------------------------


def test_warm_start_reuses_the_nlp_and_reaches_the_same_optimum():
    problem = load("dumbbell_min_pulse")
    cold = problem.solve()
    other = problem.with_parameters({"K": 6})
    nlp = design_nlp(problem.design_problem())
    warm = other.solve(warm=cold)
    assert design_nlp(other.design_problem()) is nlp  # one NLP serves every parameter value: nothing rebuilt
    again = other.solve()
    assert warm.status == again.status == "optimal"
    assert rel(warm.variables["J1"], again.variables["J1"]) < 1e-8
    assert warm.variables != cold.variables  # K changed the optimum
    assert problem.solve(warm=cold).iterations <= cold.iterations


def test_an_nlp_is_kept_by_everything_it_depends_on():
    """A copy of a problem with another design, other solver options or another structure of
    the throw gets its own NLP; one with other parameter values shares it."""
    problem = load("dumbbell_min_pulse")
    nlp = design_nlp(problem.design_problem())
    assert design_nlp(problem.with_parameters({"target": 30}).design_problem()) is nlp
    changed = dataclasses.replace(
        problem, design=dataclasses.replace(problem.design, constraints=problem.design.constraints[:1])
    )
    assert design_nlp(changed.design_problem()) is not nlp
    assert design_nlp(problem.design_problem(dataclasses.replace(problem.solver_options, steps=150))) is not nlp
    assert design_nlp(changed.design_problem()).n_user == 1 and nlp.n_user == 2


def test_solution_saves_and_reloads(tmp_path):
    sol = load("dumbbell_min_pulse").solve()
    sol.save(tmp_path / "s.json")
    back = Solution.load(tmp_path / "s.json")
    assert back.variables == sol.variables and back.status == sol.status
    assert back.trajectory.range == sol.trajectory.range
    assert back.constraints == sol.constraints


def test_compiled_nlp_is_cached_on_disk(tmp_path, monkeypatch):
    from launchopt import codegen
    from launchopt.optimize import context

    if codegen.compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("LAUNCHOPT_CACHE", str(tmp_path))
    monkeypatch.setattr(context, "_NLPS", {})  # NLPs built earlier in this process are not this test's
    text = (PROBLEMS / "dumbbell_min_pulse.yaml").read_text()
    first = launchopt.loads(text, name="cache_probe").solve()
    libraries = list(tmp_path.glob("*.so"))
    assert len(libraries) >= 1
    mtimes = {p: p.stat().st_mtime_ns for p in libraries}
    monkeypatch.setattr(context, "_NLPS", {})  # as in a new process: built again, its library loaded
    second = launchopt.loads(text, name="cache_probe").solve()
    assert {p: p.stat().st_mtime_ns for p in tmp_path.glob("*.so")} == mtimes  # loaded, not rebuilt
    assert second.setup_time < first.setup_time
    assert second.variables == first.variables


@pytest.fixture(scope="module")
def design_optimum():
    problem = load("vehicle_trebuchet_design")
    return problem, problem.solve()


def test_a_shooting_objective_of_the_throw_is_a_variable_held_by_one_constraint(design_optimum):
    """In RK shooting the M1 design's range is a variable of its NLP, held to the throw's by
    one constraint (its gradient then comes with the constraints' Jacobian): at the optimum
    that variable is the range over its scale, negated (a maximum), and that constraint's
    multiplier is -1, the objective's own weight in the Lagrangian. An objective of the
    design variables alone (the counterweight's m1) stays the NLP's objective, and so does a
    collocated one (its ends are linear in its variables)."""
    problem, sol = design_optimum
    assert sol.status == "optimal", sol.message
    w, lam_g = np.asarray(sol.warm["w"], float), np.asarray(sol.warm["lam_g"], float)
    assert design_nlp(problem.design_problem()).n_epigraph == 1
    assert rel(w[-1], -sol.quantities["range"] / float(sol.warm["fscale"])) < 1e-8  # the verified range
    assert abs(lam_g[-1] + 1.0) < 1e-8
    assert design_nlp(load("vehicle_trebuchet_counterweight").design_problem()).n_epigraph == 0
    release = load("vehicle_trebuchet_release").design_problem()
    assert design_nlp(release).n_epigraph == 1
    collocated = dataclasses.replace(release.options, transcription="collocation", intervals=10)
    assert design_nlp(release, collocated).n_epigraph == 0


def test_trebuchet_design_is_a_local_optimum_in_fact(design_optimum):
    """M1 design: every feasible move of the reported lengths and release time (within the
    bounds and l1 + l2 <= 6) throws shorter, by direct simulation."""
    problem, sol = design_optimum
    assert sol.status == "optimal", sol.message
    v = dict(sol.variables)
    assert "l1 + l2 <= max_lever" in sol.active
    lb, ub, _ = problem.variable_bounds()
    names = list(problem.design.names)

    def feasible(values):
        z = np.array([values[n] for n in names])
        return np.all(z >= lb) and np.all(z <= ub) and values["l1"] + values["l2"] <= 6 + 1e-9

    moves = []
    for name in names:
        for step in (-1e-3, 1e-3):
            moves.append({name: step})
    moves += [{"l1": -1e-3, "l2": 1e-3}, {"l1": 1e-3, "l2": -1e-3}]  # along the active constraint
    tried = 0
    for move in moves:
        values = {k: v[k] + move.get(k, 0.0) for k in v}
        if not feasible(values):
            continue
        tried += 1
        assert problem.simulate(values).range < sol.quantities["range"], move
    assert tried >= 6


def test_height_limit_makes_the_spin_out_of_reach():
    """Spin and height both come from J2: under a ceiling of 12 the 3 turns cannot be had;
    the best achievable spin is reported and the ceiling holds in the re-simulation, at its
    bound (the closed-form flight's apex is one of the NLP's points)."""
    text = (PROBLEMS / "dumbbell_min_pulse.yaml").read_text().split("expect:")[0]
    text = text.replace("revolutions >= turns]", "revolutions >= turns, max_height <= 12]")
    sol = launchopt.loads(text).solve()
    assert sol.status == "out_of_reach", sol.message
    assert "revolutions >= turns (best achievable" in sol.message
    # the closed-form flight knows its apex: the ceiling is held there exactly, not backed off
    assert 12 - 1e-8 <= sol.quantities["max_height"] <= 12 + 1e-8
    assert sol.quantities["revolutions"] < 3
    ceiling_free = launchopt.loads(text.replace(", max_height <= 12", "")).solve()
    assert ceiling_free.quantities["max_height"] > 12  # the unconstrained optimum flies higher


# -- the shipped minimum-pulse problems against their closed forms (mass-split linear drag) --

M_DB, H_DB, M2_DB, K_DB = 50.0, 5.0, 25.0, 5.0


def _landing(vy: float) -> float:
    return flight.linear_drag_landing_time(vy, M_DB, K_DB, 0.0, G)


def _decay(T: float) -> float:
    """(1 - exp(-k T)) / k: the centre of mass's drift factor and the spin's, k = K / M."""
    k = K_DB / M_DB
    return -math.expm1(-k * T) / k


def _bisect(f, a: float, b: float) -> float:
    fa = f(a)
    for _ in range(200):
        c = 0.5 * (a + b)
        if (f(c) > 0) == (fa > 0):
            a, fa = c, f(c)
        else:
            b = c
    return 0.5 * (a + b)


def test_min_impulses_match_the_closed_form_vertex():
    """With drag split by mass the centre of mass is eq 14's point mass and the spin decays as
    exp(-K t / M): J1 (on load 1, along x) gives vx = J1 / M, J2 (on load 2, up) gives
    vy = J2 / M and w' = J2 / (m2 h). Both constraints are active, so the optimum is the
    vertex: revolutions(J2) = 3 fixes J2, range = 40 then fixes J1."""
    sol = load("dumbbell_min_pulse").solve()
    assert set(sol.active) == {"range == target", "revolutions >= turns"}
    J2 = _bisect(lambda j: j / (M2_DB * H_DB) * _decay(_landing(j / M_DB)) / (2 * math.pi) - 3, 1.0, 5000.0)
    J1 = 40 * M_DB / _decay(_landing(J2 / M_DB))
    assert rel(sol.variables["J1"], J1) < 1e-6 and rel(sol.variables["J2"], J2) < 1e-6


def test_min_paper_pulses_match_the_closed_form():
    """Paper convention: vx = Px, vy = m2 h Py / M, w' = Py. Only the range is active here:
    on range = 40, Px is a closed-form function of Py; golden-section on Px(Py)^2 + Py^2."""
    sol = load("dumbbell_min_pulse_paper").solve()
    assert sol.active == ("range == target",)

    def px(py):
        return 40 / _decay(_landing(M2_DB * H_DB * py / M_DB))

    py = _golden_max(lambda p: -(px(p) ** 2 + p**2), 1.0, 30.0)
    assert rel(sol.variables["Py"], py) < 1e-6 and rel(sol.variables["Px"], px(py)) < 1e-6
    assert py * _decay(_landing(M2_DB * H_DB * py / M_DB)) / (2 * math.pi) > 3  # the spin constraint is slack


# -- time limit ----------------------------------------------------------------------------


def test_a_time_limit_ends_the_design_solve_promptly(capsys):
    """solver.time_limit in the problem file: the M1 design (scans, climbs and IPOPT runs for
    tens of seconds) stops by its deadline and says so; no IPOPT run outlives it by much."""
    import time

    text = (PROBLEMS / "vehicle_trebuchet_design.yaml").read_text()
    text = text.replace("solver: {starts: 24}", "solver: {starts: 24, time_limit: 0.5}")
    problem = launchopt.loads(text)
    assert problem.solver_options.time_limit == 0.5
    t0 = time.perf_counter()
    sol = problem.solve(sensitivities=False)
    elapsed = time.perf_counter() - t0
    assert sol.status == "failed"
    assert sol.message.startswith("time limit of 0.5 s reached"), sol.message
    assert elapsed < 5.0, elapsed  # generous: the solve alone takes far longer
    assert set(sol.variables) == set(problem.design.names)


def test_a_generous_time_limit_changes_nothing():
    problem = load("dumbbell_min_pulse")
    free, timed = problem.solve(sensitivities=False), problem.solve(sensitivities=False, time_limit=600)
    assert timed.status == free.status == "optimal", timed.message
    assert rel(timed.objective, free.objective) < 1e-10
    assert design_nlp(problem.design_problem(problem.solver_options.changed(time_limit=600))) is \
        design_nlp(problem.design_problem())  # the limit bounds the solve, not the NLP


def test_a_collocation_nlp_stops_at_its_deadline_with_the_one_solver_it_built():
    """A transcribed NLP's solver is expensive to build (seconds to minutes in collocation), so
    its deadline is a clock IPOPT consults every iteration, not an option fixed when it is
    built: a run whose deadline has passed stops at once with the wall-time status, the next
    one (a deadline far off) converges, and one solver serves every deadline."""
    import time

    from launchopt.optimize.context import Context
    from launchopt.optimize.nlp import WALL_TIME_STATUS

    problem = load("dumbbell_min_pulse")
    dp = problem.design_problem(problem.solver_options.changed(transcription="collocation", intervals=20,
                                                               flight="transcribed"))
    nlp = design_nlp(dp)
    assert nlp.graph.transcribed
    ctx = Context(dp, dp.options)
    _, durations, runs = ctx.guess_run(dp.guess)
    w0 = ctx.start_w(nlp, dp.guess, durations, runs)
    late = nlp.solve(ctx.setting, ctx.lb, ctx.ub, w0, deadline=time.perf_counter() - 1.0)
    assert late.status == WALL_TIME_STATUS and late.iterations <= 1 and not late.success
    done = nlp.solve(ctx.setting, ctx.lb, ctx.ub, w0, deadline=time.perf_counter() + 600.0)
    assert done.success, done.status
    now = time.perf_counter()
    assert nlp._solver_of("base", deadline=now + 1.0) is nlp._solver_of("base", deadline=now + 600.0)


def test_a_design_scanned_again_in_one_solve_is_the_same_scan():
    """A solve keeps its release scans by design (the other variables: a climb starts at a
    sampled design, a start at a climb's top): the scan at the same lengths with another
    release value, from the cache, equals a fresh one of another solve (the scan sets the
    release itself), and a backoff of the path constraints scans afresh."""
    from launchopt.optimize import context, search

    dp = load("vehicle_trebuchet_design").design_problem()
    r = dp.design.names.index("t_release")
    z = np.array(dp.guess, float)
    ctx = context.Context(dp, dp.options)
    first = search.scan_candidates(ctx, None, z, r, 3)
    other = z.copy()
    other[r] = 0.3
    assert search.scan_candidates(ctx, None, other, r, 3) == first
    assert search.scan_candidates(context.Context(dp, dp.options), None, other, r, 3) == first
    assert len(ctx.scans) == 1
    ctx.back_off(np.zeros(0))
    search.scan_candidates(ctx, None, z, r, 3)
    assert len(ctx.scans) == 2


@pytest.mark.parametrize("value", [0, -1, "soon"])
def test_a_bad_time_limit_is_bad_input(value):
    text = (PROBLEMS / "dumbbell_min_pulse.yaml").read_text() + f"\nsolver: {{time_limit: {value}}}\n"
    with pytest.raises(launchopt.InputError, match=r"solver\.time_limit: expected a (positive )?number"):
        launchopt.loads(text)


# -- runs that stop short of IPOPT's tolerance -----------------------------------------------


def test_a_run_stopped_short_of_tol_near_a_kkt_point_is_verified_and_says_so():
    """An unreachable tol: IPOPT stops at its iteration limit at a KKT point met to ~1e-13. The
    design is verified (optimal) and the message says which tolerance was reached; the design
    is the closed form's (J1 = J2 = M sqrt(R g / 2))."""
    import re

    # (the flight transcribed: its closed form converges in fewer iterations and otherwise)
    sol = launchopt.loads(DUMBBELL_K0).solve(tol=1e-20, max_iter=30, sensitivities=False, flight="transcribed")
    assert sol.status == "optimal", sol.message
    assert sol.ipopt_status == "Maximum_Iterations_Exceeded"
    reached = re.search(r"stopped short of tol 1e-20 \(Maximum_Iterations_Exceeded\) at a point meeting the KKT "
                        r"conditions to ([0-9.e+-]+); verified", sol.message)
    assert reached, sol.message
    assert float(reached.group(1)) <= 1e-6
    expected = 50.0 * math.sqrt(40 * G / 2)
    assert rel(sol.variables["J1"], expected) < 1e-6 and rel(sol.variables["J2"], expected) < 1e-6


def test_a_run_stopped_far_from_a_kkt_point_fails_with_the_tolerance_it_reached():
    import re

    sol = launchopt.loads(DUMBBELL_K0).solve(max_iter=9, sensitivities=False, flight="transcribed")
    assert sol.status == "failed"
    reached = re.search(r"Maximum_Iterations_Exceeded; its last point met the KKT conditions to ([0-9.e+-]+)",
                        sol.message)
    assert reached, sol.message
    assert float(reached.group(1)) > 1e-6


def test_out_of_reach_range_reports_the_longest_range_in_the_bounds():
    """target = 1e4 is far beyond the counterweight trebuchet: the best achievable range is the
    longest throw in the bounds (the global search's), not the elastic NLP's nearest local
    optimum (once 0.37 and 18.4). A brute-force search through the simulator (a grid of release
    times at a few counterweights, golden-section polish of the best cells) is a lower bound
    of that longest range; the reported one must reach it, and be a simulation of its design."""
    from launchopt.errors import LaunchoptError
    from launchopt.simulate import IntegratorOptions

    problem = load("vehicle_trebuchet_counterweight", target=1e4)
    sol = problem.solve(sensitivities=False)
    assert sol.status == "out_of_reach", sol.message
    (rng,) = [c for c in sol.constraints if c.text == "range >= target"]
    assert f"best achievable {rng.lhs:.8g}" in sol.message

    coarse = IntegratorOptions(method="cvodes", rtol=1e-10, atol=1e-10, output_step=1.0)

    def throw(m1: float, t: float) -> float:
        try:
            return problem.simulate({"m1": m1, "t_release": t}, coarse, histories=False).range
        except LaunchoptError:
            return -math.inf

    cells = []  # (range, m1, t, half-width of the cell)
    for m1, step in ((500.0, 0.02), (4250.0, 0.02), (8000.0, 0.005)):
        for t in np.arange(0.05, 2.5 + 1e-9, step):
            cells.append((throw(m1, t), m1, float(t), step))
    best = max(cells)
    for _, m1, t, step in sorted(cells, reverse=True)[:3]:
        top = _golden_max(lambda s, m1=m1: throw(m1, s), max(0.05, t - step), min(2.5, t + step), tol=1e-6)
        best = max(best, (throw(m1, top), m1, top, step))
    assert best[0] > 200  # the heaviest counterweight throws the container about 214 (18.4 was a local optimum)
    assert rng.lhs >= best[0] * (1 - 1e-6), (rng.lhs, best)
    assert sol.variables["m1"] <= 8000.0
    again = problem.simulate(sol.variables, histories=False).range  # the reported value is a throw's
    assert rel(rng.lhs, again) < 1e-8


# -- every transcription with its defaults -------------------------------------------------


@pytest.mark.parametrize("method", [{"transcription": "collocation"}, {"integrator": "cvodes"}],
                         ids=["collocation", "cvodes"])
@pytest.mark.parametrize("name", ["dumbbell_min_pulse", "floating_arm_release", "vehicle_trebuchet_release",
                                  "vehicle_trebuchet_counterweight", "vehicle_trebuchet_design",
                                  "peers/pytrebuchet_hcw_design", "peers/pytrebuchet_hcw_design_taut"])
def test_every_transcription_reaches_the_pinned_optimum_with_its_defaults(name, method):
    """solve(transcription="collocation") and solve(integrator="cvodes") with the intervals
    they take by default (40, 4) reach the file's pinned values (independent searches and
    closed forms) at its own parameters, every design among them. The HCW designs'
    collocation refines to 160 intervals, whose KKT system MUMPS factorized for minutes with
    its own scaling (off in collocation now); the M1 design's 40 intervals put its optimum on
    a lower peak, and the refinement polishes from the global search's start too."""
    from launchopt.checking import found_value

    problem = load(name)
    named = problem.named_values()
    (case,) = [c for c in problem.expect if all(named.get(k) == v for k, v in c.overrides.items())][:1]
    sol = problem.solve(sensitivities=False, **method)
    assert sol.status == "optimal", sol.message
    for key, expected in case.values.items():
        assert expected.holds(found_value(sol, key)), (key, found_value(sol, key), expected.value)
