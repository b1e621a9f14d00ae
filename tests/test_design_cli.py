"""Design blocks on the command line and in files: solve's JSON contract and exit codes,
check's table, the pytest helper, and one located line for every malformed design block."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import launchopt
from launchopt.cli import main
from launchopt.testing import assert_optimum
from launchopt.yamlfile import ProblemError

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"
MIN_PULSE = PROBLEMS / "dumbbell_min_pulse.yaml"


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_solve_json_contract(tmp_path, capsys):
    code, out, _ = run(capsys, "solve", MIN_PULSE, "--json", tmp_path / "s.json", "--plot", tmp_path / "s.png")
    assert code == 0
    assert "active" in out and "range == target" in out
    d = json.loads((tmp_path / "s.json").read_text())
    assert d["status"] == "optimal"
    assert set(d["variables"]) == {"J1", "J2"}
    assert {"range", "flight_time", "revolutions"} <= set(d["quantities"])
    assert abs(d["quantities"]["range"] - 40) < 1e-5
    assert d["iterations"] > 0 and d["solve_time"] > 0
    assert set(d["verification"]) >= {"range", "revolutions"}
    assert (tmp_path / "s.png").stat().st_size > 10_000
    back = launchopt.optimize.Solution.load(tmp_path / "s.json")
    assert back.variables == pytest.approx(d["variables"])


def test_solve_out_of_reach_exits_3_and_says_the_best(capsys, tmp_path):
    code, out, _ = run(capsys, "solve", MIN_PULSE, "--set", "target=2000", "--json", tmp_path / "o.json")
    assert code == 3
    assert "out_of_reach" in out and "best achievable" in out
    assert json.loads((tmp_path / "o.json").read_text())["status"] == "out_of_reach"


def test_solve_without_design_block_is_bad_input(capsys):
    code, _, err = run(capsys, "solve", PROBLEMS / "paper" / "dumbbell.yaml")
    assert code == 2 and "no design block" in err and "Traceback" not in err


def test_check_passes_on_a_file_and_fails_on_a_wrong_expectation(capsys, tmp_path):
    code, out, _ = run(capsys, "check", MIN_PULSE)
    assert code == 0, out
    assert "MISS" not in out
    text = MIN_PULSE.read_text()
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text(text.replace("J1: {value: 717.37", "J1: {value: 717.47"))
    assert wrong.read_text() != text
    code, out, _ = run(capsys, "check", wrong)
    assert code == 5
    assert "MISS" in out


def test_assert_optimum_helper():
    sol = assert_optimum(MIN_PULSE)
    assert sol.optimal
    with pytest.raises(AssertionError, match="MISS"):
        assert_optimum(MIN_PULSE, {"K": 6}, J1=(717.3747, 1e-6))


BASE = """
model: {name: dumbbell, params: {h: 5, m1: 25, m2: 25}, initial: {x: 0, y: 0, w: pi/2}}
parameters: {K: 5, target: 40}
launch: {pulses: impulse}
flight: {drag: {law: linear, K: K}}
"""
DESIGN = """design:
  variables: {J1: {lower: 0, upper: 5000}, J2: {lower: 0, upper: 5000}}
  minimize: J1**2 + J2**2
  subject_to: [range == target]
"""


def error_of(text: str) -> str:
    with pytest.raises(ProblemError) as info:
        launchopt.loads(text, filename="bad.yaml", name="bad").variable_bounds()
    return str(info.value)


@pytest.mark.parametrize(
    "design, pattern",
    [
        (DESIGN.replace("J1**2", "J3**2"), r"design.minimize: unknown name 'J3'"),
        (
            DESIGN.replace("range == target", "rnge == target"),
            r"design.subject_to: unknown name 'rnge'.*did you mean 'range'",
        ),
        (DESIGN.replace("range == target", "range = target"), r"design.subject_to: .*'='"),
        (DESIGN.replace("minimize: J1**2 + J2**2", "minimize: J1\n  maximize: range"), r"exactly one of 'minimize"),
        (DESIGN.replace("upper: 5000}}", "upper: 5000}, range: {lower: 0}}"), r"'range' is a quantity"),
        (DESIGN.replace("upper: 5000}, J2", "upper: -1}, J2"), r"lower bound 0 is above the upper bound -1"),
        (DESIGN.replace("{lower: 0, upper: 5000}, J2", "{lowr: 0}, J2"), r"design.variables.J1.lowr: unknown key"),
        (DESIGN.replace("range == target", "max_height >= 3"), r"max_height can only be bounded from above"),
        (
            DESIGN.replace("J2: {lower: 0, upper: 5000}", "J2: {lower: 0, upper: 5000}, s: {lower: 0}"),
            r"'s' is used nowhere",
        ),
        (DESIGN + "expect: {J9: {value: 1, source: x}}\n", r"expect.J9: cannot pin 'J9'"),
        (DESIGN + "expect: {J1: {value: 1}}\n", r"expect.J1: missing key 'source'"),
        (DESIGN + "expect: [{set: {k: 1}}]\n", r"expect\[0\].set.k: not a named parameter.*'K'"),
        (
            DESIGN + "solver: {transcription: colocation}\n",
            r"solver.transcription: expected one of .*did you mean 'collocation'",
        ),
        (DESIGN + "solver: {steps: 0}\n", r"solver.steps: expected a positive whole number"),
    ],
)
def test_bad_design_block_is_one_located_line(design, pattern):
    import re

    message = error_of(BASE + design)
    assert re.search(pattern, message), message
    assert message.startswith("bad.yaml:") and "\n" not in message


def test_check_shipped_problems_passes(capsys):
    code, out, _ = run(capsys, "check", PROBLEMS)
    assert code == 0, out
    assert "MISS" not in out
    for name in (
        "dumbbell_min_pulse",
        "dumbbell_min_pulse_paper",
        "vehicle_trebuchet_release",
        "floating_arm_release",
        "vehicle_trebuchet_design",
        "vehicle_trebuchet_counterweight",
        "pytrebuchet_hcw_design",
        "pytrebuchet_hcw_design_taut",
    ):
        assert name in out


def test_solve_rejects_bad_parameter_values_before_solving(capsys):
    code, out, err = run(capsys, "solve", MIN_PULSE, "--set", "K=-1")
    assert code == 2 and "flight.drag.K: must not be negative" in err and "Traceback" not in err
