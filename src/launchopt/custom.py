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
expression (``ground: -l2``); without one it lands at its payload's start height. Its launch
may be a sequence of phases, each with contacts (holonomic constraints by Lagrange
multipliers), force histories and an end (a time or an event); the last one ends at the
release (the launch block's rule, or its own ``end``)::

      phases:
        - name: ground
          contacts: {normal_force: {point: projectile, curve: y}}     # the point on y = 0
          forces: {sling_tension: {tension: {point: projectile, anchor: arm_tip}}}
          end: {event: normal_force, direction: falling, name: lift_off}
          when: l3 > h - l2                   # the phase takes place only where this holds
        - name: sling
          forces: {sling_tension: {tension: {point: projectile, anchor: arm_tip}}}
      release: angle                          # or time: the launch block's default rule
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import casadi as ca

from .expr import RESERVED_NAMES, Expression, ExpressionError, parse_comparison
from .mechanics import RATE_PREFIX, Mechanism, Point, Symbols
from .messages import shorten
from .throw.spec import DIRECTIONS, AtTime, Condition, Contact, LaunchPhase, Model, OnEvent, PulseScheme, Tension
from .yamlfile import Section, describe, suggestion

_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_")

#: A mechanism's name, which starts the names of its CasADi Functions (CasADi allows no spaces and no
#: "__").
_MECHANISM_NAME = re.compile(r"[A-Za-z][A-Za-z0-9]*(_[A-Za-z0-9]+)*")


@dataclass(frozen=True)
class Custom:
    """A mechanism declared in a file, with the expressions that must follow the problem's
    parameters (the model itself holds their values at the declared defaults)."""

    model: Model
    initial: dict[str, Expression]
    directions: dict[str, Expression]


def _check_names(sec: Section, key: str, names: list[str]) -> None:
    for name in names:
        if not name or not set(name) <= _NAME_CHARS or name[0].isdigit() or name.startswith("__"):
            raise sec.error(key, f"{shorten(name)!r} is not a valid name")
        if name in RESERVED_NAMES:
            raise sec.error(key, f"{shorten(name)!r} is the name of a constant or function of expressions")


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


def build_custom(sec: Section, outside: set[str] = frozenset()) -> Custom:
    """Build a :class:`Model` from a ``custom:`` section of a problem file; ``outside`` are
    the problem's named parameters and design variables (its phases' expressions may use
    them)."""
    name = sec.text("name", default="custom")
    if not _MECHANISM_NAME.fullmatch(name):  # it names CasADi Functions: '<name>_masses', ...
        raise sec.error("name", f"{shorten(name)!r} is not a valid mechanism name: expected a letter, then letters, "
                        "digits and single underscores, not at the end (e.g. my_trebuchet)")
    coordinates = _names(sec, "coordinates")
    defaults = {"g": 9.81, **_numbers(sec, "parameters")}
    try:
        symbols = Symbols(coordinates, list(defaults))
    except ValueError:
        raise sec.error(
            "coordinates", "coordinate, rate (D + coordinate) and parameter names must all differ"
        ) from None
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
            raise initial_sec.error(key, f"not a coordinate or rate of {shorten(name)!r}{suggestion(key, coordinates)}")
        initial[key] = initial_sec.constant(key, defaults)
        initial_exprs[key] = initial_sec.expression(key, set(defaults))

    payload = sec.text("payload")
    if payload is not None and payload not in point_names:
        raise sec.error("payload", f"no point {shorten(payload)!r}; points: {', '.join(point_names)}"
                        f"{suggestion(payload, point_names)}")
    spin = sec.text("spin")
    if spin is not None and spin not in coordinates:
        raise sec.error("spin", f"not a coordinate: {shorten(spin)!r}{suggestion(spin, coordinates)}")
    for key in ("spin", "pulses"):
        if payload and key in sec:
            raise sec.error(key, "only a free body (no payload) spins or is launched by pulses")
    ground = sec.expression("ground", set(defaults))
    if ground is not None:
        sec.constant("ground", defaults)  # evaluable with the defaults, or an error here
    if payload is None and "phases" in sec:
        raise sec.error("phases", "only a trebuchet (a payload) has launch phases")
    phases = _phases(sec, mechanism, set(defaults) | set(outside), drawable) if payload else ()
    release = sec.text("release", default="time", choices=("time", "angle")) if payload else "time"
    pulses, directions = _pulses(sec, coordinates, point_names, defaults)
    range_from = sec.text("range_from", default="origin" if payload else "launch", choices=("origin", "launch"))
    model = Model(
        name=name,
        title=sec.text("title", default=f"custom mechanism {name}"),
        section="problem file",
        mechanism=mechanism,
        kind="trebuchet" if payload else "body",
        defaults=defaults,
        initial=initial_exprs,
        payload=payload,
        spin=spin,
        pulses=pulses,
        ground=ground,
        range_from=range_from,
        links=_links(sec, drawable),
        phases=phases,
        release=release,
        key="custom:" + repr(sorted(_plain(sec.data).items())),
    )
    sec.finish()
    return Custom(model, initial_exprs, directions)


def _plain(value):
    """A YAML value as plain data (its identity for caches)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def state_names(mechanism: Mechanism) -> set[str]:
    """The names of the state an expression along a phase may use (see throw.spec)."""
    names = set(mechanism.coordinates) | {RATE_PREFIX + c for c in mechanism.coordinates}
    for pt in mechanism.points:
        names |= {f"x_{pt.name}", f"y_{pt.name}", f"vx_{pt.name}", f"vy_{pt.name}"}
    for name, _ in mechanism.markers:
        names |= {f"x_{name}", f"y_{name}"}
    return names


def conditions(sec: Section, key: str, allowed: set[str], single: bool = False):
    """Comparisons (``<``, ``<=``, ``>``, ``>=``) at ``key``: a list of them (or one with
    ``single``), each using only the names in ``allowed``."""
    raw = sec.raw(key)
    if raw is None:
        return None if single else ()
    items = [raw] if single or isinstance(raw, str) else raw
    if not isinstance(items, list) or not all(isinstance(i, str) for i in items) or (single and len(items) != 1):
        what = "a comparison" if single else "a comparison or a list of them"
        raise sec.error(key, f"expected {what}, e.g. 'l3 > h - l2', got {describe(raw)}")
    out = []
    for text in items:
        try:
            lhs, op, rhs = parse_comparison(text, ("<", "<=", ">", ">="))
        except ExpressionError as err:
            raise sec.error(key, str(err)) from None
        for bad in sorted((lhs.names | rhs.names) - allowed):
            raise sec.error(key, f"unknown name {shorten(bad)!r} in {shorten(text)!r}{suggestion(bad, allowed)}")
        out.append(Condition(lhs, op, rhs))
    return out[0] if single else tuple(out)


def _phases(sec: Section, mechanism: Mechanism, parameters: set[str], drawable: list[str]) -> tuple:
    """The ``phases`` list of a custom trebuchet (default: one phase ``launch``)."""
    raw = sec.raw("phases")
    if raw is None:
        return ()
    if not isinstance(raw, list) or not raw:
        raise sec.error("phases", f"expected a list of phases, got {describe(raw)}")
    points = [pt.name for pt in mechanism.points]
    state = state_names(mechanism)
    out, seen = [], set()
    for k, item in enumerate(raw):
        ph = Section(item, sec.filename, f"{sec.key_path('phases')}[{k}]", sec.line_of("phases"), sec.locations)
        name = ph.text("name", required=True)
        _check_names(ph, "name", [name])
        if name in seen or name == "flight":
            raise ph.error("name", f"phase name {shorten(name)!r} is used twice (or is the flight's)")
        seen.add(name)
        contacts = []
        c_sec = ph.section("contacts")
        for cname in c_sec.keys() if c_sec else []:
            _check_names(c_sec, cname, [cname])
            one = c_sec.section(cname)
            point = one.text("point", required=True, choices=points)
            contacts.append(Contact(cname, point, one.expression("curve", parameters | {"x", "y"})))
            if "curve" not in one:
                raise one.error(None, "missing key 'curve' (the curve the point is held on, e.g. y)")
            one.finish()
        multipliers = {c.name for c in contacts}
        allowed = parameters | state | multipliers
        forces = {}
        f_sec = ph.section("forces")
        for fname in f_sec.keys() if f_sec else []:
            _check_names(f_sec, fname, [fname])
            if isinstance(f_sec.data[fname], dict):
                one = f_sec.section(fname)
                t_sec = one.section("tension", required=True)
                forces[fname] = Tension(
                    t_sec.text("point", required=True, choices=points),
                    t_sec.text("anchor", required=True, choices=drawable),
                )
                t_sec.finish()
                one.finish()
            else:
                forces[fname] = f_sec.expression(fname, allowed)
        end = None
        e_sec = ph.section("end")
        last = k == len(raw) - 1
        if e_sec is not None:
            ename = e_sec.text("name", default="release" if last else f"{name}_end")
            _check_names(e_sec, "name", [ename])
            if "time" in e_sec:
                end = AtTime(e_sec.expression("time", parameters), ename)
            else:
                direction = e_sec.text("direction", default="falling", choices=tuple(DIRECTIONS))
                expr = e_sec.expression("event", allowed)
                if expr is None:
                    raise e_sec.error(None, "expected 'time: <expression>' or 'event: <expression>'")
                end = OnEvent(expr, DIRECTIONS[direction], ename, conditions(e_sec, "guard", allowed))
            e_sec.finish()
        elif not last:
            raise ph.error(None, f"phase {shorten(name)!r} needs an 'end' (only the last one ends at the release)")
        when = conditions(ph, "when", parameters, single=True)
        stabilization = ph.number("stabilization", 10.0, positive=True)
        ph.finish()
        out.append(LaunchPhase(name, end, tuple(contacts), forces, when, stabilization))
    return tuple(out)


def _pulses(sec: Section, coordinates, point_names, defaults) -> tuple[PulseScheme | None, dict[str, Expression]]:
    p_sec = sec.section("pulses")
    if p_sec is None:
        return None, {}
    paper = {}
    paper_sec = p_sec.section("paper")
    for pulse in paper_sec.keys() if paper_sec else []:
        coordinate = paper_sec.text(pulse)
        if coordinate not in coordinates:
            raise paper_sec.error(pulse, f"expected a coordinate ({', '.join(coordinates)}), "
                                  f"got {shorten(coordinate)!r}")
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
            raise sec.error("links", f"each link is a pair of points or markers ({', '.join(drawable)}), "
                            f"got {shorten(repr(pair))}")
        links.append((pair[0], pair[1]))
    return tuple(links)
