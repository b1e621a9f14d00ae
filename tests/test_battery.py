"""Batteries of launchers over a fire area (``launchopt battery``).

The assignment is checked by hand on the dumbbell of ``dumbbell_min_pulse.yaml``: J1 pushes
load 1 along the rod (+x), J2 pushes load 2 up, so the centre of mass leaves with velocity
(J1, J2) / M (momentum). Hence

- a launcher cannot reach a point behind it (J1 >= 0: the centre of mass never moves
  towards -x), and
- the least cost C(d) = min J1^2 + J2^2 over the designs that throw d with >= 3 turns grows
  with d >= 0: with linear drag the horizontal and vertical motions are independent, so a
  design that throws d2 keeps its turns and flight time when J1 is scaled down to throw
  d1 < d2, and costs less.

So each point goes to the nearest launcher at or behind it. Each shot is compared with an
independent cold ``solve`` of its distance.
"""

from __future__ import annotations

import json

import pytest

from conftest import PROBLEMS, run_cli
from launchopt.problem import load
from launchopt.study.battery import parse_area, solve_battery, spread
from launchopt.study.progress import Progress
from launchopt.yamlfile import ProblemError

FILE = PROBLEMS / "dumbbell_min_pulse.yaml"


def quiet(n: int) -> Progress:
    return Progress(n, enabled=False)


@pytest.fixture(scope="module")
def problem():
    return load(FILE)


@pytest.fixture(scope="module")
def two(problem, tmp_path_factory):
    """Launchers at 0 and 50; points 20, 45, 60, 75 and -10 (behind both)."""
    store = tmp_path_factory.mktemp("battery") / "two.sqlite"
    return solve_battery(problem, [20, 45, 60, 75, -10], [0, 50], store, workers=1, progress=quiet(10))


def test_two_launchers_assignment_by_hand(two):
    """The nearest launcher at or behind each point (see the module docstring): 20 and 45 from
    x = 0 (x = 50 is in front of them), 60 and 75 from x = 50 (10 and 25 cost less than 60
    and 75); -10 lies behind both: listed as out of reach, not dropped."""
    by_target = {s.target: s for s in two.shots}
    assert [s.target for s in two.shots] == [20, 45, 60, 75, -10]  # in the order given
    assert {t: by_target[t].launcher for t in (20, 45, 60, 75)} == {20: 0, 45: 0, 60: 1, 75: 1}
    assert {t: by_target[t].distance for t in (20, 45, 60, 75)} == {20: 20, 45: 45, 60: 10, 75: 25}
    behind = by_target[-10]
    assert behind.launcher is None and behind.status == "out_of_reach" and not behind.variables
    assert "launcher 0 at x = 0 (distance -10) out of reach" in behind.message
    assert two.unreachable == (behind,)
    # the cost really grows with the distance (the hand argument, on the solved designs)
    costs = sorted((s.distance, s.objective) for s in two.shots if s.reached)
    assert all(a[1] < b[1] for a, b in zip(costs, costs[1:]))


def test_each_shot_equals_a_solve_of_its_distance(problem, two):
    """Every shot (solved warm along the distances) equals a cold solve of its own target."""
    for shot in two.shots:
        if not shot.reached:
            continue
        alone = problem.with_parameters({"target": repr(shot.distance)}).solve(trajectory=False)
        assert alone.status == "optimal"
        for name, value in alone.variables.items():
            assert shot.variables[name] == pytest.approx(value, rel=1e-6)
        assert shot.objective == pytest.approx(alone.objective, rel=1e-6)
        assert shot.quantities["range"] == pytest.approx(shot.distance, rel=1e-6)


def test_spread_covers_the_area_evenly():
    assert spread(30.0, 50.0, 4) == (32.5, 37.5, 42.5, 47.5)
    assert spread(30.0, 50.0, 1) == (40.0,)
    assert parse_area("30:50") == (30.0, 50.0)
    with pytest.raises(ProblemError, match="--containers 0"):
        spread(30.0, 50.0, 0)


def test_local_pool_gives_the_same_shots(problem, tmp_path):
    """More distances than one continuation path holds: the pool solves the paths in two
    processes, with the same plan as one process."""
    kw = dict(targets=spread(10.0, 62.0, 13), launchers=(0.0, 1.5))
    serial = solve_battery(problem, store_path=tmp_path / "s.sqlite", workers=1, progress=quiet(26), **kw)
    pooled = solve_battery(problem, store_path=tmp_path / "p.sqlite", workers=2, progress=quiet(26), **kw)
    assert pooled.result.backend == "processes 2" and len(pooled.result.rows) == 26
    for a, b in zip(serial.shots, pooled.shots):
        assert (a.launcher, a.status) == (b.launcher, b.status) == (1, "optimal")  # 1.5 is nearer behind each
        for name in a.variables:
            assert a.variables[name] == pytest.approx(b.variables[name], rel=1e-9)


def test_dask_gives_the_same_shots(problem, two, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        dask = solve_battery(problem, [20, 45, 60, 75, -10], [0, 50], tmp_path / "d.sqlite",
                             scheduler=cluster.scheduler_address, progress=quiet(10))
    assert dask.result.backend.startswith("dask")
    for a, b in zip(two.shots, dask.shots):
        assert (a.launcher, a.status) == (b.launcher, b.status)
        for name in a.variables:
            assert a.variables[name] == pytest.approx(b.variables[name], rel=1e-9)


def test_battery_cli_json_contract_and_plot(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(capsys, "battery", FILE, "--area", "30:90", "--containers", "3", "--launchers", "0,35",
                             "--workers", "1", "--json", "b.json", "--plot", "b.png")
    assert code == 0, err
    data = json.loads((tmp_path / "b.json").read_text())
    assert data["launchers"] == [0, 35] and data["area"] == [30, 90] and data["targets"] == [40, 60, 80]
    assert [s["launcher"] for s in data["shots"]] == [1, 1, 1]  # 5, 25, 45 from x = 35: nearer behind each
    for shot in data["shots"]:
        assert set(shot) >= {"target", "launcher", "status", "variables", "quantities"}
        assert shot["status"] == "optimal" and set(shot["variables"]) == {"J1", "J2"}
    assert (tmp_path / "b.png").stat().st_size > 20_000
    assert "reached           3 of 3" in out
    # a point out of reach: listed, exit 3
    code, out, err = run_cli(capsys, "battery", FILE, "--targets", "30,-5", "--workers", "1", "--json", "c.json")
    assert code == 3
    shots = json.loads((tmp_path / "c.json").read_text())["shots"]
    assert [s["status"] for s in shots] == ["optimal", "out_of_reach"] and shots[1]["launcher"] is None
    assert "unreachable       -5" in out


@pytest.mark.parametrize("args, option", [
    (["--targets", "20,abc"], "--targets"),
    (["--targets", ""], "--targets"),
    (["--area", "50:30", "--containers", "3"], "--area"),
    (["--area", "30", "--containers", "3"], "--area"),
    (["--area", "30:50"], "--containers"),
    (["--area", "30:50", "--containers", "0"], "--containers"),
    (["--targets", "20", "--area", "30:50", "--containers", "2"], "--targets"),
    ([], "--targets"),
    (["--targets", "20", "--launchers", "0,x"], "--launchers"),
    (["--targets", "20", "--launchers", "0,0"], "--launchers"),
    (["--targets", "20", "--param", "turns"], "--param"),
])
def test_battery_bad_input_is_one_line_exit_2(args, option, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(capsys, "battery", FILE, *args)
    assert code == 2 and option in err and len(err.strip().splitlines()) == 1, err


def test_a_battery_needs_level_ground(tmp_path, capsys):
    path = tmp_path / "roof.yaml"
    level = "flight: {drag: {law: linear, K: K, split: mass}}"
    path.write_text(FILE.read_text().replace(level, level[:-1] + ", ground: 3*step(x - 30)}"))
    code, _, err = run_cli(capsys, "battery", path, "--targets", "40")
    assert code == 2 and "flight.ground" in err


def test_readme_battery_example_runs(monkeypatch, tmp_path):
    """The README's Python example of a battery, as written (its store under out/ of a
    scratch directory)."""
    import re

    from conftest import ROOT

    code = re.search(r"### Batteries.*?```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S).group(1)
    monkeypatch.chdir(tmp_path)
    code = code.replace('"problems/', f'"{ROOT}/problems/')
    exec(compile(code, "README.md", "exec"), {})  # our own documentation
