"""Physical units: ``units: SI`` labels printed figures, JSON fields and plot axes; files
without it keep the seed paper's conditional units."""

from __future__ import annotations

import json

from conftest import PAPER, PEERS, PROBLEMS, run_cli
from launchopt.plots import plot_phase_portraits, plot_trajectory
from launchopt.problem import load, loads
from launchopt.units import units_of

SI_DUMBBELL = "units: SI\n" + (PROBLEMS / "dumbbell_min_pulse.yaml").read_text().split("expect:")[0]


def test_units_follow_from_what_each_name_is():
    """Masses, lengths, angles, rates, impulses and paper pulses, the drag, and a named
    parameter compared with a quantity, in the dumbbell (x, y lengths, w an angle) and in a
    trebuchet (every coordinate an angle)."""
    u = units_of(loads(SI_DUMBBELL, name="db"))
    assert u.si
    expected = {"m1": "kg", "m2": "kg", "h": "m", "g": "m/s^2", "x": "m", "w": "rad", "Dx": "m/s", "Dw": "rad/s",
                "J1": "N s", "J2": "N s", "Px": "m/s", "Py": "rad/s", "K": "kg/s", "target": "m", "turns": "rev",
                "range": "m", "flight_time": "s", "spin_rate": "rad/s", "release_angle": "rad"}
    assert {k: u.of(k) for k in expected} == expected
    t = units_of(load(PEERS / "pytrebuchet_hcw.yaml"))
    assert {k: t.of(k) for k in ("u", "v", "w", "l3", "Ia", "m1", "sling_tension", "min_normal_force", "K",
                                  "diameter", "rho", "nu", "lift_off_time")} == {
        "u": "rad", "v": "rad", "w": "rad", "l3": "m", "Ia": "kg m^2", "m1": "kg", "sling_tension": "N",
        "min_normal_force": "N", "K": "kg/m", "diameter": "m", "rho": "kg/m^3", "nu": "m^2/s", "lift_off_time": "s"}
    assert t.of("f") == ""  # a name nothing says the unit of: none rather than a guess


def test_conditional_units_name_only_angles():
    u = units_of(load(PAPER / "dumbbell.yaml"))
    assert not u.si and u.of("range") == "" and u.of("w") == "rad"
    assert u.axis("x") == "(conditional units)" and u.axis("w") == "(rad)"
    assert u.describe()["fields"]["range"] == "conditional units"


def test_si_solve_prints_and_writes_units(tmp_path, capsys):
    path = tmp_path / "db_si.yaml"
    path.write_text(SI_DUMBBELL)
    code, out, _ = run_cli(capsys, "solve", path, "--json", tmp_path / "s.json")
    assert code == 0
    assert "units             SI (m, kg, s, N, N s for impulses, rad)" in out
    assert "J1 = 717.37" in out and " N s   in [0, 5000]" in out
    assert "range 40 m, flight_time 3.26830" in out and " s, revolutions" in out
    data = json.loads((tmp_path / "s.json").read_text())
    assert data["units"]["system"] == "SI" and data["units"]["fields"]["J1"] == "N s"
    assert data["units"]["fields"]["range"] == "m"


def test_peer_files_are_si_and_paper_files_conditional(capsys):
    for path in PEERS.glob("*.yaml"):
        assert load(path).units == "SI", path
    for path in PAPER.glob("*.yaml"):
        assert load(path).units == "conditional", path
    code, out, _ = run_cli(capsys, "simulate", PAPER / "dumbbell.yaml")
    assert code == 0 and "units             conditional units (the seed paper's; angles in rad)" in out
    assert "range             26.78416294\n" in out  # no unit after a conditional value


def test_plot_axes_carry_units():
    si = loads(SI_DUMBBELL, name="db")
    traj = si.simulate()
    fig = plot_trajectory(traj, units=units_of(si))
    assert fig.axes[0].get_xlabel() == "x (m)" and fig.axes[0].get_ylabel() == "y (m)"
    portraits = plot_phase_portraits(traj, units=units_of(si))
    labels = {ax.get_xlabel() for ax in portraits.axes} | {ax.get_ylabel() for ax in portraits.axes}
    assert {"w (rad)", "dw/dt (rad/s)", "x (m)", "dx/dt (m/s)", "t (s)"} <= labels
    paper = load(PAPER / "dumbbell.yaml")
    fig = plot_trajectory(paper.simulate(), units=units_of(paper))
    assert fig.axes[0].get_xlabel() == "x (conditional units)"


def test_unknown_unit_system_is_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text(SI_DUMBBELL.replace("units: SI", "units: imperial"))
    code, _, err = run_cli(capsys, "simulate", path)
    assert code == 2 and "units" in err and len(err.strip().splitlines()) == 1
