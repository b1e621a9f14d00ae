"""The seed paper's mechanisms, each with the paper's letters and test cases as presets.

A :class:`Model` wraps a :class:`~launchopt.mechanics.Mechanism` with what a throw needs
to know about it: which point is released (trebuchets) or how pulses start it (free
bodies), where the ground is, where range is measured from, which angle counts
revolutions. Built-in models are registered by name; aliases ``M1``..``M4`` follow the
paper's section order.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Literal, Mapping

from ..mechanics import Mechanism

#: ``ground(parameters)`` gives the landing height; ``None`` means the launch height of the
#: payload (trebuchet) or of the centre of mass (free body).
GroundRule = Callable[[Mapping[str, float]], float]


@dataclass(frozen=True)
class PulseScheme:
    """How two pyro pulses start a free body, in both conventions of DESIGN.md.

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
    """A named test case of the paper: parameters, initial state and launch values."""

    description: str
    parameters: Mapping[str, float] = field(default_factory=dict)
    initial: Mapping[str, float] = field(default_factory=dict)
    launch: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Model:
    """A mechanism plus the facts a throw needs about it."""

    name: str
    title: str
    mechanism: Mechanism
    kind: Literal["trebuchet", "body"]
    defaults: Mapping[str, float]
    initial: Mapping[str, float]
    presets: Mapping[str, Preset] = field(default_factory=dict)
    payload: str | None = None
    spin: str | None = None
    pulses: PulseScheme | None = None
    ground: GroundRule | None = None
    range_from: Literal["origin", "launch"] = "origin"
    links: tuple[tuple[str, str], ...] = ()
    section: str = ""

    def parameters(self, overrides: Mapping[str, float] | None = None) -> dict[str, float]:
        """Default parameter values updated with ``overrides`` (unknown names rejected)."""
        values = dict(self.defaults)
        for name, value in (overrides or {}).items():
            if name not in values:
                raise KeyError(f"model {self.name!r} has no parameter {name!r}")
            values[name] = float(value)
        return values


_FACTORIES: dict[str, Callable[[], Model]] = {}
_ALIASES: dict[str, str] = {}
_BUILT: dict[str, Model] = {}


def register(name: str, factory: Callable[[], Model], aliases: tuple[str, ...] = ()) -> None:
    """Register a model factory under ``name`` (built on first use)."""
    _FACTORIES[name] = factory
    for alias in aliases:
        _ALIASES[alias] = name


def names() -> list[str]:
    """Names of the built-in models."""
    return list(_FACTORIES)


def aliases() -> dict[str, str]:
    """Alias -> model name."""
    return dict(_ALIASES)


def get(name: str) -> Model:
    """The built-in model called ``name`` (or an alias such as ``M4``), derived once."""
    key = _ALIASES.get(name, name)
    if key not in _FACTORIES:
        raise KeyError(name)
    if key not in _BUILT:
        _BUILT[key] = _FACTORIES[key]()
    return _BUILT[key]


from . import dumbbell, floating_arm, pendulum_dumbbell, point_mass, vehicle_trebuchet  # noqa: E402

register("vehicle_trebuchet", vehicle_trebuchet.build, ("M1",))
register("floating_arm", floating_arm.build, ("M2",))
register("pendulum_dumbbell", pendulum_dumbbell.build, ("M3",))
register("dumbbell", dumbbell.build, ("M4",))
register("point_mass", point_mass.build)
