"""The built-in mechanisms: the seed paper's, with its letters and test cases as presets,
and the standard hinged-counterweight trebuchet of the peer tools.

A :class:`~launchopt.throw.spec.Model` wraps a :class:`~launchopt.mechanics.Mechanism`
with what a throw needs to know about it: its launch phases and which point is released
(trebuchets) or how pulses start it (free bodies), where the ground is, where range is
measured from, which angle counts revolutions. Built-in models are registered by name;
aliases ``M1``..``M4`` follow the paper's section order, ``HCW`` is the hinged
counterweight trebuchet.
"""

from __future__ import annotations

from collections.abc import Callable

from ..throw.spec import Model, Preset, PulseScheme

__all__ = ["Model", "Preset", "PulseScheme", "aliases", "get", "names", "register"]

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


from . import dumbbell, floating_arm, hinged_counterweight, pendulum_dumbbell, point_mass, vehicle_trebuchet  # noqa: E402

register("vehicle_trebuchet", vehicle_trebuchet.build, ("M1",))
register("floating_arm", floating_arm.build, ("M2",))
register("pendulum_dumbbell", pendulum_dumbbell.build, ("M3",))
register("dumbbell", dumbbell.build, ("M4",))
register("point_mass", point_mass.build)
register("hinged_counterweight", hinged_counterweight.build, ("HCW",))
