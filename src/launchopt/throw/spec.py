"""What a throw is made of, declared as plain frozen data (no CasADi graphs yet).

A **model** is a mechanism with the facts a throw needs: its parameters and initial state,
its launch phases (trebuchets) or its pulses (free bodies), the released point, the ground
rule, where range is measured from, which angle counts turns. A **throw** adds the values:
the model's parameters, the launch (a release rule, or pulses), the drag in flight and the
ground. :func:`launchopt.throw.define` turns a :class:`ThrowSpec` into the one symbolic
definition that the simulator, every transcription and the release scan consume.

Values are numbers or :class:`~launchopt.expr.Expression` objects; the names they may use
are the throw's inputs and the model's parameters (and, in expressions evaluated along a
phase, the state: see :data:`STATE_NAMES_DOC`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

from ..expr import Expression, parse
from ..mechanics import Mechanism

#: A value of a throw: a number or an expression of the throw's inputs and model parameters.
Value = float | Expression

STATE_NAMES_DOC = """Names an expression along a phase may use, besides the inputs and model parameters:
the coordinates and their rates (``u``, ``Du``); for every point and marker P its position
``x_P``, ``y_P``, and for every point its velocity ``vx_P``, ``vy_P``; the multiplier of
every constraint of the phase by its name (``normal_force``). Drag coefficients see ``Re``
(the Reynolds number of the air speed) and ``speed`` (the air speed)."""

DIRECTIONS = {"falling": -1, "rising": 1, "either": 0}


def as_expression(value: Value | str) -> Expression:
    """A number or expression text as an :class:`Expression`."""
    return value if isinstance(value, Expression) else parse(value)


@dataclass(frozen=True)
class Condition:
    """``lhs op rhs`` with ``op`` one of ``<``, ``<=``, ``>``, ``>=`` (a phase takes place, or a
    branch of a start rule holds, where it is true). Its *margin* is positive where it holds."""

    lhs: Expression
    op: Literal["<", "<=", ">", ">="]
    rhs: Expression

    @property
    def text(self) -> str:
        return f"{self.lhs.text} {self.op} {self.rhs.text}"


@dataclass(frozen=True)
class AtTime:
    """A phase that ends at an absolute time (``time``, from the start of the throw)."""

    time: Value
    name: str = "release"


@dataclass(frozen=True)
class OnEvent:
    """A phase that ends at the first crossing of ``expression`` (of the state) through zero
    in ``direction`` (-1 falling, +1 rising, 0 either) at which every ``guard`` condition
    holds (crossings elsewhere do not count)."""

    expression: Expression
    direction: int = -1
    name: str = "event"
    guard: tuple[Condition, ...] = ()

    def __post_init__(self):
        if self.direction not in (-1, 0, 1):
            raise ValueError(f"event direction must be -1, 0 or 1, got {self.direction!r}")


@dataclass(frozen=True)
class Contact:
    """A point held on the curve ``curve(x, y) = 0`` (frictionless): the ground ``y`` = 0, a
    rail. ``name`` is its multiplier, the force on the point along the curve's normal
    ``grad curve`` (for ``y``: the normal force, positive upwards)."""

    name: str
    point: str
    curve: Expression


@dataclass(frozen=True)
class Tension:
    """The force in a massless link from ``anchor`` to the point mass ``point``, from that
    point's equation of motion (gravity, drag and constraint forces included): positive when
    the link pulls the point towards the anchor (taut)."""

    point: str
    anchor: str


@dataclass(frozen=True)
class LaunchPhase:
    """A phase of a trebuchet before release.

    Attributes
    ----------
    name
        ``ground``, ``sling``, ``launch``, ...
    end
        How it ends; None for the last phase: the throw's release rule ends it.
    contacts
        Holonomic constraints of the phase (by Lagrange multipliers).
    forces
        Force histories reported along the phase (and usable in path constraints): a
        :class:`Tension`, or an expression of the state.
    when
        The phase takes place only where this holds (a condition on parameters); elsewhere
        it is skipped (zero duration).
    stabilization
        Baumgarte rate (1 / time) that damps the drift of the constraints.
    """

    name: str
    end: AtTime | OnEvent | None = None
    contacts: tuple[Contact, ...] = ()
    forces: Mapping[str, Tension | Expression] = field(default_factory=dict)
    when: Condition | None = None
    stabilization: float = 10.0


@dataclass(frozen=True)
class PulseScheme:
    """How two pyro pulses start a free body, in both conventions.

    Attributes
    ----------
    paper
        Pulse name -> coordinate whose initial rate it sets (seed 5.2: Px -> x, Py -> w);
        every other rate starts at zero.
    impulse
        Impulse name -> (point it acts on, default direction angle from +x, radians).
    """

    paper: Mapping[str, str]
    impulse: Mapping[str, tuple[str, float]]


@dataclass(frozen=True)
class Preset:
    """A named test case: parameters, initial state and launch values."""

    description: str
    parameters: Mapping[str, float] = field(default_factory=dict)
    initial: Mapping[str, float] = field(default_factory=dict)
    launch: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Model:
    """A mechanism plus the facts a throw needs about it.

    Attributes
    ----------
    kind
        ``trebuchet`` (launch phases, then the payload point is released and flies) or
        ``body`` (started by pulses or initial rates, flies whole).
    defaults
        Parameter values (``g`` included).
    initial
        Initial coordinates and rates (rates named ``Du``; missing ones are 0); values may be
        expressions of the parameters (a start rule).
    phases
        Trebuchets: the launch phases (default: one phase ``launch`` ended by the release).
    release
        Trebuchets: the release rule when the throw gives none: ``time`` (the input
        ``t_release``) or ``angle`` (the payload's velocity angle falls through the input
        ``release_angle``).
    ground
        Landing height, an expression of the parameters; None: the launch height of the
        payload (trebuchet) or of the centre of mass (body).
    range_from
        ``origin`` (x = 0) or ``launch`` (the payload's, or the centre of mass's, launch x).
    """

    name: str
    title: str
    mechanism: Mechanism
    kind: Literal["trebuchet", "body"]
    defaults: Mapping[str, float]
    initial: Mapping[str, Value]
    presets: Mapping[str, Preset] = field(default_factory=dict)
    payload: str | None = None
    spin: str | None = None
    pulses: PulseScheme | None = None
    ground: Value | None = None
    range_from: Literal["origin", "launch"] = "origin"
    links: tuple[tuple[str, str], ...] = ()
    section: str = ""
    phases: tuple[LaunchPhase, ...] = ()
    release: Literal["time", "angle"] = "time"
    key: str = ""

    def __post_init__(self):
        if self.kind == "trebuchet" and not self.phases:
            object.__setattr__(self, "phases", (LaunchPhase("launch"),))
        if not self.key:
            object.__setattr__(self, "key", self.name)

    def parameters(self, overrides: Mapping[str, float] | None = None) -> dict[str, float]:
        """Default parameter values updated with ``overrides`` (unknown names rejected)."""
        values = dict(self.defaults)
        for name, value in (overrides or {}).items():
            if name not in values:
                raise KeyError(f"model {self.name!r} has no parameter {name!r}")
            values[name] = float(value)
        return values

    def phase_names(self) -> tuple[str, ...]:
        """Names of the phases of a throw of this model, flight last."""
        return tuple(ph.name for ph in self.phases) + ("flight",)

    def event_names(self) -> tuple[str, ...]:
        """Names of the events that end the phases, ``landing`` last."""
        names = []
        for k, ph in enumerate(self.phases):
            last = k == len(self.phases) - 1
            names.append("release" if ph.end is None or last and isinstance(ph.end, AtTime) else ph.end.name)
        return tuple(names) + ("landing",)

    def force_names(self) -> tuple[str, ...]:
        """Names of the force histories of its phases (constraint forces and declared forces)."""
        out: list[str] = []
        for ph in self.phases:
            for name in [c.name for c in ph.contacts] + list(ph.forces):
                if name not in out:
                    out.append(name)
        return tuple(out)


@dataclass(frozen=True)
class Release:
    """How a trebuchet lets its payload go: at a time (``t_release``), when the payload's
    velocity angle above the horizontal falls through ``angle`` (radians), or at an event."""

    t_release: Value | None = None
    angle: Value | None = None
    event: OnEvent | None = None

    def __post_init__(self):
        given = [v for v in (self.t_release, self.angle, self.event) if v is not None]
        if len(given) != 1:
            raise ValueError("a release is by exactly one of t_release, angle or event")
        if isinstance(self.t_release, (int, float)):
            object.__setattr__(self, "t_release", float(self.t_release))
        if isinstance(self.angle, (int, float)):
            object.__setattr__(self, "angle", float(self.angle))


@dataclass(frozen=True)
class Pulses:
    """Free-body launch by pyro pulses.

    Attributes
    ----------
    convention
        ``paper``: each pulse is the initial rate of a coordinate (Px = Dx(0), Py = Dw(0)),
        the other rates zero. ``impulse``: each pulse is a physical impulse on a point,
        turned into rates through the mass matrix.
    values
        Pulse name -> value (``Px``, ``Py`` or ``J1``, ``J2`` for the dumbbell).
    directions
        ``impulse`` only: impulse name -> direction angle from +x (radians), overriding the
        launcher's default geometry.
    """

    convention: Literal["paper", "impulse"]
    values: Mapping[str, Value]
    directions: Mapping[str, Value] = field(default_factory=dict)


@dataclass(frozen=True)
class CdTable:
    """Drag coefficient against Reynolds number, interpolated linearly in Re between the
    points; ``below`` gives Cd below the first point (an expression of ``Re``; default: the
    first value), the last value holds above the last point."""

    re: tuple[float, ...]
    cd: tuple[float, ...]
    below: Expression | None = None

    def __post_init__(self):
        object.__setattr__(self, "re", tuple(float(v) for v in self.re))
        object.__setattr__(self, "cd", tuple(float(v) for v in self.cd))
        if len(self.re) != len(self.cd) or len(self.re) < 2:
            raise ValueError("a Cd table needs at least two (Re, Cd) pairs")
        if any(b <= a for a, b in zip(self.re, self.re[1:])):
            raise ValueError("the Reynolds numbers of a Cd table must increase")
        if not all(math.isfinite(v) and v >= 0 for v in self.re + self.cd):
            raise ValueError("a Cd table holds finite, non-negative numbers")


@dataclass(frozen=True)
class Drag:
    """Air drag in flight, relative to the air (which moves at ``wind`` along +x).

    Attributes
    ----------
    law
        ``linear``: F_i = -c_i v_i; ``quadratic``: F_i = -c_i |v_i| v_i (v_i relative to the
        air); ``none``.
    K
        Total coefficient: F = -K v (linear) or F = -K |v| v (quadratic) on the whole body.
    split
        How K is shared between the loads of a body: ``mass`` (c_i = K m_i / M; then the
        centre of mass obeys eq 14 exactly) or ``equal`` (c_i = K / n).
    Cd, diameter, area, density, viscosity
        Quadratic drag from physical inputs instead of K: K = density Cd A / 2 with
        A = area or pi diameter^2 / 4; Cd a number, an expression of ``Re`` (the Reynolds
        number |v| diameter / viscosity) and ``speed``, or a :class:`CdTable`.
    wind
        The air's velocity along +x.
    """

    law: Literal["none", "linear", "quadratic"] = "linear"
    K: Value = 0.0
    split: Literal["mass", "equal"] = "mass"
    Cd: Value | CdTable | None = None
    diameter: Value | None = None
    area: Value | None = None
    density: Value | None = None
    viscosity: Value | None = None
    wind: Value = 0.0

    def __post_init__(self):
        if self.law not in ("none", "linear", "quadratic"):
            raise ValueError(f"unknown drag law {self.law!r}; expected none, linear or quadratic")
        if self.split not in ("mass", "equal"):
            raise ValueError(f"unknown drag split {self.split!r}; expected mass or equal")
        for name in ("K", "wind"):
            value = getattr(self, name)
            if isinstance(value, (int, float)):
                object.__setattr__(self, name, float(value))
        if self.physical:
            if self.law != "quadratic":
                raise ValueError("a drag coefficient Cd makes the law quadratic")
            if self.density is None or (self.diameter is None and self.area is None):
                raise ValueError("drag from Cd needs the air density and a diameter or an area")
            if self.viscosity is None and self.diameter is None and _uses_re(self.Cd):
                raise ValueError("a Cd that depends on Re needs the diameter and the air viscosity")

    @property
    def physical(self) -> bool:
        """True when the coefficient comes from Cd, an area and a density."""
        return self.Cd is not None

    def info(self) -> dict:
        """A JSON-ready description."""
        out = {"law": self.law, "split": self.split}
        names = ("wind", "Cd", "diameter", "area", "density", "viscosity") if self.physical else ("K", "wind")
        for name in names:
            value = getattr(self, name)
            if value is None:
                continue
            out[name] = value if isinstance(value, float) else ("table" if isinstance(value, CdTable) else
                                                                 getattr(value, "text", str(value)))
        return out


def _uses_re(cd) -> bool:
    return isinstance(cd, CdTable) or (isinstance(cd, Expression) and "Re" in cd.names)


@dataclass(frozen=True)
class Throw:
    """Everything that defines one throw, with numbers (the Python API).

    Attributes
    ----------
    model
        The mechanism (see :mod:`launchopt.models`).
    parameters
        Overrides of the model's parameter defaults.
    initial
        Overrides of the initial coordinates and rates (rates named ``Du``).
    launch
        :class:`Release` for trebuchets (None: the model's rule with its default input);
        :class:`Pulses` or None (initial rates as given) for free bodies.
    drag
        Drag in flight.
    ground
        Landing height; None uses the model's rule.
    """

    model: Model
    parameters: Mapping[str, float] = field(default_factory=dict)
    initial: Mapping[str, float] = field(default_factory=dict)
    launch: Release | Pulses | None = None
    drag: Drag = field(default_factory=Drag)
    ground: float | None = None
