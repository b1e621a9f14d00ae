"""The optimization blocks of a problem file: ``design``, ``expect``, ``sweep`` and the NLP keys
of ``solver``.

::

    design:
      variables:                      # name: {lower, upper, guess} (expressions of named parameters)
        J1: {lower: 0, upper: 5000, guess: 600}
      minimize: J1**2 + J2**2         # or maximize: range
      subject_to: [range == target, revolutions >= turns]
    expect:                           # regression values: a variable, a quantity or objective
      J1: {value: 707.1, rtol: 1e-6, source: how the value was checked}
      status: optimal                 # optional; out_of_reach for a target beyond reach
    sweep:                            # the default grid of ``launchopt sweep`` (parse_range)
      grid: {K: 0:15:20, target: [20, 40, 60]}

``expect`` may also be a list of cases, each with ``set: {NAME: value}`` overriding named
parameters (one file pins its optimum at K = 0, 5 and 10, say).

A design variable named like a model parameter (``l1``, ``m1``), a coordinate (``u``: its
initial value), a pulse (``J1``, ``Px``) or ``t_release`` sets that value; any other name is
free for the file's expressions (``model.initial``, ``launch.directions``, ...).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from .errors import ProblemError
from .expr import RESERVED_NAMES, ExpressionError, parse_comparison
from .messages import shorten
from .optimize.spec import (
    FLIGHTS,
    HESSIANS,
    NLP_SOLVERS,
    QUANTITY_NAMES,
    SOLVER_LIMITS,
    Constraint,
    Design,
    PathConstraint,
    SolverOptions,
    Variable,
    default_intervals,
)
from .yamlfile import Section, describe, suggestion

#: Keys of ``solver`` that configure the NLP (the others configure simulation).
NLP_KEYS = ("transcription", "intervals", "steps", "degree", "hessian", "nlp_solver", "starts", "scan", "tol",
            "max_iter", "verify_tol", "refinements", "jit", "flight", "time_limit")

#: Names an ``expect`` block may pin besides design variables and quantities.
EXPECT_EXTRA = ("objective",)

STATUSES = ("optimal", "out_of_reach", "failed")


@dataclass(frozen=True)
class Expectation:
    """A pinned value: ``value`` within ``rtol`` (relative) or ``atol`` (absolute), and where it comes from."""

    name: str
    value: float
    rtol: float | None
    atol: float | None
    source: str
    where: str

    @property
    def tolerance_text(self) -> str:
        """``rtol 1e-06`` / ``atol 0.001``."""
        return f"rtol {self.rtol:g}" if self.rtol is not None else f"atol {self.atol:g}"

    def holds(self, found: float) -> bool:
        """Whether ``found`` matches the expected value."""
        if not found == found:  # NaN
            return False
        if self.atol is not None and abs(found - self.value) <= self.atol:
            return True
        return self.rtol is not None and abs(found - self.value) <= self.rtol * abs(self.value)


def variable_names(top: Section) -> list[str]:
    """Names of the design variables, read ahead of the rest of the file (launch and model
    expressions may use them)."""
    design = top.data.get("design")
    if not isinstance(design, dict) or not isinstance(design.get("variables"), dict):
        return []
    return [str(k) for k in design["variables"]]


_EXTREME = re.compile(r"\b(min|max)\(\s*([A-Za-z_][A-Za-z0-9_]*)\s*\)")


def _path_constraint(sec: Section, text: str, lhs, op: str, rhs, histories: dict, quantities: set[str],
                     over: tuple[str, ...] | None = None) -> PathConstraint | None:
    """A comparison that bounds an extreme of a history (``min_H >= E``, ``max_H <= E``,
    ``max_height <= E``) as a path constraint, or None when it bounds none."""
    extremes = {f"{p}_{h}": h for h in histories for p in ("min", "max")} | {"max_height": "height"}
    named = (lhs.names | rhs.names) & set(extremes)
    if not named:
        return None
    side, other, flipped = (lhs, rhs, False) if lhs.text.strip() in extremes else (rhs, lhs, True)
    name = side.text.strip()
    if flipped:
        op = {">=": "<=", "<=": ">="}.get(op, op)
    wanted = ">=" if name.startswith("min_") else "<="
    if name not in extremes or op != wanted or other.names & quantities:
        which = sorted(named)[0]
        side = "from below, as 'min_H >= <expression>'" if which.startswith("min_") else \
            "from above, as 'max_H <= <expression>'"
        raise sec.error("subject_to", f"{shorten(text)!r}: {which} can only be bounded {side} (the expression "
                                      "without quantities)")
    history = extremes[name]
    phases = histories[history] if over is None else over
    for phase in phases:
        if phase not in histories[history]:
            raise sec.error("subject_to", f"{text!r}: {history} is not defined in phase {phase!r} "
                                          f"(it is in {', '.join(histories[history])})")
    return PathConstraint(text, history, op, other, tuple(phases))


def read_design(top: Section, named: set[str], model_params: set[str], explicit_params: set[str],
                coordinates: set[str], quantities: tuple[str, ...] = QUANTITY_NAMES,
                histories: dict | None = None, release_input: str | None = None) -> Design | None:
    """The ``design`` block, validated (None when the file has none).

    ``quantities`` are the throw's quantities; ``histories`` maps each history (force,
    height) to the phases that define it, for path constraints; ``release_input`` is the
    input of an angle release (``release_angle``): a design variable of that name is the
    angle the release happens at, which is also the quantity of that name.
    """
    sec = top.section("design")
    if sec is None:
        return None
    histories = histories or {"height": ("flight",)}
    v_sec = sec.section("variables", required=True)
    variables = []
    for name in v_sec.keys():
        if not name.isidentifier() or name in RESERVED_NAMES or name.startswith("__"):
            raise v_sec.error(name, f"{shorten(name)!r} cannot name a variable (a constant, a function or not a name)")
        if name in quantities and name != release_input:
            raise v_sec.error(name, f"{name!r} is a quantity of the throw, not something to choose")
        if name in explicit_params:
            raise v_sec.error(name, f"model parameter {name!r} is also set in model.params: set it in one place")
        spec = v_sec.section(name) if isinstance(v_sec.data[name], dict) else None
        if spec is None:
            raise v_sec.error(name, "expected {lower: ..., upper: ..., guess: ...}")
        lower = spec.expression("lower", named)
        upper = spec.expression("upper", named)
        guess = spec.expression("guess", named)
        spec.finish()
        variables.append(Variable(name, lower, upper, guess))
    if not variables:
        raise v_sec.error(None, "no design variables")
    names = {v.name for v in variables}
    point = [q for q in quantities if q != "max_height" and not q.startswith(("min_", "max_"))]
    allowed = named | model_params | names | set(quantities)
    senses = [k for k in ("minimize", "maximize") if k in sec]
    if len(senses) != 1:
        raise sec.error(None, "give exactly one of 'minimize: <expression>' or 'maximize: <expression>'")
    objective = sec.expression(senses[0], named | model_params | names | set(point))
    constraints, paths = [], []
    raw = sec.raw("subject_to", default=[])
    if isinstance(raw, str):
        raw = [raw]
    if not isinstance(raw, list):
        raise sec.error("subject_to", "expected a list of comparisons, e.g. [range == target, revolutions >= 3]")
    for item in raw:
        over = None
        if isinstance(item, dict):
            item, over = _path_item(sec, item, histories)
        if not isinstance(item, str):
            raise sec.error("subject_to", f"expected a comparison string, got {describe(item)}")
        text = _EXTREME.sub(lambda m: f"{m.group(1)}_{m.group(2)}" if m.group(2) in histories else m.group(0), item)
        try:
            lhs, op, rhs = parse_comparison(text)
        except ExpressionError as err:
            raise sec.error("subject_to", str(err)) from None
        for name in sorted((lhs.names | rhs.names) - allowed):
            raise sec.error("subject_to", f"unknown name {shorten(name)!r} in {shorten(item)!r}"
                                          f"{suggestion(name, allowed)}")
        path = _path_constraint(sec, item, lhs, op, rhs, histories, set(quantities), over)
        if path is not None:
            paths.append(path)
        elif over is not None:
            raise sec.error("subject_to", f"{shorten(item)!r}: 'over' belongs to a path constraint (a history >= or "
                                          "<= a bound)")
        else:
            constraints.append(Constraint(item, lhs, op, rhs))
    sec.locations["design.objective"] = sec.locations.get(f"design.{senses[0]}", "design")
    scenarios, combine = _scenarios(sec, named, names, paths)
    sec.finish()
    return Design(tuple(variables), senses[0], objective, tuple(constraints), tuple(paths), scenarios, combine)


#: Most scenarios of a robust design (each is a throw in the one NLP).
MAX_SCENARIOS = 64


def _scenarios(sec: Section, named: set[str], variables: set[str], paths: list) -> tuple[tuple, str]:
    """``scenarios: {NAME: START:STOP:COUNT or [values]}`` and ``combine: worst | mean`` of a
    design block."""
    combine = sec.text("combine", default="worst", choices=("worst", "mean"))
    raw = sec.raw("scenarios")
    if raw is None:
        if "combine" in sec:
            raise sec.error("combine", "combine says how scenarios combine the objective, and there are no scenarios")
        return (), combine
    if not isinstance(raw, dict) or not raw:
        raise sec.error("scenarios", f"expected {{NAME: START:STOP:COUNT or [values], ...}} of named parameters, "
                                     f"e.g. {{K: 4:6:5}}, got {describe(raw)}")
    s_sec = sec.section("scenarios")
    out, total = [], 1
    for name in s_sec.keys():
        if name in variables:
            raise s_sec.error(name, f"{name!r} is a design variable; scenarios give values of named parameters")
        if name not in named:
            raise s_sec.error(name, f"not a named parameter{suggestion(name, named)}; scenarios give values of the "
                                    "file's named parameters")
        value = s_sec.raw(name)
        if isinstance(value, list):
            if not value or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                raise s_sec.error(name, f"expected START:STOP:COUNT or a list of numbers, got {describe(value)}")
            spec = ",".join(repr(float(v)) for v in value)
        elif isinstance(value, str) or (isinstance(value, (int, float)) and not isinstance(value, bool)):
            spec = str(value)
        else:
            raise s_sec.error(name, f"expected START:STOP:COUNT or a list of numbers, got {describe(value)}")
        try:
            values = parse_range(spec, s_sec.key_path(name))
        except ProblemError as err:
            raise s_sec.error(name, str(err).split(": ", 1)[-1]) from None
        total *= len(values)
        if total > MAX_SCENARIOS:
            raise s_sec.error(name, f"more than {MAX_SCENARIOS} scenarios in all (each is a throw in one NLP)")
        out.append((name, values))
    s_sec.finish()
    if paths:
        raise sec.error("scenarios", "scenarios with path constraints are not supported: give the path constraint "
                                     "without scenarios, or drop it")
    return tuple(out), combine


def _path_item(sec: Section, item: dict, histories: dict) -> tuple[str, tuple[str, ...]]:
    """``{path: "H >= E", over: PHASE or [PHASES]}`` -> ("min_H >= E", phases)."""
    unknown = sorted(set(item) - {"path", "over"})
    if unknown or not isinstance(item.get("path"), str):
        raise sec.error("subject_to", "a path constraint is {path: '<history> >= <bound>', over: <phase or "
                                      f"list of phases>}}, got {shorten(repr(dict(item)))}")
    try:
        lhs, op, rhs = parse_comparison(item["path"])
    except ExpressionError as err:
        raise sec.error("subject_to", str(err)) from None
    history = lhs.text.strip()
    if history not in histories or op not in (">=", "<="):
        raise sec.error("subject_to", f"{item['path']!r}: a path constraint bounds a history "
                                      f"({', '.join(histories)}) with >= or <={suggestion(history, histories)}")
    over = item.get("over", list(histories[history]))
    over = [over] if isinstance(over, str) else over
    if not isinstance(over, list) or not all(isinstance(p, str) for p in over) or not over:
        raise sec.error("subject_to", f"{item['path']!r}: 'over' is a phase or a list of phases")
    prefix = "min" if op == ">=" else "max"
    name = f"{prefix}_{history}" if history != "height" else "max_height"
    return f"{name} {op} {rhs.text}", tuple(over)


#: Defaults by kind of model: RK4 steps per phase (a trebuchet's launch needs finer steps than a
#: free flight) and IPOPT's Hessian. L-BFGS is the cheapest on these small NLPs; the scanned
#: release time is bracketed so that its first steps cannot jump between peaks (designer).
KIND_DEFAULTS = {"trebuchet": {"steps": 300, "hessian": "auto"},
                 "body": {"steps": 200, "hessian": "auto"}}


def read_solver_options(sec: Section | None, integrator_given: str | None, kind: str = "body") -> SolverOptions:
    """The NLP keys of the ``solver`` block (defaults by the model's kind)."""
    defaults = SolverOptions(**KIND_DEFAULTS[kind])
    if sec is None:
        return defaults
    transcription = sec.text("transcription", default=defaults.transcription,
                             choices=("multiple_shooting", "collocation"))
    values = {}
    for key in ("intervals", "steps", "degree", "starts", "scan", "max_iter", "refinements"):
        if key in sec:
            value = sec.raw(key)
            if isinstance(value, bool) or not isinstance(value, int) or value < (0 if key == "refinements" else 1):
                raise sec.error(key, f"expected a positive whole number, got {describe(value)}")
            if value > SOLVER_LIMITS.get(key, value):
                raise sec.error(key, f"expected at most {SOLVER_LIMITS[key]}, got {describe(value)}")
            values[key] = value
    for key in ("tol", "verify_tol", "time_limit"):
        if key in sec:
            values[key] = sec.number(key, positive=True)
    if "flight" in sec:
        values["flight"] = sec.text("flight", choices=FLIGHTS)
    if "nlp_solver" in sec:
        values["nlp_solver"] = sec.text("nlp_solver", choices=NLP_SOLVERS)
    if "hessian" in sec:
        values["hessian"] = sec.text("hessian", choices=HESSIANS)
    elif transcription == "collocation":
        # L-BFGS: the exact Hessian of M2's collocation made IPOPT's restoration fail here
        values["hessian"] = "limited-memory"
    else:
        values.setdefault("hessian", defaults.hessian)
    values.setdefault("steps", defaults.steps)
    if "jit" in sec:
        jit = sec.raw("jit")
        if not isinstance(jit, bool):
            raise sec.error("jit", f"expected true or false, got {describe(jit)}")
        values["jit"] = jit
    if "intervals" not in values:
        values["intervals"] = default_intervals(transcription, integrator_given or "rk")
    if "degree" in values and not 1 <= values["degree"] <= 9:
        raise sec.error("degree", f"expected 1 to 9, got {values['degree']}")
    return SolverOptions(transcription=transcription, integrator=integrator_given or "rk", **values)


@dataclass(frozen=True)
class ExpectCase:
    """Pinned values at one setting of the named parameters (``overrides``, as ``--set``)."""

    overrides: dict
    values: dict
    status: str = "optimal"


def read_expect(top: Section, allowed: set[str], named: set[str]) -> tuple[ExpectCase, ...]:
    """The ``expect`` block: one case (a mapping) or a list of cases with ``set:``."""
    raw = top.raw("expect")
    if raw is None and "expect" not in top:
        return ()
    items = raw if isinstance(raw, list) else [raw]
    if not items:
        raise top.error("expect", "expected a mapping of pinned values, or a list of cases")
    cases = []
    for i, item in enumerate(items):
        key = f"expect[{i}]" if isinstance(raw, list) else "expect"
        sec = Section(item, top.filename, key, top.line_of("expect"), top.locations)
        cases.append(_expect_case(sec, allowed, named))
    return tuple(cases)


def _expect_case(sec: Section, allowed: set[str], named: set[str]) -> ExpectCase:
    status = sec.text("status", default="optimal", choices=STATUSES)
    overrides = {}
    s_sec = sec.section("set")
    for name in s_sec.keys() if s_sec else []:
        if name not in named:
            raise s_sec.error(name, f"not a named parameter{suggestion(name, named)}")
        overrides[name] = s_sec.number(name)
    out = {}
    for name in sec.keys():
        if name in ("status", "set"):
            continue
        if name not in allowed:
            raise sec.error(name, f"cannot pin {shorten(name)!r}{suggestion(name, allowed)}; expected a design "
                                  "variable, a quantity or objective")
        spec = sec.section(name) if isinstance(sec.data[name], dict) else None
        if spec is None:
            raise sec.error(name, "expected {value: ..., rtol: ... (or atol: ...), source: ...}")
        value = spec.number("value")
        if value is None:
            raise spec.error(None, "missing key 'value'")
        rtol = spec.number("rtol", positive=True)
        atol = spec.number("atol", positive=True)
        if rtol is None and atol is None:
            rtol = 1e-6
        source = spec.text("source", required=True)
        spec.finish()
        where = f"{sec.filename}:{sec.line_of(name)}: {sec.path}.{name}"
        out[name] = Expectation(name, value, rtol, atol, source, where)
    sec.finish()
    return ExpectCase(overrides, out, status)


@dataclass(frozen=True)
class SweepSpec:
    """The ``sweep`` block: the grid of named parameters (NAME: START:STOP:COUNT or a list)
    and an optional results store path."""

    grid: tuple[tuple[str, str], ...]
    store: str | None = None


def read_sweep(top: Section, named: set[str], has_design: bool) -> SweepSpec | None:
    """The ``sweep`` block (validated against the named parameters)."""
    sec = top.section("sweep")
    if sec is None:
        return None
    if not has_design:
        raise top.error("sweep", "a sweep solves the design block over a grid, and there is none")
    grid_sec = sec.section("grid", required=True)
    axes = []
    for name in grid_sec.keys():
        if name not in named:
            raise grid_sec.error(
                name, f"not a named parameter{suggestion(name, named)}; a sweep varies the file's named parameters"
            )
        raw = grid_sec.raw(name)
        if isinstance(raw, list):
            if not raw or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in raw):
                raise grid_sec.error(name, "expected START:STOP:COUNT or a list of numbers")
            spec = ",".join(repr(float(v)) for v in raw)
        elif isinstance(raw, str) or (isinstance(raw, (int, float)) and not isinstance(raw, bool)):
            spec = str(raw)
        else:
            raise grid_sec.error(name, f"expected START:STOP:COUNT or a list of numbers, got {describe(raw)}")
        try:
            parse_range(spec, grid_sec.key_path(name))
        except ProblemError as err:
            raise grid_sec.error(name, str(err).split(": ", 1)[-1]) from None
        axes.append((name, spec))
    if not axes:
        raise grid_sec.error(None, "expected at least one named parameter, e.g. grid: {K: 0:15:20}")
    grid_sec.finish()
    store = sec.text("store")
    sec.finish()
    return SweepSpec(tuple(axes), store)


#: Largest sweep accepted (a typing slip in COUNT should not start a week of work).
MAX_CASES = 1_000_000


def parse_range(text: str, what: str) -> tuple[float, ...]:
    """``START:STOP:COUNT`` (COUNT evenly spaced values, both ends included), or a comma list."""
    text = str(text).strip()
    too_many = 0
    try:
        if ":" in text:
            parts = text.split(":")
            if len(parts) != 3:
                raise ValueError
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
            if count < 1 or not (math.isfinite(start) and math.isfinite(stop)):
                raise ValueError
            if count > MAX_CASES:
                too_many = count
                raise ValueError
            if count == 1:
                return (start,)
            return tuple(start + (stop - start) * k / (count - 1) for k in range(count))
        values = tuple(float(v) for v in text.split(","))
        if not values or not all(math.isfinite(v) for v in values):
            raise ValueError
        return values
    except ValueError:
        if too_many:
            raise ProblemError(f"{what}: COUNT {too_many} is more than {MAX_CASES} values") from None
        raise ProblemError(
            f"{what}: expected START:STOP:COUNT (e.g. 0:15:20, COUNT >= 1) or a list "
            f"of numbers (e.g. 20,40,60), got {shorten(text)!r}"
        ) from None
