"""The one symbolic definition of a throw: phases, ends, hand-overs, quantities.

:func:`define` turns a :class:`ThrowSpec` into a :class:`ThrowDefinition`: CasADi
Functions of the state ``x`` and of the throw's input vector ``P`` (whatever the spec names:
numbers of a Python :class:`~launchopt.throw.spec.Throw`, or a problem file's named
parameters and design variables). Everything downstream consumes these same Functions —
with numbers in the simulator, with CasADi symbols in every NLP transcription, mapped over
many columns in the release scan — so a launch, a release, a flight and a landing exist
exactly once.

A throw is a sequence of phases. Each has a mechanism and a state ``x = [q; q']``, an ODE
``x' = f(x, P)`` (constraint forces solved with it by Lagrange multipliers, drag relative
to the air), force histories, and an end: an absolute time ``T(P)``, or the first crossing
of an event function ``g(x, P)`` in a direction. The first phase starts at ``x0(P)``; each
later one at ``start(x_end_of_previous, P)`` (the same state when a constraint is dropped;
the released payload as a free point; pulses start a free body). The last phase is the
flight; it ends at the landing: the flying body's height crossing the ground downwards.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..codegen import numeric
from ..errors import InvalidThrow
from ..expr import Expression, ExpressionError
from ..mechanics import RATE_PREFIX, Constraint, Mechanism, Point, Symbols
from .drag import drag_forces
from .rigid import is_rigid, rigid_flight
from .spec import AtTime, CdTable, Condition, Drag, Model, OnEvent, Pulses, Release, Tension, Value, as_expression

#: Quantities of every throw, in the order they are reported (see :func:`quantity_names`).
BASE_QUANTITIES = (
    "range",
    "flight_time",
    "revolutions",
    "release_time",
    "release_speed",
    "release_angle",
    "impact_speed",
    "spin_rate",
    "max_height",
    "landing_x",
    "landing_y",
)


@dataclass(frozen=True)
class ThrowSpec:
    """A throw as values of named inputs: what :func:`define` builds.

    Attributes
    ----------
    model
        The mechanism and its rules.
    inputs
        Names of the definition's inputs, in the order of the vector ``P``.
    parameters
        Model parameter -> value (numbers or expressions of the inputs); a parameter neither
        here nor among the inputs keeps the model's default.
    initial
        Overrides of the initial coordinates and rates.
    launch
        :class:`Release` (trebuchets; None: the model's rule), :class:`Pulses` or None
        (bodies: the initial rates start them).
    drag
        Drag in flight.
    ground
        Landing height (None: the model's rule).
    """

    model: Model
    inputs: tuple[str, ...]
    parameters: Mapping[str, Value] = field(default_factory=dict)
    initial: Mapping[str, Value] = field(default_factory=dict)
    launch: Release | Pulses | None = None
    drag: Drag = field(default_factory=Drag)
    ground: Value | None = None

    def key(self) -> str:
        """Everything the definition depends on, as text (the cache key)."""
        def text(v) -> str:
            return v.text if isinstance(v, Expression) else repr(v)

        launch = self.launch
        if isinstance(launch, Pulses):
            launch_text = (launch.convention, sorted((k, text(v)) for k, v in launch.values.items()),
                           sorted((k, text(v)) for k, v in launch.directions.items()))
        elif isinstance(launch, Release):
            launch_text = ("release", text(launch.t_release) if launch.t_release is not None else None,
                           text(launch.angle) if launch.angle is not None else None,
                           (launch.event.expression.text, launch.event.direction) if launch.event else None)
        else:
            launch_text = None
        drag = tuple((k, text(v) if not hasattr(v, "re") else repr(v)) for k, v in vars(self.drag).items())
        return repr((self.model.key, self.inputs, sorted((k, text(v)) for k, v in self.parameters.items()),
                     sorted((k, text(v)) for k, v in self.initial.items()), launch_text, drag,
                     text(self.ground) if self.ground is not None else None))


@dataclass
class PhaseDefinition:
    """One phase, as CasADi Functions of the state ``x`` and the inputs ``P``.

    Attributes
    ----------
    name, mechanism
        The phase and its mechanism (coordinates, points, markers).
    ode
        ``xdot = ode(x, P)``.
    end, event_name, direction
        ``time``: the phase ends at the absolute time ``end_time(P)``; ``event``: at the
        first crossing of ``event(x, P)`` through zero in ``direction``.
    start
        ``start(x_previous_end, P)`` -> this phase's first state (phase 0: ``start(P)``).
    active
        ``margin(P)``: the phase takes place where it is positive (None: always).
    forces
        Force histories ``(x, P) -> value`` by name (constraint multipliers, tensions).
    heights
        Height histories: ``payload_height`` in launch phases, ``height`` of the flying body
        in the flight.
    body
        Flight: ``(x, P) -> [X, Y, VX, VY]`` of the flying body (payload, centre of mass).
    """

    name: str
    mechanism: Mechanism
    nx: int
    ode: ca.Function
    end: str
    event_name: str
    direction: int
    end_time: ca.Function | None
    event: ca.Function | None
    event_rate: ca.Function | None
    guard: ca.Function | None
    start: ca.Function
    active: ca.Function | None
    forces: dict[str, ca.Function]
    heights: dict[str, ca.Function]
    drift: ca.Function
    energy: ca.Function
    kinetic: ca.Function
    drawing: ca.Function
    com: ca.Function
    drawing_names: tuple[str, ...]
    body: ca.Function
    is_flight: bool = False
    constraint_names: tuple[str, ...] = ()
    active_inclusive: bool = False
    exact: ca.Function | None = None
    apex: ca.Function | None = None
    exact_landing: ca.Function | None = None
    quick_landing: ca.Function | None = None  # the same in fewer Newton steps (NaN where they do not do)

    def takes_place(self, P) -> bool:
        """Whether the phase happens at the inputs ``P`` (numbers)."""
        if self.active is None:
            return True
        margin = numeric(self.active).scalar(P)
        return margin >= 0 if self.active_inclusive else margin > 0

    @property
    def histories(self) -> dict[str, ca.Function]:
        """Forces and heights."""
        return {**self.forces, **self.heights}


class ThrowDefinition:
    """A throw as phases of CasADi Functions of ``(x, P)`` (see the module docstring).

    Attributes
    ----------
    spec
        What it was built from.
    inputs
        Names of the entries of ``P``.
    phases
        Launch phases (trebuchets), then the flight.
    x0
        ``x0(P)``: the first phase's state.
    parameters
        ``parameters(P)``: the model's parameters (in ``parameter_names`` order).
    quantities
        ``quantities(starts..., ends..., times..., P)`` -> the quantities of
        :attr:`point_quantity_names`, from every phase's start and end states and end times.
    conditions
        ``conditions(P)``: the margins of the start rules' comparisons (branches).
    """

    def __init__(self, spec: ThrowSpec):
        self.spec = spec
        model = spec.model
        self.model = model
        self.inputs = tuple(spec.inputs)
        self.P = ca.SX.sym("P", len(self.inputs))
        self._env = {name: self.P[i] for i, name in enumerate(self.inputs)}
        self._margins: list[ca.SX] = []
        mech = model.mechanism
        self.parameter_names = mech.parameters
        values = {}
        for name in mech.parameters:
            if name in spec.parameters:
                values[name] = self._value(spec.parameters[name], self._env, f"parameter {name}")
            elif name in self._env:
                values[name] = self._env[name]
            else:
                values[name] = ca.SX(model.defaults[name])
        self._pvalues = values
        self.env = {**self._env, **values}
        self._pvec = ca.vertcat(*[values[n] for n in mech.parameters])
        self.parameters = ca.Function("parameters", [self.P], [self._pvec])
        x0 = self._initial_state()
        self.initial_state = ca.Function("initial_state", [self.P], [x0])
        self._drag_functions()
        phases = self._launch_phases(x0) if model.kind == "trebuchet" else []
        phases.append(self._flight(x0, phases))
        self.phases = tuple(phases)
        self.x0 = self.phases[0].start
        self.conditions = ca.Function("conditions", [self.P], [ca.vertcat(*self._margins) if self._margins
                                                               else ca.SX(0, 1)])
        self._quantity_function()

    # -- values --------------------------------------------------------------------------

    def _drag_functions(self) -> None:
        """The drag's numeric inputs as Functions of P (for checks and reports)."""
        drag = self.spec.drag
        self.drag_values: dict[str, ca.Function] = {}
        names = ("wind", "density", "diameter", "area", "viscosity") if drag.physical else ("K", "wind")
        for name in names:
            value = getattr(drag, name)
            if value is None or (drag.law == "none" and name == "K"):
                continue
            expression = self._value(value, self.env, f"drag {name}")
            self.drag_values[name] = ca.Function(f"drag_{name}", [self.P], [expression])
        if (
            drag.physical
            and not isinstance(drag.Cd, CdTable)
            and not (isinstance(drag.Cd, Expression) and drag.Cd.names & {"Re", "speed"})
        ):
            self.drag_values["Cd"] = ca.Function("drag_Cd", [self.P], [self._value(drag.Cd, self.env, "drag Cd")])

    def drag_info(self, P) -> dict:
        """The drag as a JSON-ready description with its numeric values at ``P``."""
        info = self.spec.drag.info()
        info.update({name: numeric(fn).scalar(P) for name, fn in self.drag_values.items()})
        if self.spec.drag.law == "none":
            info["K"] = 0.0
        return info

    def _value(self, value: Value | None, env: Mapping[str, Any], what: str, margins: bool = True) -> ca.SX:
        """A value as SX in ``env`` (the start rules' comparisons are kept as branch margins)."""
        if value is None:
            raise InvalidThrow(f"{what} is missing")
        if not isinstance(value, Expression):
            return ca.SX(float(value))
        try:
            sx = value.to_sx(env)
            if margins:
                for m in value.condition_margins(env):
                    if ca.depends_on(m, self.P) and not any(ca.is_equal(m, k, 50) for k in self._margins):
                        self._margins.append(m)
        except ExpressionError as err:
            raise InvalidThrow(f"{what}: {err}") from None
        return sx if isinstance(sx, ca.SX) else ca.SX(sx)

    def _initial_state(self) -> ca.SX:
        model, mech = self.model, self.model.mechanism
        values = {**model.initial, **self.spec.initial}
        known = set(mech.coordinates) | {RATE_PREFIX + c for c in mech.coordinates}
        unknown = sorted(set(self.spec.initial) - known)
        if unknown:
            raise InvalidThrow(f"model {model.name!r} has no coordinate or rate {unknown}; known: {sorted(known)}")
        names = list(mech.coordinates) + [RATE_PREFIX + c for c in mech.coordinates]
        return ca.vertcat(*[self._value(values.get(n, 0.0), self.env, f"initial {n}") for n in names])

    def _state_env(self, mech: Mechanism, extra: Mapping[str, ca.SX] = {}) -> dict:
        """Names of the state for expressions along a phase (see throw.spec), in the
        mechanism's symbols."""
        env = dict(self.env)
        for i, c in enumerate(mech.coordinates):
            env[c], env[RATE_PREFIX + c] = mech.q[i], mech.qdot[i]
        for pt, v in zip(mech.points, mech.velocities):
            r = pt.position
            env.update({f"x_{pt.name}": r[0], f"y_{pt.name}": r[1], f"vx_{pt.name}": v[0], f"vy_{pt.name}": v[1]})
        for name, r in mech.markers:
            env.update({f"x_{name}": r[0], f"y_{name}": r[1]})
        env.update(extra)
        return env

    # -- phases --------------------------------------------------------------------------

    def _phase(
        self,
        name: str,
        mech: Mechanism,
        pvec: ca.SX,
        xdot: ca.SX,
        forces: dict,
        heights: dict,
        drift: ca.SX,
        body: ca.SX,
        end: dict,
        start: ca.Function,
        active: ca.Function | None = None,
        rename: Mapping[str, str] | None = None,
        constraints: tuple[str, ...] = (),
    ) -> PhaseDefinition:
        """A phase's Functions of (x, P), from expressions in the mechanism's symbols and the
        inputs (its parameter symbols replaced by their values ``pvec``)."""
        x, P = mech.state, self.P

        def fn(tag: str, out: ca.SX) -> ca.Function:
            return ca.Function(f"{self.model.name}_{name}_{tag}", [x, P], [ca.substitute(out, mech.p, pvec)])

        kind = end.pop("kind")
        if kind == "time":
            ends = dict(
                end="time",
                direction=0,
                event=None,
                event_rate=None,
                guard=None,
                end_time=ca.Function(f"{name}_end_time", [P], [ca.substitute(end.pop("time"), mech.p, pvec)]),
            )
        else:
            g = end.pop("g")
            guard = end.pop("guard", None)
            ends = dict(
                end="event",
                direction=end.pop("direction"),
                end_time=None,
                event=fn("event", g),
                event_rate=fn("event_rate", ca.jtimes(g, x, xdot)),
                guard=fn("guard", guard) if guard is not None and guard.numel() else None,
            )
        drawing = ca.horzcat(*[pt.position for pt in mech.points], *[r for _, r in mech.markers])
        return PhaseDefinition(
            name=name,
            mechanism=mech,
            nx=x.numel(),
            ode=fn("ode", xdot),
            event_name=end.pop("name"),
            **ends,
            start=start,
            active=active,
            forces={k: fn(k, v) for k, v in forces.items()},
            heights={k: fn(k, v) for k, v in heights.items()},
            drift=fn("drift", drift),
            energy=fn("energy", mech.E),
            kinetic=fn("kinetic", mech.T),
            drawing=fn("drawing", drawing),
            com=fn("com", sum(pt.mass * pt.position for pt in mech.points) / mech.total_mass),
            drawing_names=tuple((rename or {}).get(n, n) for n in mech.drawing_names),
            body=fn("body", body),
            is_flight=name == "flight",
            constraint_names=constraints,
        )

    def _end(self, end, env: Mapping[str, Any], phase: str) -> dict:
        """An end as expressions: ``{kind: time, time}`` or ``{kind: event, g, direction}``."""
        if isinstance(end, AtTime):
            return dict(kind="time", time=self._value(end.time, self.env, f"end time of phase {phase}"), name=end.name)
        guard = [self._margin(c, f"guard of the end of phase {phase}", env) for c in end.guard]
        return dict(
            kind="event",
            g=self._value(end.expression, env, f"end event of phase {phase}", margins=False),
            direction=end.direction,
            name=end.name,
            guard=ca.vertcat(*guard) if guard else None,
        )

    def _release_end(self, phase_end, mech: Mechanism, env: Mapping[str, Any], phase: str) -> dict:
        """The end of the last launch phase: the throw's release rule, else the phase's own
        end, else the model's default rule (the input ``t_release`` or ``release_angle``)."""
        launch = self.spec.launch
        if isinstance(launch, Pulses):
            raise InvalidThrow(f"trebuchet {self.model.name!r} is released, not launched by pulses")
        if launch is None and phase_end is not None:
            return {**self._end(phase_end, env, phase), "name": "release"}
        if launch is None:
            needed = "release_angle" if self.model.release == "angle" else "t_release"
            if needed not in self._env:
                what = "release angle" if needed == "release_angle" else "release time"
                raise InvalidThrow(f"trebuchet {self.model.name!r} needs a {what} ({needed})")
            launch = (
                Release(angle=as_expression(needed))
                if needed == "release_angle"
                else Release(t_release=as_expression(needed))
            )
        if launch.t_release is not None:
            return self._end(AtTime(launch.t_release, "release"), env, phase)
        if launch.event is not None:
            event = launch.event
            return self._end(OnEvent(event.expression, event.direction, "release", event.guard), env, phase)
        # the payload's velocity angle above the horizontal falls through the angle while the
        # payload moves forwards and upwards (a crossing elsewhere, e.g. at atan2's branch cut
        # when it moves backwards, does not count)
        angle = self._value(launch.angle, self.env, "release angle")
        v = mech.velocities[mech.point(self.model.payload)]
        return dict(
            kind="event", g=ca.atan2(v[1], v[0]) - angle, direction=-1, name="release", guard=ca.vertcat(v[0], v[1])
        )

    def _launch_phases(self, x0: ca.SX) -> list[PhaseDefinition]:
        model, mech = self.model, self.model.mechanism
        pvec = self._pvec
        payload = mech.point(model.payload)
        out = []
        for k, lp in enumerate(model.phases):
            constraints = [self._constraint(mech, con, lp.name) for con in lp.contacts]
            dyn = mech.dynamics(None, constraints, lp.stabilization)
            multipliers = {c.name: dyn.multipliers[j] for j, c in enumerate(constraints)}
            env = self._state_env(mech, multipliers)
            forces = dict(multipliers)
            for name, f in lp.forces.items():
                if isinstance(f, Tension):
                    forces[name] = self._tension(mech, f, dyn, constraints, lp.name)
                else:
                    forces[name] = self._value(f, env, f"force {name} of phase {lp.name}", margins=False)
            r_pay, v_pay = mech.points[payload].position, mech.velocities[payload]
            last = k == len(model.phases) - 1
            end = self._release_end(lp.end, mech, env, lp.name) if last else lp.end
            if end is None:
                raise InvalidThrow(f"phase {lp.name!r} of {model.name!r} has no end (only the last one is released)")
            if not last:
                end = self._end(end, env, lp.name)
            start = (
                ca.Function(f"{lp.name}_start", [self.P], [x0])
                if k == 0
                else ca.Function(f"{lp.name}_start", [mech.state, self.P], [mech.state])
            )
            active = None
            if lp.when is not None:  # positive where the phase takes place
                margin = self._margin(lp.when, f"condition of phase {lp.name}")
                if not any(ca.is_equal(margin, k, 50) for k in self._margins):
                    self._margins.append(margin)
                active = ca.Function(f"{lp.name}_active", [self.P], [margin])
            phase = self._phase(
                lp.name,
                mech,
                pvec,
                ca.vertcat(mech.qdot, dyn.qdd),
                forces,
                {"payload_height": r_pay[1]},
                ca.vertcat(dyn.residuals, dyn.rates),
                ca.vertcat(r_pay, v_pay),
                end,
                start,
                active,
                constraints=tuple(c.name for c in constraints),
            )
            phase.active_inclusive = lp.when is not None and lp.when.op in (">=", "<=")
            out.append(phase)
        return out

    def _constraint(self, mech: Mechanism, con, phase: str) -> Constraint:
        """A contact as a constraint: the point's position in the curve, and its normal."""
        i = self._point_index(mech, con.point, f"contact {con.name} of phase {phase}")
        X, Y = ca.SX.sym("X"), ca.SX.sym("Y")
        curve = self._value(
            con.curve, {**self.env, "x": X, "y": Y}, f"contact {con.name} of phase {phase}", margins=False
        )
        r = mech.points[i].position
        normal = ca.substitute(ca.gradient(curve, ca.vertcat(X, Y)), ca.vertcat(X, Y), r)
        return Constraint(con.name, ca.substitute(curve, ca.vertcat(X, Y), r), mech.points[i].name, normal)

    def _margin(self, cond: Condition, what: str, env: Mapping[str, Any] | None = None) -> ca.SX:
        """A condition's margin, positive where it holds."""
        env = self.env if env is None else env
        lhs = self._value(cond.lhs, env, what, margins=False)
        rhs = self._value(cond.rhs, env, what, margins=False)
        return lhs - rhs if cond.op in (">", ">=") else rhs - lhs

    @staticmethod
    def _point_index(mech: Mechanism, name: str, what: str) -> int:
        try:
            return mech.point(name)
        except KeyError:
            names = [pt.name for pt in mech.points]
            raise InvalidThrow(
                f"{what} names no point of the mechanism: {name!r} (points: {', '.join(names)})"
            ) from None

    def _tension(self, mech: Mechanism, f: Tension, dyn, constraints: Sequence[Constraint], phase: str) -> ca.SX:
        """The force of a massless link on a point mass, from the point's equation of motion,
        along the link towards its anchor (positive: taut)."""
        i = self._point_index(mech, f.point, f"tension in phase {phase}")
        anchors = {pt.name: pt.position for pt in mech.points} | dict(mech.markers)
        if f.anchor not in anchors:
            raise InvalidThrow(
                f"tension in phase {phase} names no point or marker as its anchor: {f.anchor!r} "
                f"(known: {', '.join(anchors)})"
            )
        point = mech.points[i]
        a = mech.acceleration_of(i, dyn.qdd)
        reaction = ca.SX.zeros(2)
        for j, con in enumerate(constraints):
            if con.point == point.name:
                reaction = reaction + dyn.multipliers[j] * con.normal
        g = mech.symbols.p["g"]
        link = point.mass * ca.vertcat(a[0], a[1] + g) - reaction
        towards = anchors[f.anchor] - point.position
        return ca.dot(link, towards) / ca.sqrt(ca.dot(towards, towards))

    def _pulse_rates(self, q0: ca.SX) -> ca.SX:
        model, mech, launch = self.model, self.model.mechanism, self.spec.launch
        scheme = model.pulses
        if scheme is None:
            raise InvalidThrow(f"model {model.name!r} is not launched by pulses")
        if launch.convention not in ("paper", "impulse"):
            raise InvalidThrow(f"unknown pulse convention {launch.convention!r}; expected paper or impulse")
        expected = scheme.paper if launch.convention == "paper" else scheme.impulse
        if set(launch.values) != set(expected):
            raise InvalidThrow(
                f"{launch.convention} pulses of {model.name!r} are {sorted(expected)}, got {sorted(launch.values)}"
            )
        if launch.convention == "paper":
            if launch.directions:
                raise InvalidThrow("pulse directions belong to the impulse convention; the paper convention sets rates")
            rates = [ca.SX(0)] * mech.nq
            for name, coordinate in scheme.paper.items():
                rates[mech.coordinates.index(coordinate)] = self._value(launch.values[name], self.env, f"pulse {name}")
            return ca.vertcat(*rates)
        unknown = sorted(set(launch.directions) - set(scheme.impulse))
        if unknown:
            raise InvalidThrow(f"no impulse {unknown} to direct; impulses: {sorted(scheme.impulse)}")
        J = [ca.SX.zeros(2) for _ in mech.points]
        for name, (point, angle) in scheme.impulse.items():
            a = self._value(launch.directions.get(name, angle), self.env, f"direction of {name}")
            i = mech.point(point)
            J[i] = J[i] + self._value(launch.values[name], self.env, f"pulse {name}") * ca.vertcat(ca.cos(a), ca.sin(a))
        return mech.impulse_map(q0, self._pvec, ca.horzcat(*J))

    def _body_start(self, x0: ca.SX) -> ca.SX:
        """A free body's first state: the pulses' rates from rest, or the initial rates."""
        mech = self.model.mechanism
        if isinstance(self.spec.launch, Release):
            raise InvalidThrow(
                f"{self.model.name!r} is a free body: launch it by pulses or initial rates, not a release"
            )
        if isinstance(self.spec.launch, Pulses):
            return ca.vertcat(x0[: mech.nq], self._pulse_rates(x0[: mech.nq]))
        return x0

    def _drag_value(self, value, extra: Mapping[str, ca.SX]) -> ca.SX:
        return self._value(value, {**self.env, **extra}, "drag", margins=False)

    def _flight(self, x0: ca.SX, launch: list[PhaseDefinition]) -> PhaseDefinition:
        """The free flight: the released payload as a point (trebuchets) or the body, with
        drag; it ends at the landing."""
        model = self.model
        if model.kind == "trebuchet":
            mech = point_mass_mechanism()
            payload = model.mechanism.points[model.mechanism.point(model.payload)]
            mass = ca.substitute(payload.mass, model.mechanism.p, self._pvec)
            pvec = ca.vertcat(*[mass if n == "m" else self._pvalues["g"] for n in mech.parameters])
            rename = {"body": model.payload}
            last = launch[-1]
            start = ca.Function(
                "flight_start", [last.mechanism.state, self.P], [last.body(last.mechanism.state, self.P)]
            )
            body = mech.state
        else:
            mech, pvec, rename = model.mechanism, self._pvec, None
            start = ca.Function("flight_start", [self.P], [self._body_start(x0)])
            rc = sum(pt.mass * pt.position for pt in mech.points) / mech.total_mass
            vc = sum(pt.mass * v for pt, v in zip(mech.points, mech.velocities)) / mech.total_mass
            body = ca.vertcat(rc, vc)
        forces = drag_forces(self.spec.drag, mech.velocities, [pt.mass for pt in mech.points], self._drag_value)
        dyn = mech.dynamics(forces)
        landing = body[1] - self._terrain_under(body[0], x0)
        end = dict(kind="event", g=landing, direction=-1, name="landing")
        phase = self._phase(
            "flight",
            mech,
            pvec,
            ca.vertcat(mech.qdot, dyn.qdd),
            {},
            {"height": body[1]},
            ca.SX(0, 1),
            body,
            end,
            start,
            rename=rename,
        )
        drag = self.spec.drag
        if (
            model.kind == "trebuchet"
            and not drag.physical
            and drag.law in ("none", "linear")
            and not self.terrain_varies
        ):  # the closed-form landing's Newton assumes level ground
            phase.exact, phase.apex = self._linear_flight(pvec[0], self._pvalues["g"])
            phase.exact_landing = self._exact_landing(phase, self._pvalues["g"])
            phase.quick_landing = self._exact_landing(phase, self._pvalues["g"], newton=self.QUICK_NEWTON)
        elif (
            model.kind == "body"
            and not drag.physical
            and drag.law in ("none", "linear")
            and (drag.split == "mass" or len(mech.points) == 1)
        ):
            self._rigid_exact(phase, mech, pvec)
        return phase

    def _rigid_exact(self, phase: PhaseDefinition, mech: Mechanism, pvec: ca.SX) -> None:
        """The closed-form flight of a rigid body under mass-split linear drag (see
        :mod:`launchopt.throw.rigid`), when the mechanism is one."""
        defaults = np.array([float(self.model.defaults.get(n, 1.0)) for n in mech.parameters])
        try:
            if not is_rigid(mech, self.model.spin, defaults):
                return
        except RuntimeError:  # an expression CasADi cannot evaluate at a random state: not a known rigid body
            return
        M = ca.substitute(mech.total_mass, mech.p, pvec)
        point_exact, point_apex = self._linear_flight(M, self._pvalues["g"])
        drag = self.spec.drag
        K = self._value(drag.K, self.env, "drag K", margins=False) if drag.law == "linear" else ca.SX(0)
        phase.exact = rigid_flight(mech, self.model.spin, pvec, self.P, point_exact, K / M)
        x0 = ca.SX.sym("x0", phase.nx)
        phase.apex = ca.Function("flight_apex", [x0, self.P], [point_apex(phase.body(x0, self.P), self.P)])
        phase.exact_landing = self._exact_landing(phase, self._pvalues["g"], point_exact)
        phase.quick_landing = self._exact_landing(phase, self._pvalues["g"], point_exact, self.QUICK_NEWTON)

    #: Newton steps of the closed-form landing (from the drag-free time, an upper bound from
    #: which the concave height converges monotonically; quadratically near the root).
    LANDING_NEWTON = 24

    #: ... and of the quick landing that batched scans try first (M1 lands to 1e-13 of its
    #: height in 8 from K = 0 to 1000; the rest is left NaN and taken by the full 24).
    QUICK_NEWTON = 8

    def _exact_landing(self, phase: PhaseDefinition, g: ca.SX, centre: ca.Function | None = None,
                       newton: int | None = None) -> ca.Function:
        """``(x0, P) -> (flight time, landing state, apex height)`` of the closed-form flight:
        Newton on the height above the ground, unrolled, from the drag-free landing time (NaN
        where the point never comes down to the ground). ``centre``: the closed form of a
        body's centre of mass (``phase.exact`` is the point's own by default), on which the
        Newton steps (``newton``, default LANDING_NEWTON) run before the body's state is made
        once at the landing."""
        x0 = ca.SX.sym("x0", phase.nx)
        c0 = phase.body(x0, self.P)  # the point, or a body's centre of mass
        h0 = phase.event(x0, self.P)  # height above the ground at release
        vy0 = c0[3]
        fly = centre if centre is not None else phase.exact
        disc = vy0 * vy0 + 2 * g * h0
        t = (vy0 + ca.sqrt(ca.fmax(disc, 0))) / g
        for _ in range(self.LANDING_NEWTON if newton is None else newton):
            c = fly(c0, self.P, t)
            height, vy = h0 + c[1] - c0[1], c[3]
            t = t - ca.if_else(vy < 0, height / ca.if_else(vy < 0, vy, 1), 0)
        x = phase.exact(x0, self.P, t)
        landed = 1e-9 if newton is None else 1e-13  # a quick landing only where it converged
        ok = ca.logic_and(
            ca.logic_and(disc >= 0, h0 >= 0),
            ca.logic_and(t > 0, ca.fabs(phase.event(x, self.P)) <= landed * ca.fmax(1, ca.fabs(h0))),
        )
        ok = ca.logic_and(ok, ca.logic_not(ca.logic_and(h0 == 0, vy0 <= 0)))
        nan = ca.SX(float("nan"))
        apex_t = ca.fmin(ca.fmax(phase.apex(x0, self.P), 0), t)
        apex = ca.fmax(ca.fmax(c0[1], fly(c0, self.P, apex_t)[1]), phase.body(x, self.P)[1])
        return ca.Function(
            "flight_landing" if newton is None else "flight_landing_quick", [x0, self.P],
            [ca.if_else(ok, t, nan), ca.if_else(ok, x, nan), ca.if_else(ok, apex, nan)]
        )

    def _linear_flight(self, mass: ca.SX, g: ca.SX) -> tuple[ca.Function, ca.Function]:
        """The released point's flight under linear drag relative to the air, in closed form
        (seed eq 14 with the wind): ``state(x0, P, t)`` and the time of the apex ``apex(x0, P)``.

        With k = K / m and the wind w along +x: VX = w + (VX0 - w) e^{-kt},
        X = X0 + w t + (VX0 - w) t phi(kt), VY = VY0 e^{-kt} - g t phi(kt),
        Y = Y0 + VY0 t phi(kt) - g t^2 psi(kt), where phi(u) = (1 - e^{-u}) / u and
        psi(u) = (u - 1 + e^{-u}) / u^2 (series below u = 1e-2, so that K = 0 is the vacuum).
        """
        drag = self.spec.drag
        K = self._value(drag.K, self.env, "drag K", margins=False) if drag.law == "linear" else ca.SX(0)
        wind = self._value(drag.wind, self.env, "wind", margins=False)
        x0, t = ca.SX.sym("x0", 4), ca.SX.sym("t")
        k = K / mass
        u = k * t
        phi = ca.if_else(u < 1e-2, 1 - u / 2 + u**2 / 6 - u**3 / 24 + u**4 / 120, -ca.expm1(-u) / u)
        psi = ca.if_else(u < 1e-2, 0.5 - u / 6 + u**2 / 24 - u**3 / 120 + u**4 / 720, (u + ca.expm1(-u)) / u**2)
        X0, Y0, VX0, VY0 = x0[0], x0[1], x0[2], x0[3]
        decay = 1 - u * phi  # e^{-kt}
        state = ca.vertcat(
            X0 + wind * t + (VX0 - wind) * t * phi,
            Y0 + VY0 * t * phi - g * t**2 * psi,
            wind + (VX0 - wind) * decay,
            VY0 * decay - g * t * phi,
        )
        exact = ca.Function("flight_exact", [x0, self.P, t], [state])
        up = ca.fmax(VY0, 0)
        apex = ca.if_else(k * up / g < 1e-8, up / g, ca.log1p(k * up / g) / ca.fmax(k, 1e-300))
        return exact, ca.Function("flight_apex", [x0, self.P], [apex])

    #: The name of the horizontal distance in a ground expression (see :meth:`_terrain_under`).
    TERRAIN_DISTANCE = "x"

    def _terrain_under(self, x_body: ca.SX, x0: ca.SX) -> ca.SX:
        """The ground height under the flying body at ``x_body``; sets :attr:`terrain`
        (``(d, P) -> height``), :attr:`terrain_varies` and the height under the range's
        origin (:attr:`ground`).

        A ground expression may name ``x``: the horizontal distance measured as the range is
        (from the range's origin, positive in the throw direction), so that a roof whose edge
        lies at range X0 is ``H*step(x - X0)`` and a slope is ``s*x``. The landing is then
        the first descending crossing of that terrain.
        """
        d = ca.SX.sym(self.TERRAIN_DISTANCE)
        value = self.spec.ground if self.spec.ground is not None else self.model.ground
        height = None
        if isinstance(value, Expression) and self.TERRAIN_DISTANCE in value.names:
            height = self._value(value, {**self.env, self.TERRAIN_DISTANCE: d}, "ground", margins=False)
        self.terrain_varies = height is not None and bool(ca.depends_on(height, d))
        if not self.terrain_varies:  # level ground: as it always was
            self._ground = self._ground_height(x0)
            self.terrain = ca.Function("terrain", [d, self.P], [self._ground])
            return self._ground
        origin = self._launch_point(x0)[0] if self.model.range_from == "launch" else ca.SX(0)
        self._ground = ca.substitute(height, d, ca.SX(0))
        self.terrain = ca.Function("terrain", [d, self.P], [height])
        return ca.substitute(height, d, x_body - origin)

    def _launch_point(self, x0: ca.SX) -> ca.SX:
        """The payload's (trebuchet) or the centre of mass's (body) position at the first
        state ``x0``, as an expression of the inputs."""
        mech = self.model.mechanism
        if self.model.kind == "trebuchet":
            point = mech.points[mech.point(self.model.payload)].position
        else:
            point = sum(pt.mass * pt.position for pt in mech.points) / mech.total_mass
        return ca.substitute(ca.substitute(point, mech.p, self._pvec), mech.state, x0)

    def _ground_height(self, x0: ca.SX) -> ca.SX:
        """The landing height, an expression of the inputs and of the first state ``x0``: the
        throw's, else the model's rule, else the launch height of the payload (trebuchet) or
        of the centre of mass (body)."""
        if self.spec.ground is not None:
            return self._value(self.spec.ground, self.env, "ground")
        if self.model.ground is not None:
            return self._value(self.model.ground, self.env, "ground")
        return self._launch_point(x0)[1]

    # -- quantities ----------------------------------------------------------------------

    def _quantity_function(self) -> None:
        """The quantities of a throw from its phases' start and end states and end times."""
        model, phases = self.model, self.phases
        starts = [ca.SX.sym(f"start_{ph.name}", ph.nx) for ph in phases]
        ends = [ca.SX.sym(f"end_{ph.name}", ph.nx) for ph in phases]
        times = [ca.SX.sym(f"t_{ph.name}") for ph in phases]
        flight = phases[-1]
        b0, b1 = flight.body(starts[-1], self.P), flight.body(ends[-1], self.P)
        t_free = times[-2] if len(phases) > 1 else ca.SX(0)
        # the launch position of the payload, or of the centre of mass (the pulses move no mass)
        origin = phases[0].body(starts[0], self.P)[0] if model.range_from == "launch" else ca.SX(0)
        q = dict.fromkeys(BASE_QUANTITIES, ca.SX(0))
        q.update(
            range=b1[0] - origin,
            flight_time=times[-1] - t_free,
            release_time=t_free,
            release_speed=ca.norm_2(b0[2:4]),
            release_angle=ca.atan2(b0[3], b0[2]),
            impact_speed=ca.norm_2(b1[2:4]),
            landing_x=b1[0],
            landing_y=b1[1],
        )
        if model.kind == "body" and model.spin:
            k = model.mechanism.coordinates.index(model.spin)
            nq = model.mechanism.nq
            q.update(revolutions=ca.fabs(ends[-1][k] - starts[-1][k]) / (2 * math.pi), spin_rate=ends[-1][nq + k])
        for ph, t in zip(phases, times):
            q[f"{ph.event_name}_time"] = t
        del q["max_height"]  # a path quantity: the flight's highest point
        self.point_quantity_names = tuple(q)
        self.quantities = ca.Function("quantities", [*starts, *ends, *times, self.P], [ca.vertcat(*q.values())])
        self.ground = ca.Function("ground", [self.P], [self._ground])
        self.origin = ca.Function("origin", [starts[0], self.P], [origin])

    @property
    def path_quantity_names(self) -> tuple[str, ...]:
        """Quantities that are extremes of histories: ``max_height`` (of the flight) and
        ``min_``/``max_`` of every force and of the payload's height in the launch."""
        return path_quantity_names_of(self.model)

    @property
    def quantity_names(self) -> tuple[str, ...]:
        """Every quantity of this throw."""
        return self.point_quantity_names + self.path_quantity_names

    def history_phases(self, name: str) -> tuple[int, ...]:
        """Indices of the phases where the history ``name`` is defined."""
        return tuple(k for k, ph in enumerate(self.phases) if name in ph.histories)


def path_quantity_names_of(model: Model) -> tuple[str, ...]:
    """``max_height`` and the ``min_``/``max_`` of every history of the launch phases."""
    names = ["max_height"]
    for ph in model.phases if model.kind == "trebuchet" else ():
        for name in [c.name for c in ph.contacts] + list(ph.forces) + ["payload_height"]:
            for prefix in ("min_", "max_"):
                if prefix + name not in names:
                    names.append(prefix + name)
    return tuple(names)


def quantity_names_of(model: Model) -> tuple[str, ...]:
    """Every quantity of a throw of ``model`` (those of :attr:`ThrowDefinition.quantity_names`)."""
    names = [q for q in BASE_QUANTITIES if q != "max_height"]
    events = (
        [
            ("release" if k == len(model.phases) - 1 else (ph.end.name if ph.end else "release"))
            for k, ph in enumerate(model.phases)
        ]
        if model.kind == "trebuchet"
        else []
    )
    for event in [*events, "landing"]:
        if f"{event}_time" not in names:
            names.append(f"{event}_time")
    return tuple(names) + path_quantity_names_of(model)


def point_mass_mechanism() -> Mechanism:
    """A free point mass: coordinates X, Y, mass m (the released payload in flight)."""
    s = Symbols(["X", "Y"], ["m"])
    return Mechanism("point_mass", s, [Point("body", ca.vertcat(s.q["X"], s.q["Y"]), s.p["m"])])


_DEFINITIONS: dict[str, ThrowDefinition] = {}


def define(spec: ThrowSpec) -> ThrowDefinition:
    """The definition of ``spec``, built once per process and kept by its :meth:`ThrowSpec.key`."""
    key = spec.key()
    if key not in _DEFINITIONS:
        _DEFINITIONS[key] = ThrowDefinition(spec)
    return _DEFINITIONS[key]
