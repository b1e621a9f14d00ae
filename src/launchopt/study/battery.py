"""Batteries: several identical launchers covering a fire area.

A battery is the problem file's machine placed at several positions ``p`` along x, and a fire
area: impact points ``X`` given one by one, or an interval covered by N impacts spread evenly
(the centres of N equal parts of it, so that each impact covers its part). A launcher at ``p``
reaches ``X`` by the file's design for the target distance ``X - p`` (its *range parameter*,
the ``NAME`` of the design's ``range == NAME`` constraint, as a firing table's). Every
distance any launcher needs is solved once, as a firing table is: a one-axis sweep over the
distances in increasing order, each warm-started from the optimum before it, verified by its
own re-simulation, on the sweep's back ends (this process, a local pool, Dask) and resumable
from its store. Each impact point then goes to the launcher that reaches it at the least
cost of the file's objective (the greatest value when it maximizes; ties to the first
launcher). A point no launcher reaches is kept, with the statuses that say why.

In the battery's frame, a launcher at ``p`` has the origin of its range at ``x = p``: a shot
at ``X`` lands at ``x = X`` whatever the machine (the dumbbell's range is measured from its
centre of mass, a trebuchet's from its pivot).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Any

from ..messages import shorten
from ..problem import Problem
from ..simulate.trajectory import Trajectory
from ..yamlfile import ProblemError
from .grid import Axis, Grid
from .runner import SweepResult, run_sweep
from .table import range_parameter, table_key

#: Statuses of a distance's solve, best first (a point no launcher reaches gets the best of them).
STATUS_ORDER = ("optimal", "out_of_reach", "failed", "error")

#: Significant digits a distance is known to (two launchers needing the same one solve it once).
DISTANCE_DIGITS = 12


def _numbers(text: str, option: str, example: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in str(text).split(","))
    except ValueError:
        values = ()
    if not values or not all(math.isfinite(v) for v in values):
        raise ProblemError(f"{option} {shorten(str(text))!r}: expected a comma list of finite numbers, e.g. "
                           f"{option} {example}")
    return values


def parse_targets(text: str, option: str = "--targets") -> tuple[float, ...]:
    """``X1,X2,...`` -> the impact points (distances along x), in the order given."""
    return _numbers(text, option, "20,35,50")


def parse_launchers(text: str, option: str = "--launchers") -> tuple[float, ...]:
    """``P1,P2,...`` -> the launchers' positions along x (each once)."""
    values = _numbers(text, option, "0,50")
    for v in values:
        if values.count(v) > 1:
            raise ProblemError(f"{option} {shorten(str(text))!r}: the position {v:g} is given twice")
    return values


def parse_area(text: str, option: str = "--area") -> tuple[float, float]:
    """``START:STOP`` -> the fire area's interval (STOP not below START)."""
    parts = str(text).split(":")
    try:
        start, stop = (float(v) for v in parts) if len(parts) == 2 else (math.nan, math.nan)
    except ValueError:
        start = stop = math.nan
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise ProblemError(f"{option} {shorten(str(text))!r}: expected START:STOP, two finite numbers, e.g. "
                           f"{option} 30:60")
    if stop < start:
        raise ProblemError(f"{option} {shorten(str(text))}: STOP {stop:g} is below START {start:g}")
    return start, stop


def spread(start: float, stop: float, count: int) -> tuple[float, ...]:
    """``count`` impact points covering [start, stop] evenly: the centres of ``count`` equal
    parts of it."""
    if count < 1:
        raise ProblemError(f"--containers {count}: expected at least 1")
    width = (stop - start) / count
    return tuple(start + (k + 0.5) * width for k in range(count))


def distance_of(target: float, position: float) -> float:
    """The target distance a launcher at ``position`` is solved for (rounded, so that equal
    distances share one solve)."""
    return float(f"{target - position:.{DISTANCE_DIGITS}g}")


@dataclass(frozen=True)
class Shot:
    """One impact point and the launcher that reaches it.

    Attributes
    ----------
    target
        The impact point (x in the battery's frame).
    launcher
        Index of the launcher in :attr:`Battery.launchers`; None when none reaches it.
    position, distance
        Where that launcher stands, and the target distance it was solved for
        (``target - position``); None without a launcher.
    status
        ``optimal``, or the best status any launcher's solve ended with (``out_of_reach``,
        ``failed``, ``error``).
    objective, variables, quantities
        The verified design of the shot (empty without a launcher).
    message
        What the solve said, or why no launcher reaches the point.
    """

    target: float
    launcher: int | None
    position: float | None
    distance: float | None
    status: str
    objective: float
    variables: Mapping[str, float] = field(default_factory=dict)
    quantities: Mapping[str, float] = field(default_factory=dict)
    message: str = ""

    @property
    def reached(self) -> bool:
        """Whether a launcher reaches the point."""
        return self.status == "optimal"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (NaN as None)."""
        return {"target": self.target, "launcher": self.launcher, "position": self.position,
                "distance": self.distance, "status": self.status, "objective": _num(self.objective),
                "variables": {k: _num(v) for k, v in self.variables.items()},
                "quantities": {k: _num(v) for k, v in self.quantities.items()}, "message": self.message}


@dataclass(frozen=True)
class Battery:
    """A solved battery: launchers, impact points and one shot per point (in the order given).

    Attributes
    ----------
    problem
        The problem's name; ``parameter`` its range parameter; ``objective`` the objective.
    launchers, targets
        Positions of the launchers and the impact points.
    area
        The fire area's interval, when the points were spread over one.
    shots
        One per impact point.
    result
        The sweep over the distances (its store, back end, timings).
    """

    problem: str
    parameter: str
    objective: str
    sense: str
    launchers: tuple[float, ...]
    targets: tuple[float, ...]
    shots: tuple[Shot, ...]
    result: SweepResult
    area: tuple[float, float] | None = None

    @property
    def unreachable(self) -> tuple[Shot, ...]:
        """The impact points no launcher reaches."""
        return tuple(s for s in self.shots if not s.reached)

    @property
    def total(self) -> float:
        """The objective summed over the shots that reach their points."""
        return float(sum(s.objective for s in self.shots if s.reached))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the battery, then ``shots``."""
        return {"problem": self.problem, "parameter": self.parameter, "objective": f"{self.sense} {self.objective}",
                "launchers": list(self.launchers), "area": list(self.area) if self.area else None,
                "targets": list(self.targets), "reached": sum(s.reached for s in self.shots),
                "unreachable": len(self.unreachable), "total_objective": _num(self.total),
                "store": str(self.result.store), "shots": [s.to_dict() for s in self.shots]}


def _num(value) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def default_battery_path(problem: Problem, parameter: str, distances: Sequence[float]) -> FilePath:
    """Where ``launchopt battery`` keeps the solves of these distances by default."""
    key = hashlib.sha256(json.dumps([float(d) for d in distances]).encode()).hexdigest()[:6]
    return FilePath("out") / "batteries" / f"{problem.name}-{table_key(problem)}-{parameter}-{key}.sqlite"


def check_level_ground(problem: Problem) -> None:
    """A battery's launchers share one ground; a terrain is measured from each machine's own
    range origin, so a battery needs level ground (ProblemError otherwise)."""
    if problem.definition().terrain_varies:
        raise ProblemError(f"{problem.path or problem.name}: flight.ground depends on x: a battery needs level "
                           "ground (a terrain is measured from each launcher's own origin)")


def solve_battery(problem: Problem, targets: Sequence[float], launchers: Sequence[float] = (0.0,),
                  store_path: str | FilePath | None = None, parameter: str | None = None,
                  workers: int | None = None, scheduler=None, progress=None,
                  area: tuple[float, float] | None = None) -> Battery:
    """Solve a battery: every distance a launcher needs (a one-axis sweep, warm-started along
    the distances, verified), then each impact point assigned to its cheapest launcher.

    Parameters
    ----------
    problem
        The loaded problem (``--set`` applied) with a ``range == NAME`` design constraint.
    targets
        The impact points, x in the battery's frame.
    launchers
        The launchers' positions (default: one at 0).
    store_path
        The SQLite store of the solves (default ``out/batteries/...``; resumed when it holds
        the same study).
    parameter
        The range parameter (default: from the design's range constraint).
    workers, scheduler, progress
        The sweep's back end (see :func:`launchopt.study.runner.run_sweep`).
    area
        The interval the targets were spread over (kept for the report and the picture).
    """
    if not targets:
        raise ProblemError("a battery needs at least one impact point (--targets or --area with --containers)")
    if not launchers:
        raise ProblemError("a battery needs at least one launcher (--launchers)")
    parameter = range_parameter(problem, parameter)
    check_level_ground(problem)
    targets, launchers = tuple(float(t) for t in targets), tuple(float(p) for p in launchers)
    distances = sorted({distance_of(t, p) for t in targets for p in launchers})
    grid = Grid([Axis(parameter, tuple(distances))])
    store_path = FilePath(store_path) if store_path else default_battery_path(problem, parameter, distances)
    result = run_sweep(problem, grid, store_path, workers=workers, scheduler=scheduler, progress=progress,
                       kind="battery")
    rows = {distance_of(r["parameters"][parameter], 0.0): r for r in result.rows}
    shots = tuple(assign(t, launchers, rows, problem.design.sense) for t in targets)
    return Battery(problem.name, parameter, problem.design.objective.text, problem.design.sense, launchers, targets,
                   shots, result, area)


def assign(target: float, launchers: Sequence[float], rows: Mapping[float, Mapping[str, Any]], sense: str) -> Shot:
    """The shot at ``target``: the launcher whose optimal design for its distance has the least
    cost (``sense`` ``maximize``: the greatest objective), ties to the first; or, when none
    reaches it, the best status of their solves and why."""
    best = None
    for k, p in enumerate(launchers):
        row = rows.get(distance_of(target, p))
        if row is None or row["status"] != "optimal":
            continue
        cost = row["objective"] if sense == "minimize" else -row["objective"]
        if best is None or cost < best[0]:
            best = (cost, k, p, row)
    if best is not None:
        _, k, p, row = best
        return Shot(target, k, p, distance_of(target, p), "optimal", float(row["objective"]), dict(row["variables"]),
                    dict(row["quantities"]), row.get("message", ""))
    statuses = []
    for p in launchers:
        row = rows.get(distance_of(target, p))
        statuses.append(row["status"] if row is not None else "error")
    status = min(statuses, key=lambda s: STATUS_ORDER.index(s) if s in STATUS_ORDER else len(STATUS_ORDER))
    why = ", ".join(f"launcher {k} at x = {p:g} (distance {distance_of(target, p):g}) {s.replace('_', ' ')}"
                    for k, (p, s) in enumerate(zip(launchers, statuses)))
    return Shot(target, None, None, None, status, math.nan, {}, {}, f"no launcher reaches it: {why}")


def shot_trajectories(problem: Problem, battery: Battery) -> list[Trajectory | None]:
    """The verified throw of each shot (None for a point no launcher reaches): the file's design
    at the shot's distance, re-simulated (the same CVODES throw the verification flew)."""
    out = []
    for shot in battery.shots:
        if not shot.reached:
            out.append(None)
            continue
        case = problem.with_parameters({battery.parameter: repr(float(shot.distance))})
        out.append(case.simulate(design=dict(shot.variables)))
    return out
