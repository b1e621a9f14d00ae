"""Problem files: YAML -> a validated, immutable :class:`Problem` -> a throw and a design problem.

A problem names a model (built-in, with an optional preset, or declared in the file), the
named parameters that every expression may use and that overrides (``--set NAME=VALUE``)
change, the launch, the flight (drag, ground) and the integrator. Reading is strict: unknown
keys are rejected with a did-you-mean, wrong types and unknown names are reported with the
file, line and key. See README.md for the format.

Data flows one way. The file is read into plain data (expressions, this module and
:mod:`launchopt.designfile`); :meth:`Problem.spec` turns it into a
:class:`~launchopt.throw.ThrowSpec` whose inputs are the named parameters and the design
variables, and :meth:`Problem.design_problem` into a numeric
:class:`~launchopt.optimize.DesignProblem`; the simulator and the optimizer consume those and
never call back into the file reader.

Named parameters are evaluated in order (each may use those before it). Every model
parameter is a named parameter too (its default, or the preset's value), unless the file sets
it in ``model.params`` or makes it a design variable; a named parameter that is also a design
variable gives the variable's default guess (and the value ``simulate`` uses).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from . import models
from .custom import Custom, build_custom, conditions, state_names
from .designfile import ExpectCase, SweepSpec, read_design, read_expect, read_solver_options, read_sweep, variable_names
from .errors import InvalidThrow, ProblemError
from .expr import RESERVED_NAMES, Expression, ExpressionError, parse
from .mechanics import RATE_PREFIX
from .messages import shorten
from .optimize.spec import Design, DesignProblem, SolverOptions
from .simulate import IntegratorOptions, Trajectory, simulate
from .simulate.trajectory import Phase
from .throw import CdTable, Drag, Model, OnEvent, Pulses, Release, ThrowDefinition, ThrowSpec, define
from .throw.definition import quantity_names_of
from .throw.spec import DIRECTIONS
from .yamlfile import Section, describe, load_yaml, read_problem_text, suggestion

#: Keys of ``flight.drag`` that hold values (expressions of the named parameters).
DRAG_VALUES = ("K", "wind", "diameter", "area", "density", "viscosity")


@dataclass(frozen=True)
class LaunchSpec:
    """How the throw starts, as expressions.

    ``kind`` is ``release`` (trebuchet: ``release`` is a :class:`~launchopt.throw.Release`
    of expressions, or None for the model's own rule), ``pulses`` (free body;
    ``convention``, ``pulses``, ``directions``) or ``rates`` (free body started with the
    initial rates of :attr:`Problem.initial`, e.g. ``Dw: 25``; no ``launch`` block).
    """

    kind: Literal["release", "pulses", "rates"]
    release: Release | None = None
    convention: str | None = None
    pulses: Mapping[str, Expression] = field(default_factory=dict)
    directions: Mapping[str, Expression] = field(default_factory=dict)

    def expressions(self) -> dict[str, Expression]:
        """Every value expression of the launch by its key (for checks and messages)."""
        out = {}
        if self.release is not None:
            if isinstance(self.release.t_release, Expression):
                out["launch.release"] = self.release.t_release
            if isinstance(self.release.angle, Expression):
                out["launch.release.angle"] = self.release.angle
        out.update({f"launch.{k}": e for k, e in self.pulses.items()})
        out.update({f"launch.directions.{k}": e for k, e in self.directions.items()})
        return out


@dataclass(frozen=True)
class Problem:
    """A validated problem file.

    Attributes
    ----------
    name
        The file's stem.
    parameters
        Named parameters (name -> expression), in evaluation order: the model's parameters
        first (defaults, or the preset's), then the file's ``parameters`` block, then any
        overrides; overrides (:meth:`with_parameters`) replace them.
    model_parameters, initial
        Expressions that set the model's parameters and initial coordinates / rates.
    launch, drag, ground
        The launch and the flight.
    units
        ``SI`` or ``conditional`` (the seed paper's): what the figures are labelled with.
    integrator
        Integrator options.
    locations
        Where each expression came from (``file:line: key``), for messages.
    """

    name: str
    description: str
    model: Model
    parameters: Mapping[str, Expression]
    model_parameters: Mapping[str, Expression]
    initial: Mapping[str, Expression]
    launch: LaunchSpec
    drag: Drag
    ground: Expression | None
    integrator: IntegratorOptions
    locations: Mapping[str, str] = field(default_factory=dict)
    source: str = ""
    path: Path | None = None
    preset: str | None = None
    design: Design | None = None
    solver_options: SolverOptions = field(default_factory=SolverOptions)
    expect: tuple[ExpectCase, ...] = ()
    sweep: SweepSpec | None = None
    units: str = "conditional"

    # -- named parameters -------------------------------------------------------------

    def with_parameters(self, overrides: Mapping[str, float | str], label: str = "override") -> Problem:
        """A copy with named parameters replaced (values or expressions); ``label`` names
        the overrides in messages (the command line says ``--set``)."""
        params = dict(self.parameters)
        locations = dict(self.locations)
        for key, value in overrides.items():
            where = f"{label} {shorten(key)}"
            if key not in params:
                if key in self.model_parameters:
                    raise ProblemError(f"{where}: {self.name} sets the model parameter {key!r} in model.params: "
                                       "change it there")
                hint = suggestion(key, params) or (f"; named parameters: {', '.join(params)}" if params else "")
                raise ProblemError(f"{where}: {self.name} has no named parameter {shorten(key)!r}{hint}")
            try:
                params[key] = parse(value)
            except ExpressionError as err:
                raise ProblemError(f"{where}: {err}") from None
            earlier = list(params)[: list(params).index(key)]
            for name in sorted(params[key].names - set(earlier)):
                raise ProblemError(f"{where}: unknown name {shorten(name)!r}{suggestion(name, earlier)}")
            locations[f"parameters.{key}"] = f"{where}: parameters.{key}"
        return replace(self, parameters=params, locations=locations)

    def named_values(self) -> dict[str, float]:
        """The named parameters, evaluated in order."""
        named: dict[str, float] = {}
        for key, expr in self.parameters.items():
            named[key] = self._evaluate(expr, named, f"parameters.{key}")
        return named

    def values(self, design: Mapping[str, float] | None = None) -> dict[str, float]:
        """Named parameters, design variables (``design``, else their guesses) and model
        parameters, evaluated."""
        named = self.named_values()
        if self.design is not None and design is None:
            design = self.design_guess(named)
        env = {**named, **(design or {})}
        return {**env, **self._model_values(env)}

    def _model_values(self, env: Mapping[str, float]) -> dict[str, float]:
        values = {k: env[k] for k in self.model.defaults if k in env}
        values.update({k: self._evaluate(e, env, f"model.params.{k}") for k, e in self.model_parameters.items()})
        return values

    def _error(self, where: str, message: str) -> ProblemError:
        return ProblemError(f"{self.locations.get(where, f'{self.name}: {where}')}: {message}")

    def _evaluate(self, expr: Expression, env: Mapping[str, float], where: str) -> float:
        try:
            value = expr.evaluate(env)
        except ExpressionError as err:
            raise self._error(where, str(err)) from None
        if not math.isfinite(value):
            raise self._error(where, f"{shorten(expr.text)!r} is {value}; expected a finite number")
        return value

    def _where(self) -> str:
        return str(self.path) if self.path else self.name

    # -- the throw ----------------------------------------------------------------------

    @property
    def variable_names(self) -> tuple[str, ...]:
        """The design variables (none without a design block)."""
        return self.design.names if self.design is not None else ()

    @property
    def inputs(self) -> tuple[str, ...]:
        """Names of the throw's inputs: the named parameters that are not design variables,
        then the design variables."""
        variables = self.variable_names
        return tuple(n for n in self.parameters if n not in variables) + variables

    def spec(self) -> ThrowSpec:
        """The throw this problem describes, as a specification of its inputs."""
        release = self.launch.release if self.launch.kind == "release" else None
        if self.launch.kind == "pulses":
            launch = Pulses(self.launch.convention, dict(self.launch.pulses), dict(self.launch.directions))
        else:
            launch = release
        initial = dict(self.initial)
        for name in self.variable_names:
            if name in self.model.mechanism.coordinates and name not in initial:
                initial[name] = parse(name)
        if self.preset:
            for k, v in self.model.presets[self.preset].initial.items():
                initial.setdefault(k, parse(repr(float(v))))
        return ThrowSpec(self.model, self.inputs, dict(self.model_parameters), initial, launch, self.drag, self.ground)

    def definition(self) -> ThrowDefinition:
        """The symbolic definition of the throw (built once per process for its structure)."""
        try:
            return define(self.spec())
        except InvalidThrow as err:
            raise ProblemError(f"{self._where()}: {err}") from None

    def input_values(self, design: Mapping[str, float] | None = None) -> np.ndarray:
        """The input vector at the named parameters' values and the design variables' values
        ``design`` (default: their guesses), checked value by value first."""
        named = self.named_values()
        if self.design is not None:
            design = {**self.design_guess(named), **(design or {})}
        env = {**named, **(design or {})}
        self.check_values(env)
        return np.array([env[n] for n in self.inputs], dtype=float)

    def check_values(self, env: Mapping[str, float]) -> None:
        """Evaluate every value of the throw at ``env`` (named parameters and design
        variables), so that bad values are reported where the file gives them."""
        env = {**env, **self._model_values(env)}
        for key, expr in self.initial.items():
            self._evaluate(expr, env, f"model.initial.{key}")
        for where, expr in self.launch.expressions().items():
            value = self._evaluate(expr, env, where)
            if where == "launch.release" and not value > 0:
                raise self._error(where, f"the release time must be positive, got {value:g}")
        for key in DRAG_VALUES:
            expr = getattr(self.drag, key)
            if isinstance(expr, Expression):
                value = self._evaluate(expr, env, f"flight.drag.{key}")
                if key != "wind" and value < 0:
                    raise self._error(f"flight.drag.{key}", f"must not be negative, got {value:g}")
        if isinstance(self.drag.Cd, Expression) and not self.drag.Cd.names & {"Re", "speed"}:
            self._evaluate(self.drag.Cd, env, "flight.drag.Cd")
        if self.ground is not None:  # a terrain at the range's origin
            distance = ThrowDefinition.TERRAIN_DISTANCE
            self._evaluate(self.ground, {**env, distance: 0.0} if distance in self.ground.names else env,
                           "flight.ground")
        elif isinstance(self.model.ground, Expression):  # a custom mechanism's rule
            self._evaluate(self.model.ground, env, "model.custom.ground")

    def simulate(self, design: Mapping[str, float] | None = None, options: IntegratorOptions | None = None,
                 **kwargs) -> Trajectory:
        """Simulate the throw (at the design variables' values ``design``, else at their
        guesses).

        Raises :class:`ProblemError` for inputs that make no physical sense and
        :class:`~launchopt.errors.SimulationError` when the throw cannot be completed.
        """
        P = self.input_values(design)
        try:
            return simulate(self.definition(), options or self.integrator, inputs=P, **kwargs)
        except InvalidThrow as err:
            raise ProblemError(f"{self._where()}: {err}") from None

    def simulate_launch(self) -> tuple[Phase, ...]:
        """Only the launch phases of a trebuchet, up to the release."""
        from .simulate.run import _phase_record, run_phases, validate

        definition, P = self.definition(), self.input_values()
        if self.model.kind != "trebuchet":
            raise ProblemError(f"{self._where()}: {self.model.name!r} is a free body: it has no launch phase")
        try:
            validate(definition, P)
            runs = run_phases(definition, P, self.integrator, upto=len(definition.phases) - 1)
        except InvalidThrow as err:
            raise ProblemError(f"{self._where()}: {err}") from None
        return tuple(_phase_record(ph, t, X, P, True) for ph, (t, X) in zip(definition.phases, runs))

    # -- design ---------------------------------------------------------------------------

    @property
    def release_variable(self) -> str | None:
        """The design variable that is the release time or the release angle itself (scanned
        before IPOPT)."""
        release = self.launch.release
        if self.design is None or self.launch.kind != "release" or release is None:
            return None
        value = release.t_release if release.t_release is not None else release.angle
        text = value.text if isinstance(value, Expression) else None
        return text if text in self.design.names else None

    def design_guess(self, named: Mapping[str, float] | None = None) -> dict[str, float]:
        """Starting values of the design variables."""
        return dict(zip(self.design.names, self.variable_bounds(named)[2]))

    def variable_bounds(self, named: Mapping[str, float] | None = None):
        """Lower bounds, upper bounds and guesses of the design variables (arrays)."""
        named = self.named_values() if named is None else named
        preset = self.model.presets[self.preset] if self.preset else None
        nominal = {**self.model.defaults, **(preset.parameters if preset else {}),
                   **{k: v for k, v in self.model.initial.items() if not isinstance(v, Expression)},
                   **(preset.initial if preset else {}), **(preset.launch if preset else {})}
        lb, ub, guess = [], [], []
        for v in self.design.variables:
            where = f"design.variables.{v.name}"
            lo = self._evaluate(v.lower, named, f"{where}.lower") if v.lower is not None else -math.inf
            hi = self._evaluate(v.upper, named, f"{where}.upper") if v.upper is not None else math.inf
            if not lo <= hi:
                raise self._error(f"{where}.lower", f"lower bound {lo:g} is above the upper bound {hi:g}")
            if v.guess is not None:
                g = self._evaluate(v.guess, named, f"{where}.guess")
            elif v.name in named:  # a named parameter of the same name: its value
                g = named[v.name]
            elif v.name in nominal:
                g = nominal[v.name]
            elif math.isfinite(lo) and math.isfinite(hi):
                g = 0.5 * (lo + hi)
            else:
                g = lo if math.isfinite(lo) else hi if math.isfinite(hi) else 1.0
            lb.append(lo)
            ub.append(hi)
            guess.append(min(max(g, lo), hi))
        return np.array(lb), np.array(ub), np.array(guess)

    def design_problem(self, options: SolverOptions | None = None) -> DesignProblem:
        """The numeric design problem the optimizer solves (named values evaluated, bounds and
        guesses evaluated, the throw's definition built)."""
        if self.design is None:
            raise ProblemError(f"{self._where()}: has no 'design' block: nothing to optimize")
        named = self.named_values()
        lb, ub, guess = self.variable_bounds(named)
        self.check_values({**named, **dict(zip(self.design.names, guess))})
        theta_names = tuple(n for n in self.inputs if n not in self.design.names)
        return DesignProblem(
            name=self.name,
            definition=self.definition(),
            design=self.design,
            named=theta_names,
            theta=np.array([named[n] for n in theta_names], dtype=float),
            lower=lb, upper=ub, guess=guess,
            options=options or self.solver_options,
            release_variable=self.release_variable,
            where=self._where(),
        )

    def solve(self, warm=None, trajectory: bool = True, sensitivities: bool = True, **options):
        """Solve the design block; returns a frozen :class:`~launchopt.optimize.Solution`.

        Parameters
        ----------
        warm
            A previous :class:`~launchopt.optimize.Solution` to start from (no scan).
        trajectory
            False leaves the verified throw's histories out (studies keep the quantities).
        sensitivities
            Add the optimum's sensitivities (:mod:`launchopt.sensitivities`); sweeps leave
            them out.
        **options
            Overrides of the solver options (``transcription="collocation"``, ``steps=200``...).
        """
        from .optimize.designer import solve_design

        if self.design is None:
            raise ProblemError(f"{self._where()}: has no 'design' block: nothing to optimize")
        try:
            opts = self.solver_options.changed(**options) if options else self.solver_options
        except (TypeError, ValueError) as err:
            raise ProblemError(f"{self._where()}: solver options: {err}") from None
        problem = self.design_problem(opts)
        try:
            if self.design.scenarios:  # a robust design (launchopt.optimize.scenarios)
                from .sensitivities import solve_robust

                return solve_robust(self, problem, warm, trajectory, sensitivities)
            sol = solve_design(problem, warm=warm, trajectory=trajectory)
            if sensitivities:
                from .sensitivities import with_sensitivities

                sol = with_sensitivities(self, problem, sol)
            return sol
        except InvalidThrow as err:
            raise ProblemError(f"{self._where()}: {err}") from None


def load(path: str | Path, overrides: Mapping[str, float | str] | None = None, label: str = "override") -> Problem:
    """Read and validate a problem file; ``overrides`` replace named parameters (``label``
    names them in messages)."""
    path = Path(path)
    text = read_problem_text(path)  # only a regular file, of a bounded size
    problem = loads(text, filename=str(path), name=path.stem)
    problem = replace(problem, path=path)
    return problem.with_parameters(overrides, label) if overrides else problem


def loads(text: str, filename: str = "<problem>", name: str = "problem") -> Problem:
    """Read and validate a problem from YAML text."""
    data = load_yaml(text, filename)
    top = Section(data, filename)
    description = top.text("description", default="")
    explicit = _named_parameters(top)
    variables = variable_names(top)
    model, preset, model_params, initial, custom = _model(top, explicit, variables)
    params = _implicit_parameters(model, preset, model_params, explicit, variables)
    allowed = set(params) | set(model.defaults) | set(variables)
    launch = _launch(top, model, params, allowed, custom, variables)
    drag, ground = _flight(top, params, allowed)
    integrator, solver_options = _integrator(top, model.kind)
    quantities = quantity_names_of(model)
    histories = _histories(model)
    release = launch.release.angle if launch.release is not None else None
    design = read_design(top, set(params), set(model.defaults), set(model_params), set(model.mechanism.coordinates),
                         quantities, histories, release.text if isinstance(release, Expression) else None)
    expect = read_expect(top, set(design.names if design else ()) | set(quantities) | {"objective"}, set(params))
    if expect and design is None:
        raise top.error("expect", "an expect block pins the optimum of a design block, and there is none")
    if design is not None:
        _check_variables_used(top, design, model, launch, model_params, initial, drag, ground)
    sweep = read_sweep(top, set(params), design is not None)
    units = top.text("units", default="conditional", choices=("SI", "conditional"))  # labels only
    top.finish()
    locations = dict(top.locations)
    if custom is not None:  # expressions of the mechanism evaluated under the problem's keys
        for key in custom.directions:
            locations.setdefault(f"launch.directions.{key}", locations[f"model.custom.pulses.impulse.{key}.direction"])
    return Problem(
        name=name,
        description=description,
        model=model,
        parameters=params,
        model_parameters=model_params,
        initial=initial,
        launch=launch,
        drag=drag,
        ground=ground,
        integrator=integrator,
        locations=locations,
        source=text,
        preset=preset,
        design=design,
        solver_options=solver_options,
        expect=expect,
        sweep=sweep,
        units=units,
    )


def _histories(model: Model) -> dict[str, tuple[str, ...]]:
    """History name -> the phases that define it (path constraints name them)."""
    out: dict[str, list[str]] = {"height": ["flight"]}
    for ph in model.phases if model.kind == "trebuchet" else ():
        for name in [c.name for c in ph.contacts] + list(ph.forces) + ["payload_height"]:
            out.setdefault(name, []).append(ph.name)
    return {k: tuple(v) for k, v in out.items()}


def _implicit_parameters(model: Model, preset: str | None, model_params, explicit: dict[str, Expression],
                         variables) -> dict[str, Expression]:
    """Every model parameter as a named parameter (default, or the preset's value), before
    the file's own, unless the file sets it in model.params or makes it a design variable."""
    values = dict(model.defaults)
    if preset:
        values.update(model.presets[preset].parameters)
    implicit = {k: parse(repr(float(v))) for k, v in values.items()
                if k not in explicit and k not in model_params and k not in variables}
    return {**implicit, **explicit}


def _check_variables_used(top: Section, design: Design, model: Model, launch: LaunchSpec, model_params,
                          initial, drag: Drag, ground) -> None:
    """Every design variable must change the throw or appear in the objective or a constraint."""
    used = set(design.objective.names)
    for c in design.constraints:
        used |= c.lhs.names | c.rhs.names
    for c in design.path_constraints:
        used |= c.bound.names
    values = [*model_params.values(), *initial.values(), *launch.expressions().values(), ground, drag.Cd,
              *(getattr(drag, k) for k in DRAG_VALUES)]
    if launch.release is not None and launch.release.event is not None:
        values.append(launch.release.event.expression)
    for expr in values:
        if isinstance(expr, Expression):
            used |= expr.names
    for ph in model.phases:
        for expr in [getattr(ph.end, "expression", None), getattr(ph.end, "time", None), *ph.forces.values()]:
            if isinstance(expr, Expression):
                used |= expr.names
    used |= set(model.defaults) | set(model.mechanism.coordinates)
    for v in design.variables:
        if v.name not in used:
            raise top.error("design", f"design variable {v.name!r} is used nowhere: name a model parameter, a "
                                      "coordinate, a pulse, t_release or release_angle, or use it in an expression")


def _named_parameters(top: Section) -> dict[str, Expression]:
    sec = top.section("parameters")
    params: dict[str, Expression] = {}
    for key in sec.keys() if sec else []:
        if key in RESERVED_NAMES or not key.isidentifier() or key.startswith("__"):
            raise sec.error(key, f"{shorten(key)!r} cannot name a parameter (a constant, a function or not a name)")
        params[key] = sec.expression(key, set(params))
    return params


def _model(top: Section, params: dict[str, Expression], variables: list[str] = ()):
    raw = top.raw("model", required=True)
    if isinstance(raw, str):
        raw_name, sec = raw, None
    else:
        sec = top.section("model")
        raw_name = None
    custom = None
    if sec is not None and "custom" in sec:
        if "name" in sec:
            raise sec.error("name", "give either a built-in model's name or a custom mechanism, not both")
        custom = build_custom(sec.section("custom"), set(params) | set(variables))
        model = custom.model
    else:
        raw_name = raw_name if sec is None else sec.text("name", required=True)
        try:
            model = models.get(raw_name)
        except KeyError:
            known = models.names() + list(models.aliases())
            raise top.error("model", f"unknown model {shorten(raw_name)!r}{suggestion(raw_name, known)}; "
                            f"built-in models: {', '.join(models.names())}") from None
    preset, model_params, initial = None, {}, {}
    if sec is not None:
        preset = sec.text("preset")
        if preset is not None and preset not in model.presets:
            raise sec.error("preset", f"model {model.name!r} has no preset {shorten(preset)!r}"
                            f"{suggestion(preset, model.presets)}; presets: {', '.join(model.presets) or 'none'}")
        p_sec = sec.section("params")
        for key in p_sec.keys() if p_sec else []:
            if key not in model.defaults:
                raise p_sec.error(key, f"model {model.name!r} has no parameter {shorten(key)!r}"
                                  f"{suggestion(key, model.defaults)}; parameters: {', '.join(model.defaults)}")
            if key in params:
                raise p_sec.error(key, f"{key!r} is also a named parameter: set it in one place")
            if key in variables:
                raise p_sec.error(key, f"model parameter {key!r} is also a design variable: set it in one place")
            model_params[key] = p_sec.expression(key, set(params) | set(variables))
        i_sec = sec.section("initial")
        coords = model.mechanism.coordinates
        state_names = list(coords) + [RATE_PREFIX + c for c in coords]
        for key in i_sec.keys() if i_sec else []:
            if key not in state_names:
                raise i_sec.error(key, f"not a coordinate or rate of {model.name!r}{suggestion(key, state_names)}; "
                                  f"expected one of {', '.join(state_names)}")
            initial[key] = i_sec.expression(key, set(params) | set(model.defaults) | set(variables))
        sec.finish()
    if preset:  # preset launch values (t_release, Px, K, ...) are defaults of named parameters
        for key, value in model.presets[preset].launch.items():
            if key not in variables:
                params.setdefault(key, parse(value))
    return model, preset, model_params, initial, custom


def _release(sec: Section, model: Model, params, allowed: set[str], variables) -> Release | None:
    """The release rule of a trebuchet's launch block (None: the model's own)."""
    raw = sec.raw("release")
    if raw is None:
        default = "release_angle" if model.release == "angle" else "t_release"
        if default in params or default in variables:
            e = parse(default)
            return Release(angle=e) if model.release == "angle" else Release(t_release=e)
        if model.phases and model.phases[-1].end is not None:
            return None  # the last phase's own end (a custom model)
        what = "release_angle: <angle>" if model.release == "angle" else "release: <time>"
        raise sec.error(None, f"trebuchet {model.name!r} needs '{what}' (or a named parameter {default})")
    if not isinstance(raw, dict):
        return Release(t_release=sec.expression("release", allowed))
    r_sec = sec.section("release")
    given = [k for k in ("time", "angle", "event") if k in r_sec]
    if len(given) != 1:
        raise r_sec.error(None, "expected one of time: <expression>, angle: <expression> or "
                                "event: <expression of the state>")
    if given[0] == "time":
        release = Release(t_release=r_sec.expression("time", allowed))
        sec.locations["launch.release"] = sec.locations["launch.release.time"]
    elif given[0] == "angle":  # the payload's velocity angle falls through it, moving forwards and up
        release = Release(angle=r_sec.expression("angle", allowed))
    else:
        names = allowed | state_names(model.mechanism)
        direction = r_sec.text("direction", default="falling", choices=tuple(DIRECTIONS))
        event = r_sec.expression("event", names)
        release = Release(event=OnEvent(event, DIRECTIONS[direction], "release", conditions(r_sec, "guard", names)))
    r_sec.finish()
    return release


def _launch(top: Section, model: Model, params, allowed: set[str], custom: Custom | None,
            variables: list[str] = ()) -> LaunchSpec:
    sec = top.section("launch")
    if model.kind == "trebuchet":
        sec = sec or top.sub("launch", {})
        if "release_angle" in sec:  # short for release: {angle: ...}
            if "release" in sec:
                raise sec.error("release_angle", "give either release or release_angle, not both")
            release = Release(angle=sec.expression("release_angle", allowed))
        else:
            release = _release(sec, model, params, allowed, variables)
        sec.finish()
        return LaunchSpec("release", release=release)
    if sec is None:
        # no launch block: the initial rates start the body, unless the named parameters
        # (from a preset, say) hold the paper-convention pulses
        if model.pulses and model.pulses.paper and set(model.pulses.paper) <= set(params) | set(variables):
            sec = top.sub("launch", {"pulses": "paper"})
        elif model.pulses and model.pulses.impulse and set(model.pulses.impulse) <= set(params) | set(variables):
            sec = top.sub("launch", {"pulses": "impulse"})
        else:
            return LaunchSpec("rates")
    convention = sec.text("pulses", required=True, choices=("paper", "impulse"))
    if model.pulses is None:
        raise sec.error("pulses", f"model {model.name!r} is not launched by pulses")
    names = list(model.pulses.paper if convention == "paper" else model.pulses.impulse)
    if not names:
        raise sec.error("pulses", f"model {model.name!r} declares no {convention}-convention pulses")
    pulses = {}
    for name in names:
        given = name in params or name in variables
        pulses[name] = sec.expression(name, allowed, default=name if given else None)
        if pulses[name] is None:
            raise sec.error(None, f"missing pulse {name!r} ({convention} convention needs {', '.join(names)})")
    directions = dict(custom.directions) if custom and convention == "impulse" else {}
    d_sec = sec.section("directions") if convention == "impulse" else None
    for name in d_sec.keys() if d_sec else []:
        if name not in names:
            raise d_sec.error(name, f"no impulse {name!r}{suggestion(name, names)}")
        directions[name] = d_sec.expression(name, allowed)
    sec.finish()
    return LaunchSpec("pulses", convention=convention, pulses=pulses, directions=directions)


def _cd(drag: Section, allowed: set[str]):
    """``Cd``: a number or an expression of Re and speed, or {table: [[Re, Cd], ...], below: EXPR}."""
    raw = drag.raw("Cd")
    if raw is None:
        return None
    if not isinstance(raw, dict):
        return drag.expression("Cd", allowed | {"Re", "speed"})
    t_sec = drag.section("Cd")
    rows = t_sec.raw("table", required=True)
    ok = isinstance(rows, list) and all(isinstance(r, list) and len(r) == 2 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in r) for r in rows)
    if not ok:
        raise t_sec.error("table", "expected a list of [Re, Cd] pairs of numbers")
    below = t_sec.expression("below", allowed | {"Re"})
    t_sec.finish()
    try:
        return CdTable(tuple(r[0] for r in rows), tuple(r[1] for r in rows), below)
    except ValueError as err:
        raise t_sec.error("table", str(err)) from None


def _flight(top: Section, params, allowed: set[str]) -> tuple[Drag, Expression | None]:
    sec = top.section("flight") or top.sub("flight", {})
    d_sec = sec.section("drag") or sec.sub("drag", {})
    law = d_sec.text("law", default="linear", choices=("none", "linear", "quadratic"))
    cd = _cd(d_sec, allowed)
    if cd is not None and "law" not in d_sec:
        law = "quadratic"
    K = d_sec.expression("K", allowed, default="K" if "K" in params and cd is None else 0)
    if cd is not None and "K" in d_sec:
        raise d_sec.error("K", "give either K or Cd (with density and diameter or area), not both")
    values = {k: d_sec.expression(k, allowed) for k in ("diameter", "area", "density", "viscosity")}
    wind = d_sec.expression("wind", allowed, default=0)
    split = d_sec.text("split", default="mass", choices=("mass", "equal"))
    try:
        drag = Drag(law, parse(0) if law == "none" else K, split, cd, values["diameter"], values["area"],
                    values["density"], values["viscosity"], wind)
    except ValueError as err:
        raise d_sec.error(None, str(err)) from None
    d_sec.finish()
    distance = ThrowDefinition.TERRAIN_DISTANCE  # a terrain: the ground as an expression of the distance x
    ground = sec.expression("ground", allowed | {distance})
    if ground is not None and distance in ground.names and distance in allowed:
        raise sec.error("ground", f"{distance!r} in the ground is the horizontal distance; the file also has a "
                                  f"parameter or design variable {distance!r}: rename that one")
    sec.finish()
    return drag, ground


def _whole(sec: Section, key: str, default: int) -> int:
    """A whole number of the ``solver`` block (range checked by IntegratorOptions)."""
    value = sec.raw(key, default)
    if isinstance(value, bool) or not isinstance(value, int):
        raise sec.error(key, f"expected a whole number, got {describe(value)}")
    return value


def _integrator(top: Section, kind: str) -> tuple[IntegratorOptions, SolverOptions]:
    """Simulation options and NLP options of the ``solver`` block."""
    sec = top.section("solver")
    if sec is None:
        return IntegratorOptions(), read_solver_options(None, None, kind)
    defaults = IntegratorOptions()
    given = sec.text("integrator", choices=("cvodes", "rk"))
    try:
        options = IntegratorOptions(
            method=given or "cvodes",
            rtol=sec.number("rtol", defaults.rtol, positive=True),
            atol=sec.number("atol", defaults.atol, positive=True),
            step=sec.number("step", defaults.step, positive=True),
            output_step=sec.number("output_step", defaults.output_step, positive=True),
            max_flight_time=sec.number("max_flight_time", defaults.max_flight_time, positive=True),
            max_phase_time=sec.number("max_phase_time", defaults.max_phase_time, positive=True),
            max_steps=_whole(sec, "max_steps", defaults.max_steps),
        )
    except ValueError as err:
        raise sec.error(None, str(err)) from None
    nlp = read_solver_options(sec, given, kind)
    sec.finish()
    return options, nlp
