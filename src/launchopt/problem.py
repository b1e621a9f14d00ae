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
from .yamlfile import ProblemError, Section, load_yaml, suggestion

#: Top-level keys kept for the design and regression blocks of the optimization issue.
RESERVED = ("design", "expect", "sweep")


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

    def values(self) -> dict[str, float]:
        """Named parameters and model parameters, evaluated."""
        named: dict[str, float] = {}
        for key, expr in self.parameters.items():
            named[key] = self._evaluate(expr, named, f"parameters.{key}")
        model_values = dict(self.model.defaults)
        if self.preset:
            model_values.update(self.model.presets[self.preset].parameters)
        model_values.update({k: v for k, v in named.items() if k in model_values})
        for key, expr in self.model_parameters.items():
            model_values[key] = self._evaluate(expr, named, f"model.params.{key}")
        return {**named, **model_values}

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

    def throw(self) -> Throw:
        """The :class:`~launchopt.simulate.Throw` this problem describes, all values evaluated."""
        env = self.values()
        model_params = {k: env[k] for k in self.model.defaults}
        initial = dict(self.model.presets[self.preset].initial) if self.preset else {}
        initial.update({k: self._evaluate(e, env, f"model.initial.{k}") for k, e in self.initial.items()})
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

    def _where(self) -> str:
        return str(self.path) if self.path else self.name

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
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ProblemError(f"{path}: cannot read the problem file ({err.strerror or err})") from None
    except UnicodeDecodeError as err:
        raise ProblemError(f"{path}: not a text file (UTF-8): {err.reason} at byte {err.start}") from None
    problem = loads(text, filename=str(path), name=path.stem)
    problem = replace(problem, path=path)
    return problem.with_parameters(overrides) if overrides else problem


def loads(text: str, filename: str = "<problem>", name: str = "problem") -> Problem:
    """Read and validate a problem from YAML text."""
    data = load_yaml(text, filename)
    top = Section(data, filename)
    description = top.text("description", default="")
    for key in RESERVED:
        if key in top:
            raise top.error(key, "design, expect and sweep blocks are not supported by this version of launchopt")
    params = _named_parameters(top)
    model, preset, model_params, initial, custom = _model(top, params)
    allowed = set(params) | set(model.defaults)
    launch = _launch(top, model, params, allowed, custom)
    drag_law, drag_K, drag_split, ground = _flight(top, params, allowed, custom)
    integrator = _integrator(top)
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
    )


def _named_parameters(top: Section) -> dict[str, Expression]:
    sec = top.section("parameters")
    params: dict[str, Expression] = {}
    for key in sec.keys() if sec else []:
        if key in RESERVED_NAMES or not key.isidentifier() or key.startswith("__"):
            raise sec.error(key, f"{key!r} cannot name a parameter (a constant, a function or not a name)")
        params[key] = sec.expression(key, set(params))
    return params


def _model(top: Section, params: Mapping[str, Expression]):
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
            model_params[key] = p_sec.expression(key, set(params))
        i_sec = sec.section("initial")
        coords = model.mechanism.coordinates
        state_names = list(coords) + [RATE_PREFIX + c for c in coords]
        for key in i_sec.keys() if i_sec else []:
            if key not in state_names:
                raise i_sec.error(key, f"not a coordinate or rate of {model.name!r}{suggestion(key, state_names)}; "
                                  f"expected one of {', '.join(state_names)}")
            initial[key] = i_sec.expression(key, set(params) | set(model.defaults))
        sec.finish()
    if preset:  # preset launch values (t_release, Px, K, ...) are defaults of named parameters
        for key, value in model.presets[preset].launch.items():
            params.setdefault(key, parse(value))
    return model, preset, model_params, initial, custom


def _launch(top: Section, model: Model, params, allowed: set[str], custom: Custom | None) -> LaunchSpec:
    sec = top.section("launch")
    if model.kind == "trebuchet":
        default = "t_release" if "t_release" in params else None
        sec = sec or top.sub("launch", {})
        t_release = sec.expression("release", allowed, default=default)
        if t_release is None:
            raise sec.error(None, f"trebuchet {model.name!r} needs 'release: <time>' (or a named parameter t_release)")
        sec.finish()
        return LaunchSpec("release", t_release=t_release)
    if sec is None:
        # no launch block: the initial rates start the body, unless the named parameters
        # (from a preset, say) hold the paper-convention pulses
        if model.pulses and model.pulses.paper and set(model.pulses.paper) <= set(params):
            sec = top.sub("launch", {"pulses": "paper"})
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
        pulses[name] = sec.expression(name, allowed, default=name if name in params else None)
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


def _integrator(top: Section) -> IntegratorOptions:
    sec = top.section("solver")
    if sec is None:
        return IntegratorOptions()
    defaults = IntegratorOptions()
    options = IntegratorOptions(
        method=sec.text("integrator", default="cvodes", choices=("cvodes", "rk")),
        rtol=sec.number("rtol", defaults.rtol, positive=True),
        atol=sec.number("atol", defaults.atol, positive=True),
        step=sec.number("step", defaults.step, positive=True),
        output_step=sec.number("output_step", defaults.output_step, positive=True),
        max_flight_time=sec.number("max_flight_time", defaults.max_flight_time, positive=True),
    )
    sec.finish()
    return options
