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


def test_models_lists_every_builtin_and_presets(capsys):
    code, out, _ = run(capsys, "models")
    assert code == 0
    for name in ("vehicle_trebuchet (M1)", "floating_arm (M2)", "pendulum_dumbbell (M3)", "dumbbell (M4)", "point_mass"):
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
    code, _, err = run(capsys, "simulate", PAPER / "vehicle_trebuchet.yaml", "--set", "t_release=0.9", "--json", out_json)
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
    """The README's Python example is executed as written (from the repository root)."""
    text = (ROOT / "README.md").read_text()
    code = re.search(r"## Python API.*?```python\n(.*?)```", text, re.S).group(1)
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
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "paper_table.py")], cwd=ROOT,
                          capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    assert done.stdout == (ROOT / "problems" / "paper" / "COMPARISON.md").read_text(), "run `make paper`"
