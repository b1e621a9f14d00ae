"""Problem files: YAML -> a validated, immutable :class:`Problem`.

A problem names a model (built-in, with an optional preset, or declared in the file), the
named parameters that every expression may use and that ``--set NAME=VALUE`` overrides,
the launch, the flight (drag, ground) and the integrator. Reading is strict: unknown keys
are rejected with a did-you-mean, wrong types and unknown names are reported with the
file, line and key. See README.md for the format.

Values are expressions (:mod:`launchopt.expr`) evaluated in order: named parameters first
(each may use those before it), then the model's parameters (defaults <- preset <- named
parameters of the same name <- ``model.params``), then the initial state, launch, drag and
ground, which may use both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal, Mapping

import casadi as ca
import numpy as np

from . import models
from .custom import Custom, build_custom
from .errors import InvalidThrow
from .expr import RESERVED_NAMES, Expression, ExpressionError, parse
from .flight import Drag
from .integrators import IntegratorOptions
from .mechanics import RATE_PREFIX
from .models import Model
from .simulate import Pulses, Release, Throw, simulate, simulate_launch
from .trajectory import Phase, Trajectory
from .designfile import ExpectCase, SweepSpec, read_design, read_expect, read_solver_options, read_sweep, variable_names
from .optimize.nlp import SymbolicThrow
from .optimize.spec import QUANTITY_NAMES, Design, SolverOptions
from .yamlfile import ProblemError, Section, load_yaml, read_problem_text, suggestion



@dataclass(frozen=True)
class LaunchSpec:
    """How the throw starts, as expressions (evaluated by :meth:`Problem.throw`).

    ``kind`` is ``release`` (trebuchet; ``t_release``), ``pulses`` (free body;
    ``convention``, ``pulses``, ``directions``) or ``rates`` (free body started with the
    initial rates of :attr:`Problem.initial`, e.g. ``Dw: 25``; no ``launch`` block).
    """

    kind: Literal["release", "pulses", "rates"]
    t_release: Expression | None = None
    convention: str | None = None
    pulses: Mapping[str, Expression] = field(default_factory=dict)
    directions: Mapping[str, Expression] = field(default_factory=dict)


@dataclass(frozen=True)
class Problem:
    """A validated problem file.

    Attributes
    ----------
    name
        The file's stem.
    parameters
        Named parameters (name -> expression), in file order; ``--set`` overrides them.
    model_parameters, initial
        Expressions that set the model's parameters and initial coordinates / rates.
    launch, drag_law, drag_K, drag_split, ground
        The launch and the flight.
    integrator
        Integrator options.
    locations
        Where each evaluated expression came from (``file:line: key``), for messages.
    """

    name: str
    description: str
    model: Model
    parameters: Mapping[str, Expression]
    model_parameters: Mapping[str, Expression]
    initial: Mapping[str, Expression]
    launch: LaunchSpec
    drag_law: str
    drag_K: Expression
    drag_split: str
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
    _nlps: dict = field(default_factory=dict, compare=False, repr=False)

    def with_parameters(self, overrides: Mapping[str, float | str]) -> "Problem":
        """A copy with named parameters replaced (values or expressions)."""
        params = dict(self.parameters)
        locations = dict(self.locations)
        for key, value in overrides.items():
            where = f"--set {key}"
            if key not in params:
                hint = suggestion(key, params) or (f"; named parameters: {', '.join(params)}" if params else "")
                raise ProblemError(f"{where}: {self.name} has no named parameter {key!r}{hint}")
            try:
                params[key] = parse(value)
            except ExpressionError as err:
                raise ProblemError(f"{where}: {err}") from None
            earlier = list(params)[: list(params).index(key)]
            for name in sorted(params[key].names - set(earlier)):
                raise ProblemError(f"{where}: unknown name {name!r}{suggestion(name, earlier)}")
            locations[f"parameters.{key}"] = f"{where}: parameters.{key}"
        return replace(self, parameters=params, locations=locations)

    def named_values(self) -> dict[str, float]:
        """The named parameters, evaluated in file order."""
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
        return {**env, **self._model_values(env, self._evaluate)}

    def _model_values(self, env: Mapping, evaluate) -> dict:
        """Model parameters: defaults <- preset <- named parameters or design variables of
        the same name <- ``model.params`` expressions."""
        model_values = dict(self.model.defaults)
        if self.preset:
            model_values.update(self.model.presets[self.preset].parameters)
        model_values.update({k: v for k, v in env.items() if k in model_values})
        for key, expr in self.model_parameters.items():
            model_values[key] = evaluate(expr, env, f"model.params.{key}")
        return model_values

    def _error(self, where: str, message: str) -> ProblemError:
        return ProblemError(f"{self.locations.get(where, f'{self.name}: {where}')}: {message}")

    def _evaluate(self, expr: Expression, env: Mapping[str, float], where: str) -> float:
        try:
            value = expr.evaluate(env)
        except ExpressionError as err:
            raise self._error(where, str(err)) from None
        if not math.isfinite(value):
            raise self._error(where, f"{expr.text!r} is {value}; expected a finite number")
        return value

    def throw(self, design: Mapping[str, float] | None = None) -> Throw:
        """The :class:`~launchopt.simulate.Throw` this problem describes, all values evaluated
        (at the design variables' values ``design``, else at their guesses)."""
        env = self.values(design)
        model_params = {k: env[k] for k in self.model.defaults}
        initial = self._initial(env, self._evaluate)
        launch: Release | Pulses | None = None
        if self.launch.kind == "release":
            t_release = self._evaluate(self.launch.t_release, env, "launch.release")
            if not t_release > 0:
                raise self._error("launch.release", f"the release time must be positive, got {t_release:g}")
            launch = Release(t_release)
        elif self.launch.kind == "pulses":
            launch = Pulses(
                self.launch.convention,
                {k: self._evaluate(e, env, f"launch.{k}") for k, e in self.launch.pulses.items()},
                {k: self._evaluate(e, env, f"launch.directions.{k}") for k, e in self.launch.directions.items()},
            )
        drag = Drag(law=self.drag_law, K=self._evaluate(self.drag_K, env, "flight.drag.K"), split=self.drag_split)
        if drag.K < 0:
            raise self._error("flight.drag.K", f"must not be negative, got {drag.K:g}")
        ground = self._evaluate(self.ground, env, "flight.ground") if self.ground is not None else None
        return Throw(self.model, model_params, initial, launch, drag, ground)

    def _initial(self, env: Mapping, evaluate) -> dict:
        initial = dict(self.model.presets[self.preset].initial) if self.preset else {}
        initial.update({k: evaluate(e, env, f"model.initial.{k}") for k, e in self.initial.items()})
        for name in self.design.names if self.design else ():
            if name in self.model.mechanism.coordinates and name not in self.initial:
                initial[name] = env[name]
        return initial

    def _where(self) -> str:
        return str(self.path) if self.path else self.name

    # -- design ---------------------------------------------------------------------------

    @property
    def release_variable(self) -> str | None:
        """The design variable that is the release time itself (scanned before IPOPT)."""
        if self.design is None or self.launch.kind != "release":
            return None
        text = self.launch.t_release.text
        return text if text in self.design.names else None

    def design_guess(self, named: Mapping[str, float] | None = None) -> dict[str, float]:
        """Starting values of the design variables."""
        return dict(zip(self.design.names, self.variable_bounds(named)[2]))

    def variable_bounds(self, named: Mapping[str, float] | None = None):
        """Lower bounds, upper bounds and guesses of the design variables (arrays)."""
        named = self.named_values() if named is None else named
        nominal = {**self.model.defaults, **(self.model.presets[self.preset].parameters if self.preset else {}),
                   **self.model.initial, **(self.model.presets[self.preset].initial if self.preset else {})}
        lb, ub, guess = [], [], []
        for v in self.design.variables:
            where = f"design.variables.{v.name}"
            lo = self._evaluate(v.lower, named, f"{where}.lower") if v.lower is not None else -math.inf
            hi = self._evaluate(v.upper, named, f"{where}.upper") if v.upper is not None else math.inf
            if not lo <= hi:
                raise self._error(f"{where}.lower", f"lower bound {lo:g} is above the upper bound {hi:g}")
            if v.guess is not None:
                g = self._evaluate(v.guess, named, f"{where}.guess")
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

    def symbolic_throw(self, env: dict) -> SymbolicThrow:
        """The throw as CasADi expressions of ``env`` (named parameters and design variables)."""
        def sx(expr: Expression, values: Mapping, where: str):
            try:
                value = expr.to_sx(values)
                return value if isinstance(value, ca.MX) else ca.MX(ca.DM(ca.evalf(value)))
            except ExpressionError as err:
                raise self._error(where, str(err)) from None

        params = self._model_values(env, sx)
        env = {**env, **params}
        initial = self._initial(env, sx)
        launch = self.launch
        t_release = sx(launch.t_release, env, "launch.release") if launch.kind == "release" else None
        pulses = {k: sx(e, env, f"launch.{k}") for k, e in launch.pulses.items()}
        directions = {k: sx(e, env, f"launch.directions.{k}") for k, e in launch.directions.items()}
        return SymbolicThrow(
            model=self.model,
            parameters=params,
            initial=initial,
            t_release=t_release,
            convention=launch.convention if launch.kind == "pulses" else None,
            pulses=pulses,
            directions=directions,
            drag_law=self.drag_law,
            drag_split=self.drag_split,
            K=sx(self.drag_K, env, "flight.drag.K"),
            ground=sx(self.ground, env, "flight.ground") if self.ground is not None else None,
        )

    def design_throw(self, values: Mapping[str, float]) -> Throw:
        """The numeric throw at the design variables' ``values``."""
        return self.throw(values)

    def nlp_cache(self) -> dict:
        """NLPs built for this problem (shared by its :meth:`with_parameters` copies)."""
        return self._nlps

    def solve(self, warm=None, trajectory: bool = True, **options):
        """Solve the design block; returns a frozen :class:`~launchopt.optimize.Solution`.

        Parameters
        ----------
        warm
            A previous :class:`~launchopt.optimize.Solution` to start from (no scan).
        trajectory
            False leaves the verified throw's histories out (studies keep the quantities).
        **options
            Overrides of the solver options (``transcription="collocation"``, ``steps=200``...).
        """
        from .optimize.designer import solve_design

        if self.design is None:
            raise ProblemError(f"{self._where()}: has no 'design' block: nothing to optimize")
        try:
            opts = replace(self.solver_options, **options) if options else self.solver_options
        except (TypeError, ValueError) as err:
            raise ProblemError(f"{self._where()}: solver options: {err}") from None
        try:
            self.throw()  # the parameters' values are checked before any solve (e.g. K < 0 is bad input)
            return solve_design(self, warm=warm, options=opts, trajectory=trajectory)
        except InvalidThrow as err:
            raise ProblemError(f"{self._where()}: {err}") from None

    def simulate(self) -> Trajectory:
        """Simulate the throw.

        Raises :class:`ProblemError` for inputs that make no physical sense and
        :class:`~launchopt.errors.SimulationError` when the throw cannot be completed.
        """
        try:
            return simulate(self.throw(), self.integrator)
        except InvalidThrow as err:
            raise ProblemError(f"{self._where()}: {err}") from None

    def simulate_launch(self) -> Phase:
        """Only the launch phase of a trebuchet, up to the release time."""
        try:
            return simulate_launch(self.throw(), self.integrator)
        except InvalidThrow as err:
            raise ProblemError(f"{self._where()}: {err}") from None


def load(path: str | Path, overrides: Mapping[str, float | str] | None = None) -> Problem:
    """Read and validate a problem file; ``overrides`` are ``--set`` values."""
    path = Path(path)
    text = read_problem_text(path)  # only a regular file, of a bounded size
    problem = loads(text, filename=str(path), name=path.stem)
    problem = replace(problem, path=path)
    return problem.with_parameters(overrides) if overrides else problem


def loads(text: str, filename: str = "<problem>", name: str = "problem") -> Problem:
    """Read and validate a problem from YAML text."""
    data = load_yaml(text, filename)
    top = Section(data, filename)
    description = top.text("description", default="")
    params = _named_parameters(top)
    variables = variable_names(top)
    model, preset, model_params, initial, custom = _model(top, params, variables)
    allowed = set(params) | set(model.defaults) | set(variables)
    launch = _launch(top, model, params, allowed, custom, variables)
    drag_law, drag_K, drag_split, ground = _flight(top, params, allowed, custom)
    integrator, solver_options = _integrator(top, model.kind)
    design = read_design(top, set(params), set(model.defaults), set(model_params), set(model.mechanism.coordinates))
    expect = read_expect(top, set(design.names if design else ()) | set(QUANTITY_NAMES) | {"objective"}, set(params))
    if expect and design is None:
        raise top.error("expect", "an expect block pins the optimum of a design block, and there is none")
    if design is not None:
        _check_variables_used(top, design, model, launch, model_params, initial, drag_K, ground)
    sweep = read_sweep(top, set(params), design is not None)
    top.finish()
    locations = dict(top.locations)
    if custom is not None:  # expressions of the mechanism evaluated under the problem's keys
        for key in custom.initial:
            locations.setdefault(f"model.initial.{key}", locations[f"model.custom.initial.{key}"])
        for key in custom.directions:
            locations.setdefault(f"launch.directions.{key}", locations[f"model.custom.pulses.impulse.{key}.direction"])
        if custom.ground is not None:
            locations.setdefault("flight.ground", locations["model.custom.ground"])
    return Problem(
        name=name,
        description=description,
        model=model,
        parameters=params,
        model_parameters=model_params,
        initial=initial,
        launch=launch,
        drag_law=drag_law,
        drag_K=drag_K,
        drag_split=drag_split,
        ground=ground,
        integrator=integrator,
        locations=locations,
        source=text,
        preset=preset,
        design=design,
        solver_options=solver_options,
        expect=expect,
        sweep=sweep,
    )


def _check_variables_used(top: Section, design: Design, model: Model, launch: LaunchSpec, model_params,
                          initial, drag_K, ground) -> None:
    """Every design variable must change the throw or appear in the objective or a constraint."""
    used = set(design.objective.names)
    for c in design.constraints:
        used |= c.lhs.names | c.rhs.names
    for expr in [*model_params.values(), *initial.values(), launch.t_release, *launch.pulses.values(),
                 *launch.directions.values(), drag_K, ground]:
        if expr is not None:
            used |= expr.names
    used |= set(model.defaults) | set(model.mechanism.coordinates)
    for v in design.variables:
        if v.name not in used:
            raise top.error("design", f"design variable {v.name!r} is used nowhere: name a model parameter, a "
                                      "coordinate, a pulse or t_release, or use it in an expression")


def _named_parameters(top: Section) -> dict[str, Expression]:
    sec = top.section("parameters")
    params: dict[str, Expression] = {}
    for key in sec.keys() if sec else []:
        if key in RESERVED_NAMES or not key.isidentifier() or key.startswith("__"):
            raise sec.error(key, f"{key!r} cannot name a parameter (a constant, a function or not a name)")
        params[key] = sec.expression(key, set(params))
    return params


def _model(top: Section, params: Mapping[str, Expression], variables: list[str] = ()):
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
        custom = build_custom(sec.section("custom"))
        model = custom.model
    else:
        raw_name = raw_name if sec is None else sec.text("name", required=True)
        try:
            model = models.get(raw_name)
        except KeyError:
            known = models.names() + list(models.aliases())
            raise top.error("model", f"unknown model {raw_name!r}{suggestion(raw_name, known)}; "
                            f"built-in models: {', '.join(models.names())}") from None
    preset, model_params = None, {}
    initial = dict(custom.initial) if custom else {}  # follow the problem's parameter values
    if sec is not None:
        preset = sec.text("preset")
        if preset is not None and preset not in model.presets:
            raise sec.error("preset", f"model {model.name!r} has no preset {preset!r}"
                            f"{suggestion(preset, model.presets)}; presets: {', '.join(model.presets) or 'none'}")
        p_sec = sec.section("params")
        for key in p_sec.keys() if p_sec else []:
            if key not in model.defaults:
                raise p_sec.error(key, f"model {model.name!r} has no parameter {key!r}"
                                  f"{suggestion(key, model.defaults)}; parameters: {', '.join(model.defaults)}")
            if key in params:
                raise p_sec.error(key, f"{key!r} is also a named parameter: set it in one place")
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


def _launch(top: Section, model: Model, params, allowed: set[str], custom: Custom | None,
            variables: list[str] = ()) -> LaunchSpec:
    sec = top.section("launch")
    if model.kind == "trebuchet":
        default = "t_release" if "t_release" in params or "t_release" in variables else None
        sec = sec or top.sub("launch", {})
        t_release = sec.expression("release", allowed, default=default)
        if t_release is None:
            raise sec.error(None, f"trebuchet {model.name!r} needs 'release: <time>' (or a named parameter t_release)")
        sec.finish()
        return LaunchSpec("release", t_release=t_release)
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


def _flight(top: Section, params, allowed: set[str], custom: Custom | None):
    sec = top.section("flight") or top.sub("flight", {})
    drag = sec.section("drag") or sec.sub("drag", {})
    law = drag.text("law", default="linear", choices=("none", "linear", "quadratic"))
    K = drag.expression("K", allowed, default="K" if "K" in params else 0)
    split = drag.text("split", default="mass", choices=("mass", "equal"))
    drag.finish()
    if law == "none":
        K = parse(0)
    ground = sec.expression("ground", allowed)
    if ground is None and custom is not None:
        ground = custom.ground  # the mechanism's rule, evaluated with the problem's values
    sec.finish()
    return law, K, split, ground


def _integrator(top: Section, kind: str) -> tuple[IntegratorOptions, SolverOptions]:
    """Simulation options and NLP options of the ``solver`` block."""
    sec = top.section("solver")
    if sec is None:
        return IntegratorOptions(), read_solver_options(None, None, kind)
    defaults = IntegratorOptions()
    given = sec.text("integrator", choices=("cvodes", "rk"))
    options = IntegratorOptions(
        method=given or "cvodes",
        rtol=sec.number("rtol", defaults.rtol, positive=True),
        atol=sec.number("atol", defaults.atol, positive=True),
        step=sec.number("step", defaults.step, positive=True),
        output_step=sec.number("output_step", defaults.output_step, positive=True),
        max_flight_time=sec.number("max_flight_time", defaults.max_flight_time, positive=True),
    )
    nlp = read_solver_options(sec, given, kind)
    sec.finish()
    return options, nlp
