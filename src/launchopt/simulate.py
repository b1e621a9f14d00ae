"""Simulate a throw: launch -> release -> free flight with drag -> landing.

A trebuchet is integrated from its initial state up to the release time; the payload then
flies as a point mass from its position and velocity at release. A free body (dumbbell) is
started by two pulses (or given initial rates) and flies whole, with drag on each load.
Landing is the first descending crossing of the ground height by the payload (or the
centre of mass), bracketed on the output grid and then located by a safeguarded Newton
iteration on the integrated state, so its time is exact to the integrator's accuracy, not to
the grid spacing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Mapping

import numpy as np

from . import models
from .errors import InvalidThrow, SimulationError
from .flight import Drag, descending_crossing, revolutions
from .integrators import IntegratorOptions, Propagator, propagator
from .mechanics import RATE_PREFIX, Mechanism
from .models import Model
from .trajectory import Phase, State, Trajectory

#: Length of one window of flight integration, in time units.
FLIGHT_WINDOW = 2.0

#: Least number of reported CVODES samples of a trebuchet's launch phase.
LAUNCH_SAMPLES = 1000

#: Drag rate c_i / m_i (1 / time unit) above which a flight is integrated as stiff (BDF).
STIFF_DRAG_RATE = 1e3

#: Sub-samples used to find a body leaving the ground within its first output interval.
FIRST_INTERVAL_SAMPLES = 64


@dataclass(frozen=True)
class Release:
    """Trebuchet launch: run the machine from its initial state, release at ``t_release``."""

    t_release: float

    def __post_init__(self):
        object.__setattr__(self, "t_release", float(self.t_release))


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
    values: Mapping[str, float]
    directions: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Throw:
    """Everything that defines one throw.

    Attributes
    ----------
    model
        The mechanism (see :mod:`launchopt.models`).
    parameters
        Overrides of the model's parameter defaults.
    initial
        Overrides of the initial coordinates and rates (rates named ``Du``; default 0).
    launch
        :class:`Release` for trebuchets; :class:`Pulses` or None (initial rates as given) for
        free bodies.
    drag
        Drag in flight.
    ground
        Landing height; None uses the model's rule (DESIGN.md sec. 2).
    """

    model: Model
    parameters: Mapping[str, float] = field(default_factory=dict)
    initial: Mapping[str, float] = field(default_factory=dict)
    launch: Release | Pulses | None = None
    drag: Drag = field(default_factory=Drag)
    ground: float | None = None


def initial_state(model: Model, initial: Mapping[str, float]) -> np.ndarray:
    """The state ``[q; q']`` from the model's initial values updated with ``initial``."""
    coords = model.mechanism.coordinates
    known = set(coords) | {RATE_PREFIX + c for c in coords}
    unknown = sorted(set(initial) - known)
    if unknown:
        raise InvalidThrow(f"model {model.name!r} has no coordinate or rate {unknown}; known: {sorted(known)}")
    values = {**model.initial, **initial}
    q = [float(values.get(c, 0.0)) for c in coords]
    qdot = [float(values.get(RATE_PREFIX + c, 0.0)) for c in coords]
    return np.array(q + qdot)


def pulse_rates(model: Model, q0: np.ndarray, p: list[float], pulses: Pulses) -> np.ndarray:
    """Initial generalized rates produced by the pulses, from rest."""
    scheme = model.pulses
    if scheme is None:
        raise InvalidThrow(f"model {model.name!r} is not launched by pulses")
    if pulses.convention not in ("paper", "impulse"):
        raise InvalidThrow(f"unknown pulse convention {pulses.convention!r}; expected paper or impulse")
    mech = model.mechanism
    expected = scheme.paper if pulses.convention == "paper" else scheme.impulse
    if set(pulses.values) != set(expected):
        raise InvalidThrow(
            f"{pulses.convention} pulses of {model.name!r} are {sorted(expected)}, got {sorted(pulses.values)}"
        )
    if pulses.convention == "paper":
        rates = np.zeros(mech.nq)
        for name, coordinate in scheme.paper.items():
            rates[mech.coordinates.index(coordinate)] = pulses.values[name]
        return rates
    unknown = sorted(set(pulses.directions) - set(scheme.impulse))
    if unknown:
        raise InvalidThrow(f"no impulse {unknown} to direct; impulses: {sorted(scheme.impulse)}")
    J = np.zeros((2, len(mech.points)))
    for name, (point, angle) in scheme.impulse.items():
        angle = pulses.directions.get(name, angle)
        J[:, mech.point(point)] += pulses.values[name] * np.array([math.cos(angle), math.sin(angle)])
    return np.asarray(mech.impulse_map(q0, p, J)).ravel()


class _Evaluator:
    """Vectorized evaluation of a mechanism's kinematics, centre of mass and energy."""

    def __init__(self, mechanism: Mechanism, p: list[float]):
        self.mech, self.p = mechanism, p

    def com(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rc, vc = self.mech.mapped(self.mech.centre_of_mass, X.shape[0])(X.T, self.p)
        return np.asarray(rc).T, np.asarray(vc).T

    def phase(self, name: str, t: np.ndarray, X: np.ndarray, rename: Mapping[str, str] | None = None,
              histories: bool = True) -> Phase:
        n, nq = X.shape[0], self.mech.nq
        if not histories:
            com = self.com(X)[0]
            if not np.all(np.isfinite(com)):
                raise SimulationError(f"the {name} phase is not finite: check the mechanism's terms and parameters")
            return Phase(name=name, t=t, coordinates=self.mech.coordinates, q=X[:, :nq].copy(), qdot=X[:, nq:].copy(),
                         points={}, com=com, energy=np.zeros(0), kinetic=np.zeros(0))
        drawing = np.asarray(self.mech.mapped(self.mech.drawing, n)(X[:, :nq].T, self.p))
        names = [(rename or {}).get(k, k) for k in self.mech.drawing_names]
        points = {name: drawing[:, i::len(names)].T.copy() for i, name in enumerate(names)}
        energy = np.asarray(self.mech.mapped(self.mech.energy, n)(X.T, self.p)).ravel()
        kinetic = np.asarray(self.mech.mapped(self.mech.kinetic_energy, n)(X.T, self.p)).ravel()
        if not (np.all(np.isfinite(energy)) and np.all(np.isfinite(drawing))):
            raise SimulationError(
                f"the {name} phase is not finite (energy or positions): check the mechanism's terms and parameters"
            )
        return Phase(
            name=name,
            t=t,
            coordinates=self.mech.coordinates,
            q=X[:, :nq].copy(),
            qdot=X[:, nq:].copy(),
            points=points,
            com=self.com(X)[0],
            energy=energy,
            kinetic=kinetic,
        )


def _locate_landing(prop: Propagator, ev: _Evaluator, c, xa: np.ndarray, ha: float, hb: float, dt: float,
                    ground: float, stiff: bool, guess: float | None = None):
    """Time after ``xa`` (height above ground ``ha`` > 0) at which the height reaches ``ground``.

    The crossing lies within ``(0, dt]``, where the height is ``hb`` <= 0. Newton steps on the
    height (its rate is the vertical velocity) from ``guess`` (default: the linear
    interpolation), kept inside the shrinking bracket, bisection when Newton leaves it. Each
    trial state is integrated from the previous one (forwards or backwards), so the spans
    shrink with the steps.
    """
    p = ev.p

    def height(x):
        rc, vc = ev.mech.centre_of_mass(x, p)
        return float(rc[1]) - ground, float(vc[1])

    a, b = 0.0, dt
    tau = dt * ha / (ha - hb) if ha != hb else dt
    if guess is not None and 0.0 < guess < dt:
        tau = guess
    t_cur, x_cur = 0.0, xa
    for _ in range(100):
        x_cur, t_cur = prop.advance(x_cur, p, c, tau - t_cur, stiff), tau
        h, vy = height(x_cur)
        if h > 0:
            a = tau
        else:
            b = tau
        new = tau - h / vy if vy != 0 else 0.5 * (a + b)
        if not (a <= new <= b):
            new = 0.5 * (a + b)
        if abs(new - tau) <= 1e-15 * max(1.0, dt) or b - a <= 1e-15:
            tau = new
            break
        tau = new
    return tau, prop.advance(x_cur, p, c, tau - t_cur, stiff)


def _fly(prop: Propagator, ev: _Evaluator, c, x0: np.ndarray, t0: float, ground: float, options: IntegratorOptions,
         stiff: bool = False, hint: float | None = None):
    """Integrate the flight from ``x0`` at ``t0`` to the first descending crossing of ``ground``.

    The flight is integrated in windows of FLIGHT_WINDOW; with ``hint`` (an expected flight
    time) the first window ends just after it, so that a good guess costs one window. The
    landing found is the first crossing whatever the hint.
    """
    times, states = [np.array([t0])], [x0[None, :]]
    rc0, vc0 = ev.com(x0[None, :])
    h0, vy0 = rc0[0, 1] - ground, vc0[0, 1]
    if h0 == 0 and vy0 <= 0:
        raise SimulationError(f"starts on the ground (height {ground:.6g}) without rising: nothing is thrown")
    risen = h0 > 0
    x_start = x0
    first = FLIGHT_WINDOW
    if hint is not None and math.isfinite(hint) and hint > 0:
        first = hint + 2 * (options.step if options.method == "rk" else options.output_step)
    first = min(first, options.max_flight_time)
    windows = 1 + max(0, math.ceil((options.max_flight_time - first) / FLIGHT_WINDOW - 1e-12))
    for w in range(windows):  # a counted loop: it ends whatever the rounding of the times
        start = 0.0 if w == 0 else first + (w - 1) * FLIGHT_WINDOW
        t_start = t0 + start
        window = first if w == 0 else min(FLIGHT_WINDOW, options.max_flight_time - start)
        n = prop.samples(window)
        X = prop.grid(x_start, ev.p, c, window, n, stiff)
        t = t_start + np.linspace(0.0, window, n + 1)
        if not np.all(np.isfinite(X)):
            raise SimulationError(f"the integration blew up in flight near t = {t_start:.6g}")
        rc, vc = ev.com(X)
        heights = rc[:, 1] - ground
        if w == 0 and h0 == 0:  # leaves the ground going up: the start counts as above it
            heights[0] = math.inf
        k = descending_crossing(heights)
        if k is not None:
            xa, ha, hb, ta, dt = X[k - 1], heights[k - 1], heights[k], t[k - 1], t[k] - t[k - 1]
            if w == 0 and k == 1 and h0 == 0:  # up and down within the first interval
                xa, ha, hb, ta, dt = _first_rise(prop, ev, c, x0, t0, dt, ground, stiff)
            guess = t0 + hint - ta if hint is not None else None
            tau, x_land = _locate_landing(prop, ev, c, xa, ha, hb, dt, ground, stiff, guess)
            times.append(np.append(t[1:k], ta + tau))
            states.append(np.vstack([X[1:k], x_land]))
            return np.concatenate(times), np.vstack(states)
        times.append(t[1:])
        states.append(X[1:])
        x_start = X[-1]
        risen = risen or bool(np.any(heights > 0))
        if not risen and vc[-1, 1] < 0:
            where = f"starts below the ground height {ground:.6g} (at {rc0[0, 1]:.6g})" if h0 < 0 else \
                f"starts at the ground height {ground:.6g}"
            raise SimulationError(f"{where} and never rises above it: no landing")
    raise SimulationError(
        f"never lands within the time limit: still above the ground height {ground:.6g} "
        f"after {options.max_flight_time:.6g} time units of flight"
    )


def _first_rise(prop: Propagator, ev: _Evaluator, c, x0, t0: float, dt: float, ground: float, stiff: bool):
    """A body that leaves the ground and comes back within one output interval: a sample
    above the ground on a finer grid, and the sub-interval after it that holds the landing."""
    n = FIRST_INTERVAL_SAMPLES
    X = prop.grid(x0, ev.p, c, dt, n, stiff)
    heights = ev.com(X)[0][:, 1] - ground
    heights[0] = math.inf
    k = descending_crossing(heights)
    if k is None or k == 1:
        raise SimulationError(f"rises less above the ground height {ground:.6g} than the integrator resolves")
    return X[k - 1], heights[k - 1], heights[k], t0 + (k - 1) * dt / n, dt / n


def _stiff(c: list[float], masses: list[float]) -> bool:
    """Whether drag is fast enough against the throw to call for BDF (max c_i / m_i)."""
    return any(ci > STIFF_DRAG_RATE * m for ci, m in zip(c, masses) if ci > 0)


def _flight_state(t: float, rc: np.ndarray, vc: np.ndarray) -> State:
    return State(float(t), float(rc[0]), float(rc[1]), float(vc[0]), float(vc[1]))


def simulate(throw: Throw, options: IntegratorOptions | None = None, flight_time: float | None = None,
             histories: bool = True) -> Trajectory:
    """Simulate one throw.

    Parameters
    ----------
    throw
        Model, parameters, initial state, launch, drag and ground.
    options
        Integrator and tolerances (default: CVODES, rtol = atol = 1e-10).
    flight_time
        An expected flight time, when one is known (e.g. an optimizer's): the flight is then
        integrated in one window that ends just after it. It changes the cost, not the result.
    histories
        False leaves out the drawing points and energies of the phases (``points`` empty,
        ``energy`` and ``kinetic`` of length 0): quicker, when only the quantities matter.

    Returns
    -------
    Trajectory
        Phases, release and landing states, range, flight time, revolutions, ...

    Raises
    ------
    SimulationError
        When the throw cannot be completed (e.g. never lands within the time limit).
    """
    options = options or IntegratorOptions()
    params, p, x0 = _setup(throw, check=True)
    if throw.model.kind == "trebuchet":
        return _simulate_trebuchet(throw, options, params, p, x0, flight_time, histories)
    return _simulate_body(throw, options, params, p, x0, flight_time, histories)


def _drag_info(drag: Drag) -> dict:
    return {"law": drag.law, "K": float(drag.K), "split": drag.split}


def _setup(throw: Throw, check: bool = False):
    """Parameter values, parameter vector and initial state; ``check`` validates them."""
    model, mech = throw.model, throw.model.mechanism
    try:
        params = model.parameters(throw.parameters)
    except KeyError as err:
        raise InvalidThrow(str(err.args[0])) from None
    p = mech.parameter_vector(params)
    x0 = initial_state(model, throw.initial)
    if check:
        _check(throw, params, p, x0)
    return params, p, x0


def _check(throw: Throw, params: Mapping[str, float], p: list[float], x0: np.ndarray) -> None:
    """Reject inputs that make no physical sense, before any integration."""
    model, mech = throw.model, throw.model.mechanism
    values = {**params, **{f"initial {n}": v for n, v in zip(_state_names(mech), x0)}, "drag K": throw.drag.K}
    if throw.ground is not None:
        values["ground"] = throw.ground
    if isinstance(throw.launch, Release):
        values["release time"] = throw.launch.t_release
    if isinstance(throw.launch, Pulses):
        values.update({f"pulse {k}": v for k, v in throw.launch.values.items()})
        values.update({f"direction of {k}": v for k, v in throw.launch.directions.items()})
    bad = [name for name, value in values.items() if not math.isfinite(float(value))]
    if bad:
        raise InvalidThrow(f"{', '.join(bad)} must be finite numbers")
    if throw.drag.K < 0:
        raise InvalidThrow(f"the drag coefficient K must not be negative, got {throw.drag.K:g}")
    masses = mech.point_masses(p)
    if min(masses) < 0 or sum(masses) <= 0:
        listing = ", ".join(f"{pt.name} {m:g}" for pt, m in zip(mech.points, masses))
        raise InvalidThrow(f"masses must be positive ({listing})")
    M = np.asarray(mech.mass_matrix_function(x0[: mech.nq], p))
    if not np.all(np.isfinite(M)) or np.min(np.linalg.eigvalsh(0.5 * (M + M.T))) <= 1e-12 * max(1.0, np.abs(M).max()):
        raise InvalidThrow(
            f"the mass matrix of {model.name!r} is singular at the initial state: "
            "every coordinate must move a mass (check the masses and the geometry)"
        )
    rates = np.asarray(mech.ode(throw.drag.ode_law)(x0, p, throw.drag.coefficients(masses)))
    if not np.all(np.isfinite(rates)):
        raise InvalidThrow(f"the equations of motion of {model.name!r} are not finite at the initial state "
                           "(check the magnitudes of the parameters)")
    if isinstance(throw.launch, Pulses) and throw.launch.convention == "paper" and throw.launch.directions:
        raise InvalidThrow("pulse directions belong to the impulse convention; the paper convention sets rates")
    if isinstance(throw.launch, Pulses) and np.any(x0[mech.nq :] != 0):
        raise InvalidThrow("a body launched by pulses starts at rest: give pulses or initial rates, not both")
    if model.kind == "trebuchet" and not masses[mech.point(model.payload)] > 0:
        raise InvalidThrow(f"the payload {model.payload!r} must have a positive mass")
    if isinstance(throw.launch, Release) and not throw.launch.t_release > 0:
        raise InvalidThrow(f"the release time must be positive, got {throw.launch.t_release:g}")


def _state_names(mech: Mechanism) -> list[str]:
    return list(mech.coordinates) + [RATE_PREFIX + c for c in mech.coordinates]


def landing_height(throw: Throw) -> float:
    """The ground height of a throw: ``throw.ground``, else the model's rule, else the launch
    height of the payload (trebuchet) or of the centre of mass (free body)."""
    if throw.ground is not None:
        ground = float(throw.ground)
    else:
        params, p, x0 = _setup(throw)
        model, mech = throw.model, throw.model.mechanism
        if model.ground is not None:
            ground = float(model.ground(params))
        elif model.kind == "trebuchet":
            ground = float(np.asarray(mech.kinematics(x0, p)[0])[1, mech.point(model.payload)])
        else:
            ground = float(np.asarray(mech.centre_of_mass(x0, p)[0]).ravel()[1])
    if not math.isfinite(ground):
        raise InvalidThrow(f"the ground height is not a finite number ({ground})")
    return ground


def simulate_launch(throw: Throw, options: IntegratorOptions | None = None) -> Phase:
    """Only the launch phase of a trebuchet: the machine from rest up to the release time.

    Useful to study the machine itself (phase portraits, rates) whether or not a release at
    that time would land.
    """
    return _launch_phase(throw, options or IntegratorOptions(), True)


def _launch_phase(throw: Throw, options: IntegratorOptions, histories: bool) -> Phase:
    model, mech = throw.model, throw.model.mechanism
    if model.kind != "trebuchet":
        raise InvalidThrow(f"{model.name!r} is a free body: it has no launch phase")
    if not isinstance(throw.launch, Release):
        raise InvalidThrow(f"trebuchet {model.name!r} needs a release time (launch: release)")
    t_r = float(throw.launch.t_release)
    _, p, x0 = _setup(throw, check=True)
    prop = propagator(mech, "none", options)
    n = prop.samples(t_r)
    if options.method == "cvodes":  # the sling whips near release: report the launch densely
        n = max(n, LAUNCH_SAMPLES)
    X = prop.grid(x0, p, [0.0] * len(mech.points), t_r, n)
    if not np.all(np.isfinite(X)):
        raise SimulationError("the integration of the launch phase blew up (check the integrator's step)")
    return _Evaluator(mech, p).phase("launch", np.linspace(0.0, t_r, n + 1), X, histories=histories)


def _simulate_trebuchet(throw: Throw, options, params, p, x0, hint, histories) -> Trajectory:
    model, mech = throw.model, throw.model.mechanism
    launch_phase = _launch_phase(throw, options, histories)
    t_r = float(launch_phase.t[-1])
    X = np.hstack([launch_phase.q, launch_phase.qdot])

    i = mech.point(model.payload)
    r, v = (np.asarray(a) for a in mech.kinematics(X[-1], p))
    release = State(t_r, float(r[0, i]), float(r[1, i]), float(v[0, i]), float(v[1, i]))
    ground = landing_height(throw)

    payload = models.get("point_mass")
    mass = mech.point_masses(p)[i]
    fp = payload.mechanism.parameter_vector({"m": mass, "g": params["g"]})
    fev = _Evaluator(payload.mechanism, fp)
    fprop = propagator(payload.mechanism, throw.drag.ode_law, options)
    c = throw.drag.coefficients([mass])
    xf0 = np.array([release.x, release.y, release.vx, release.vy])
    t, Xf = _fly(fprop, fev, c, xf0, t_r, ground, options, _stiff(c, [mass]), hint)
    flight = fev.phase("flight", t, Xf, rename={"body": model.payload}, histories=histories)
    landing = State(float(t[-1]), *map(float, Xf[-1]))
    origin = 0.0 if model.range_from == "origin" else float(np.asarray(mech.kinematics(x0, p)[0])[0, i])
    return Trajectory(
        model=model.name,
        kind=model.kind,
        title=model.title,
        loads=tuple(pt.name for pt in mech.points),
        parameters=params,
        phases=(launch_phase, flight),
        links=model.links,
        release=release,
        departure=release,
        landing=landing,
        ground=float(ground),
        origin=origin,
        range=landing.x - origin,
        flight_time=landing.t - t_r,
        revolutions=0.0,
        spin_rate=0.0,
        max_height=float(flight.com[:, 1].max()),
        drag=_drag_info(throw.drag),
    )


def _simulate_body(throw: Throw, options, params, p, x0, hint, histories) -> Trajectory:
    model, mech = throw.model, throw.model.mechanism
    nq = mech.nq
    if isinstance(throw.launch, Pulses):
        x0 = np.concatenate([x0[:nq], pulse_rates(model, x0[:nq], p, throw.launch)])
    elif throw.launch is not None:
        raise InvalidThrow(f"{model.name!r} is a free body: launch it by pulses or initial rates, not a release")
    ev = _Evaluator(mech, p)
    rc0, vc0 = (a[0] for a in ev.com(x0[None, :]))
    ground = landing_height(throw)
    masses = mech.point_masses(p)
    c = throw.drag.coefficients(masses)
    prop = propagator(mech, throw.drag.ode_law, options)
    t, X = _fly(prop, ev, c, x0, 0.0, ground, options, _stiff(c, masses), hint)
    flight = ev.phase("flight", t, X, histories=histories)
    rc, vc = ev.com(X[-1:])
    landing = _flight_state(t[-1], rc[0], vc[0])
    origin = float(rc0[0]) if model.range_from == "launch" else 0.0
    spin = mech.coordinates.index(model.spin) if model.spin else None
    return Trajectory(
        model=model.name,
        kind=model.kind,
        title=model.title,
        loads=tuple(pt.name for pt in mech.points),
        parameters=params,
        phases=(flight,),
        links=model.links,
        release=None,
        departure=_flight_state(0.0, rc0, vc0),
        landing=landing,
        ground=float(ground),
        origin=origin,
        range=landing.x - origin,
        flight_time=float(t[-1]),
        revolutions=float(revolutions(X[0, spin], X[-1, spin])) if spin is not None else 0.0,
        spin_rate=float(X[-1, nq + spin]) if spin is not None else 0.0,
        max_height=float(flight.com[:, 1].max()),
        drag=_drag_info(throw.drag),
    )
