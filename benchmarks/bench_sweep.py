"""Throughput of what-if studies and the latency of ``aim``.

The study: the shipped ``dumbbell_min_pulse.yaml`` over K in [0, 15] x target in [20, 60]
(20 x 10 = 200 cases; every one reachable). Each variant solves the whole grid into a fresh
store (every case verified by its CVODES re-simulation, as always), ``--repeat`` times; the
median wall time is reported (this machine's timings scatter by +-30 % from run to run):

- cold, 1 process: every case from the file's guess (the baseline of the ratios);
- warm, 1 process: along the continuation paths of :meth:`Grid.plan`;
- warm, 2 processes: the local pool (workers fork from this process);
- warm, Dask LocalCluster (2 worker processes, 1 thread each, on loopback): the cluster is
  started before the clock; its first sweep includes the workers rebuilding the problem
  (loading the compiled NLP from the disk cache), the second one is the steady state. Skipped
  (and said so) when ``distributed`` is not installed, or with ``--no-dask``.

Then ``aim``: a firing table over target 20..60 (41 entries) at K = 5, and the median time
of :meth:`Aimer.aim` for 100 random distances inside it (interpolation + one warm-started,
verified solve).

The machine may be shared: the load average is printed first, and every time is a median.

Run: ``python benchmarks/bench_sweep.py [--no-dask] [--repeat N]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from launchopt.problem import load
from launchopt.study import Grid, parse_axis, run_sweep
from launchopt.study.progress import Progress
from launchopt.study.table import Aimer, build_table

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems" / "dumbbell_min_pulse.yaml"
GRID = ["K=0:15:20", "target=20:60:10"]


def sweep(problem, grid, tmp: Path, label: str, repeat: int = 1, **kw) -> dict:
    walls = []
    for k in range(repeat):  # each into a fresh store; the median wall time is reported
        store = tmp / f"{label.replace(' ', '_').replace(',', '')}_{k}.sqlite"
        t0 = time.perf_counter()
        result = run_sweep(problem, grid, store, progress=Progress(grid.size, enabled=False), **kw)
        walls.append(time.perf_counter() - t0)
    wall = statistics.median(walls)
    rows = result.rows
    warm = [r["iterations"] for r in rows if r["warm_from"].startswith("case")]
    return {
        "label": label,
        "wall": wall,
        "rate": grid.size / wall,
        "failed": sum(r["status"] != "optimal" for r in rows),
        "iterations": statistics.mean(r["iterations"] for r in rows),
        "warm_iterations": statistics.median(warm) if warm else float("nan"),
        "case_ms": 1e3 * statistics.median(r["wall_time"] for r in rows),
        "rows": rows,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-dask", action="store_true", help="skip the Dask LocalCluster")
    parser.add_argument("--repeat", type=int, default=3, help="sweeps per variant (median wall time)")
    args = parser.parse_args()
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()), flush=True)
    dask = None
    if args.no_dask:
        dask = "skipped (--no-dask)"
    else:
        try:
            from distributed import LocalCluster
        except ImportError:
            dask = "skipped (distributed is not installed: pip install 'dask[distributed]')"
    problem = load(PROBLEM)
    grid = Grid([parse_axis(g) for g in GRID])
    problem.solve()  # builds (or loads) the compiled NLP once, outside every clock
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        n = args.repeat
        results.append(sweep(problem, grid, tmp, "cold, 1 process", n, workers=1, warm_starts=False))
        results.append(sweep(problem, grid, tmp, "warm, 1 process", n, workers=1))
        results.append(sweep(problem, grid, tmp, "cold, 2 processes", n, workers=2, warm_starts=False))
        results.append(sweep(problem, grid, tmp, "warm, 2 processes", n, workers=2))
        if dask is None:
            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                              dashboard_address=None) as cluster:
                address = cluster.scheduler_address
                results.append(sweep(problem, grid, tmp, "warm, dask 2 workers, first", scheduler=address))
                results.append(sweep(problem, grid, tmp, "warm, dask 2 workers", n, scheduler=address))
        base = results[0]
        print(f"sweep of {PROBLEM.name} over {' x '.join(GRID)} ({grid.size} cases, each verified)\n")
        print("| variant | wall (s) | solves/s | ratio | not optimal | mean iterations | median warm iterations "
              "| median case (ms) |")
        print("| --- | --- | --- | --- | --- | --- | --- | --- |")
        for r in results:
            print(f"| {r['label']} | {r['wall']:.2f} | {r['rate']:.0f} | {r['rate'] / base['rate']:.2f}x | "
                  f"{r['failed']} | {r['iterations']:.1f} | {r['warm_iterations']:g} | {r['case_ms']:.1f} |")
        if dask is not None:
            print(f"| warm, dask 2 workers | {dask} | | | | | | |")
        pool = next(r for r in results if r["label"] == "warm, 2 processes")
        dask = [r for r in results if r["label"] == "warm, dask 2 workers"]
        worst = max(abs(a["variables"][n] / b["variables"][n] - 1) for r in results[1:] for a, b in
                    zip(r["rows"], base["rows"]) for n in b["variables"] if b["variables"][n])
        print(f"\nlargest relative difference of a design variable from the cold baseline: {worst:.1e}")
        print(f"targets (issue 10): warm 2 processes >= 500 solves/s: {pool['rate']:.0f} "
              f"({'met' if pool['rate'] >= 500 and pool['failed'] == 0 else 'NOT met'})"
              + (f"; Dask within 1.5x of the pool: {pool['rate'] / dask[0]['rate']:.2f}x "
                 f"({'met' if pool['rate'] / dask[0]['rate'] <= 1.5 else 'NOT met'})" if dask else ""))

        K5 = problem.with_parameters({"K": "5"})
        table_store = tmp / "table.sqlite"
        t0 = time.perf_counter()
        _, table = build_table(K5, np.linspace(20, 60, 41), table_store, workers=1,
                               progress=Progress(41, enabled=False))
        build = time.perf_counter() - t0
        aimer = Aimer(K5, table)
        rng = np.random.default_rng(1)
        times, iterations, worst = [], [], 0.0
        for R in rng.uniform(20, 60, 100):
            t0 = time.perf_counter()
            sol = aimer.aim(float(R))
            times.append(time.perf_counter() - t0)
            iterations.append(sol.iterations)
            worst = max(worst, abs(sol.quantities["range"] - R) / R)
            assert sol.optimal, sol.message
        direct = []
        for R in rng.uniform(20, 60, 10):
            t0 = time.perf_counter()
            K5.with_parameters({"target": repr(float(R))}).solve(trajectory=False)
            direct.append(time.perf_counter() - t0)
        med = 1e3 * statistics.median(times)
        print(f"\naim: table of 41 entries built in {build:.2f} s; 100 distances: median {med:.1f} ms "
              f"(p90 {1e3 * np.percentile(times, 90):.1f} ms), median {statistics.median(iterations):g} NLP "
              f"iterations, range error <= {worst:.1e} (relative); a cold solve takes "
              f"{1e3 * statistics.median(direct):.1f} ms ({statistics.median(direct) * 1e3 / med:.1f}x). "
              f"target (issue 10) <= 4 ms: {'met' if med <= 4 else 'NOT met'}")


if __name__ == "__main__":
    main()
