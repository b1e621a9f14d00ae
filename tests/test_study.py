"""What-if studies: sweeps equal individual solves, every back end gives the same results, the
store survives killed workers and killed sweeps, firing tables and aim."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from launchopt.cli import main
from launchopt.problem import load
from launchopt.study import Grid, parse_axis, run_sweep
from launchopt.study.grid import PATH_LENGTH, Axis
from launchopt.study.progress import Progress
from launchopt.study.table import Aimer, FiringTable, build_table
from launchopt.yamlfile import ProblemError

ROOT = Path(__file__).resolve().parents[1]
MIN_PULSE = ROOT / "problems" / "dumbbell_min_pulse.yaml"


def quiet(total):
    return Progress(total, enabled=False)


def small_grid():
    return Grid([parse_axis("K=0:15:3"), parse_axis("target=20:60:4")])


@pytest.fixture(scope="module")
def problem():
    return load(MIN_PULSE)


@pytest.fixture(scope="module")
def serial_rows(problem, tmp_path_factory):
    grid = small_grid()
    result = run_sweep(problem, grid, tmp_path_factory.mktemp("serial") / "s.sqlite", workers=1,
                       progress=quiet(grid.size))
    assert result.complete and result.solved == grid.size
    return result.rows


# -- the plan -----------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(60,), (4, 7), (7, 4), (2, 3, 5), (1, 1), (1, 6)])
def test_plan_solves_every_case_once_along_neighbours(shape):
    grid = Grid([Axis(f"p{i}", tuple(float(v) for v in range(n))) for i, n in enumerate(shape)])
    first, later = grid.plan()
    seen = [c.index for p in first + later for c in p.cases]
    assert sorted(seen) == list(range(grid.size))
    first_cases = {c.index for p in first for c in p.cases}
    for path in first + later:
        if path.warm_from is not None:
            assert path.warm_from in first_cases  # rows start from a case solved before them
        chain = ([grid.case(path.warm_from)] if path.warm_from is not None else []) + list(path.cases)
        for a, b in zip(chain, chain[1:]):  # neighbours: one axis, one step
            moved = [abs(a.values[k] - b.values[k]) for k in a.values]
            assert sorted(moved)[-1] == 1.0 and sum(moved) == 1.0, (a, b)
    if len(shape) == 1:
        assert max(len(p.cases) for p in first) <= PATH_LENGTH


def test_grid_syntax_errors_are_one_line():
    for text, pattern in [("K", "expected NAME=START:STOP:COUNT"), ("K=0:1", "START:STOP:COUNT"),
                          ("K=0:1:0", "COUNT >= 1"), ("K=a,b", "list of numbers"), ("K=0:inf:3", "START:STOP")]:
        with pytest.raises(ProblemError, match=pattern):
            parse_axis(text)
    with pytest.raises(ProblemError, match="given twice"):
        Grid([parse_axis("K=1,2"), parse_axis("K=3")])
    assert parse_axis("K=0:15:4").values == (0.0, 5.0, 10.0, 15.0)


# -- results ------------------------------------------------------------------------------


def test_sweep_equals_individual_solves(problem, serial_rows):
    assert [r["case"] for r in serial_rows] == list(range(12))
    for row in serial_rows:
        direct = problem.with_parameters({k: repr(v) for k, v in row["parameters"].items()}).solve()
        assert row["status"] == direct.status == "optimal"
        for name, value in direct.variables.items():
            assert row["variables"][name] == pytest.approx(value, rel=1e-6)
        assert row["quantities"]["range"] == pytest.approx(row["parameters"]["target"], rel=1e-7)
        assert row["quantities"]["revolutions"] >= 3 - 1e-6
        assert row["deviation"] < 1e-6  # every case is verified by its own re-simulation
    warm = [r for r in serial_rows if r["warm_from"].startswith("case")]
    cold = [r for r in serial_rows if r["warm_from"] == "cold"]
    assert len(cold) == 1 and len(warm) == 11  # one cold start, then continuation
    assert sum(r["iterations"] for r in warm) / len(warm) < cold[0]["iterations"]


def test_local_pool_gives_the_same_results(problem, serial_rows, tmp_path):
    grid = small_grid()
    result = run_sweep(problem, grid, tmp_path / "p.sqlite", workers=2, progress=quiet(grid.size))
    assert result.backend == "processes 2"
    assert all(not r["worker"].endswith(f":{os.getpid()}") for r in result.rows)  # solved in the workers
    _same_rows(result.rows, serial_rows)


def test_dask_gives_the_same_results(problem, serial_rows, tmp_path):
    distributed = pytest.importorskip("distributed")
    grid = small_grid()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        result = run_sweep(problem, grid, tmp_path / "d.sqlite", scheduler=cluster.scheduler_address,
                           progress=quiet(grid.size))
    assert result.backend.startswith("dask")
    assert all(str(os.getpid()) not in r["worker"] for r in result.rows)  # solved on the cluster's workers
    _same_rows(result.rows, serial_rows)


def _same_rows(rows, reference):
    assert [r["case"] for r in rows] == [r["case"] for r in reference]
    for a, b in zip(rows, reference):
        assert a["status"] == b["status"]
        assert a["warm_from"] == b["warm_from"]  # the same continuation plan
        for name in b["variables"]:
            assert a["variables"][name] == pytest.approx(b["variables"][name], rel=1e-9)


def test_resume_skips_stored_cases_and_changed_files_are_refused(problem, tmp_path):
    grid = small_grid()
    store = tmp_path / "r.sqlite"
    first = run_sweep(problem, grid, store, workers=1, progress=quiet(grid.size))
    again = run_sweep(problem, grid, store, workers=1, progress=quiet(grid.size))
    assert again.solved == 0 and again.skipped == grid.size and again.rows == first.rows
    changed = tmp_path / "changed.yaml"
    changed.write_text(MIN_PULSE.read_text().replace("turns: 3", "turns: 4"))
    with pytest.raises(ProblemError, match="different problem"):
        run_sweep(load(changed), grid, store, workers=1, progress=quiet(grid.size))
    with pytest.raises(ProblemError, match="another grid"):
        run_sweep(problem, Grid([parse_axis("K=0:15:4"), parse_axis("target=20:60:4")]), store, workers=1,
                  progress=quiet(16))
    with pytest.raises(ProblemError, match="named parameters"):  # changed in memory, not in the file
        run_sweep(problem.with_parameters({"turns": "4"}), grid, store, workers=1, progress=quiet(grid.size))


def test_a_failing_case_does_not_stop_the_sweep(problem, tmp_path):
    grid = Grid([parse_axis("target=40,2000,60")])  # 2000 is out of reach (best 802)
    result = run_sweep(problem, grid, tmp_path / "f.sqlite", workers=1, progress=quiet(3))
    status = {r["parameters"]["target"]: r for r in result.rows}
    assert status[40.0]["status"] == status[60.0]["status"] == "optimal"
    assert status[2000.0]["status"] == "out_of_reach"
    assert status[2000.0]["warm_from"].startswith("cold retry")  # retried cold before it was recorded
    assert status[60.0]["warm_from"] == "case 0"  # continues from the last optimum


# -- killed workers and killed sweeps -----------------------------------------------------------


def _children(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


def _stored(store: Path) -> list[tuple]:
    if not store.exists():
        return []
    try:
        db = sqlite3.connect(str(store), timeout=5)
        rows = db.execute('SELECT "case", status, J1, J2 FROM cases ORDER BY "case"').fetchall()
        db.close()
        return rows
    except sqlite3.OperationalError:
        return []


def _start_sweep(store: Path, *extra):
    cmd = [sys.executable, "-m", "launchopt", "sweep", str(MIN_PULSE), "--grid", "K=0:15:8",
           "--grid", "target=20:60:10", "--store", str(store), *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_for_rows(proc, store: Path, count: int, limit: float = 120.0) -> None:
    t0 = time.time()
    while len(_stored(store)) < count:
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < limit
        time.sleep(0.02)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="finds the workers through /proc")
def test_killed_worker_then_rerun_completes_every_case_exactly_once(tmp_path):
    store = tmp_path / "k.sqlite"
    proc = _start_sweep(store, "--workers", "2")
    _wait_for_rows(proc, store, 12)
    workers = _children(proc.pid)
    assert workers, "the sweep has no worker processes"
    os.kill(workers[0], signal.SIGKILL)
    out, err = proc.communicate(timeout=120)
    before = _stored(store)
    assert proc.returncode == 4, err
    assert "run the same command again to resume" in err
    assert 12 <= len(before) < 80
    again = subprocess.run([sys.executable, "-m", "launchopt", "sweep", str(MIN_PULSE), "--grid", "K=0:15:8",
                            "--grid", "target=20:60:10", "--store", str(store), "--workers", "2"],
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    after = _stored(store)
    assert [r[0] for r in after] == list(range(80))  # every case, exactly once (the case is the key)
    assert set(before) <= set(after)  # nothing stored before was lost or rewritten
    assert f"found {len(before)} in the store" in again.stdout


def test_sigkilled_sweep_keeps_every_finished_case_and_no_half_row(tmp_path):
    store = tmp_path / "s.sqlite"
    proc = _start_sweep(store, "--workers", "2")
    _wait_for_rows(proc, store, 10)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, at once
    proc.communicate(timeout=60)
    db = sqlite3.connect(str(store))
    assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    rows = db.execute('SELECT status, objective, J1, J2, quantities FROM cases').fetchall()
    db.close()
    assert len(rows) >= 10
    for status, objective, J1, J2, quantities in rows:  # complete rows only
        assert status == "optimal" and math.isfinite(objective) and J1 > 0 and J2 > 0
        assert json.loads(quantities)["range"] > 0


# -- command line, CSV, plots -------------------------------------------------------------------


def test_sweep_cli_csv_contract_and_plot(tmp_path, capsys):
    code = main(["sweep", str(MIN_PULSE), "--grid", "K=0:10:3", "--grid", "target=30:50:3", "--store",
                 str(tmp_path / "c.sqlite"), "--csv", str(tmp_path / "c.csv"), "--plot", str(tmp_path / "c.png"),
                 "--workers", "1"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "9 optimal" in out and "\r" not in err  # no progress bar when not on a terminal
    with (tmp_path / "c.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 9
    assert {"K", "target", "status", "objective", "J1", "J2"} <= set(rows[0])
    for r in rows:
        assert float(r["objective"]) == pytest.approx(float(r["J1"]) ** 2 + float(r["J2"]) ** 2, rel=1e-9)
    assert (tmp_path / "c.png").stat().st_size > 20_000


def test_sweep_block_in_the_file(tmp_path, capsys):
    path = tmp_path / "block.yaml"
    path.write_text(MIN_PULSE.read_text().split("sweep:")[0] + "sweep:\n  grid: {K: [1, 2], target: 30:40:2}\n"
                    f"  store: {tmp_path / 'b.sqlite'}\n")
    assert main(["sweep", str(path), "--workers", "1"]) == 0
    assert "4 optimal" in capsys.readouterr()[0]
    assert len(_stored(tmp_path / "b.sqlite")) == 4


@pytest.mark.parametrize("extra, pattern", [
    (["--grid", "Q=0:1:2"], "no named parameter 'Q'"),
    (["--grid", "K=0:1"], "expected START:STOP:COUNT"),
    (["--workers", "0"], "--workers 0: expected at least 1"),
    ([], "no --grid given and the file has no sweep block"),
    (["--grid", "K=1,2", "--store", "x.txt"], "--store x.txt: expected a file name ending in"),
])
def test_sweep_bad_input_is_one_line(extra, pattern, capsys):
    assert main(["sweep", str(ROOT / "problems" / "dumbbell_min_pulse_paper.yaml"), *extra]) == 2
    err = capsys.readouterr()[1]
    assert pattern in err and "Traceback" not in err and len(err.strip().splitlines()) <= 2


# -- firing tables and aim ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def table(problem, tmp_path_factory):
    path = tmp_path_factory.mktemp("table") / "t.sqlite"
    result, table = build_table(problem, np.linspace(20, 100, 9), path, workers=1, progress=quiet(9))  # numpy too
    assert result.complete
    return table


def test_table_entries_and_limits(problem, table):
    assert table.parameter == "target"
    assert list(table.ranges) == [20 + 10 * k for k in range(9)]
    hi = table.limits["max"]
    # the longest throw within the bounds: both impulses at their bound, re-simulated independently
    sim = problem.with_parameters({"target": "100"}).simulate({"J1": 5000, "J2": 5000})

    assert hi == pytest.approx(sim.range, rel=1e-7)
    below = problem.with_parameters({"target": repr(hi - 1)}).solve()
    above = problem.with_parameters({"target": repr(hi + 1)}).solve()
    assert below.status == "optimal" and above.status == "out_of_reach"
    # the shortest: J1 = 0 gives the centre of mass no horizontal speed, range 0 exactly; the
    # tie-break (the file's objective) picks the smallest J2 that still turns 3 times, which is
    # the pinned optimum's J2 (its spin constraint alone fixes J2)
    limits = json.loads(table.meta["limits"])
    assert table.limits["min"] == pytest.approx(0.0, abs=1e-6)
    assert limits["min_design"]["J1"] == pytest.approx(0.0, abs=1e-6)
    assert limits["min_design"]["J2"] == pytest.approx(problem.expect[0].values["J2"].value, rel=1e-5)


def test_aim_inside_the_table_matches_a_direct_solve(problem, table):
    aimer = Aimer(problem, table)
    for R in (33.3, 47.0, 71.25):
        sol = aimer.aim(R)
        direct = problem.with_parameters({"target": repr(R)}).solve()
        assert sol.status == "optimal" and "interpolated in the firing table" in sol.message
        for name, value in direct.variables.items():
            assert sol.variables[name] == pytest.approx(value, rel=1e-6)
        assert sol.quantities["range"] == pytest.approx(R, rel=1e-7)


def test_aim_outside_says_so(problem, table):
    aimer = Aimer(problem, table)
    far = aimer.aim(table.limits["max"] + 50)
    assert far.status == "out_of_reach" and "beyond the longest reachable range" in far.message
    outside = aimer.aim(120.0)  # reachable, beyond the table: solved from the nearest entry
    assert outside.status == "optimal" and "nearest table entry" in outside.message
    other = Aimer(problem.with_parameters({"K": "7"}), table)
    assert other.table is None and other.unmatched  # a table of other settings is not used


def test_aim_cli_json_contract(table, tmp_path, capsys):
    store = tmp_path / "t.sqlite"
    code = main(["table", str(MIN_PULSE), "--range", "20:60:5", "--store", str(store), "--workers", "1",
                 "--plot", str(tmp_path / "t.png")])
    out = capsys.readouterr()[0]
    assert code == 0 and "reachable range" in out
    code = main(["aim", str(MIN_PULSE), "--range", "45", "--table", str(store), "--json", str(tmp_path / "a.json")])
    assert code == 0
    d = json.loads((tmp_path / "a.json").read_text())
    assert d["status"] == "optimal" and set(d["variables"]) == {"J1", "J2"}
    assert d["quantities"]["range"] == pytest.approx(45, rel=1e-7)
    assert main(["aim", str(MIN_PULSE), "--range", "5000", "--table", str(store)]) == 3
    assert "beyond the longest reachable range" in capsys.readouterr()[0]
    assert FiringTable.load(store).ranges.size == 5


def test_continuation_does_not_stay_on_a_lower_release_peak(tmp_path):
    """The range of a trebuchet is multi-peaked in the release time; along K the highest
    peak moves to another lobe (between K = 5 and 10). The sweep must find it there too: its
    values are the independent reference's (sympy + DOP853, problems/vehicle_trebuchet_release.yaml)."""
    problem = load(ROOT / "problems" / "vehicle_trebuchet_release.yaml")
    grid = Grid([parse_axis("K=0:10:6")])
    rows = run_sweep(problem, grid, tmp_path / "t.sqlite", workers=1, progress=quiet(6)).rows
    by_K = {r["parameters"]["K"]: r for r in rows}
    assert all(r["warm_from"] != "cold" for r in rows[1:])  # solved by continuation
    for case in problem.expect:
        K = case.overrides.get("K", 5.0)
        if K in by_K:
            for name, pin in case.values.items():
                found = by_K[K]["variables"].get(name, by_K[K]["quantities"].get(name))
                assert found == pytest.approx(pin.value, rel=1e-6), (K, name)
    assert by_K[10.0]["variables"]["t_release"] > 0.95  # the other lobe


def test_a_case_that_raises_is_recorded_and_the_path_goes_on(problem, tmp_path):
    grid = Grid([parse_axis("K=5,-1,6")])  # a negative drag coefficient is bad input for that case
    rows = run_sweep(problem, grid, tmp_path / "e.sqlite", workers=1, progress=quiet(3)).rows
    assert [r["status"] for r in rows] == ["optimal", "error", "optimal"]
    assert "must not be negative" in rows[1]["message"]
    assert rows[2]["warm_from"] == "case 0"  # continues from the last optimum


def test_secant_predictor_is_exact_on_a_line_and_only_on_one_axis():
    from launchopt.optimize.solution import Solution
    from launchopt.study.paths import secant

    def sol(J, w):
        return Solution("optimal", "", J * J, {"J": J}, {}, {}, (), 0, "", 0, 0, "",
                        warm={"w": np.array(w), "flight_time": 2.0 + J, "fscale": 1.0, "mesh": {"steps": 200}})

    a, b = ({"K": 1.0, "t": 0.0}, sol(1.0, [1.0, 3.0])), ({"K": 2.0, "t": 0.0}, sol(2.0, [2.0, 5.0]))
    p = secant(a, b, {"K": 3.5, "t": 0.0})
    assert p.variables["J"] == pytest.approx(3.5)
    assert p.warm["w"] == pytest.approx([3.5, 8.0]) and p.warm["flight_time"] == pytest.approx(5.5)
    assert p.warm["fscale"] == 1.0 and p.warm["mesh"] == {"steps": 200}
    assert secant(a, b, {"K": 3.0, "t": 1.0}) is None  # a turn of the path: no line through it
    assert secant(a, b, {"K": 0.0, "t": 0.0}) is None  # backwards


def test_multipliers_are_blended_unscaled():
    """IPOPT's multipliers scale with 1 / fscale: the same true multiplier stored under two
    objective scales must blend to itself, whatever the scales."""
    from launchopt.optimize.solution import Solution
    from launchopt.study.paths import along

    def sol(fscale):
        return Solution("optimal", "", 1.0, {"J": 1.0}, {}, {}, (), 0, "", 0, 0, "",
                        warm={"lam_g": np.array([6.0 / fscale]), "fscale": fscale})

    for t in (-0.25, 0.5, 1.0):
        mixed = along(sol(2.0), sol(3.0), t)
        assert mixed.warm["lam_g"] * mixed.warm["fscale"] == pytest.approx([6.0])


def test_a_problem_changed_in_memory_is_its_own_study(problem, tmp_path):
    """with_parameters in Python counts like --set: another study, never mixed, never cached as the file."""
    grid = Grid([parse_axis("target=30,40")])
    two = run_sweep(problem.with_parameters({"turns": "2"}), grid, tmp_path / "a.sqlite", workers=1, progress=quiet(2))
    three = run_sweep(problem, grid, tmp_path / "b.sqlite", workers=1, progress=quiet(2))
    assert all(r["quantities"]["revolutions"] >= 3 - 1e-6 for r in three.rows)
    assert min(r["quantities"]["revolutions"] for r in two.rows) < 3 - 1e-3  # turns = 2 binds lower
    with pytest.raises(ProblemError, match="named parameters"):
        run_sweep(problem, grid, tmp_path / "a.sqlite", workers=1, progress=quiet(2))


def test_resume_continues_with_the_same_secant(problem, tmp_path):
    grid = Grid([parse_axis("K=1:4:7")])
    store = tmp_path / "s.sqlite"
    full = run_sweep(problem, grid, store, workers=1, progress=quiet(7)).rows
    db = sqlite3.connect(str(store))
    with db:
        db.execute('DELETE FROM cases WHERE "case" IN (3, 4)')
    db.close()
    resumed = run_sweep(problem, grid, store, workers=1, progress=quiet(7)).rows
    assert [r["case"] for r in resumed] == list(range(7))
    assert resumed[3]["warm_from"] == full[3]["warm_from"] == "case 2 + secant from case 1"
    assert resumed[3]["variables"] == full[3]["variables"]  # the same start: the same result, bit for bit


def test_table_parameter_must_be_a_range_target(problem):
    from launchopt.study.table import range_parameter

    assert range_parameter(problem) == "target"
    with pytest.raises(ProblemError, match="--param turns: not the target of a range constraint"):
        range_parameter(problem, "turns")


def test_store_paths_with_uri_characters_and_foreign_databases(problem, tmp_path, capsys):
    odd = tmp_path / "a#b%c.sqlite"
    code = main(["sweep", str(MIN_PULSE), "--grid", "target=30,40", "--store", str(odd), "--csv",
                 str(tmp_path / "o.csv"), "--workers", "1"])
    assert code == 0, capsys.readouterr()[1]
    assert (tmp_path / "o.csv").read_text().count("\n") == 3
    foreign = tmp_path / "foreign.sqlite"
    db = sqlite3.connect(str(foreign))
    db.execute("CREATE TABLE meta (a, b)")
    db.close()
    assert main(["sweep", str(MIN_PULSE), "--grid", "target=30", "--store", str(foreign)]) == 2
    assert "not a launchopt results store" in capsys.readouterr()[1]
    assert main(["sweep", str(MIN_PULSE), "--grid", "K=0:1:100000000000"]) == 2
    assert "more than" in capsys.readouterr()[1]


def test_dask_workers_with_several_threads(problem, tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    grid = Grid([parse_axis("K=0:15:4"), parse_axis("target=20:60:3")])
    with distributed.LocalCluster(n_workers=1, threads_per_worker=3, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        rows = run_sweep(problem, grid, tmp_path / "t.sqlite", scheduler=cluster.scheduler_address,
                         progress=quiet(grid.size)).rows
        code = main(["sweep", str(MIN_PULSE), "--grid", "target=30,35", "--store", str(tmp_path / "c.sqlite"),
                     "--scheduler", cluster.scheduler_address])  # the command line connects, then sweeps
    assert [r["status"] for r in rows] == ["optimal"] * grid.size
    assert code == 0 and f"dask {cluster.scheduler_address}" in capsys.readouterr()[0]


def test_ctrl_c_in_process_stops_between_cases(tmp_path):
    store = tmp_path / "i.sqlite"
    proc = subprocess.Popen([sys.executable, "-m", "launchopt", "sweep", str(MIN_PULSE), "--grid", "K=0:15:40",
                             "--store", str(store), "--workers", "1"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _wait_for_rows(proc, store, 3)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "run the same command again to resume" in err
    rows = _stored(store)
    assert 3 <= len(rows) < 40 and all(r[1] == "optimal" for r in rows)  # no case stored as an error


@pytest.mark.parametrize("buffered", [True, False])
@pytest.mark.parametrize("target, code", [("40", 0), ("2000", 3)])
def test_a_closed_pipe_loses_no_output_file_and_keeps_the_exit_code(tmp_path, buffered, target, code):
    """``launchopt solve ... | head -1``: the JSON is written before the summary is printed,
    and the exit code is the solve's, whether Python buffers stdout or not."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED" or not buffered}
    if not buffered:
        env["PYTHONUNBUFFERED"] = "1"
    proc = subprocess.Popen([sys.executable, "-m", "launchopt", "solve", str(MIN_PULSE), "--set", f"target={target}",
                             "--json", str(tmp_path / "s.json")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=env)
    proc.stdout.close()  # the reader goes away before anything is printed
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == code, err
    assert "internal error" not in err and "Traceback" not in err and "Exception ignored" not in err
    assert json.loads((tmp_path / "s.json").read_text())["status"] == ("optimal" if code == 0 else "out_of_reach")


def test_tables_are_found_per_range_parameter_and_old_stores_open(problem, tmp_path, monkeypatch):
    from launchopt.study.table import default_table_path, find_table

    monkeypatch.chdir(tmp_path)
    assert find_table(problem, "target") is None  # no out/ yet
    path = default_table_path(problem, [30.0, 40.0], "target")
    assert "-target-" in path.name
    copy = tmp_path / "elsewhere" / MIN_PULSE.name  # the same file from another path: the same study
    copy.parent.mkdir()
    copy.write_text(MIN_PULSE.read_text())
    assert default_table_path(load(copy), [30.0, 40.0], "target") == path
    build_table(problem, [30.0, 40.0], path, workers=1, progress=quiet(2))
    assert find_table(load(copy), "target") == path
    db = sqlite3.connect(str(path))  # a store written before solver options were recorded
    with db:
        db.execute("DELETE FROM meta WHERE key = 'solver'")
    db.close()
    assert FiringTable.load(path).ranges.size == 2


def test_ctrl_c_is_left_alone_when_the_parent_ignores_it(tmp_path):
    """A shell script's background job inherits SIGINT ignored: the sweep must not stop on it."""
    store = tmp_path / "bg.sqlite"
    proc = subprocess.Popen([sys.executable, "-c", "import signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); "
                             "from launchopt.cli import main; sys.exit(main(sys.argv[1:]))", "sweep", str(MIN_PULSE),
                             "--grid", "target=30:40:6", "--store", str(store), "--workers", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_rows(proc, store, 2)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert len(_stored(store)) == 6


# -- scheduler addresses ------------------------------------------------------------------


@pytest.mark.parametrize("address, pattern", [
    ("garbage://x", r"--scheduler 'garbage://x': unknown scheme 'garbage'; expected tcp://HOST:PORT"),
    ("", r"--scheduler '': empty"),
    ("   ", r"--scheduler '   ': empty"),
    ("tcp://127.0.0.1:99999", r"port '99999' is not a number from 1 to 65535"),
    ("tcp://127.0.0.1:0", r"port '0' is not a number from 1 to 65535"),
    ("127.0.0.1", r"--scheduler '127.0.0.1': expected HOST:PORT, got '127.0.0.1'"),
    ("tcp://", r"no location after tcp://"),
    ("tcp://:8786", r"expected HOST:PORT after tcp://"),
    ("tcp://a b:1", r"contains spaces"),
    ("tcp://a/b:1", r"'a/b' is not a host name"),
    ("tcp://" + "h" * 100_000 + ":1", r"--scheduler 'tcp://h{70,}\.\.\.': "),
])
def test_malformed_scheduler_addresses_are_one_line_at_once(address, pattern, tmp_path, capsys):
    store = tmp_path / "s.sqlite"
    t0 = time.perf_counter()
    code = main(["sweep", str(MIN_PULSE), "--grid", "target=30,35", "--store", str(store), "--scheduler", address])
    err = capsys.readouterr()[1]
    assert code == 2 and err.count("\n") == 1 and re.search(pattern, err), err
    assert len(err) < 300 and "Traceback" not in err
    assert time.perf_counter() - t0 < 3 and not store.exists()  # before any work, without connecting


def test_scheduler_address_forms():
    from launchopt.study.runner import SchedulerError, check_scheduler_address

    for good in ("tcp://127.0.0.1:8786", "localhost:8786", "tls://scheduler.example.org:8786", "ws://h:80",
                 "wss://h-1.x:443", "tcp://[::1]:8786", "inproc://192.0.2.2/5932/1", " tcp://h:1 "):
        assert check_scheduler_address(good) == good.strip()
    for bad in ("garbage://x", "", "http://h:80", "tcp://h:port", "tcp://h:-1", "h:65536", None):
        with pytest.raises(SchedulerError):
            check_scheduler_address(bad)


def _closed_port() -> int:
    import socket

    with socket.socket() as s:  # a port that was free a moment ago: nothing listens there
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("command", ["sweep", "table"])
@pytest.mark.parametrize("address", ["closed", "tcp://10.255.255.1:8786"])
def test_unreachable_schedulers_end_in_exit_2_within_10_s(command, address, tmp_path, capsys):
    """A closed port, and an unroutable address (where a proxy may answer in another protocol:
    Dask then tried to allocate 3 EiB), are one line and exit 2 within 10 s, nothing stored."""
    pytest.importorskip("distributed")
    address = f"tcp://127.0.0.1:{_closed_port()}" if address == "closed" else address
    store = tmp_path / "s.sqlite"
    argv = ["--grid", "target=30,35"] if command == "sweep" else ["--range", "30:35:2"]
    t0 = time.perf_counter()
    code = main([command, str(MIN_PULSE), *argv, "--store", str(store), "--scheduler", address])
    elapsed = time.perf_counter() - t0
    err = capsys.readouterr()[1]
    assert code == 2 and err.count("\n") == 1, err
    assert re.search(rf"--scheduler '{re.escape(address)}': cannot connect \(", err), err
    assert "Traceback" not in err and "MemoryError" not in err
    assert elapsed <= 10 and not store.exists()


def test_unreachable_scheduler_from_the_library(problem, tmp_path):
    pytest.importorskip("distributed")
    from launchopt.study.runner import SchedulerError

    with pytest.raises(SchedulerError, match=r"^scheduler address 'tcp://127.0.0.1:\d+': cannot connect"):
        run_sweep(problem, small_grid(), tmp_path / "l.sqlite", scheduler=f"tcp://127.0.0.1:{_closed_port()}")
    with pytest.raises(ProblemError, match="unknown scheme"):
        build_table(problem, [30, 35], tmp_path / "t.sqlite", scheduler="garbage://x")
    assert not (tmp_path / "l.sqlite").exists() and not (tmp_path / "t.sqlite").exists()


@pytest.fixture
def fake_scheduler():
    """A TCP server that is not a Dask scheduler: it answers in HTTP (as a proxy on an
    unroutable address did) or, with ``silent``, accepts and never answers."""
    import socket
    import threading

    servers = []

    def start(silent: bool) -> str:
        server = socket.socket()
        server.bind(("127.0.0.1", 0))
        server.listen()
        servers.append(server)

        def serve():
            while True:
                try:
                    conn, _ = server.accept()
                except OSError:
                    return
                if not silent:
                    conn.sendall(b"HTTP/1.1 400 Bad Request\r\nconnection: close\r\ncontent-length: 0\r\n\r\n")
                    conn.close()
                else:
                    servers.append(conn)  # held open, never answered

        threading.Thread(target=serve, daemon=True).start()
        return f"tcp://127.0.0.1:{server.getsockname()[1]}"

    yield start
    for s in servers:
        s.close()


@pytest.mark.parametrize("silent", [False, True])
def test_a_server_that_is_not_a_scheduler_is_exit_2_within_10_s(silent, fake_scheduler, tmp_path, capsys):
    pytest.importorskip("distributed")
    address = fake_scheduler(silent)
    t0 = time.perf_counter()
    code = main(["sweep", str(MIN_PULSE), "--grid", "target=30,35", "--store", str(tmp_path / "s.sqlite"),
                 "--scheduler", address])
    elapsed = time.perf_counter() - t0
    err = capsys.readouterr()[1]
    assert code == 2 and err.count("\n") == 1, err
    expected = "no answer within 5 s" if silent else "the reply is not Dask's protocol"
    assert f"--scheduler '{address}': cannot connect ({expected}" in err, err
    assert elapsed <= 10 and (silent or elapsed < 3)


# -- damaged stores -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def finished_stores(tmp_path_factory):
    """A finished sweep store and a finished firing-table store (to be damaged by copies)."""
    root = tmp_path_factory.mktemp("stores")
    sweep, table = root / "sweep.sqlite", root / "table.sqlite"
    assert main(["sweep", str(MIN_PULSE), "--grid", "target=30,35", "--store", str(sweep), "--workers", "1"]) == 0
    assert main(["table", str(MIN_PULSE), "--range", "30:35:2", "--store", str(table), "--workers", "1"]) == 0
    return sweep, table


def _commands(kind: str, store: Path, tmp_path: Path) -> list[list[str]]:
    if kind == "sweep":
        return [["sweep", str(MIN_PULSE), "--grid", "target=30,35", "--store", str(store), "--workers", "1",
                 "--csv", str(tmp_path / "o.csv")]]
    return [["table", str(MIN_PULSE), "--range", "30:35:2", "--store", str(store), "--workers", "1"],
            ["aim", str(MIN_PULSE), "--range", "32", "--table", str(store)]]


def _damaged_copy(source: Path, target: Path, damage: str, seed: int = 0) -> Path:
    import random
    import shutil

    shutil.copy(source, target)
    if damage == "cases dropped":
        db = sqlite3.connect(str(target))
        db.execute("DROP TABLE cases")
        db.commit()
        db.close()
        return target
    rng = random.Random(seed)
    data = bytearray(target.read_bytes())
    if damage == "pages after the first":  # the schema survives, the tables' pages are noise
        data[4096:] = bytes(rng.randrange(256) for _ in range(len(data) - 4096))
    else:  # a few random bytes at random places
        for _ in range(8):
            at = rng.randrange(len(data))
            data[at:at + 16] = bytes(rng.randrange(256) for _ in range(16))
    target.write_bytes(bytes(data))
    return target


@pytest.mark.parametrize("kind", ["sweep", "table"])
@pytest.mark.parametrize("damage", ["cases dropped", "pages after the first"])
def test_damaged_stores_are_one_line_exit_2_naming_the_file(kind, damage, finished_stores, tmp_path, capsys):
    source = finished_stores[0] if kind == "sweep" else finished_stores[1]
    store = _damaged_copy(source, tmp_path / "damaged.sqlite", damage)
    for argv in _commands(kind, store, tmp_path):
        code = main(argv)
        err = capsys.readouterr()[1]
        last = err.strip().splitlines()[-1]
        assert code == 2 and "internal error" not in err and "Traceback" not in err, (argv, err)
        assert re.match(rf"launchopt: error: --(store|table) {re.escape(str(store))}: ", last), last
        assert "damaged" in last or "not a launchopt results store" in last, last
        assert err.count("\n") <= 2  # the "sweeping ..." / "firing table ..." line, then the error


@pytest.mark.parametrize("seed", range(6))
def test_random_bytes_in_a_store_never_an_internal_error(seed, finished_stores, tmp_path, capsys):
    for kind, source in zip(("sweep", "table"), finished_stores):
        store = _damaged_copy(source, tmp_path / f"{kind}.sqlite", "random", seed)
        for argv in _commands(kind, store, tmp_path):
            code = main(argv)
            err = capsys.readouterr()[1]
            assert code in (0, 2, 3, 4) and "internal error" not in err and "Traceback" not in err, (argv, err)
            if code == 2:
                assert str(store) in err.strip().splitlines()[-1], err
