"""Mechanisms declared entirely in a problem file (``model: {custom: ...}``).

The declaration is the same one the built-in models make in Python — coordinates,
parameters, points with masses, extra T and V terms — written as expressions of the
coordinates, their rates (``Du``) and the parameters. It runs through the same
:class:`~launchopt.mechanics.Mechanism`, so nothing about it is special afterwards::

    custom:
      name: paper_pendulum_dumbbell
      coordinates: [u, v, w]
      parameters: {h: 2, m1: 1, m2: 1}
      points:
        load1: {x: u, y: v, mass: m1}
        load2: {x: u + h*sin(w), y: v - h*cos(w), mass: m2}
      gravity: false                       # drop sum m g y ...
      potential: g*(2*m1 + m2)*(v - h*cos(w))   # ... and use the seed's eq 8 instead
      initial: {u: 0, v: 0, w: pi/2}
      spin: w
      pulses: {paper: {Px: u, Py: w}}
      range_from: launch
      links: [[load1, load2]]

A trebuchet names the released point (``payload: container``) and may give a ground height
expression (``ground: -l2``); without one it lands at its payload's start height.
"""

from __future__ import annotations

import casadi as ca

from dataclasses import dataclass

from .errors import InvalidThrow
from .expr import RESERVED_NAMES, Expression, ExpressionError
from .mechanics import RATE_PREFIX, Mechanism, Point, Symbols
from .models import Model, PulseScheme
from .yamlfile import Section, describe, suggestion

_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_")


@dataclass(frozen=True)
class Custom:
    """A mechanism declared in a file, with the expressions that must follow the problem's
    parameters (the model itself holds their values at the declared defaults)."""

    model: Model
    initial: dict[str, Expression]
    directions: dict[str, Expression]
    ground: Expression | None


def _check_names(sec: Section, key: str, names: list[str]) -> None:
    for name in names:
        if not name or not set(name) <= _NAME_CHARS or name[0].isdigit() or name.startswith("__"):
            raise sec.error(key, f"{name!r} is not a valid name")
        if name in RESERVED_NAMES:
            raise sec.error(key, f"{name!r} is the name of a constant or function of expressions")


def _names(sec: Section, key: str) -> list[str]:
    value = sec.raw(key, required=True)
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise sec.error(key, f"expected a list of names, got {describe(value)}")
    _check_names(sec, key, value)
    return list(value)


def _numbers(sec: Section, key: str) -> dict[str, float]:
    sub = sec.section(key)
    if sub is None:
        return {}
    _check_names(sec, key, sub.keys())
    return {name: sub.constant(name, {}) for name in sub.keys()}


def build_custom(sec: Section) -> Custom:
    """Build a :class:`Model` from a ``custom:`` section of a problem file."""
    name = sec.text("name", default="custom")
    coordinates = _names(sec, "coordinates")
    defaults = {"g": 9.81, **_numbers(sec, "parameters")}
    try:
        symbols = Symbols(coordinates, list(defaults))
    except ValueError:
        raise sec.error("coordinates", "coordinate, rate (D + coordinate) and parameter names must all differ") from None
    env = symbols.namespace()
    geometry_names = set(symbols.q) | set(symbols.p)
    every_name = set(env)

    def sx(sub: Section, key: str, allowed: set[str], default=None) -> ca.SX:
        expr = sub.expression(key, allowed, default)
        return expr.to_sx(env) if expr is not None else ca.SX(0)

    points_sec = sec.section("points", required=True)
    points = []
    for pname in points_sec.keys():
        p_sec = points_sec.section(pname)
        position = ca.vertcat(sx(p_sec, "x", geometry_names, 0), sx(p_sec, "y", geometry_names, 0))
        if "mass" not in p_sec:
            raise p_sec.error(None, "missing key 'mass'")
        mass = sx(p_sec, "mass", set(symbols.p))
        p_sec.finish()
        points.append(Point(pname, position, mass))
    if not points:
        raise points_sec.error(None, "declare at least one point")
    markers = []
    markers_sec = sec.section("markers")
    for mname in markers_sec.keys() if markers_sec else []:
        m_sec = markers_sec.section(mname)
        markers.append((mname, ca.vertcat(sx(m_sec, "x", geometry_names, 0), sx(m_sec, "y", geometry_names, 0))))
        m_sec.finish()

    gravity = sec.raw("gravity", True)
    if not isinstance(gravity, bool):
        raise sec.error("gravity", f"expected true or false, got {describe(gravity)}")
    mechanism = Mechanism(
        name,
        symbols,
        points,
        kinetic_extra=sx(sec, "kinetic", every_name, 0),
        potential_extra=sx(sec, "potential", geometry_names, 0),
        markers=markers,
        gravity=gravity,
    )
    if ca.depends_on(mechanism.mass_matrix, mechanism.qdot):
        raise sec.error("kinetic", "the kinetic energy must be quadratic (or linear) in the rates")
    point_names = [pt.name for pt in points]
    drawable = point_names + [m for m, _ in markers]

    initial_sec = sec.section("initial")
    initial, initial_exprs = {}, {}
    rate_names = {RATE_PREFIX + c for c in coordinates}
    for key in initial_sec.keys() if initial_sec else []:
        if key not in set(coordinates) | rate_names:
            raise initial_sec.error(key, f"not a coordinate or rate of {name!r}{suggestion(key, coordinates)}")
        initial[key] = initial_sec.constant(key, defaults)
        initial_exprs[key] = initial_sec.expression(key, set(defaults))

    payload = sec.text("payload")
    if payload is not None and payload not in point_names:
        raise sec.error("payload", f"no point {payload!r}; points: {', '.join(point_names)}{suggestion(payload, point_names)}")
    spin = sec.text("spin")
    if spin is not None and spin not in coordinates:
        raise sec.error("spin", f"not a coordinate: {spin!r}{suggestion(spin, coordinates)}")
    for key in ("spin", "pulses"):
        if payload and key in sec:
            raise sec.error(key, "only a free body (no payload) spins or is launched by pulses")
    ground_expr = sec.expression("ground", set(defaults))
    if ground_expr is not None:
        sec.constant("ground", defaults)  # evaluable with the defaults, or an error here
    ground = _ground_rule(ground_expr) if ground_expr is not None else None
    pulses, directions = _pulses(sec, coordinates, point_names, defaults)
    range_from = sec.text("range_from", default="origin" if payload else "launch", choices=("origin", "launch"))
    model = Model(
        name=name,
        title=sec.text("title", default=f"custom mechanism {name}"),
        section="problem file",
        mechanism=mechanism,
        kind="trebuchet" if payload else "body",
        defaults=defaults,
        initial=initial,
        payload=payload,
        spin=spin,
        pulses=pulses,
        ground=ground,
        range_from=range_from,
        links=_links(sec, drawable),
    )
    sec.finish()
    return Custom(model, initial_exprs, directions, ground_expr)


def _ground_rule(expr: Expression):
    def ground(params) -> float:
        try:
            return expr.evaluate(params)
        except ExpressionError as err:
            raise InvalidThrow(f"ground: {err}") from None

    return ground


def _pulses(sec: Section, coordinates, point_names, defaults) -> tuple[PulseScheme | None, dict[str, Expression]]:
    p_sec = sec.section("pulses")
    if p_sec is None:
        return None, {}
    paper = {}
    paper_sec = p_sec.section("paper")
    for pulse in paper_sec.keys() if paper_sec else []:
        coordinate = paper_sec.text(pulse)
        if coordinate not in coordinates:
            raise paper_sec.error(pulse, f"expected a coordinate ({', '.join(coordinates)}), got {coordinate!r}")
        paper[pulse] = coordinate
    impulse, directions = {}, {}
    imp_sec = p_sec.section("impulse")
    for pulse in imp_sec.keys() if imp_sec else []:
        one = imp_sec.section(pulse)
        point = one.text("point", required=True, choices=point_names)
        impulse[pulse] = (point, one.constant("direction", defaults, default=0))
        directions[pulse] = one.expression("direction", set(defaults), default=0)
        one.finish()
    p_sec.finish()
    return PulseScheme(paper=paper, impulse=impulse), directions


def _links(sec: Section, drawable: list[str]) -> tuple[tuple[str, str], ...]:
    value = sec.raw("links", [])
    if not isinstance(value, list):
        raise sec.error("links", f"expected a list of [point, point] pairs, got {describe(value)}")
    links = []
    for pair in value:
        if not (isinstance(pair, list) and len(pair) == 2 and all(p in drawable for p in pair)):
            raise sec.error("links", f"each link is a pair of points or markers ({', '.join(drawable)}), got {pair!r}")
        links.append((pair[0], pair[1]))
    return tuple(links)
