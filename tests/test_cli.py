"""The command line: exit codes, one-line errors, the JSON contract, the README's commands."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from launchopt import Trajectory
from launchopt.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "problems" / "paper"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_solve_takes_solver_keys_from_the_command_line(capsys):
    """``--solver transcription=collocation`` solves M2's release in collocation: the same
    optimum as the file's pinned value (an independent sympy + DOP853 scan), and the report
    says which transcription it was."""
    import launchopt

    path = ROOT / "problems" / "floating_arm_release.yaml"
    problem = launchopt.load(path)
    named = problem.named_values()
    (case,) = [c for c in problem.expect if all(named.get(k) == v for k, v in c.overrides.items())]
    code, out, _ = run(capsys, "solve", path, "--solver", "transcription=collocation", "--solver", "time_limit=none")
    assert code == 0, out
    assert re.search(r"transcription\s+collocation degree=3 intervals=\d+", out), out
    found = float(re.search(r"maximize range = ([0-9.]+)", out).group(1))
    assert case.values["range"].holds(found), (found, case.values["range"].value)


def test_models_lists_every_builtin_and_presets(capsys):
    code, out, _ = run(capsys, "models")
    assert code == 0
    for name in (
        "vehicle_trebuchet (M1)",
        "floating_arm (M2)",
        "pendulum_dumbbell (M3)",
        "dumbbell (M4)",
        "point_mass",
    ):
        assert name in out
    assert "preset paper" in out


def test_simulate_json_contract(tmp_path, capsys):
    out_json = tmp_path / "d.json"
    code, out, err = run(capsys, "simulate", PAPER / "dumbbell.yaml", "--set", "K=10", "--json", out_json)
    assert code == 0, err
    data = json.loads(out_json.read_text())
    for key in ("range", "flight_time", "revolutions"):
        assert type(data[key]) is float
    assert set(data["landing"]) >= {"t", "x", "y"}
    assert data["drag"]["K"] == 10.0
    assert f"{data['range']:.10g}" in out
    again = Trajectory.load(out_json)  # the JSON reloads as a trajectory
    assert again.range == data["range"]


def test_simulate_trebuchet_json_has_release(tmp_path, capsys):
    out_json = tmp_path / "t.json"
    code, _, err = run(
        capsys, "simulate", PAPER / "vehicle_trebuchet.yaml", "--set", "t_release=0.9", "--json", out_json
    )
    assert code == 0, err
    data = json.loads(out_json.read_text())
    assert set(data["release"]) >= {"t", "x", "y", "vx", "vy"}
    assert data["release"]["t"] == 0.9
    assert data["landing"]["y"] == pytest.approx(-4.2, abs=1e-9)  # ground y = -l2


@pytest.mark.parametrize(
    "argv, pattern",
    [
        (["simulate", "missing.yaml"], r"missing.yaml: cannot read"),
        (["simulate", PAPER / "dumbbell.yaml", "--set", "Q=3"], r"no named parameter 'Q'"),
        (["simulate", PAPER / "dumbbell.yaml", "--set", "K"], r"expected NAME=VALUE"),
        (["simulate", PAPER / "dumbbell.yaml", "--set", "K=__import__('os')"], r"'__'"),
        (["simulate", PAPER / "dumbbell.yaml", "--set", "K=1+"], r"malformed expression"),
        (["simulat", "x.yaml"], r"invalid choice"),
        (["simulate"], r"required"),
        (["solve", ROOT / "problems" / "dumbbell_min_pulse.yaml", "--solver", "transcription=colocation"],
         r"--solver: unknown transcription 'colocation'; expected one of .*'collocation'"),
        (["solve", ROOT / "problems" / "dumbbell_min_pulse.yaml", "--solver", "stepz=3"],
         r"--solver stepz: no such solver key; keys: transcription, .*steps"),
        (["solve", ROOT / "problems" / "dumbbell_min_pulse.yaml", "--solver", "steps=many"],
         r"--solver steps: expected an integer, got 'many'"),
        (["solve", ROOT / "problems" / "dumbbell_min_pulse.yaml", "--solver", "steps"], r"expected KEY=VALUE"),
        (["solve", ROOT / "problems" / "dumbbell_min_pulse.yaml", "--solver", "steps=0"],
         r"--solver: steps must be a positive integer, got 0"),
    ],
)
def test_bad_input_exit_2_one_line(capsys, argv, pattern):
    code, out, err = run(capsys, *argv)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("launchopt: error:"), err
    assert re.search(pattern, err), err
    assert "Traceback" not in err + out


def test_bad_problem_file_names_file_line_key(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("model: dumbbell\nlaunch: {pulses: paper, Px: 1, Py: 2}\nflight:\n  drag: {law: linear, KK: 3}\n")
    code, _, err = run(capsys, "simulate", bad)
    assert code == 2
    assert f"{bad}:4: flight.drag.KK: unknown key (did you mean 'K'?)" in err


def test_never_lands_is_a_clear_failure(tmp_path, capsys):
    text = (PAPER / "dumbbell.yaml").read_text() + "solver: {max_flight_time: 0.5}\n"
    f = tmp_path / "short.yaml"
    f.write_text(text)
    code, _, err = run(capsys, "simulate", f)
    assert code == 4
    assert "never lands within the time limit" in err and err.count("\n") == 1


def readme_commands():
    """The set-up commands of README.md (the shell block under 'Set-up')."""
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Set-up.*?```(?:sh|bash)\n(.*?)```", text, re.S).group(1)
    return [line.strip() for line in block.splitlines() if line.strip() and not line.startswith("#")]


def test_readme_setup_is_make_demo_and_make_test():
    assert readme_commands() == ["make demo", "make test"]
    assert "make test" in (ROOT / ".ci" / "run").read_text()


def test_readme_demo_command_runs(tmp_path):
    """Run what `make demo` runs, through the installed console script."""
    makefile = (ROOT / "Makefile").read_text()
    demo = re.search(r"^demo:.*\n\t\$\(BIN\)/(launchopt .*)$", makefile, re.M).group(1)
    args = shlex.split(demo)[1:]
    args = [str(tmp_path / Path(a).name) if a.startswith("out/") else a for a in args]
    exe = Path(sys.executable).with_name("launchopt")
    done = subprocess.run([str(exe), *args], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "status            optimal" in done.stdout and "range" in done.stdout
    assert (tmp_path / "dumbbell_min_pulse.json").exists() and (tmp_path / "dumbbell_min_pulse.png").exists()


def test_readme_python_example_runs():
    """The README's Python example is executed as written (from the repository root); its
    claims are asserts in it (collocation reaches the default transcription's optimum)."""
    text = (ROOT / "README.md").read_text()
    code = re.search(r"## Python API.*?```python\n(.*?)```", text, re.S).group(1)
    assert "assert collocated.optimal" in code
    import os

    cwd = os.getcwd()
    try:
        os.chdir(ROOT)
        exec(compile(code, "README.md", "exec"), {})  # our own documentation, not user input
    finally:
        os.chdir(cwd)


def test_readme_yaml_examples_are_valid_problems():
    """Every complete problem in README.md's YAML blocks loads and simulates."""
    import launchopt

    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```yaml\n(.*?)```", text, re.S)
    assert len(blocks) >= 2
    for block in blocks:
        traj = launchopt.loads(block, filename="README.md").simulate()
        assert traj.range > 0 and traj.flight_time > 0


def test_comparison_table_is_up_to_date():
    """problems/paper/COMPARISON.md is what scripts/paper_table.py writes now."""
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "paper_table.py")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout == (ROOT / "problems" / "paper" / "COMPARISON.md").read_text(), "run `make paper`"


# -- failure output -------------------------------------------------------------------------

HUGE = "a" * 100_000  # a 100 KB value
MIN_PULSE = ROOT / "problems" / "dumbbell_min_pulse.yaml"
PULSES = "launch: {pulses: paper, Px: 8, Py: 8}\n"


@pytest.mark.parametrize(
    "text, argv, pattern",
    [
        (
            "model: dumbbell\nparameters: {K: " + HUGE + "}\n" + PULSES,
            [],
            r"parameters.K: expression of 100000 characters",
        ),
        (
            "model: dumbbell\nparameters: {K: " + "b" * 1500 + "}\n" + PULSES,
            [],
            r"parameters.K: unknown name 'b{80}\.\.\.'",
        ),
        ("model: dumbbell\n? " + HUGE + "\n: 1\n" + PULSES, [], r"bad.yaml:2: a{80}\.\.\.: unknown key"),
        (
            "model: dumbbell\nparameters:\n  ? " + HUGE + "!\n  : 1\n" + PULSES,
            [],
            r"parameters.a{80}\.\.\.: 'a+\.\.\.' cannot",
        ),
        (
            "model: dumbbell\n" + PULSES + "flight: {drag: {law: " + HUGE + "}}\n",
            [],
            r"flight.drag.law: expected one of none, linear, quadratic, got 'a{80}\.\.\.'",
        ),
        (
            "model: dumbbell\n" + PULSES + "description: [" + HUGE + "]\n",
            [],
            r"description: expected a string, got a list",
        ),
        (
            "model: {name: dumbbell, params: {m1: " + HUGE + "}}\n" + PULSES,
            [],
            r"model.params.m1: expression of 100000",
        ),
        (
            MIN_PULSE.read_text().replace("[range == target,", "[{k: " + HUGE + "}, range == target,"),
            ["solve"],
            r"design.subject_to: a path constraint is \{path: .*, got \{.k.: .a{20}.*\.\.\.",
        ),
        (
            MIN_PULSE.read_text().replace("[range == target,", "[range == target + " + "c" * 1500 + ","),
            ["solve"],
            r"design.subject_to: unknown name 'c{80}\.\.\.' in 'range == target \+ c+\.\.\.'",
        ),
        (MIN_PULSE.read_text().replace("K: 0:15:20", "K: " + HUGE), ["sweep"], r"sweep.grid.K: .*got 'a{80}\.\.\.'"),
        (None, ["simulate", "--set", "K=" + HUGE], r"--set K: expression of 100000 characters"),
        (None, ["simulate", "--set", HUGE], r"--set 'a{80}\.\.\.': expected NAME=VALUE"),
        (
            None,
            ["simulate", "--set", HUGE + "=1"],
            r"--set a{80}\.\.\.: .* no named parameter 'a+\.\.\.';",
        ),  # the CLI's guard
        (None, ["sweep", "--grid", HUGE + "=1,2"], r"--grid a{80}\.\.\.: .* has no named parameter 'a{80}\.\.\.'"),
        (None, ["sweep", "--grid", "K=" + HUGE], r"--grid K: expected START:STOP:COUNT .* got 'a{80}\.\.\.'"),
        (None, ["simulate", "--json", HUGE], r"--json a{80}\.\.\.: expected a file name ending in .json"),
    ],
)
def test_long_values_are_not_echoed_whole(tmp_path, capsys, text, argv, pattern):
    """A 100 KB value once came back in a 100 KB error line: at most 80 characters of it now."""
    command, *rest = argv or ["simulate"]
    path = MIN_PULSE if text is None else tmp_path / "bad.yaml"
    if text is not None:
        path.write_text(text)
    code, out, err = run(capsys, command, path, *rest)
    assert code == 2, err[:500]
    lines = [line for line in err.splitlines() if not line.endswith(": solving ...")]
    assert len(lines) == 1 and len(err) < 600, err[:1000]
    assert re.search(pattern, err), err


@pytest.mark.parametrize("argv", [["--range", "-5"], ["--range=-5"], ["--range", "-5e1"], ["--range", "-.5"]])
def test_negative_numbers_are_values_not_options(capsys, argv):
    """argparse took '--range -5' for an option when the number had an exponent or a colon."""
    code, out, err = run(capsys, "aim", MIN_PULSE, *argv)
    assert "expected one argument" not in err and code == 3, err  # a negative range is out of reach
    assert "status            out_of_reach" in out


def test_negative_values_of_every_option_parse():
    from launchopt.cli import _parser

    args = _parser().parse_args(["table", "f.yaml", "--range", "-5:10:3", "--set", "K=-1", "--workers", "-1"])
    assert (args.range, args.set, args.workers) == ("-5:10:3", ["K=-1"], -1)
    args = _parser().parse_args(["sweep", "f.yaml", "--grid", "K=-1:1:3", "--set", "target=-1e3"])
    assert (args.grid, args.set) == (["K=-1:1:3"], ["target=-1e3"])
    assert _parser().parse_args(["aim", "f.yaml", "--range", "-1e-3"]).range == -1e-3


WARN_AND_SUCCEED = """
import sys
import casadi as ca
import numpy as np
from launchopt import cli

def run(args):  # a command that overflows in numpy and makes CasADi warn (through sys.stderr)
    np.float64(1e308) * np.float64(10)
    x = ca.SX.sym("x")
    ca.integrator("F", "cvodes", {"x": x, "ode": -x}, {"t0": 0, "tf": 1})  # deprecated options
    print("done")
    return 0

cli._run = run
sys.exit(cli.main(sys.argv[1:]))
"""


@pytest.mark.parametrize("debug", [False, True])
def test_warnings_do_not_reach_stderr(debug):
    """numpy's overflow RuntimeWarning and CasADi's warnings (printed by its C++ core) are not
    shown; --debug says in one line that there were some."""
    argv = ["--debug", "models"] if debug else ["models"]
    done = subprocess.run(
        [sys.executable, "-W", "default", "-c", WARN_AND_SUCCEED, *argv], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0 and done.stdout == "done\n", done.stderr
    if not debug:
        assert done.stderr == ""
    else:
        assert done.stderr.count("\n") == 1, done.stderr
        assert re.match(
            r"launchopt: note: 2 warnings hidden: RuntimeWarning: overflow encountered .*; "
            r"CasADi: The options 't0', 'tf'",
            done.stderr,
        ), done.stderr


def test_warnings_made_errors_stay_errors():
    done = subprocess.run(
        [sys.executable, "-W", "error::RuntimeWarning", "-c", WARN_AND_SUCCEED, "models"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 1 and "internal error: RuntimeWarning: overflow encountered" in done.stderr, done.stderr
    assert done.stderr.count("\n") == 1


def test_casadi_warnings_in_process_are_counted(monkeypatch, capsys):
    from launchopt import cli

    def warns(args):  # the pieces CasADi 3.8 writes for one warning
        for piece in (
            "CasADi - ",
            "2026",
            "-",
            "12",
            " 10:09:22",
            ' WARNING("',
            "The options 't0' have been\ndeprecated.",
            '") [',
            ".../casadi/core/integrator.cpp:695",
            "]\n",
        ):
            sys.stderr.write(piece)
        sys.stderr.write("ours\n")
        return 0

    monkeypatch.setattr(cli, "_run", warns)
    assert run(capsys, "models")[1:] == ("", "ours\n")
    code, out, err = run(capsys, "--debug", "models")
    assert err == "ours\nlaunchopt: note: 1 warning hidden: CasADi: The options 't0' have been\n"


def test_other_casadi_output_passes(monkeypatch, capsys):
    from launchopt import cli

    def prints(args):
        for piece in ("CasADi - ", "2026-01-01 00:00:00", ' NOTICE("', "something\nelse", '") [', "x.cpp:1", "]\n"):
            sys.stderr.write(piece)
        sys.stderr.write("CasADi - unfinished")
        return 0

    monkeypatch.setattr(cli, "_run", prints)
    code, out, err = run(capsys, "models")
    assert code == 0 and err == 'CasADi - 2026-01-01 00:00:00 NOTICE("something\nelse") [x.cpp:1]\nCasADi - unfinished'


#: The pieces CasADi 3.8 writes for the inputs of a failed call (an integrator inside a
#: Function, cut short by a Ctrl-C in its right-hand side), a matrix input on rows of its own.
DUMP = ("Function ", "sens_launch", " (", "0x5612424e8010", ")", "\n", "Input ", "0", " (", "x0", "): ", "[",
        "-0.429204", ", ", "2", "]", "\n", "Input ", "1", " (", "z0", "): ", "0", "x", "1", "\n", "Input ", "2", " (",
        "p", "): ", "\n", "[[", "50", ", ", "1", "], ", "\n", " [", "0.65", ", ", "0", "]]", "\n")


@pytest.mark.parametrize("after", ["launchopt: interrupted\n", ""], ids=["followed", "last"])
def test_casadi_input_dumps_of_failed_calls_are_hidden(monkeypatch, capsys, after):
    """launchopt reports a failure itself (or retries it): the inputs CasADi prints of the
    calls it cut short are noise, hidden like its warnings; what follows them passes."""
    from launchopt import cli

    def dumps(args):
        sys.stderr.write("solving ...\n")
        for piece in DUMP + tuple(p.replace("sens_launch", "flow_launch") for p in DUMP):  # nested calls
            sys.stderr.write(piece)
        for piece in after:
            sys.stderr.write(piece)
        sys.stderr.write("Function words that are no dump\n")
        return 0

    monkeypatch.setattr(cli, "_run", dumps)
    assert run(capsys, "models")[1:] == ("", "solving ...\n" + after + "Function words that are no dump\n")
    code, out, err = run(capsys, "--debug", "models")
    assert err.endswith("launchopt: note: 2 warnings hidden: CasADi: the inputs of a failed call of sens_launch; "
                        "CasADi: the inputs of a failed call of flow_launch\n"), err

    def ends_with_a_dump(args):
        for piece in ("ours\n",) + DUMP[:-3]:  # the process ends inside the dump's last input
            sys.stderr.write(piece)
        return 0

    monkeypatch.setattr(cli, "_run", ends_with_a_dump)
    assert run(capsys, "models")[1:] == ("", "ours\n")
