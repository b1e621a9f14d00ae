"""Problem files: strict reading, expressions, --set, custom mechanisms in YAML."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import launchopt
from launchopt import ProblemError, models
from launchopt.simulate import Pulses, Throw, simulate

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "problems" / "paper"

DUMBBELL = """
model: {name: dumbbell, initial: {x: 0, y: 0, w: pi/2}}
parameters: {h: 5, m1: 25, m2: 25, Px: 8.23, Py: 8.23, K: 5}
launch: {pulses: paper, Px: Px, Py: Py}
flight: {drag: {law: linear, K: K}}
"""


def error_of(text: str) -> str:
    with pytest.raises(ProblemError) as info:
        launchopt.loads(text, filename="bad.yaml").simulate()
    message = str(info.value)
    assert "\n" not in message
    return message


def test_contract_files_have_the_named_parameters():
    expected = {
        "dumbbell.yaml": {"h", "m1", "m2", "Px", "Py", "K"},
        "pendulum_dumbbell.yaml": {"h", "m1", "m2", "Du", "Dv", "Dw", "K"},
        "vehicle_trebuchet.yaml": {"t_release", "K"},
        "floating_arm.yaml": {"t_release", "K"},
    }
    for name, params in expected.items():
        problem = launchopt.load(PAPER / name)
        assert params <= set(problem.parameters), name


def test_file_equals_direct_throw():
    problem = launchopt.loads(DUMBBELL)
    traj = problem.simulate()
    direct = simulate(Throw(models.get("dumbbell"), launch=Pulses("paper", {"Px": 8.23, "Py": 8.23}),
                            drag=launchopt.Drag(K=5)))
    assert traj.range == pytest.approx(direct.range, rel=1e-12)
    assert traj.revolutions == pytest.approx(direct.revolutions, rel=1e-12)


def test_set_overrides_named_parameter_and_dependents():
    text = DUMBBELL.replace("Py: 8.23,", "Py: Px,")
    base = launchopt.loads(text)
    changed = base.with_parameters({"Px": "2*4"})
    values = changed.values()
    assert values["Px"] == 8 and values["Py"] == 8  # Py = Px follows the override
    direct = simulate(Throw(models.get("dumbbell"), launch=Pulses("paper", {"Px": 8.0, "Py": 8.0}),
                            drag=launchopt.Drag(K=5)))
    assert changed.simulate().range == pytest.approx(direct.range, rel=1e-12)
    assert base.values()["Px"] == 8.23  # the original is untouched (frozen)


def test_set_unknown_parameter_suggests():
    with pytest.raises(ProblemError, match=r"no named parameter 'k'.*did you mean 'K'"):
        launchopt.loads(DUMBBELL).with_parameters({"k": 3})


@pytest.mark.parametrize(
    "text, pattern",
    [
        (DUMBBELL + "flght: {}\n", r"bad.yaml:6: flght: unknown key \(did you mean 'flight'\?\)"),
        (DUMBBELL.replace("law: linear", "law: linaer"), r"flight.drag.law: expected one of .*did you mean 'linear'"),
        (DUMBBELL.replace("name: dumbbell", "name: dumbel"), r"unknown model 'dumbel' \(did you mean 'dumbbell'\?\)"),
        (
            DUMBBELL.replace("Px: Px, Py", "Px: [1], Py"),
            r"bad.yaml:4: launch.Px: expected a number or an expression, got a list",
        ),
        (DUMBBELL.replace("Px: Px, Py", "Px: 2 +* 3, Py"), r"launch.Px: malformed expression '2 \+\* 3' at column 3"),
        (DUMBBELL.replace("Px: Px, Py", "Px: __import__('os'), Py"), r"launch.Px: .*'__'"),
        (DUMBBELL.replace("Px: Px, Py", "Px: os.system(1), Py"), r"launch.Px: .*attribute access"),
        (DUMBBELL.replace("Px: Px, Py", "Px: Pz, Py"), r"unknown name 'Pz' in 'Pz' \(did you mean 'P[xy]'\?\)"),
        (DUMBBELL.replace("Px: Px, Py", "Px: evil(3), Py"), r"unknown function 'evil'"),
        (DUMBBELL.replace("x: 0, y: 0", "x: 0, z: 0"), r"model.initial.z: not a coordinate or rate"),
        (DUMBBELL.replace("pulses: paper", "pulses: papr"), r"launch.pulses: expected one of paper, impulse"),
        (DUMBBELL.replace("Px: Px, Py: Py", "Px: Px").replace("Py: 8.23, ", ""), r"missing pulse 'Py'"),
        ("model: [dumbbell\n", r"bad.yaml:\d+: not valid YAML"),
        ("- 1\n- 2\n", r"the file: expected a mapping"),
        (DUMBBELL + "model: dumbbell\n", r"duplicate key"),
        ("parameters: {a: 1}\n", r"missing key 'model'"),
        (DUMBBELL + "solver: {rtol: -1}\n", r"solver.rtol: expected a positive number"),
        (DUMBBELL + "design: {}\n", r"design: missing key .variables."),
        (DUMBBELL + "sweep: {}\n", r"sweep: a sweep solves the design block"),
        (DUMBBELL.replace("K: 5}", "K: -5}"), r"flight.drag.K: must not be negative"),
    ],
)
def test_bad_input_is_one_located_line(text, pattern):
    import re

    assert re.search(pattern, error_of(text)), error_of(text)


def test_preset_fills_parameters_and_launch_values():
    problem = launchopt.loads("model: {name: vehicle_trebuchet, preset: paper}\n")
    assert problem.values()["t_release"] == pytest.approx(0.62)
    traj = problem.simulate()
    assert traj.release.t == pytest.approx(0.62)
    with pytest.raises(ProblemError, match="no preset 'papr'.*did you mean 'paper'"):
        launchopt.loads("model: {name: vehicle_trebuchet, preset: papr}\n")


def test_trebuchet_needs_a_release_time():
    assert "needs 'release" in error_of("model: vehicle_trebuchet\n")


CUSTOM_M4 = """
model:
  custom:
    name: my_dumbbell
    coordinates: [x, y, w]
    parameters: {h: 5, m1: 25, m2: 50}
    points:
      load1: {x: x, y: y, mass: m1}
      load2: {x: x + h*sin(w), y: y - h*cos(w), mass: m2}
    initial: {w: pi/2}
    spin: w
    pulses:
      paper: {Px: x, Py: w}
      impulse: {J1: {point: load1, direction: 0}, J2: {point: load2, direction: pi/2}}
    links: [[load1, load2]]
parameters: {K: 7}
launch: {pulses: impulse, J1: 600, J2: 3000}
flight: {drag: {law: linear, K: K}}
"""


def test_custom_yaml_mechanism_matches_builtin():
    traj = launchopt.loads(CUSTOM_M4).simulate()
    builtin = simulate(
        Throw(
            models.get("dumbbell"),
            parameters=dict(m2=50),
            launch=Pulses("impulse", {"J1": 600, "J2": 3000}),
            drag=launchopt.Drag(K=7),
        )
    )
    for key in ("range", "flight_time", "revolutions", "spin_rate"):
        assert getattr(traj, key) == pytest.approx(getattr(builtin, key), rel=1e-9), key


def test_custom_mechanism_errors_are_located():
    bad = CUSTOM_M4.replace("mass: m2}", "mass: m3}")
    assert re_search(r"model.custom.points.load2.mass: unknown name 'm3'.*did you mean", error_of(bad))
    bad = CUSTOM_M4.replace("spin: w", "spin: q")
    assert "model.custom.spin: not a coordinate" in error_of(bad)
    bad = CUSTOM_M4.replace("links:", "linx:")
    assert "model.custom.linx: unknown key (did you mean 'links'?)" in error_of(bad)


def re_search(pattern, text):
    import re

    return re.search(pattern, text)


@pytest.mark.parametrize(
    "case, paper_T",
    [
        (dict(Dw=18, Du=13.5, Dv=0, h=2), 2.5),
        (dict(Dw=25, Du=10, Dv=0, h=2), 3.4),
        (dict(Dw=10, Du=25, Dv=0, h=2), 1.4),
        (dict(Dw=16, Du=16, Dv=0, h=2), 2.17),
    ],
)
def test_paper_potential_reproduces_the_papers_times(case, paper_T):
    """The seed's eq 8 (P = g (2 m1 + m2) y2) as a custom mechanism gives the paper's T (figs 10-15).

    Its centre of mass falls at (2 m1 + m2)/(m1 + m2) g = 1.5 g, the correct one at g, with
    the same launch velocity: flight times and ranges differ by exactly 1.5. The paper's
    times are read off its captions to 2-3 digits, hence the 3 % (a reproduction, not a
    physics check).
    """
    paper = launchopt.load(PAPER / "pendulum_dumbbell_paper_potential.yaml").with_parameters(case).simulate()
    correct = launchopt.load(PAPER / "pendulum_dumbbell.yaml").with_parameters(case).simulate()
    assert correct.flight_time / paper.flight_time == pytest.approx(1.5, rel=1e-8)
    assert correct.range / paper.range == pytest.approx(1.5, rel=1e-8)  # integrated at rtol 1e-12
    assert paper.flight_time == pytest.approx(paper_T, rel=0.03)
    # the deliberately different model still conserves its own energy
    e = paper.flight.energy
    assert np.max(np.abs(e - e[0])) / abs(e[0]) < 1e-7


def test_set_may_only_use_earlier_parameters():
    text = DUMBBELL.replace("Px: 8.23, Py: 8.23", "Px: 8.23, Py: Px")
    with pytest.raises(ProblemError, match=r"^override Px: unknown name 'Py'"):
        launchopt.loads(text).with_parameters({"Px": "Py"})
    with pytest.raises(ProblemError, match=r"^--set Px: unknown name 'Py'"):  # as the command line names it
        launchopt.loads(text).with_parameters({"Px": "Py"}, "--set")


def test_file_parameters_override_preset_launch_values():
    problem = launchopt.loads("model: {name: vehicle_trebuchet, preset: paper}\nparameters: {t_release: 0.9}\n")
    assert problem.simulate().release.t == pytest.approx(0.9)
