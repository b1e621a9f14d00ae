"""Firing tables and aiming.

A firing table is a one-axis sweep of the problem's *range parameter* — the named parameter
of the constraint ``range == NAME`` (or ``>=``, ``<=``) — over target ranges, at the file's
drag and spin requirement, plus the range limits of the launcher: the shortest and longest
range any design within the bounds throws while meeting the other constraints (two more
IPOPT solves, ``minimize range`` and ``maximize range``).

:class:`Aimer` answers one distance at once: inside the table it interpolates the design and
IPOPT's variables and multipliers between the two neighbouring optima, then polishes them by
one warm-started solve (verified like every solve); outside the table it solves from the
nearest entry; beyond the limits it says so without solving.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from ..expr import parse
from ..messages import shorten
from ..optimize.solution import Solution
from ..optimize.spec import QUANTITY_NAMES, Design
from ..problem import Problem
from ..yamlfile import ProblemError
from .grid import Axis, Grid
from .paths import along, carried_mesh, problem_ref, warm_solution
from .runner import SweepResult, run_sweep, scheduler_client, study_identity
from .store import Store, read_store


def range_parameter(problem: Problem, name: str | None = None) -> str:
    """The named parameter that sets the target range (``range == NAME``, or ``>=`` / ``<=``,
    in the design); ``name`` picks one when there are several."""
    where = str(problem.path or problem.name)
    if problem.design is None:
        raise ProblemError(f"{where}: has no design block: no firing table to make")
    found = [c.rhs.text.strip() for c in problem.design.constraints
             if c.lhs.text.strip() == "range" and c.rhs.text.strip() in problem.parameters]
    if not found:
        raise ProblemError(f"{where}: no design constraint 'range == NAME' (or >=, <=) with a named parameter "
                           "NAME: a firing table needs the target range as a parameter")
    if name is not None and name not in found:
        raise ProblemError(f"--param {name}: not the target of a range constraint in {where} "
                           f"(the range parameters: {', '.join(found)})")
    return name or found[0]


#: Weight of the file's objective as a tie-break in the limit problems, per unit of range.
TIE_BREAK = 1e-6


def _limit_problem(problem: Problem, parameter: str, sense: str, range_scale: float = 1.0) -> Problem:
    """The problem with the range constraint dropped and ``range`` as the objective.

    Many designs may throw the shortest (or longest) range, e.g. the dumbbell's J1 = 0 with
    any J2: that optimum is not unique and IPOPT does not converge on it. The file's own
    objective, weighted by TIE_BREAK (relative to its value at the guess and to the ranges'
    scale), picks one, when it needs no simulated quantity.
    """
    design = problem.design
    others = tuple(c for c in design.constraints if not (c.lhs.text.strip() == "range"
                                                         and c.rhs.text.strip() == parameter))
    objective = "range"
    if not design.objective.names & set(QUANTITY_NAMES):
        try:
            scale = abs(design.objective.evaluate(problem.values()))
        except (ValueError, ArithmeticError):
            scale = 0.0
        if math.isfinite(scale) and scale > 0:
            weight = float(TIE_BREAK * max(float(range_scale), 1.0) / scale)
            same = (design.sense == "minimize") == (sense == "minimize")
            objective = f"range {'+' if same else '-'} {weight!r} * ({design.objective.text})"
    limit = Design(design.variables, sense, parse(objective), others, design.path_constraints)
    return replace(problem, name=f"{problem.name}_{sense[:3]}_range", design=limit, expect=())


def range_limits(problem: Problem, parameter: str, range_scale: float = 1.0) -> dict[str, Any]:
    """The shortest and longest ranges the launcher can throw within the bounds (while
    meeting the other constraints), each with its design and status; ``range_scale`` is the
    size of the ranges of interest (it sizes the tie-break, see :func:`_limit_problem`)."""
    out: dict[str, Any] = {}
    for sense, key in (("minimize", "min"), ("maximize", "max")):
        sol = _limit_problem(problem, parameter, sense, range_scale).solve(trajectory=False, sensitivities=False)
        out[key] = sol.quantities.get("range", math.nan) if sol.optimal else math.nan
        out[f"{key}_status"] = sol.status
        out[f"{key}_design"] = dict(sol.variables)
    return out


def table_key(problem: Problem) -> str:
    """A short hash of the problem as it is solved (file, overrides, solver options)."""
    return problem_ref(problem).key[:12]


def default_table_path(problem: Problem, ranges: Sequence[float], parameter: str) -> FilePath:
    """Where ``launchopt table`` keeps a table of this problem over these ranges of
    ``parameter`` by default."""
    ranges_key = hashlib.sha256(json.dumps([float(r) for r in ranges]).encode()).hexdigest()[:6]
    return FilePath("out") / "tables" / f"{problem.name}-{table_key(problem)}-{parameter}-{ranges_key}.sqlite"


def find_table(problem: Problem, parameter: str) -> FilePath | None:
    """The default table of this problem (as it is solved) over ``parameter``: a complete one
    before an unfinished one, then the newest; None when there is none."""
    candidates = []
    for path in FilePath("out", "tables").glob(f"{problem.name}-{table_key(problem)}-{parameter}-*.sqlite"):
        try:
            table = FiringTable.load(path)
        except ProblemError:
            continue
        if table.parameter == parameter:
            candidates.append((len(table.all_rows) == table.size, path.stat().st_mtime, path))
    return max(candidates)[2] if candidates else None


@dataclass(frozen=True)
class FiringTable:
    """A firing table read from its store.

    Attributes
    ----------
    parameter
        The range parameter.
    ranges
        Target ranges of the optimal entries, ascending.
    rows
        The stored rows of those entries (same order).
    limits
        ``min`` and ``max``: the launcher's reachable ranges.
    meta
        The store's description.
    """

    parameter: str
    ranges: np.ndarray
    rows: tuple[dict, ...]
    limits: Mapping[str, float]
    meta: Mapping[str, str]
    all_rows: tuple[dict, ...] = ()

    @property
    def size(self) -> int:
        """Entries the table was made for."""
        return len(next(iter(json.loads(self.meta["grid"]).values())))

    @classmethod
    def load(cls, path: str | FilePath) -> FiringTable:
        """Read a table written by :func:`build_table` (``launchopt table``)."""
        meta, rows = read_store(path, "--table")
        if meta.get("kind") != "table":
            raise ProblemError(f"--table {path}: holds a {shorten(str(meta.get('kind')))}, not a firing table")
        try:
            parameter = json.loads(meta["parameters"])[0]
            good = sorted((r for r in rows if r["status"] == "optimal"), key=lambda r: r["parameters"][parameter])
            limits = json.loads(meta.get("limits", "{}"))
            limits = {k: (math.nan if v is None else float(v)) for k, v in limits.items() if k in ("min", "max")}
        except (KeyError, IndexError, ValueError, TypeError, AttributeError) as err:
            raise ProblemError(f"--table {path}: a damaged firing table ({type(err).__name__}: "
                               f"{shorten(str(err))})") from None
        return cls(parameter, np.array([r["parameters"][parameter] for r in good]), tuple(good), limits, meta,
                   tuple(rows))

    def matches(self, problem: Problem, parameter: str) -> bool:
        """Whether the table was made from this problem (file, overrides and solver options)
        over this range parameter."""
        ref = problem_ref(problem)
        return (self.meta.get("problem_hash") == ref.content_hash and self.parameter == parameter
                and self.meta.get("overrides") == json.dumps(dict(ref.overrides), sort_keys=True)
                and self.meta.get("solver", "") == repr(problem.solver_options))

    def reachable(self, R: float) -> bool:
        """Whether R lies within the launcher's limits (True when they are unknown)."""
        lo, hi = self.limits.get("min", math.nan), self.limits.get("max", math.nan)
        return not ((math.isfinite(lo) and R < lo) or (math.isfinite(hi) and R > hi))

    def interpolate(self, R: float) -> Solution | None:
        """A warm start at R: the design and IPOPT's variables and multipliers interpolated
        linearly between the two neighbouring entries (None outside the table)."""
        r = self.ranges
        if r.size < 2 or not (r[0] <= R <= r[-1]):
            return None
        k = int(np.clip(np.searchsorted(r, R) - 1, 0, r.size - 2))
        a, b = self.rows[k], self.rows[k + 1]
        s = (R - r[k]) / (r[k + 1] - r[k]) if r[k + 1] > r[k] else 0.0
        wa, wb = warm_solution(a), warm_solution(b)
        if wa is None or wb is None:
            return None
        if wa.warm.get("mesh") != wb.warm.get("mesh"):  # different NLPs: the nearer entry as it is
            return replace(wa if s < 0.5 else wb, message=f"nearest entry of {r[k]:g} and {r[k + 1]:g}")
        mixed = along(wa, wb, s - 1.0)  # b + (s - 1)(b - a) = (1 - s) a + s b
        return replace(mixed, message=f"interpolated between {r[k]:g} and {r[k + 1]:g}") if mixed else None

    def nearest(self, R: float) -> Solution | None:
        """The entry nearest to R, as a warm start."""
        if self.ranges.size == 0:
            return None
        return warm_solution(self.rows[int(np.argmin(np.abs(self.ranges - R)))])


def build_table(problem: Problem, ranges: Sequence[float], store_path: str | FilePath | None = None,
                parameter: str | None = None, workers: int | None = None, scheduler=None,
                progress=None) -> tuple[SweepResult, FiringTable]:
    """Solve the firing table over ``ranges`` (resuming its store) and its range limits."""
    parameter = range_parameter(problem, parameter)
    grid = Grid([Axis(parameter, tuple(float(r) for r in ranges))])
    store_path = FilePath(store_path) if store_path else default_table_path(problem, ranges, parameter)
    identity = study_identity("table", problem, grid)
    with scheduler_client(scheduler) as client:  # connected before the limits are solved
        with Store(store_path, identity) as store:
            if "limits" not in store.meta():
                store.set_meta("limits", json.dumps({k: (v if not isinstance(v, float) or math.isfinite(v) else None)
                                                     for k, v in range_limits(problem, parameter,
                                                                              max(abs(r) for r in ranges)).items()}))
        result = run_sweep(problem, grid, store_path, workers=workers, scheduler=client, progress=progress,
                           kind="table")
    return result, FiringTable.load(store_path)


class Aimer:
    """Designs for one distance at once, from a firing table when one matches.

    Parameters
    ----------
    problem
        The loaded problem (``--set`` applied).
    table
        A firing table (or its store's path); used only when it was made from this problem as
        it is (file, overrides, solver options) over the same range parameter.
    parameter
        The range parameter (default: the target of the design's range constraint).
    """

    def __init__(self, problem: Problem, table: FiringTable | str | FilePath | None = None,
                 parameter: str | None = None):
        self.problem = problem
        self.parameter = range_parameter(problem, parameter)
        if table is not None and not isinstance(table, FiringTable):
            table = FiringTable.load(table)
        self.table = table if table is not None and table.matches(problem, self.parameter) else None
        self.unmatched = table is not None and self.table is None

    def aim(self, R: float, trajectory: bool = False) -> Solution:
        """The design that throws R: interpolated in the table and polished, or solved."""
        case = self.problem.with_parameters({self.parameter: repr(float(R))})
        table = self.table
        if table is not None and not table.reachable(R):
            lo, hi = table.limits.get("min", math.nan), table.limits.get("max", math.nan)
            side = f"beyond the longest reachable range {hi:.6g}" if R > hi else f"below the shortest range {lo:.6g}"
            return Solution("out_of_reach", f"R = {R:g} is {side} of this launcher (with the design's bounds and "
                            f"other constraints; reachable {_limit(lo)} .. {_limit(hi)}, from the firing table)",
                            math.nan, {}, {}, {}, (), 0, "not solved", 0.0, 0.0, "firing table")
        warm = table.interpolate(R) if table is not None else None
        how = "interpolated in the firing table, polished"
        if warm is None and table is not None:
            warm, how = table.nearest(R), "warm-started from the nearest table entry"
        if warm is None:
            how = "solved (no firing table)"
        sol = case.solve(warm=warm, trajectory=trajectory, **(carried_mesh(self.problem, warm) if warm else {}))
        if not sol.optimal and warm is not None:
            sol, how = case.solve(trajectory=trajectory), "solved cold (the warm start failed)"
        return replace(sol, message=f"{sol.message}; {how}")


#: The errors whose effect on the landing a firing table and aim report: a relative error of
#: every design variable (a pyro cartridge's pulse) and a change of the drag coefficient K.
PULSE_ERROR, K_CHANGE = 0.01, 0.5


def landing_precision(problem: Problem, variables: Mapping[str, float]) -> dict[str, float]:
    """How far the landing moves at the design ``variables``: d range / d v * 1 % of v for every
    design variable v, d range / d K * 0.5 (when K is a named parameter), and ``combined``:
    the root sum of squares of them (independent errors); from the throw's derivatives
    (:mod:`launchopt.simulate.sensitivity`). Empty when the throw cannot be differentiated."""
    from ..errors import InvalidThrow, SimulationError
    from ..sensitivities import parameter_jacobian
    from ..simulate.sensitivity import throw_sensitivity

    dp = problem.design_problem()
    try:
        sens = throw_sensitivity(dp.definition, problem.input_values(dict(variables)))
    except (SimulationError, InvalidThrow, np.linalg.LinAlgError):
        return {}
    row = sens.jacobian[sens.names.index("range")]
    out = {v: float(row[dp.definition.inputs.index(v)] * PULSE_ERROR * abs(variables[v])) for v in dp.design.names}
    if "K" in problem.parameters and "K" not in dp.design.names:
        chain = parameter_jacobian(problem, ["K"], dp.named)[:, 0]
        out["K"] = float(row[: len(dp.named)] @ chain * K_CHANGE)
    out["combined"] = float(np.sqrt(sum(v * v for v in out.values())))
    return out


def precision_text(precision: Mapping[str, float]) -> str:
    """One line: how far each error moves the landing."""
    if not precision:
        return "  precision         not available (the throw could not be differentiated)"
    parts = [f"{100 * PULSE_ERROR:g} % of {k} {abs(v):.4g}" for k, v in precision.items() if k not in ("K", "combined")]
    if "K" in precision:
        parts.append(f"K +- {K_CHANGE:g} {abs(precision['K']):.4g}")
    return (f"  precision         the landing moves by {', '.join(parts)}; together (independent) "
            f"+- {precision['combined']:.4g}")


def _limit(value: float) -> str:
    return f"{value:.6g}" if math.isfinite(value) else "not determined"
