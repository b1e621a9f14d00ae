"""The study commands of the command line: ``sweep``, ``table`` and ``aim``.

Their contract for scripts::

    launchopt sweep FILE [--grid NAME=START:STOP:COUNT ...] [--set ...] [--store PATH] [--csv PATH]
                         [--plot PATH] [--workers N] [--scheduler ADDRESS]
    launchopt table FILE --range START:STOP:COUNT [--set ...] [--store PATH] [--csv PATH] [--plot PATH]
                         [--workers N] [--scheduler ADDRESS]
    launchopt aim FILE --range R [--set ...] [--table PATH] [--json PATH] [--plot PATH]
    launchopt battery FILE (--targets X1,X2,... | --area START:STOP --containers N) [--launchers P1,P2,...]
                      [--param NAME] [--set ...] [--json PATH] [--plot PATH] [--store PATH] [--workers N]
                      [--scheduler ADDRESS]
    launchopt dispersion FILE [--set ...] --sigma NAME=VALUE ... [--samples N] [--radius R] [--at NAME=VALUE ...]
                         [--seed S] [--json PATH] [--plot PATH]

``battery`` exits 0 when every impact point is reached, 3 when some are out of reach, 4 when
a solve failed or a worker died; ``sweep`` and ``table`` exit 0 once every case is stored
(whatever the cases' statuses; the store and the CSV have them), 4 when a worker died
(re-run to resume); ``aim`` exits like ``solve``: 0 optimal, 3 out of reach, 4 failed.
"""

from __future__ import annotations

import hashlib
import json
import math
import statistics
import sys
from collections.abc import Callable
from pathlib import Path

from .messages import shorten
from .problem import Problem, load
from .study.grid import Grid, grid_from_mapping, parse_axis, parse_range
from .units import units_of
from .yamlfile import ProblemError


def add_parsers(sub, output_path: Callable) -> None:
    """Add the study commands to the CLI's subparsers."""
    sweep = sub.add_parser("sweep", help="solve the design block over a grid of named parameters (what-if study)")
    sweep.add_argument("file", help="problem file (YAML) with a design block")
    sweep.add_argument("--grid", action="append", default=[], metavar="NAME=START:STOP:COUNT",
                       help="a swept named parameter (repeat for more axes; default: the file's sweep block)")
    _common(sweep)
    sweep.add_argument("--store", metavar="PATH", help="SQLite results store (resumed when it holds this sweep)")
    sweep.add_argument("--csv", metavar="PATH", help="also export every case as CSV")
    sweep.add_argument("--plot", metavar="PATH", help="picture of the objective over the swept parameters (PNG)")
    table = sub.add_parser("table", help="firing table: the optimal design against target range, with its limits")
    table.add_argument("file", help="problem file (YAML) with a 'range == NAME' constraint")
    table.add_argument("--range", required=True, metavar="START:STOP:COUNT", help="target ranges of the table")
    table.add_argument("--param", metavar="NAME", help="the range parameter (default: from 'range == NAME')")
    _common(table)
    table.add_argument("--store", metavar="PATH", help="SQLite store of the table (default out/tables/...)")
    table.add_argument("--csv", metavar="PATH", help="also export the table as CSV")
    table.add_argument("--plot", metavar="PATH", help="picture of the table: design and revolutions against range")
    aim = sub.add_parser("aim", help="the design for one target distance, from the firing table when there is one")
    aim.add_argument("file", help="problem file (YAML) with a 'range == NAME' constraint")
    aim.add_argument("--range", required=True, type=float, metavar="R", help="target range")
    aim.add_argument("--param", metavar="NAME", help="the range parameter (default: from 'range == NAME')")
    aim.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override a named parameter")
    aim.add_argument("--table", metavar="PATH", help="firing table store (default: the one 'launchopt table' wrote)")
    aim.add_argument("--json", metavar="PATH", help="write status, variables, quantities as JSON (like solve)")
    aim.add_argument("--plot", metavar="PATH", help="picture of the throw (PNG)")
    battery = sub.add_parser("battery", help="several launchers covering a fire area: each impact point by its "
                                             "cheapest launcher")
    battery.add_argument("file", help="problem file (YAML) with a 'range == NAME' constraint")
    battery.add_argument("--targets", metavar="X1,X2,...", help="impact points along x")
    battery.add_argument("--area", metavar="START:STOP", help="the fire area, covered by --containers impacts")
    battery.add_argument("--containers", type=int, metavar="N", help="impacts spread evenly over --area")
    battery.add_argument("--launchers", metavar="P1,P2,...", default="0", help="launcher positions (default 0)")
    battery.add_argument("--param", metavar="NAME", help="the range parameter (default: from 'range == NAME')")
    _common(battery)
    battery.add_argument("--store", metavar="PATH", help="SQLite store of the solves (default out/batteries/...)")
    battery.add_argument("--json", metavar="PATH", help="write the battery and its shots as JSON")
    battery.add_argument("--plot", metavar="PATH", help="picture of the scene: launchers, trajectories, impacts")
    disp = sub.add_parser("dispersion", help="landing dispersion: scattered parameters and pulses, linear and Monte "
                                             "Carlo")
    disp.add_argument("file", help="problem file (YAML)")
    disp.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override a named parameter")
    disp.add_argument("--sigma", action="append", default=[], metavar="NAME=VALUE",
                      help="standard deviation of a named parameter or design variable (VALUE%% relative); repeat")
    disp.add_argument("--samples", type=int, default=None, metavar="N", help="Monte-Carlo throws (default 100000)")
    disp.add_argument("--radius", type=float, default=1.0, metavar="R",
                      help="share of throws landing within R of the target range (default 1)")
    disp.add_argument("--at", action="append", default=[], metavar="NAME=VALUE",
                      help="design values (every design variable) instead of the optimum")
    disp.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    disp.add_argument("--json", metavar="PATH", help="write the statistics as JSON")
    disp.add_argument("--plot", metavar="PATH", help="landing histogram with the target band and the linear estimate")


def _common(parser) -> None:
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override a named parameter")
    parser.add_argument("--workers", type=int, metavar="N", help="local processes (default: one per core)")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster (pip install 'launchopt[dask]')")


def _key(*parts) -> str:
    return hashlib.sha256(json.dumps(parts, default=str).encode()).hexdigest()[:12]


def _grid(args, problem: Problem) -> Grid:
    if args.grid:
        return Grid([parse_axis(text) for text in args.grid])
    if problem.sweep is None:
        raise ProblemError(f"{args.file}: no --grid given and the file has no sweep block "
                           "(e.g. --grid K=0:15:20 --grid target=20:60:10)")
    return Grid(grid_from_mapping(dict(problem.sweep.grid), "sweep.grid"))


def _check_workers(args) -> None:
    if args.workers is not None and args.workers < 1:
        raise ProblemError(f"--workers {args.workers}: expected at least 1")


def _axis_text(grid: Grid) -> str:
    return " x ".join(f"{shorten(a.name)} ({len(a.values)} values {a.values[0]:g}..{a.values[-1]:g})"
                      for a in grid.axes)


def _study_inputs(args, output_path: Callable, parse_sets: Callable) -> tuple[Path | None, Path | None, Problem]:
    """The output paths (checked before any work) and the problem of a sweep or a table."""
    _check_workers(args)
    if args.scheduler is not None:
        from .study.runner import SchedulerError, check_scheduler_address

        try:
            check_scheduler_address(args.scheduler)
        except SchedulerError as err:
            raise _scheduler_error(err) from None
    csv_path = output_path("--csv", args.csv, (".csv",))
    plot_path = output_path("--plot", args.plot, (".png",))
    return csv_path, plot_path, load(args.file, parse_sets(args.set), "--set")


def _scheduler_error(err) -> ProblemError:
    return ProblemError(f"--scheduler {shorten(str(err.address))!r}: {err.detail}")


def _connect(args):
    """The Dask client of ``--scheduler``, connected before any work (None without it)."""
    if args.scheduler is None:
        return None
    from .study.runner import SchedulerError, connect_scheduler

    try:
        return connect_scheduler(args.scheduler)
    except SchedulerError as err:
        raise _scheduler_error(err) from None


def _resumable(store: Path, what: str, run: Callable):
    """``run()``, or the exit code when a worker died (4) or the user interrupted (130): the
    finished ``what`` are in the store, and re-running resumes."""
    from .study.runner import WorkerDied

    try:
        return run(), None
    except WorkerDied as err:
        reason, code = str(err), 4
    except KeyboardInterrupt:
        reason, code = "interrupted", 130
    print(f"launchopt: {reason}; the finished {what} are in {store}: run the same command again to resume",
          file=sys.stderr)
    return None, code


def run_sweep_command(args, output_path: Callable, parse_sets: Callable) -> int:
    """``launchopt sweep``."""
    from .study.paths import problem_ref
    from .study.runner import check_axes, run_sweep

    csv_path, plot_path, problem = _study_inputs(args, output_path, parse_sets)
    grid = _grid(args, problem)
    check_axes(problem, grid)  # before the progress line: a bad axis is one line
    store = args.store or (problem.sweep.store if problem.sweep and problem.sweep.store else None)
    store = Path(store) if store else \
        Path("out") / "sweeps" / f"{problem.name}-{_key(problem_ref(problem).key, grid.to_dict())}.sqlite"
    output_path("--store", str(store), (".sqlite", ".db", ".sqlite3"))
    client = _connect(args)
    try:
        print(f"{problem.name}: sweeping {grid.size} cases over {_axis_text(grid)} -> {store}", file=sys.stderr,
              flush=True)
        result, code = _resumable(store, "cases", lambda: run_sweep(problem, grid, store, workers=args.workers,
                                                                    scheduler=client))
    finally:
        if client is not None:
            client.close()
    if result is None:
        return code
    written = _exports(result.store, csv_path, plot_path, problem)  # before printing: a closed pipe loses nothing
    rate = f" ({result.solved / result.elapsed:.1f} cases/s)" if result.solved and result.elapsed > 0 else ""
    iterations = [r["iterations"] for r in result.rows if r["warm_from"].startswith("case")]
    statuses = sorted(result.statuses.items(), key=lambda kv: kv[0] != "optimal")
    print(f"{problem.name}: {grid.size} cases over {_axis_text(grid)}")
    print(f"  status            {', '.join(f'{n} {s}' for s, n in statuses)}")
    print(f"  this run          solved {result.solved}, found {result.skipped} in the store, "
          f"{result.elapsed:.2f} s{rate}, {result.backend}")
    if iterations:
        print(f"  warm starts       {len(iterations)} cases, median {statistics.median(iterations):g} IPOPT iterations")
    print(f"  store             {store}")
    for path in written:
        print(f"  wrote {path}")
    return 0


def _exports(store_path: Path, csv_path: Path | None, plot_path: Path | None, problem: Problem | None = None
             ) -> list[Path]:
    """Write the CSV and the picture of a study; returns what was written."""
    from .study.store import open_store

    written = []
    if csv_path:
        with open_store(store_path) as store:
            written.append(store.export_csv(csv_path))
    if plot_path:
        from .plots.study import save_study_plot

        try:
            plot_path.parent.mkdir(parents=True, exist_ok=True)
            written.append(save_study_plot(store_path, plot_path, units_of(problem) if problem else None))
        except OSError as err:
            raise ProblemError(f"--plot {plot_path}: cannot write ({err.strerror or err})") from None
    return written


def run_table_command(args, output_path: Callable, parse_sets: Callable) -> int:
    """``launchopt table``."""
    from .study.table import build_table, default_table_path, range_parameter

    csv_path, plot_path, problem = _study_inputs(args, output_path, parse_sets)
    ranges = parse_range(args.range, "--range")
    parameter = range_parameter(problem, args.param)
    store = Path(args.store) if args.store else default_table_path(problem, ranges, parameter)
    output_path("--store", str(store), (".sqlite", ".db", ".sqlite3"))
    client = _connect(args)
    try:
        print(f"{problem.name}: firing table of {len(ranges)} ranges -> {store}", file=sys.stderr, flush=True)
        done, code = _resumable(store, "entries", lambda: build_table(problem, ranges, store, parameter,
                                                                      args.workers, client))
    finally:
        if client is not None:
            client.close()
    if done is None:
        return code
    result, table = done
    written = _exports(result.store, csv_path, plot_path, problem)
    print(table_text(problem, table))
    print(f"  store  {store}   ({result.solved} solved in {result.elapsed:.2f} s, {result.skipped} from the store)")
    for path in written:
        print(f"  wrote {path}")
    return 0


def table_text(problem: Problem, table) -> str:
    """The firing table as text, with its limits and how far a 1 % error of each design
    variable and a change of 0.5 of K move each entry's landing (``dR ...`` columns)."""
    from .study.table import K_CHANGE, PULSE_ERROR, landing_precision

    names = list(problem.design.names)
    p = table.parameter
    lo, hi = table.limits.get("min", math.nan), table.limits.get("max", math.nan)
    fmt = lambda v: f"{v:.6g}" if math.isfinite(v) else "not determined"  # noqa: E731
    lines = [f"{problem.name}: firing table over {p}  (reachable range {fmt(lo)} .. {fmt(hi)})"]
    errors = [f"dR {100 * PULSE_ERROR:g}%{n}" for n in names]
    with_k = "K" in problem.parameters and "K" not in names
    errors += [f"dR K+-{K_CHANGE:g}"] if with_k else []
    head = [p, "status", *names, "revolutions", "flight_time", *errors]
    lines.append("  " + "".join(f"{h:>14}" for h in head))
    for r in sorted(table.all_rows, key=lambda r: r["parameters"][p]):
        q = r["quantities"]
        cells = [f"{r['parameters'][p]:.6g}", r["status"], *(f"{r['variables'].get(n, math.nan):.8g}" for n in names),
                 f"{q.get('revolutions', math.nan):.6g}", f"{q.get('flight_time', math.nan):.6g}"]
        if r["status"] == "optimal":
            case = problem.with_parameters({p: repr(float(r["parameters"][p]))})
            precision = landing_precision(case, r["variables"])
            cells += [f"{abs(precision.get(k, math.nan)):.4g}" for k in names + (["K"] if with_k else [])]
        lines.append("  " + "".join(f"{c:>14}" for c in cells))
    return "\n".join(lines)


def run_aim_command(args, output_path: Callable, parse_sets: Callable, solution_text: Callable,
                    status_exit: dict) -> int:
    """``launchopt aim``."""
    from dataclasses import replace

    from .study.table import Aimer, find_table, landing_precision, precision_text, range_parameter

    json_path = output_path("--json", args.json, (".json",))
    plot_path = output_path("--plot", args.plot, (".png",))
    problem = load(args.file, parse_sets(args.set), "--set")
    if not math.isfinite(args.range):
        raise ProblemError(f"--range {args.range}: expected a finite distance")
    table_path = Path(args.table) if args.table else find_table(problem, range_parameter(problem, args.param))
    if args.table and not table_path.is_file():
        raise ProblemError(f"--table {table_path}: no such firing table (make it with 'launchopt table')")
    aimer = Aimer(problem, table_path, args.param)
    if aimer.unmatched:
        print(f"launchopt: note: {table_path} was made from another version of the file, other --set values, "
              "other solver options or another range parameter; solving directly", file=sys.stderr)
    sol = aimer.aim(args.range, trajectory=plot_path is not None)
    case = problem.with_parameters({aimer.parameter: repr(args.range)})
    if sol.optimal:  # the answer's precision: how far pulse and drag errors move its landing
        sol = replace(sol, sensitivities={**sol.sensitivities, "precision": landing_precision(case, sol.variables)})
    written = []
    if json_path:
        try:
            json_path.parent.mkdir(parents=True, exist_ok=True)
            json_path.write_text(json.dumps({**sol.to_dict(), "units": units_of(problem).describe()}, indent=1))
        except OSError as err:
            raise ProblemError(f"--json {json_path}: cannot write ({err.strerror or err})") from None
        written.append(json_path)
    if plot_path and sol.trajectory is not None:
        from .plots import save_throw_plots

        written += save_throw_plots(sol.trajectory, plot_path, units_of(problem))
    args.exit_code = status_exit[sol.status]  # kept if the reader of the output goes away
    if sol.constraints or sol.variables:  # after the files: a closed pipe (| head) loses nothing
        print(solution_text(case, sol))
        if sol.optimal:
            print(precision_text(sol.sensitivities.get("precision", {})))
    else:
        print(f"{problem.name}: {aimer.parameter} = {args.range:g}\n  status            {sol.status}: {sol.message}")
    for path in written:
        print(f"  wrote {path}")
    return status_exit[sol.status]



def _battery_points(args) -> tuple[tuple[float, ...], tuple[float, float] | None]:
    """The impact points of ``--targets``, or of ``--area`` with ``--containers``."""
    from .study.battery import parse_area, parse_targets, spread

    if (args.targets is None) == (args.area is None):
        raise ProblemError("battery: give either --targets X1,X2,... or --area START:STOP with --containers N")
    if args.targets is not None:
        if args.containers is not None:
            raise ProblemError("--containers: goes with --area, not with --targets")
        return parse_targets(args.targets), None
    if args.containers is None:
        raise ProblemError(f"--area {shorten(args.area)}: needs --containers N (how many impacts cover it)")
    area = parse_area(args.area)
    return spread(*area, args.containers), area


def run_battery_command(args, output_path: Callable, parse_sets: Callable, status_exit: dict) -> int:
    """``launchopt battery``."""
    from .study.battery import check_level_ground, parse_launchers, shot_trajectories, solve_battery
    from .study.table import range_parameter

    targets, area = _battery_points(args)
    launchers = parse_launchers(args.launchers)
    json_path = output_path("--json", args.json, (".json",))
    args.csv = None  # a battery writes no CSV
    _, plot_path, problem = _study_inputs(args, output_path, parse_sets)
    range_parameter(problem, args.param)  # bad input before any work
    check_level_ground(problem)
    if args.store:
        output_path("--store", args.store, (".sqlite", ".db", ".sqlite3"))
    client = _connect(args)
    try:
        print(f"{problem.name}: battery of {len(launchers)} launcher{'s' * (len(launchers) != 1)}, "
              f"{len(targets)} impact points", file=sys.stderr, flush=True)
        battery, code = _resumable(Path(args.store or "out/batteries"), "solves", lambda: solve_battery(
            problem, targets, launchers, args.store, args.param, args.workers, client, area=area))
    finally:
        if client is not None:
            client.close()
    if battery is None:
        return code
    written = []
    if json_path:
        try:
            json_path.parent.mkdir(parents=True, exist_ok=True)
            json_path.write_text(json.dumps({**battery.to_dict(), "units": units_of(problem).describe()}, indent=1))
        except OSError as err:
            raise ProblemError(f"--json {json_path}: cannot write ({err.strerror or err})") from None
        written.append(json_path)
    if plot_path:
        from .plots.scene import plot_battery

        try:
            plot_battery(battery, shot_trajectories(problem, battery), plot_path, units_of(problem).axis("x"))
        except OSError as err:
            raise ProblemError(f"--plot {plot_path}: cannot write ({err.strerror or err})") from None
        written.append(plot_path)
    statuses = {s.status for s in battery.shots}
    code = status_exit["failed"] if statuses & {"failed", "error"} else \
        status_exit["out_of_reach"] if "out_of_reach" in statuses else status_exit["optimal"]
    args.exit_code = code  # kept if the reader of the output goes away
    print(battery_text(problem, battery))
    for path in written:
        print(f"  wrote {path}")
    return code


def battery_text(problem: Problem, battery) -> str:
    """The battery as text: one row per impact point, the unreachable ones listed."""
    names = list(problem.design.names)
    where = ", ".join(f"{p:g}" for p in battery.launchers)
    area = f" over the fire area {battery.area[0]:g} .. {battery.area[1]:g}" if battery.area else ""
    lines = [f"{problem.name}: battery of {len(battery.launchers)} launcher{'s' * (len(battery.launchers) != 1)} "
             f"at x = {where}, {len(battery.shots)} impact points{area}",
             f"  each point by the launcher with the {'least' if battery.sense == 'minimize' else 'greatest'} "
             f"{battery.objective}, solved for {battery.parameter} = impact - launcher's x"]
    head = ["impact", "launcher", "at x", battery.parameter, "status", "objective", *names, "flight_time"]
    lines.append("  " + "".join(f"{h:>13}" for h in head))
    for s in battery.shots:
        fmt = lambda v: f"{v:.8g}" if v is not None and math.isfinite(v) else "-"  # noqa: E731
        cells = [f"{s.target:.6g}", "-" if s.launcher is None else str(s.launcher),
                 "-" if s.position is None else f"{s.position:g}", fmt(s.distance), s.status, fmt(s.objective),
                 *(fmt(s.variables.get(n)) for n in names), fmt(s.quantities.get("flight_time"))]
        lines.append("  " + "".join(f"{c:>13}" for c in cells))
    missed = battery.unreachable
    lines.append(f"  reached           {len(battery.shots) - len(missed)} of {len(battery.shots)}, total objective "
                 f"{battery.total:.10g}")
    for s in missed:
        lines.append(f"  unreachable       {s.target:g}: {s.message}")
    r = battery.result
    lines.append(f"  solves            {len(r.rows)} distances ({r.solved} solved in {r.elapsed:.2f} s, {r.skipped} "
                 f"from the store, {r.backend}); store {r.store}")
    return "\n".join(lines)


def _at_values(items, problem: Problem) -> dict[str, float]:
    """``--at NAME=VALUE`` for every design variable."""
    names = list(problem.variable_names)
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not sep or not math.isfinite(number):
            raise ProblemError(f"--at {shorten(item)!r}: expected NAME=VALUE with a number, e.g. --at J1=700")
        if name not in names:
            from .yamlfile import suggestion

            raise ProblemError(f"--at {shorten(name)}: not a design variable of {problem.name}{suggestion(name, names)}"
                               f"; design variables: {', '.join(names) or 'none'}")
        out[name] = number
    missing = [n for n in names if n not in out]
    if out and missing:
        raise ProblemError(f"--at: give every design variable (missing {', '.join(missing)})")
    return out


def run_dispersion_command(args, output_path: Callable, parse_sets: Callable, status_exit: dict) -> int:
    """``launchopt dispersion``."""
    from .study.dispersion import DEFAULT_SAMPLES, MAX_SAMPLES, check_sigmas, dispersion, dispersion_text, parse_sigma

    json_path = output_path("--json", args.json, (".json",))
    plot_path = output_path("--plot", args.plot, (".png",))
    sigmas = [parse_sigma(text) for text in args.sigma]
    if not sigmas:
        raise ProblemError("--sigma: give at least one, e.g. --sigma K=0.5 --sigma J1=1%")
    samples = DEFAULT_SAMPLES if args.samples is None else args.samples
    if not 2 <= samples <= MAX_SAMPLES:
        raise ProblemError(f"--samples {samples}: expected 2 to {MAX_SAMPLES}")
    if not (math.isfinite(args.radius) and args.radius > 0):
        raise ProblemError(f"--radius {args.radius}: expected a positive distance")
    problem = load(args.file, parse_sets(args.set), "--set")
    check_sigmas(problem, sigmas)
    design = _at_values(args.at, problem)
    source = "given design values"
    if not design and problem.design is not None:
        print(f"{problem.name}: solving ...", file=sys.stderr, flush=True)
        sol = problem.solve(trajectory=False, sensitivities=False)
        if not sol.optimal:
            print(f"{problem.name}: no optimum to scatter about: {sol.status}: {sol.message}")
            return status_exit[sol.status]
        design, source = dict(sol.variables), "the optimum"
    elif not design:
        source = "the file's values"
    result = dispersion(problem, sigmas, design, samples, args.radius, args.seed, source)
    written = []
    if json_path:
        try:
            json_path.parent.mkdir(parents=True, exist_ok=True)
            json_path.write_text(json.dumps(result.to_dict(), indent=1))
        except OSError as err:
            raise ProblemError(f"--json {json_path}: cannot write ({err.strerror or err})") from None
        written.append(json_path)
    if plot_path:
        from .plots.dispersion import save_dispersion_plot

        try:
            plot_path.parent.mkdir(parents=True, exist_ok=True)
            written.append(save_dispersion_plot(result, plot_path, problem.name))
        except OSError as err:
            raise ProblemError(f"--plot {plot_path}: cannot write ({err.strerror or err})") from None
    print(dispersion_text(problem, result))
    for path in written:
        print(f"  wrote {path}")
    return 0
