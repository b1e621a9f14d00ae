"""Hardening of the numeric core (issue 11): a bounded integration per phase, Ctrl-C as an
interrupt, custom names CasADi would refuse, and short echoes of long values."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest

import launchopt
from conftest import PAPER, ROOT, run_cli


class _Hung(BaseException):
    """Raised by the alarm in a case that runs too long (not an Exception: main must not catch it)."""


@pytest.fixture
def bounded():
    """Fail (instead of hanging the suite) when a case runs for more than 30 s."""

    def alarm(signum, frame):
        raise _Hung

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(30)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


def with_solver(tmp_path, base, solver: str):
    path = tmp_path / base.name
    path.write_text(base.read_text() + f"solver: {solver}\n")
    return path


# -- 1. the integration of a phase is bounded -------------------------------------------------

@pytest.mark.parametrize(
    "base, sets, phase",
    [
        ("pendulum_dumbbell.yaml", ["Dw=160000"], "flight"),  # 50000 turns of the rod in flight
        ("pendulum_dumbbell_fig14.yaml", ["Dv=1e12", "K=0"], "flight"),
        ("pendulum_dumbbell_fig12.yaml", ["Dw=1e6", "K=0"], "flight"),
        ("vehicle_trebuchet.yaml", ["l2=0", "t_release=6.2"], "launch"),
        ("dumbbell_example2_swapped.yaml", ["Px=12345678901234567890"], "flight"),
    ],
)
def test_rates_too_high_for_the_tolerances_end_promptly_naming_the_phase(base, sets, phase, capsys, bounded):
    argv = ["simulate", PAPER / base]
    for s in sets:
        argv += ["--set", s]
    code, _, err = run_cli(capsys, *argv)
    assert code == 4, err
    assert err.count("\n") == 1, err
    assert f"the integration of phase {phase!r} needs more than" in err and "rtol 1e-12" in err, err
    assert "solver.max_steps" in err, err


def test_the_step_budget_counts_the_steps_of_a_phase(tmp_path, capsys):
    """RK4 takes duration / step steps: a flight of about 3.26 s at a step of 1e-3 needs more than 3000."""
    reference = launchopt.load(PAPER / "pendulum_dumbbell.yaml").simulate()
    assert 3.0 < reference.flight_time < 3.5
    short = with_solver(tmp_path, PAPER / "pendulum_dumbbell.yaml", "{integrator: rk, step: 0.001, max_steps: 3000}")
    code, _, err = run_cli(capsys, "simulate", short)
    assert code == 4 and "the integration of phase 'flight' needs more than 3000 steps" in err, err
    enough = with_solver(tmp_path, PAPER / "pendulum_dumbbell.yaml", "{integrator: rk, step: 0.001, max_steps: 10000}")
    rk = launchopt.load(enough).simulate()
    assert rk.range == pytest.approx(reference.range, rel=1e-9)  # RK4 at 1e-3 against CVODES


def test_a_budget_that_is_not_reached_changes_nothing(tmp_path):
    """The limits on a CVODES call only stop it: a throw within them is integrated the same."""
    base = PAPER / "pendulum_dumbbell_fig12.yaml"
    wide = launchopt.load(with_solver(tmp_path, base, "{max_steps: 100000000}")).simulate()
    tight = launchopt.load(with_solver(tmp_path, base, "{max_steps: 20000}")).simulate()
    assert tight.range == wide.range and tight.flight_time == wide.flight_time


@pytest.mark.parametrize("value, pattern", [("0", "max_steps must be an integer from 100"),
                                            ("1.5", "max_steps: expected a whole number, got"),
                                            ("1e12", "max_steps: expected a whole number, got"),
                                            ("1000000000000", "max_steps must be an integer from 100 to")])
def test_bad_step_budgets_are_bad_input(value, pattern, tmp_path, capsys):
    path = with_solver(tmp_path, PAPER / "dumbbell.yaml", f"{{max_steps: {value}}}")
    code, _, err = run_cli(capsys, "simulate", path)
    assert code == 2 and err.count("\n") == 1 and pattern in err and "solver" in err, err


# -- 2. Ctrl-C -------------------------------------------------------------------------------

def _interrupted_run(argv: list[str], after: float) -> tuple[int, str]:
    """Run ``launchopt ARGV`` in a subprocess, send it SIGINT ``after`` s after it has imported
    launchopt, and return its exit code and stderr."""
    script = "from launchopt.cli import entry; print('ready', flush=True); entry()"  # the console script's way
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    proc = subprocess.Popen([sys.executable, "-c", script, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=env, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(after)
        assert proc.poll() is None, "ended before the interrupt"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, err


def test_ctrl_c_during_a_long_simulation_is_an_interrupt(tmp_path):
    """A spin of 1600 rad/s with a budget of 1e8 steps integrates for many seconds."""
    path = with_solver(tmp_path, PAPER / "pendulum_dumbbell.yaml", "{max_steps: 100000000}")
    code, err = _interrupted_run(["simulate", str(path), "--set", "Dw=1600"], after=3.0)
    assert code == 130 and err == "launchopt: interrupted\n", (code, err)


def test_ctrl_c_during_a_solve_is_an_interrupt(tmp_path):
    """Wherever it lands (the release scan's CVODES, IPOPT, a verification), CasADi must not turn it
    into a failure, an internal error or a finished solve."""
    path = with_solver(tmp_path, ROOT / "problems" / "vehicle_trebuchet_counterweight.yaml",
                       "{starts: 1000, jit: false}")  # many starts: it runs for minutes
    code, err = _interrupted_run(["solve", str(path)], after=6.0)
    assert code == 130 and err.endswith("\nlaunchopt: interrupted\n") and "failed" not in err, (code, err)


def test_an_interrupt_that_came_through_is_not_raised_again():
    from launchopt import interrupts

    def raise_one():
        with interrupts.noted():
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        raise_one()
    assert not interrupts.pending()
    interrupts.check()  # nothing to raise


# -- 3. custom mechanism names ----------------------------------------------------------------

CUSTOM = PAPER / "pendulum_dumbbell_paper_potential.yaml"


def with_custom_name(tmp_path, name: str):
    path = tmp_path / "named.yaml"
    text = CUSTOM.read_text()
    assert "name: paper_pendulum_dumbbell\n" in text
    path.write_text(text.replace("name: paper_pendulum_dumbbell\n", f"name: {json.dumps(name)}\n", 1))
    return path


@pytest.mark.parametrize("name", ["my model", "(paper_pendulum_dumbbell)*-1", "a__b", "_a", "a_", "9a",
                                  "\u00e9t\u00e9"])
def test_custom_mechanism_names_casadi_refuses_are_bad_input(name, tmp_path, capsys):
    code, _, err = run_cli(capsys, "simulate", with_custom_name(tmp_path, name))
    assert code == 2 and err.count("\n") == 1, err
    assert "model.custom.name" in err and "not a valid mechanism name" in err and "single underscores" in err, err


def test_a_custom_mechanism_name_of_letters_digits_and_underscores_works(tmp_path):
    renamed = launchopt.load(with_custom_name(tmp_path, "My_pendulum_2")).simulate()
    assert renamed.model == "My_pendulum_2"
    assert renamed.range == launchopt.load(CUSTOM).simulate().range


# -- 4. long values are echoed short ----------------------------------------------------------

LONG = 5000


def _message(call) -> str:
    with pytest.raises(launchopt.ProblemError) as info:
        call()
    return str(info.value)


def _replace_once(path, old: str, new: str) -> str:
    text = path.read_text()
    assert old in text, old
    return text.replace(old, new, 1)


DUMBBELL = PAPER / "dumbbell.yaml"


@pytest.mark.parametrize(
    "what, make",
    [
        ("a parameter key that is no name",  # '? key' with ': value' below: YAML's long keys
         lambda: _replace_once(DUMBBELL, "  h: 5\n", f"  h: 5\n  ? '1{'a' * LONG}'\n  : 5\n")),
        ("an unknown model", lambda: _replace_once(DUMBBELL, "name: dumbbell", f"name: m{'z' * LONG}")),
        ("an unknown preset",
         lambda: _replace_once(DUMBBELL, "name: dumbbell", f"name: dumbbell\n  preset: {'p' * LONG}")),
        ("an unknown model parameter",
         lambda: _replace_once(DUMBBELL, "name: dumbbell", f"name: dumbbell\n  params:\n    ? {'q' * LONG}\n    : 1")),
        ("a value that is not a number",
         lambda: _replace_once(DUMBBELL, "  h: 5\n", f"  h: 5\n  nan_value: 1e308*10 - 1e308*10 + 0.{'0' * 1900}1\n")),
        ("a bad custom coordinate", lambda: _replace_once(CUSTOM, "coordinates: [u, v, w]",
                                                          f"coordinates: [u, v, '1{'w' * LONG}']")),
        ("a bad custom name", lambda: _replace_once(CUSTOM, "name: paper_pendulum_dumbbell", f"name: {'a b' * LONG}")),
    ],
)
def test_long_values_in_problem_files_are_echoed_short(what, make):
    text = make()
    message = _message(lambda: launchopt.loads(text).simulate())
    assert len(message) < 600 and "..." in message, (what, len(message), message[:300])


@pytest.mark.parametrize("overrides", [{"k" * LONG: 1}, {"K": "b" * 1500}])
def test_long_overrides_are_echoed_short(overrides):
    problem = launchopt.load(DUMBBELL)
    message = _message(lambda: problem.with_parameters(overrides))
    assert len(message) < 600 and "..." in message, (len(message), message[:300])


@pytest.mark.parametrize("width", [1e-4, 1e-7])
def test_a_narrow_release_window_is_scanned_without_sizing_the_run_by_it(width, bounded):
    """A release window far narrower than the launch ([1, 1 + width] for M2, whose best release
    at K = 5 is 1.1466) once sized the scan's run by the window (1e-7: 74.5 GiB asked for). Now
    the run is bounded and the window read between its samples: the optimum is the window's
    upper end (the range still rises there), as a simulation at both ends confirms."""
    from conftest import PROBLEMS

    text = (PROBLEMS / "floating_arm_release.yaml").read_text()
    old = "t_release: {lower: 0.05, upper: 2.0}"
    assert old in text
    upper = 1.0 + width
    problem = launchopt.loads(text.replace(old, f"t_release: {{lower: 1.0, upper: {upper!r}}}"))
    sol = problem.solve(trajectory=False, sensitivities=False)
    assert sol.optimal, sol.message
    assert sol.variables["t_release"] == pytest.approx(upper, abs=1e-9)
    at_upper = problem.simulate({"t_release": upper}).range
    assert sol.quantities["range"] == pytest.approx(at_upper, rel=1e-9)
    assert at_upper > problem.simulate({"t_release": 1.0}).range


@pytest.mark.parametrize("key, value", [("intervals", 1_000_000), ("steps", 10**7), ("starts", 5000),
                                        ("scan", 10**7), ("max_iter", 10**9), ("refinements", 50)])
def test_solver_sizes_beyond_their_limits_are_bad_input(key, value, tmp_path, capsys):
    """`solver: {intervals: 1000000}` ran past 90 s: every size the solver block sets is bounded
    before anything is built, in one line naming the key and the limit."""
    from conftest import PROBLEMS
    from launchopt.optimize.spec import SOLVER_LIMITS

    path = with_solver(tmp_path, PROBLEMS / "dumbbell_min_pulse.yaml", f"{{{key}: {value}}}")
    code, _, err = run_cli(capsys, "solve", path)
    assert code == 2 and f"solver.{key}" in err and f"at most {SOLVER_LIMITS[key]}" in err, err
    assert len(err.strip().splitlines()) == 1


def test_refined_meshes_stop_at_the_limits():
    from launchopt.optimize.spec import SOLVER_LIMITS, SolverOptions

    with pytest.raises(ValueError, match="intervals must be at most"):
        SolverOptions(intervals=SOLVER_LIMITS["intervals"] + 1)
    assert SolverOptions(steps=90_000).refined(4).steps == SOLVER_LIMITS["steps"]
    assert SolverOptions(transcription="collocation", intervals=4000).refined(2).intervals == SOLVER_LIMITS["intervals"]
    assert SolverOptions(steps=300).refined(4).steps == 1200  # below the limits nothing changes


def test_a_path_constraint_that_no_design_meets_is_out_of_reach_with_its_best():
    """M1's release with the payload held at least 100 high through the whole launch: it starts
    at -2.12 and first falls, so no release time meets that. A design with path constraints only
    once never reached the elastic NLP (it has one slack per path constraint) and ended
    'failed'; it is out of reach. The lowest point of the launch only falls as the release
    comes later, so the best is the earliest release, and its value is the least payload
    height of a dense, tight re-simulation of the launch (an output every 0.1 ms), which lies
    no higher than where the payload starts."""
    import numpy as np

    from conftest import PROBLEMS

    text = (PROBLEMS / "vehicle_trebuchet_release.yaml").read_text().split("expect:")[0]
    text = text.replace("  maximize: range\n", "  maximize: range\n  subject_to: [{path: payload_height >= 100, "
                        "over: launch}]\n")
    problem = launchopt.loads(text)
    sol = problem.solve(trajectory=False, sensitivities=False)
    assert sol.status == "out_of_reach", sol.message
    assert "min_payload_height >= 100 (best achievable" in sol.message, sol.message
    (report,) = sol.constraints
    lower, _, _ = problem.variable_bounds()
    assert abs(sol.variables["t_release"] - lower[0]) < 1e-9
    traj = problem.simulate(sol.variables, launchopt.IntegratorOptions(rtol=1e-12, atol=1e-12, output_step=1e-4))
    definition, P = problem.definition(), problem.design_problem().inputs(np.array([sol.variables["t_release"]]))
    launch = traj.phase("launch")
    X = np.hstack([launch.q, launch.qdot])
    heights = np.asarray(definition.phases[0].histories["payload_height"].map(X.shape[0])(X.T, P)).ravel()
    assert abs(report.lhs - heights.min()) < 1e-9 * max(1.0, abs(heights.min())), (report.lhs, heights.min())
    assert report.lhs <= heights[0] + 1e-12


def test_out_of_reach_is_claimed_only_where_the_mesh_resolves_the_miss():
    """The paper-convention dumbbell asked for 10000 (at most about 1000 within its bounds).
    Its flight in closed form resolves any miss: out of reach, with the longest throw in the
    bounds (Px = Py = 100, the corner: vx = 100, vy = m2 h Py / M = 250, k = K / M = 0.1; its
    range from eq 14, the landing by bisection here). With the flight transcribed by RK4 on
    200 steps the elastic NLP's closest design spins 154 turns, far beyond what the mesh
    follows (re-simulated range 3e-8): that proves nothing, and the report says so instead of
    a 'best achievable' that the re-simulation contradicts (or, from a start 1e-13 away, it
    ends on a 54-turn design whose miss the mesh resolves though not its range: out of reach,
    its best value named as the best found on a mesh to refine). Where the mesh resolves the miss
    (the impulse dumbbell asked for 2000: 802 at J1 = J2 = 5000) it stays out of reach."""
    from conftest import PROBLEMS, G

    paper = launchopt.load(PROBLEMS / "dumbbell_min_pulse_paper.yaml").with_parameters({"target": "10000"})
    sol = paper.solve(trajectory=False, sensitivities=False)
    k, vx, vy = 0.1, 100.0, 250.0

    def height(t: float) -> float:
        return (vy + G / k) * (1 - math.exp(-k * t)) / k - G * t / k

    lo, hi = 1.0, 100.0  # height > 0, < 0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if height(mid) > 0 else (lo, mid)
    longest = vx * (1 - math.exp(-k * lo)) / k
    assert sol.status == "out_of_reach", sol.message
    assert abs(sol.quantities["range"] - longest) < 1e-6 * longest, (sol.quantities["range"], longest)
    sol = paper.solve(trajectory=False, sensitivities=False, flight="transcribed")
    # the elastic NLP is local: from one start it ends on a 154-turn design the mesh does not
    # follow, from a start 1e-13 away on a resolved one; either way nothing is claimed that the
    # re-simulation contradicts, and no best beyond the longest throw in the bounds
    if sol.status == "failed":
        assert "does not resolve" in sol.message, sol.message
    else:
        assert sol.status == "out_of_reach" and sol.resimulated, sol.message
        assert sol.quantities["range"] <= longest * (1 + 1e-9)
        resolved = sol.max_deviation <= 1e-6 * max(1.0, sol.quantities["range"])
        assert ("best achievable" in sol.message) == resolved, sol.message
        assert resolved or "best found on a mesh that deviates" in sol.message and "refine" in sol.message
    impulse = launchopt.load(PROBLEMS / "dumbbell_min_pulse.yaml").with_parameters({"target": "2000"})
    sol = impulse.solve(trajectory=False, sensitivities=False)
    assert sol.status == "out_of_reach" and "best achievable 802.01" in sol.message, sol.message
