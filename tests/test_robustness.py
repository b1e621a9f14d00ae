"""Bad input never escapes as a traceback or an 'internal error': exit 2 with one located line."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

import launchopt
from launchopt import flight, models
from launchopt.cli import main
from launchopt.simulate import Pulses, Release, Throw, simulate

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "problems" / "paper"
PULSES = "launch: {pulses: paper, Px: 8, Py: 8}\n"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def write(tmp_path, text: str | bytes, name: str = "bad.yaml") -> Path:
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


CUSTOM = "model:\n  custom:\n    coordinates: [x, y]\n    points:\n      a: {x: x, y: y, mass: 1}\n"

BAD_FILES = [
    ("model: dumbbell\nparameters:\n  K: 1e400\n" + PULSES, r"bad.yaml:3: parameters.K: .*finite"),
    ("model: dumbbell\nparameters:\n  K: .inf\n" + PULSES, r"bad.yaml:3: parameters.K: expected a finite number"),
    ("model: dumbbell\nparameters:\n  K: .nan\n" + PULSES, r"bad.yaml:3: parameters.K: expected a finite number"),
    ("model: dumbbell\nparameters:\n  K: 1/0\n" + PULSES, r"bad.yaml:3: parameters.K: cannot evaluate"),
    ("model: dumbbell\nparameters:\n  K: 10**400\n" + PULSES, r"bad.yaml:3: parameters.K: "),
    ("model: {name: dumbbell, params: {m1: 0, m2: 0}}\n" + PULSES, r"masses must be positive"),
    ("model: {name: dumbbell, params: {m1: -25}}\n" + PULSES, r"masses must be positive"),
    ("model: {name: dumbbell, params: {m1: 0}}\n" + PULSES, r"mass matrix .* singular"),
    (
        "model:\n  custom:\n    coordinates: [x, y, z]\n    points:\n      a: {x: x, y: y, mass: 1}\n"
        "  initial: {Dy: 5}\n",
        r"mass matrix .* singular",
    ),
    (
        "model:\n  custom:\n    coordinates: [pi, y]\n    points:\n      a: {x: pi, y: y, mass: 1}\n",
        r"bad.yaml:3: model.custom.coordinates: 'pi' is the name of a constant",
    ),
    (CUSTOM + "    initial: {Dy: 1/0}\n", r"bad.yaml:6: model.custom.initial.Dy: cannot evaluate"),
    (CUSTOM + "    parameters: {m: 1/0}\n", r"bad.yaml:6: model.custom.parameters.m: cannot evaluate"),
    (CUSTOM + "    parameters: {l: 1}\n    ground: log(l - 5)\n", r"bad.yaml:7: model.custom.ground: cannot evaluate"),
    (
        CUSTOM + "    pulses: {impulse: {J1: {point: a, direction: 1/0}}}\n",
        r"model.custom.pulses.impulse.J1.direction: cannot",
    ),
    (
        "model: dumbbell\n" + PULSES + "solver: {max_flight_time: .inf}\n",
        r"solver.max_flight_time: expected a finite number",
    ),
    ("model: dumbbell\n" + PULSES + "solver: {output_step: 1e-300}\n", r"needs more than \d+ samples"),
    ("model: dumbbell\n" + PULSES + "solver: {rtol: .inf}\n", r"solver.rtol: expected a finite number"),
    ("model: vehicle_trebuchet\nlaunch: {release: 1e12}\n", r"needs more than \d+ samples"),
    (
        "model: vehicle_trebuchet\nlaunch: {release: -1}\n",
        r"bad.yaml:2: launch.release: the release time must be positive",
    ),
    (
        "model: dumbbell\nparameters:\n  K: " + "(" * 600 + "1" + ")" * 600 + "\n" + PULSES,
        r"parameters.K: .*nested too deeply",
    ),
    (
        "model: dumbbell\nparameters:\n  K: " + "(" * 3000 + "1" + ")" * 3000 + "\n" + PULSES,
        r"parameters.K: .*too long",
    ),
    (
        "model: dumbbell\nparameters:\n  K: " + "+".join(["1"] * 990) + "\n" + PULSES,
        r"launchopt: error: .*parameters.K",
    ),
    ("model: dumbbell\nparameters:\n  K: " + "1" + "0" * 400 + "\n" + PULSES, r"parameters.K: .*too large"),
    ("model: dumbbell\n" + PULSES + "solver: {rtol: 1" + "0" * 400 + "}\n", r"solver.rtol: .*too large"),
    ("model: dumbbell\nx: " + "[" * 5000 + "]" * 5000 + "\n", r"bad.yaml: .*(nested too deeply|not valid YAML)"),
    ("model: dumbbell\n\x00\n", r"bad.yaml.*not valid YAML"),
    ("model: dumbbell\n" + PULSES + '"bad\\nkey": 1\n', r"unknown key 'bad\\nkey'"),
    (CUSTOM + "    kinetic: Dx^4\n", r"model.custom.kinetic: the kinetic energy must be quadratic"),
    (
        CUSTOM
        + "    parameters: {l2: 4.2}\n    payload: a\n    ground: -sqrt(l2)\nparameters: {l2: -4.2, t_release: 1}\n",
        r"bad.yaml:8: model.custom.ground: cannot evaluate",
    ),
    ("model: {name: dumbbell, params: {m1: 1e300, m2: 1e300}}\n" + PULSES, r"error|failed"),
    ("model: {name: dumbbell, initial: {Dy: 1}}\n" + PULSES, r"pulses .* not both"),
    ("model: dumbbell\n", r"simulation failed: starts on the ground .* nothing is thrown"),
    (b"\xff\xfe\x00bad", r"bad.yaml: not a text file"),
]


@pytest.mark.parametrize("text, pattern", BAD_FILES)
def test_bad_problem_files(tmp_path, capsys, text, pattern):
    code, out, err = run(capsys, "simulate", write(tmp_path, text))
    assert code in (2, 4), err
    assert err.count("\n") == 1, err
    assert "Traceback" not in err and "internal error" not in err
    assert re.search(pattern, err), err
    if "simulation failed" not in pattern:
        assert code == 2


@pytest.mark.parametrize(
    "argv, pattern",
    [
        (["--set", "K=1e400"], r"--set K: parameters.K: .*finite"),
        (["--set", "Px=1e308*10"], r"--set Px: parameters.Px: .*finite"),
        (["--set", "m1=0"], r"masses must be positive|singular"),
        (["--set", "m1=-1"], r"masses must be positive"),
        (["--json", "out_dir_that_is_a_dir"], r"--json .*: expected a file name ending in .json"),
        (["--plot", "picture.xyz"], r"--plot picture.xyz: expected a file name ending in .png"),
        (["--json", "/proc/no/such/dir/x.json"], r"--json /proc/no/such/dir/x.json: cannot write"),
    ],
)
def test_bad_command_lines(capsys, argv, pattern):
    code, out, err = run(capsys, "simulate", PAPER / "dumbbell.yaml", *argv)
    assert code == 2, err
    assert err.count("\n") == 1 and re.search(pattern, err), err


def test_stiff_drag_falls_back_to_bdf_and_says_why(capsys):
    """A huge K is stiff: Adams/functional gives up, BDF/Newton finishes with a physical verdict."""
    code, _, err = run(
        capsys, "simulate", PAPER / "vehicle_trebuchet.yaml", "--set", "K=1e9", "--set", "t_release=0.88"
    )
    assert code == 4 and "never lands within the time limit" in err, err  # terminal speed g m / K = 5e-7
    traj = launchopt.load(PAPER / "dumbbell.yaml").with_parameters({"K": "1e6"}).simulate()
    vc = traj.departure.vy
    M = 50.0
    t = flight.linear_drag_landing_time(vc, M, 1e6)
    assert traj.flight_time == pytest.approx(t, rel=1e-6)


def test_preset_pulses_are_used_without_a_launch_block():
    traj = launchopt.loads("model: {name: dumbbell, preset: example1}\n").simulate()
    direct = simulate(
        Throw(
            models.get("dumbbell"),
            parameters=dict(m2=50),
            launch=Pulses("paper", {"Px": 16, "Py": 16}),
            drag=launchopt.Drag(K=0.05),
        )
    )
    assert traj.range == pytest.approx(direct.range, rel=1e-12) and traj.range > 100


def test_trebuchet_range_from_launch_is_measured_from_the_payload_start():
    text = (PAPER / "vehicle_trebuchet.yaml").read_text()
    m1 = models.get("vehicle_trebuchet")
    spec = """model:
  custom:
    name: my_m1
    coordinates: [u, v, w]
    parameters: {m1: 4000, m2: 50, l1: 0.65, l2: 4.2, l3: 2.5, l4: 1.5}
    points:
      counterweight: {x: -l1*sin(u) + l4*sin(u + v), y: l1*cos(u) - l4*cos(u + v), mass: m1}
      container: {x: l2*sin(u) - l3*sin(u - w), y: -l2*cos(u) + l3*cos(u - w), mass: m2}
    initial: {u: pi/2 - 2, v: 2, w: pi/8}
    payload: container
    ground: -l2
    range_from: FROM
parameters: {t_release: 0.9}
"""
    origin = launchopt.loads(spec.replace("FROM", "origin")).simulate()
    launch = launchopt.loads(spec.replace("FROM", "launch")).simulate()
    builtin = simulate(Throw(m1, launch=Release(0.9)))
    assert origin.range == pytest.approx(builtin.range, rel=1e-9)  # the YAML mechanism is M1
    x_start = launch.phase("launch").points["container"][0, 0]
    assert launch.range == pytest.approx(origin.range - x_start, rel=1e-12)
    assert abs(x_start) > 1e-3 and "t_release" in text


def test_release_below_the_ground_going_down_says_so(capsys):
    """M2's payload swings below its landing height early in the launch: no landing then."""
    code, _, err = run(capsys, "simulate", PAPER / "floating_arm.yaml", "--set", "t_release=0.5")
    assert code == 4
    assert re.search(r"starts below the ground height -1.81\d+ .* never rises above it", err), err


CUSTOM_BODY = """
model:
  custom:
    coordinates: [x, y]
    parameters: {v0: 10, th: 0}
    points:
      a: {x: x, y: y, mass: 1}
    initial: {Dx: v0, Dy: v0}
    pulses: {impulse: {J: {point: a, direction: th}}}
    range_from: launch
parameters: {v0: 20, th: pi/2}
"""


def test_custom_initial_and_directions_follow_the_problems_parameters():
    """A named parameter sets the custom mechanism's parameter everywhere, initial rates and
    impulse directions included (not only where the model is evaluated)."""
    traj = launchopt.loads(CUSTOM_BODY).simulate()
    assert traj.flight_time == pytest.approx(2 * 20 / 9.81, rel=1e-9)  # v0 = 20, not the default 10
    kicked = launchopt.loads(
        CUSTOM_BODY.replace("    initial: {Dx: v0, Dy: v0}\n", "") + "launch: {pulses: impulse, J: 10}\n"
    ).simulate()
    assert kicked.departure.vx == pytest.approx(0, abs=1e-12) and kicked.departure.vy == pytest.approx(10)


def test_landing_within_the_first_output_interval():
    """A tiny vertical pulse: up and down within one output step, found on a finer grid."""
    traj = launchopt.load(PAPER / "dumbbell.yaml").with_parameters({"Py": "0.001", "K": "0"}).simulate()
    vy = 25 * 5 * 0.001 / 50
    assert traj.flight_time == pytest.approx(2 * vy / 9.81, abs=1e-9)  # atol 1e-12 on a 3e-7 high hop


def test_results_do_not_depend_on_what_ran_before():
    """A stiff throw (BDF) leaves later non-stiff throws on the same propagators unchanged."""
    dumbbell = launchopt.load(PAPER / "dumbbell.yaml")
    trebuchet = launchopt.load(PAPER / "vehicle_trebuchet.yaml").with_parameters({"t_release": "0.88", "K": "5"})
    before = dumbbell.simulate().range, trebuchet.simulate().range
    with pytest.raises(launchopt.SimulationError):
        trebuchet.with_parameters({"K": "1e9"}).simulate()
    launchopt.load(PAPER / "dumbbell.yaml").with_parameters({"K": "1e9"}).simulate()
    assert (dumbbell.simulate().range, trebuchet.simulate().range) == before


def test_energy_drift_warning_is_independent_of_the_potentials_zero(tmp_path, capsys):
    base = (
        "model: {name: dumbbell, initial: {y: Y}}\nparameters: {Y: 0}\n"
        + PULSES
        + "solver: {integrator: rk, step: 0.05}\n"
    )
    outs = []
    for Y in ("0", "1e5"):
        code, out, err = run(capsys, "simulate", write(tmp_path, base), "--set", f"Y={Y}")
        assert code == 0, err
        outs.append("warning: the energy drifts" in out)
    assert outs == [True, True]
    code, out, _ = run(capsys, "simulate", write(tmp_path, base.replace("0.05", "0.001")))
    assert code == 0 and "warning" not in out


@pytest.mark.parametrize("bad", ["parameters: {pi: 3}\n", "parameters: {sin: 3}\n"])
def test_reserved_names_cannot_be_parameters(bad):
    with pytest.raises(launchopt.ProblemError, match="cannot name a parameter"):
        launchopt.loads("model: dumbbell\n" + bad + PULSES)


def test_api_rejects_unknown_drag_options_and_misplaced_directions():
    with pytest.raises(ValueError, match="unknown drag split"):
        launchopt.Drag(split="equl")
    with pytest.raises(ValueError, match="unknown drag law"):
        launchopt.Drag(law="cubic")
    with pytest.raises(launchopt.InvalidThrow, match="directions belong to the impulse convention"):
        simulate(Throw(models.get("dumbbell"), launch=Pulses("paper", {"Px": 8, "Py": 8}, {"J2": 0.0})))


@pytest.fixture
def no_hang():
    """Fail (instead of hanging the suite) when a read blocks for more than 10 s."""
    import signal

    def alarm(signum, frame):
        raise TimeoutError("blocked for 10 s")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(10)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


@pytest.mark.parametrize(
    "kind, pattern",
    [
        ("fifo", r"is a named pipe, not a problem file \(only regular files are read\)"),
        ("directory", r"is a directory, not a problem file"),
        ("/dev/zero", r"/dev/zero: is a character device, not a problem file"),
        ("large", r"the problem file is larger than 1000000 bytes \(the limit\)"),
    ],
)
@pytest.mark.parametrize("command", ["simulate", "solve", "sweep", "aim"])
def test_only_regular_files_are_read_as_problem_files(kind, pattern, command, tmp_path, capsys, no_hang):
    import os
    import time

    path = tmp_path / "p.yaml"
    if kind == "fifo":
        os.mkfifo(path)  # nobody writes: opening it to read would wait forever
    elif kind == "directory":
        path.mkdir()
    elif kind == "large":
        path.write_text("model: dumbbell\n" + "#" * 1_000_000 + "\n")
    else:
        path = Path(kind)
    extra = {"sweep": ["--grid", "K=1,2"], "aim": ["--range", "30"]}.get(command, [])
    t0 = time.perf_counter()
    code, out, err = run(capsys, command, path, *extra)
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith(f"launchopt: error: {path}: ") and re.search(pattern, err), err
    assert time.perf_counter() - t0 < 2


def test_check_does_not_block_on_a_named_pipe_under_a_directory(tmp_path, capsys, no_hang):
    import os

    (tmp_path / "sub").mkdir()
    os.mkfifo(tmp_path / "sub" / "pipe.yaml")
    code, out, err = run(capsys, "check", tmp_path)
    assert code == 2 and "pipe.yaml: is a named pipe" in err, err
    with pytest.raises(launchopt.ProblemError, match="is a named pipe"):
        launchopt.load(tmp_path / "sub" / "pipe.yaml")


MIN_PULSE_TEXT = (ROOT / "problems" / "dumbbell_min_pulse.yaml").read_text()
POTENTIAL_TEXT = (PAPER / "pendulum_dumbbell_paper_potential.yaml").read_text()
OBJECTIVE, CONSTRAINTS = "minimize: J1**2 + J2**2", "subject_to: [range == target, revolutions >= turns]"
BIG = "1" * 5000  # more digits than Python converts to an int (4300)


def _min_pulse(old: str, new: str) -> str:
    assert old in MIN_PULSE_TEXT
    return MIN_PULSE_TEXT.replace(old, new)


def _chain(term: str, n: int) -> str:
    return "+".join([term] * n)


LIMIT_FILES = [
    (
        _min_pulse(
            CONSTRAINTS, "subject_to: [range == target, revolutions >= " + "(" * 400 + "turns" + ")" * 400 + "]"
        ),
        r"design.subject_to: expression '\.\.\.\(+\.\.\.' is nested too deeply: more than 50 levels of parentheses",
    ),
    (
        _min_pulse(CONSTRAINTS, "subject_to: [range == target, revolutions >= " + "-" * 300 + "turns]"),
        r"design.subject_to: .*nested too deeply: more than 50 levels",
    ),
    (
        _min_pulse(OBJECTIVE, "minimize: J1**2 + J2**2 + " + _chain("K", 900)),
        r"design.minimize: expression 'J1\*\*2 \+ J2\*\*2 \+ K\+K\+.{40,90}\.\.\.' "
        r"is nested too deeply: 90\d levels of "
        r"operations \(at most 200;",
    ),
    (
        _min_pulse(CONSTRAINTS, "subject_to: [range == target, revolutions >= " + _chain("K", 900) + "]"),
        r"design.subject_to: .*nested too deeply: 899 levels of operations \(at most 200;",
    ),
    (
        _min_pulse(CONSTRAINTS, "subject_to: [range == target, revolutions >= " + _chain("turns", 500) + "]"),
        r"design.subject_to: expression of 3014 characters is too long \(at most 2000\): 'revolutions >= turns\+",
    ),
    (
        _min_pulse(OBJECTIVE, "minimize: " + "*".join(["(" + _chain("K", 150) + ")"] * 4)),
        r"design.minimize: expression .* is too large: 1199 numbers, names and operations \(at most 1000\)",
    ),
    (
        POTENTIAL_TEXT.replace("load1: {x: u, y: v, mass: m1}", "load1: {x: u" + "+h" * 900 + ", y: v, mass: m1}"),
        r"pendulum.yaml:12: model.custom.points.load1.x: .*nested too deeply: 900 levels of operations",
    ),
    (
        _min_pulse("target: 40", "target: " + BIG),
        r"bad.yaml:6: parameters.target: the integer '1{40}\.\.\.' is too large "
        r"\(a float holds at most about 1.8e308\)",
    ),
    (
        _min_pulse("target: 40", "target: -0x" + "f" * 5000),
        r"parameters.target: the integer '-0xf+\.\.\.' is too large",
    ),
    (_min_pulse("target: 40", "target: " + BIG + ".5"), r"parameters.target: the number '1{40}\.\.\.' is too large"),
    (_min_pulse("target: 40", "target: 1.5e+999"), r"parameters.target: the number '1.5e\+999' is too large"),
    (_min_pulse(CONSTRAINTS, f"subject_to: [range == target, {BIG}]"), r"design.subject_to\[1\]: the integer"),
    (
        _min_pulse(CONSTRAINTS, CONSTRAINTS + f"\nsolver: {{max_iter: {BIG}}}"),
        r"bad.yaml:\d+: solver.max_iter: the integer",
    ),
    (_min_pulse("sweep:", f"sweep:\n  store: {BIG}\n"), r"sweep.store: the integer"),
]


@pytest.mark.parametrize("text, pattern", LIMIT_FILES)
@pytest.mark.parametrize("command", ["simulate", "solve"])
def test_expression_and_number_limits_are_bad_input(tmp_path, capsys, text, pattern, command):
    """Once RecursionError, 'nested too deeply' or int-to-str ValueError escaped as exit 1."""
    name = "pendulum.yaml" if "custom" in text else "bad.yaml"
    code, out, err = run(capsys, command, write(tmp_path, text, name))
    assert code == 2, err
    assert err.count("\n") == 1 and "internal error" not in err, err
    assert re.search(pattern, err), err
    assert len(err) < 400  # the long value is cut, not echoed


def test_expression_limits_leave_room_below_the_recursion_limit():
    import sys

    from launchopt import expr

    deepest = expr.parse("(" * expr.MAX_NESTING + "1" + ")" * expr.MAX_NESTING)
    longest_chain = expr.parse(_chain("x", expr.MAX_DEPTH + 1))  # MAX_DEPTH operations deep: accepted
    assert deepest.evaluate({}) == 1 and longest_chain.evaluate({"x": 1.0}) == expr.MAX_DEPTH + 1
    assert float(longest_chain.to_sx({"x": 2.0})) == 2 * (expr.MAX_DEPTH + 1)
    with pytest.raises(expr.ExpressionError, match=r"201 levels of operations \(at most 200"):
        expr.parse(_chain("x", expr.MAX_DEPTH + 2))
    with pytest.raises(expr.ExpressionError, match="nested too deeply"):
        expr.parse("(" * (expr.MAX_NESTING + 1) + "1" + ")" * (expr.MAX_NESTING + 1))
    with pytest.raises(expr.ExpressionError, match="too long"):
        expr.parse_comparison("x <= " + _chain("1", 1000))
    with pytest.raises(expr.ExpressionError, match="nested too deeply"):
        expr.parse_comparison("x <= " + "(" * 400 + "1" + ")" * 400)

    def at_depth(n, f):  # evaluate with n frames already on the stack
        return f() if n == 0 else at_depth(n - 1, f)

    room = sys.getrecursionlimit() - 2 * expr.MAX_DEPTH - 100
    assert at_depth(room, lambda: longest_chain.evaluate({"x": 1.0})) == expr.MAX_DEPTH + 1
    assert at_depth(room, lambda: deepest.to_sx({})) is not None


@pytest.mark.parametrize(
    "value, pattern",
    [
        ("!!float 1e999", r"parameters.K: the number '1e999' is too large"),
        ("!!int abc", r"bad.yaml:3: parameters.K: not a valid 'int' value"),
        ("!!bool maybe", r"parameters.K: not a valid 'bool' value"),
        ("!!timestamp garbage", r"parameters.K: not a valid 'timestamp' value"),
        ("!!map [1]", r"parameters.K: not a valid 'map' value"),
        ("!!int {a: 1}", r"parameters.K: not a valid 'int' value"),
        ("!!python/object/apply:os.system ['true']", r"not valid YAML: could not determine a constructor"),
    ],
)
def test_yaml_tags_that_do_not_fit_their_value(tmp_path, capsys, value, pattern):
    """Found by the fuzz test: PyYAML's ValueError, KeyError, AttributeError and TypeError on
    explicitly tagged values escaped as internal errors."""
    code, out, err = run(capsys, "simulate", write(tmp_path, f"model: dumbbell\nparameters:\n  K: {value}\n" + PULSES))
    assert code == 2 and err.count("\n") == 1 and "internal error" not in err, err
    assert re.search(pattern, err), err


@pytest.mark.parametrize("name", ["dumbbell_min_pulse.yaml", "dumbbell_min_pulse_paper.yaml",
                                  "vehicle_trebuchet_design.yaml", "floating_arm_release.yaml",
                                  "peers/pytrebuchet_hcw_design.yaml", "peers/pytrebuchet_hcw_design_taut.yaml"])
def test_the_one_call_validation_agrees_with_the_checks_one_by_one(name):
    """validate's fast path (every number from one compiled call) passes exactly the inputs
    that the checks one by one pass: the design's guess, and every input set to NaN, to
    minus itself, to zero and to 1e300 in turn (negative masses and drag, singular mass
    matrices, infinite rates...)."""
    import importlib

    from launchopt.errors import InvalidThrow

    run = importlib.import_module("launchopt.simulate.run")
    dp = launchopt.load(ROOT / "problems" / name).design_problem()
    base = dp.inputs(np.clip(dp.guess, dp.lower, dp.upper))
    cases = [base]
    for i in range(base.size):
        for value in (math.nan, -base[i], 0.0, 1e300):
            P = base.copy()
            P[i] = value
            cases.append(P)
    failing = 0
    for P in cases:
        try:
            run._validate(dp.definition, P)
            ok = True
        except InvalidThrow:
            ok = False
        failing += not ok
        assert run._passes(dp.definition, P) == ok, (name, P)
    assert failing > 0  # the cases reach the checks
