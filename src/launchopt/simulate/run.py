"""Simulate a throw: its phases one after the other, each to its end, then the landing.

A phase that ends at a time is integrated to it; a phase that ends at an event (lift-off,
release by a condition, landing) is integrated window by window on an output grid until its
event function crosses zero in its direction, and the crossing is then located by a
safeguarded Newton iteration on the integrated state (its rate is the event function's time
derivative), so event times are exact to the integrator's accuracy, not to the grid spacing.
The phases, ends and hand-overs are the throw's definition (:mod:`launchopt.throw`): the same
Functions the optimizer transcribes.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Mapping

import casadi as ca
import numpy as np

from ..codegen import hot, mapped, numeric
from ..errors import EventNotReached, InvalidThrow, SimulationError
from ..expr import Expression, parse
from ..mechanics import RATE_PREFIX
from ..throw import Drag, PhaseDefinition, Pulses, Release, Throw, ThrowDefinition, ThrowSpec, define
from .integrators import IntegratorOptions, Propagator, TooManySteps, propagator
from .trajectory import Phase, State, Trajectory

#: Length of one window of integration towards an event, in time units.
WINDOW = 2.0

#: The first window of a phase without a hint (the next ones double up to WINDOW), and the
#: most windows of one phase.
FIRST_WINDOW, MAX_WINDOWS = 0.25, 100_000

#: Sub-samples used to find a crossing within the first output interval of a phase.
FIRST_INTERVAL_SAMPLES = 64

#: A constraint holds at the start of its phase within this, relative to the mechanism's size.
CONSTRAINT_TOL = 1e-9

#: Golden-section steps that refine an extreme of a history between grid samples.
EXTREME_STEPS = 40


# -- the Python API's numeric throw as a definition -------------------------------------------

def compile_throw(throw: Throw) -> tuple[ThrowDefinition, np.ndarray]:
    """The definition of a numeric :class:`~launchopt.throw.Throw` and its input vector.

    Every number of the throw is an input of its own (model parameters by name, launch
    values, drag values, the ground, initial values), so one definition serves every throw
    of the same structure.
    """
    model = throw.model
    try:
        params = model.parameters(throw.parameters)
    except KeyError as err:
        raise InvalidThrow(str(err.args[0])) from None
    names, values = list(params), [float(v) for v in params.values()]

    def number(name: str, value) -> Expression | None:
        if value is None or isinstance(value, Expression):
            return value
        names.append(name)
        values.append(float(value))
        return parse(name)

    initial = {k: number(f"_init_{k}", v) for k, v in throw.initial.items()}
    launch = throw.launch
    if isinstance(launch, Release):
        if launch.event is not None:
            pass
        elif launch.t_release is not None:
            launch = Release(t_release=number("t_release", launch.t_release))
        else:
            launch = Release(angle=number("release_angle", launch.angle))
    elif isinstance(launch, Pulses):
        launch = Pulses(launch.convention, {k: number(k, v) for k, v in launch.values.items()},
                        {k: number(f"_direction_{k}", v) for k, v in launch.directions.items()})
    drag = throw.drag
    fields = {}
    for key in ("K", "wind", "diameter", "area", "density", "viscosity"):
        fields[key] = number(f"_drag_{key}", getattr(drag, key))
    cd = drag.Cd if not isinstance(drag.Cd, (int, float)) else number("_drag_Cd", drag.Cd)
    drag = Drag(drag.law, fields["K"], drag.split, cd, fields["diameter"], fields["area"], fields["density"],
                fields["viscosity"], fields["wind"])
    ground = number("_ground", throw.ground)
    spec = ThrowSpec(model, tuple(names), {}, initial, launch, drag, ground)
    return define(spec), np.array(values, dtype=float)


# -- checks of the inputs ----------------------------------------------------------------------

def validate(definition: ThrowDefinition, P: np.ndarray) -> None:
    """Reject inputs that make no physical sense, before any integration (InvalidThrow).

    Every number the checks read comes from one compiled call (:func:`_checked_values`); only
    when one of them fails are the checks run one by one, to say which and why."""
    P = np.asarray(P, dtype=float).ravel()
    if _passes(definition, P):
        return
    _validate(definition, P)


_CHECKS: dict[int, tuple] = {}


def _checked_values(definition: ThrowDefinition) -> ca.Function:
    """``P -> (inputs, model parameters, drag values, masses, x0, M(x0), each phase's active
    margin, and each phase's rates and constraint drift at the state it would start from)``:
    what :func:`_validate` reads, in one Function (the phase that starts the throw is the
    first that takes place: phase 0 from its own start, a later one from the initial state)."""
    if id(definition) not in _CHECKS:
        model, mech = definition.model, definition.model.mechanism
        P = definition.P
        p = definition.parameters(P)
        x0 = definition.phases[0].start(P) if model.kind == "trebuchet" else definition.initial_state(P)
        drag = [fn(P) for fn in definition.drag_values.values()]
        margins, rates, drifts = [], [], []
        for k, ph in enumerate(definition.phases):  # the phases that may start the throw
            if k > 0 and (ph.nx != x0.numel() or definition.phases[k - 1].active is None):
                break
            start = ph.start(P) if k == 0 else x0
            margins.append(ph.active(P) if ph.active is not None else ca.SX(1))
            rates.append(ph.ode(start, P))
            drifts.append(ph.drift(start, P) if ph.constraint_names else ca.SX(0, 1))
        col = lambda parts: ca.vertcat(*parts) if parts else ca.SX(0, 1)  # noqa: E731
        fn = ca.Function("validation_values", [P], [P, p, col(drag), mech.masses(p), x0,
                                                     mech.mass_matrix_function(x0[: mech.nq], p),
                                                     col(margins), col(rates), col(drifts)])
        _CHECKS[id(definition)] = (definition, fn)
    return _CHECKS[id(definition)][1]


def _passes(definition: ThrowDefinition, P: np.ndarray) -> bool:
    """Whether every check of :func:`_validate` passes, from one call (False: run them)."""
    model, mech = definition.model, definition.model.mechanism
    fn = _checked_values(definition)
    inputs, p, drag, masses, x0, M, margins, rates, drifts = numeric(fn).values(P)
    M = M.reshape(fn.size2_out(5), fn.size1_out(5)).T
    if not (np.all(np.isfinite(inputs)) and np.all(np.isfinite(p)) and np.all(np.isfinite(drag))):
        return False
    if any(name != "wind" and value < 0 for name, value in zip(definition.drag_values, drag.ravel())):
        return False
    masses = masses.ravel()
    if min(masses) < 0 or sum(masses) <= 0 or not np.all(np.isfinite(x0)) or not np.all(np.isfinite(M)):
        return False
    x0 = x0.ravel()
    if np.min(np.linalg.eigvalsh(0.5 * (M + M.T))) <= 1e-12 * max(1.0, np.abs(M).max()):
        return False
    if isinstance(definition.spec.launch, Pulses) and np.any(x0[mech.nq:] != 0):
        return False
    if model.kind == "trebuchet" and not masses[mech.point(model.payload)] > 0:
        return False
    margins = margins.ravel()
    first = next((k for k, ph in enumerate(definition.phases[: margins.size])
                  if ph.active is None or (margins[k] >= 0 if ph.active_inclusive else margins[k] > 0)), None)
    if first is None:  # no phase among those the values cover takes place: checked one by one
        return False
    nx = [ph.nx for ph in definition.phases[: margins.size]]
    offset = sum(nx[:first])
    if not np.all(np.isfinite(rates.ravel()[offset:offset + nx[first]])):
        return False
    ph = definition.phases[first]
    if ph.constraint_names:
        sizes = [q.drift.numel_out(0) if q.constraint_names else 0 for q in definition.phases[: margins.size]]
        start = sum(sizes[:first])
        drift = np.abs(drifts.ravel()[start:start + sizes[first]])
        if drift.size and np.max(drift) > CONSTRAINT_TOL * max(1.0, float(np.max(np.abs(p)))):
            return False
    return True


def _validate(definition: ThrowDefinition, P: np.ndarray) -> None:
    """The checks of :func:`validate` one by one, each failure with its message."""
    model, mech = definition.model, definition.model.mechanism
    bad = [name for name, value in zip(definition.inputs, P) if not math.isfinite(value)]
    if bad:
        raise InvalidThrow(f"{', '.join(bad)} must be finite numbers")
    p = np.asarray(definition.parameters(P)).ravel()
    bad = [name for name, value in zip(definition.parameter_names, p) if not math.isfinite(value)]
    if bad:
        raise InvalidThrow(f"the model parameters {', '.join(bad)} must be finite numbers")
    for name, fn in definition.drag_values.items():
        value = float(fn(P))
        if not math.isfinite(value):
            raise InvalidThrow(f"the drag's {name} must be a finite number, got {value}")
        if name != "wind" and value < 0:
            raise InvalidThrow(f"the drag coefficient {name} must not be negative, got {value:g}" if name == "K"
                               else f"the drag's {name} must not be negative, got {value:g}")
    masses = mech.point_masses(p)
    if min(masses) < 0 or sum(masses) <= 0:
        listing = ", ".join(f"{pt.name} {m:g}" for pt, m in zip(mech.points, masses))
        raise InvalidThrow(f"masses must be positive ({listing})")
    x0 = np.asarray(definition.phases[0].start(P) if model.kind == "trebuchet" else
                    definition.initial_state(P)).ravel()
    if not np.all(np.isfinite(x0)):
        names = list(mech.coordinates) + [RATE_PREFIX + c for c in mech.coordinates]
        bad = [n for n, v in zip(names, x0) if not math.isfinite(v)]
        raise InvalidThrow(f"the initial {', '.join(bad)} must be finite numbers (check the start rule's values)")
    M = np.asarray(mech.mass_matrix_function(x0[: mech.nq], p))
    if not np.all(np.isfinite(M)) or np.min(np.linalg.eigvalsh(0.5 * (M + M.T))) <= 1e-12 * max(1.0, np.abs(M).max()):
        raise InvalidThrow(
            f"the mass matrix of {model.name!r} is singular at the initial state: "
            "every coordinate must move a mass (check the masses and the geometry)"
        )
    if isinstance(definition.spec.launch, Pulses) and np.any(x0[mech.nq:] != 0):
        raise InvalidThrow("a body launched by pulses starts at rest: give pulses or initial rates, not both")
    if model.kind == "trebuchet" and not masses[mech.point(model.payload)] > 0:
        raise InvalidThrow(f"the payload {model.payload!r} must have a positive mass")
    first = next((ph for ph in definition.phases if ph.takes_place(P)), definition.phases[-1])
    start = np.asarray(first.start(P) if first is definition.phases[0] else x0).ravel()
    rates = np.asarray(first.ode(start, P)).ravel()
    if not np.all(np.isfinite(rates)):
        raise InvalidThrow(f"the equations of motion of {model.name!r} are not finite at the initial state "
                           "(check the magnitudes of the parameters)")
    if first.constraint_names:
        drift = np.abs(np.asarray(first.drift(start, P)).ravel())
        scale = max(1.0, float(np.max(np.abs(p))))
        worst = int(np.argmax(drift))
        if drift[worst] > CONSTRAINT_TOL * scale:
            names = list(first.constraint_names)
            what = names[worst % len(names)]
            kind = "value" if worst < len(names) else "rate"
            raise InvalidThrow(f"the initial state breaks the constraint {what!r} of phase {first.name!r} "
                               f"(its {kind} is {drift[worst]:.3g}, not 0)")


# -- integration to an end ---------------------------------------------------------------------

def _crossings(g: np.ndarray, direction: int) -> np.ndarray:
    """Indices k of the samples where g crosses zero from g[k-1] in ``direction``."""
    a, b = g[:-1], g[1:]
    if direction < 0:
        hit = (a > 0) & (b <= 0)
    elif direction > 0:
        hit = (a < 0) & (b >= 0)
    else:
        hit = ((a > 0) & (b <= 0)) | ((a < 0) & (b >= 0))
    return np.nonzero(hit)[0] + 1


def _crossing(g: np.ndarray, direction: int) -> int | None:
    """Index k of the first sample where g crosses zero from g[k-1] in ``direction``."""
    found = _crossings(g, direction)
    return int(found[0]) if found.size else None


def _guarded(ph: PhaseDefinition, x, P, strict: bool = False) -> bool:
    """Whether the phase's event guard holds at the state ``x`` (no guard: always); ``strict``:
    with every margin above zero."""
    if ph.guard is None:
        return True
    margins = np.asarray(ph.guard(x, P)).ravel()
    return bool(np.all(margins > 0) if strict else np.all(margins >= 0))


def _before(g: float, ga: float) -> bool:
    """Whether a value g lies on the same side of zero as the value before the crossing."""
    return g > 0 if ga > 0 else g < 0


def _event_values(ph: PhaseDefinition, x, P) -> tuple[float, float]:
    """The event function and its rate at ``x``, in one call."""
    key = id(ph.event)
    if key not in _EVENT_VALUES:
        xs, Ps = ca.SX.sym("x", ph.nx), ca.SX.sym("P", ph.event.size1_in(1))
        _EVENT_VALUES[key] = (ca.Function("event_values", [xs, Ps], [ph.event(xs, Ps), ph.event_rate(xs, Ps)]),
                              ph.event)  # the event is kept: its id stays its own
    g, rate = numeric(_EVENT_VALUES[key][0]).values(x, P)
    return float(g[0]), float(rate[0])


_EVENT_VALUES: dict[int, tuple[ca.Function, ca.Function]] = {}


def _locate(prop: Propagator, ph: PhaseDefinition, P, xa: np.ndarray, xb: np.ndarray, ga: float, gb: float,
            dt: float, stiff: bool, guess: float | None = None) -> tuple[float, np.ndarray]:
    """Time after ``xa`` at which the event function crosses zero, within ``(0, dt]`` (``xb``:
    the state at ``dt``).

    Newton steps on g (its rate is the event's time derivative) from ``guess`` (default:
    the linear interpolation; a guess on either sample: a Newton step from that sample),
    kept inside the shrinking bracket, bisection when Newton leaves it (a jump of a guarded
    event function is found by bisection). Each trial state is integrated from the previous
    one (forwards or backwards).
    """
    a, b = 0.0, dt
    tau = dt * ga / (ga - gb) if ga != gb else dt
    t_cur, x_cur = 0.0, xa
    near = 1e-9 * max(1.0, dt)
    if guess is not None and 0.0 < guess < dt and min(guess, dt - guess) > near:
        tau = guess
    elif guess is not None and (abs(guess) <= near or abs(guess - dt) <= near):  # a sample at the guess
        t_cur, x_cur, g = (dt, xb, gb) if abs(guess - dt) <= near else (0.0, xa, ga)
        rate = _event_values(ph, x_cur, P)[1]
        new = t_cur - g / rate if rate != 0 and math.isfinite(rate) else tau
        tau = new if a <= new <= b else tau
    for _ in range(100):
        x_cur, t_cur = prop.advance(x_cur, P, tau - t_cur, stiff), tau
        g, rate = _event_values(ph, x_cur, P)
        if _before(g, ga):
            a = tau
        else:
            b = tau
        new = tau - g / rate if rate != 0 and math.isfinite(rate) else 0.5 * (a + b)
        if not (a <= new <= b):
            new = 0.5 * (a + b)
        if abs(new - tau) <= 1e-15 * max(1.0, dt) or b - a <= 1e-15:
            tau = new
            break
        tau = new
    if abs(tau - t_cur) <= 1e-15 * max(1.0, dt):  # the last Newton step is below the time's precision
        return tau, x_cur
    return tau, prop.advance(x_cur, P, tau - t_cur, stiff)


def _to_event(prop: Propagator, ph: PhaseDefinition, P, x0: np.ndarray, t0: float, limit: float,
              spacing: float, hint: float | None, stiff: bool) -> tuple[np.ndarray, np.ndarray]:
    """Integrate a phase from ``x0`` at ``t0`` to the first crossing of its event.

    A launch phase whose event already holds at its start (its guard strictly) ends at once; the flight must
    first rise above the ground it lands on (a body launched from the ground height counts
    as above it when it rises).
    """
    g0, rate0 = _event_values(ph, x0, P)
    d = ph.direction
    flight = ph.is_flight
    if not math.isfinite(g0):
        raise SimulationError(f"the {ph.event_name} event of phase {ph.name!r} is not a number at its start")
    # an event that already holds at the start ends the phase at once (a normal force already
    # negative), where its guard holds strictly: a velocity angle at rest, or of a projectile
    # just off the ground (vy = 0), has not fallen through anything
    if not flight and (g0 * d > 0 or g0 == 0) and _guarded(ph, x0, P, strict=True):
        return np.array([t0]), x0[None, :]
    if flight and g0 == 0 and rate0 * d >= 0:
        raise SimulationError(f"starts on the ground (height {_ground(ph, x0, P):.6g}) without rising: "
                              "nothing is thrown")
    times, states = [np.array([t0])], [x0[None, :]]
    first, first_samples = FIRST_WINDOW, None
    if hint is not None and math.isfinite(hint) and 0 < hint < limit:
        # the hint is a sample of the first window, two samples before its end: a good hint
        # (the NLP's landing) puts a sample on the crossing, and Newton steps from there
        # (at least the spacing's samples, a power of two of them: CVODES's grid is a Function
        # built per sample count, and every flight time of a sweep would build its own)
        n_hint = 1 << (prop.samples(hint, spacing) - 1).bit_length()
        if hint * (n_hint + 2) / n_hint <= limit:
            first, first_samples = hint * (n_hint + 2) / n_hint, n_hint + 2
    first = min(first, limit)
    # windows that double from the first up to WINDOW (a lift-off after 0.7 s is not paid
    # for 2 s of integration and events), then WINDOW each, to the limit
    spans = [first]
    while sum(spans) < limit - 1e-12 and len(spans) < MAX_WINDOWS:
        spans.append(min(max(WINDOW, spans[-1]) if spans[-1] >= WINDOW else 2 * spans[-1], limit - sum(spans)))
    x_start, risen = x0, g0 * d < 0
    for w, span in enumerate(spans):  # a counted loop: it ends whatever the rounding of the times
        start = sum(spans[:w])
        n = first_samples if w == 0 and first_samples is not None else prop.samples(span, spacing)
        X = prop.grid(x_start, P, span, n, stiff)
        t = t0 + start + np.linspace(0.0, span, n + 1)
        if not np.all(np.isfinite(X)):
            raise SimulationError(f"the integration of phase {ph.name!r} blew up near t = {t0 + start:.6g}")
        g = np.asarray(mapped(hot(ph.event), X.shape[0])(X.T, P)).ravel()
        if w == 0 and g0 == 0:  # leaves the event surface in the right direction: not a crossing
            g[0] = -d * math.inf if d else g[0]
        for k in _crossings(g, d):
            xa, xb, ga, gb, ta, dt = X[k - 1], X[k], g[k - 1], g[k], t[k - 1], t[k] - t[k - 1]
            if w == 0 and k == 1 and g0 == 0:  # up and down within the first interval
                xa, xb, ga, gb, ta, dt = _first_rise(prop, ph, P, x0, t0, dt, stiff)
            guess = t0 + hint - ta if hint is not None else None
            tau, x_end = _locate(prop, ph, P, xa, xb, ga, gb, dt, stiff, guess)
            if not _guarded(ph, x_end, P):  # a crossing where the guard fails does not count
                continue
            times.append(np.append(t[1:k], ta + tau))
            states.append(np.vstack([X[1:k], x_end]))
            return np.concatenate(times), np.vstack(states)
        times.append(t[1:])
        states.append(X[1:])
        x_start = X[-1]
        risen = risen or bool(np.any(g * d < 0))
        if flight and not risen and float(ph.event_rate(X[-1], P)) * d > 0:
            where = f"starts below the ground height {_ground(ph, x0, P):.6g}" if g0 * d > 0 else \
                f"starts at the ground height {_ground(ph, x0, P):.6g}"
            raise SimulationError(f"{where} and never rises above it: no landing")
    if flight:
        raise EventNotReached(f"never lands within the time limit: still above the ground after {limit:.6g} "
                              "time units of flight", "landing", "flight")
    raise EventNotReached(f"the {ph.event_name} event of phase {ph.name!r} does not happen within "
                          f"{limit:.6g} time units (solver.max_phase_time)", ph.event_name, ph.name)


def _ground(ph: PhaseDefinition, x, P) -> float:
    return float(ph.body(x, P)[1]) - float(ph.event(x, P))


def _first_rise(prop: Propagator, ph: PhaseDefinition, P, x0, t0: float, dt: float, stiff: bool):
    """A crossing within the first output interval of a phase that starts on its event
    surface: a sample beyond it on a finer grid, and the sub-interval that holds the crossing."""
    n = FIRST_INTERVAL_SAMPLES
    X = prop.grid(x0, P, dt, n, stiff)
    g = np.asarray(mapped(ph.event, n + 1)(X.T, P)).ravel()
    g[0] = -ph.direction * math.inf
    k = _crossing(g, ph.direction)
    if k is None or k == 1:
        raise SimulationError(f"rises less above the ground height {_ground(ph, x0, P):.6g} than the "
                              "integrator resolves")
    return X[k - 1], X[k], g[k - 1], g[k], t0 + (k - 1) * dt / n, dt / n


def _to_time(prop: Propagator, ph: PhaseDefinition, P, x0, t0: float, T: float, spacing: float, stiff: bool):
    n = prop.samples(T - t0, spacing)
    X = prop.grid(x0, P, T - t0, n, stiff)
    if not np.all(np.isfinite(X)):
        raise SimulationError(f"the integration of phase {ph.name!r} blew up (check the integrator's step)")
    return t0 + np.linspace(0.0, T - t0, n + 1), X


@contextlib.contextmanager
def _budget(prop: Propagator, ph: PhaseDefinition) -> Iterator[None]:
    """The integration of one phase under the propagator's step budget, its failure named with the phase."""
    try:
        with prop.budget():
            yield
    except TooManySteps as err:
        raise err.in_phase(ph.name) from None


def run_phases(definition: ThrowDefinition, P: np.ndarray, options: IntegratorOptions,
               flight_time: float | None = None, upto: int | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Integrate the phases (up to phase index ``upto``, exclusive); returns each phase's
    time grid and states (a skipped phase has its start state alone)."""
    runs: list[tuple[np.ndarray, np.ndarray]] = []
    t, x_prev = 0.0, None
    phases = definition.phases if upto is None else definition.phases[:upto]
    for k, ph in enumerate(phases):
        x = (numeric(ph.start).values(P) if k == 0 else numeric(ph.start).values(x_prev, P))[0]
        if not np.all(np.isfinite(x)):
            raise SimulationError(f"phase {ph.name!r} starts from a state that is not finite")
        prop = propagator(ph.ode, options)
        spacing = options.output_step if ph.is_flight else options.launch_step
        if not ph.takes_place(P):
            run = (np.array([t]), x[None, :])
        elif ph.end == "time":
            T = float(ph.end_time(P))
            if not T > t:
                what = "release time" if ph.event_name == "release" else f"end of phase {ph.name!r}"
                after = f" the start of phase {ph.name!r} at {t:.6g}" if t > 0 else " 0"
                raise InvalidThrow(f"the {what} must come after{after}, got {T:.6g}")
            with _budget(prop, ph):
                run = _to_time(prop, ph, P, x, t, T, spacing, prop.stiff(x, P))
        else:
            limit = options.max_flight_time if ph.is_flight else options.max_phase_time
            hint = flight_time if ph.is_flight else None
            with _budget(prop, ph):
                run = _to_event(prop, ph, P, x, t, limit, spacing, hint, prop.stiff(x, P))
        runs.append(run)
        t, x_prev = float(run[0][-1]), run[1][-1]
    return runs


# -- results -----------------------------------------------------------------------------------

def _mapped(fn, X: np.ndarray, P) -> np.ndarray:
    return np.asarray(mapped(fn, X.shape[0])(X.T, P))


_RECORDS: dict[tuple[int, bool], tuple[PhaseDefinition, ca.Function, tuple[str, ...]]] = {}


def _record_function(ph: PhaseDefinition, full: bool) -> tuple[ca.Function, tuple[str, ...]]:
    """One Function of (x, P) for everything a phase's record holds (centre of mass, drift,
    histories; with ``full`` also energies and drawing points), so that a grid is evaluated in
    one call with the subexpressions the outputs share (the mass matrix, the sines) computed once."""
    key = (id(ph), full)
    if key not in _RECORDS:
        if len(_RECORDS) > 256:
            _RECORDS.clear()
        parts = {"com": ph.com, "drift": ph.drift, **{f"history:{k}": f for k, f in ph.histories.items()}}
        if full:
            parts.update(energy=ph.energy, kinetic=ph.kinetic, drawing=ph.drawing)
        x = ca.SX.sym("x", ph.ode.size1_in(0))
        P = ca.SX.sym("P", ph.ode.size1_in(1))
        outs = [f(x, P) for f in parts.values()]
        fn = ca.Function(f"{ph.ode.name()}_record{'_full' if full else ''}", [x, P], outs, {"cse": True})
        _RECORDS[key] = (ph, fn, tuple(parts))  # the phase is kept: its id stays its own
    return _RECORDS[key][1:]


def _evaluate_record(ph: PhaseDefinition, X: np.ndarray, P, full: bool) -> dict[str, np.ndarray]:
    """The outputs of :func:`_record_function` on the rows of X (each ``(rows, len(X))``)."""
    fn, names = _record_function(ph, full)
    outs = mapped(hot(fn), X.shape[0])(X.T, P)  # compiled once hot: every sample of every run
    outs = outs if isinstance(outs, tuple) else (outs,)
    return {name: np.asarray(out) for name, out in zip(names, outs)}


def _phase_record(ph: PhaseDefinition, t: np.ndarray, X: np.ndarray, P, histories: bool,
                  record: dict | None = None) -> Phase:
    """The record of one integrated phase; ``record``: :func:`_evaluate_record` of it, if done."""
    nq = ph.mechanism.nq
    record = record if record is not None else _evaluate_record(ph, X, P, histories)
    com = record["com"].T
    forces = {name: record[f"history:{name}"].ravel() for name in ph.forces}
    drift = float(np.max(np.abs(record["drift"]))) if ph.constraint_names else 0.0
    if not histories:
        return Phase(ph.name, t, ph.mechanism.coordinates, X[:, :nq].copy(), X[:, nq:].copy(), {}, com,
                     np.zeros(0), np.zeros(0), forces, drift)
    drawing = record["drawing"]
    names = ph.drawing_names
    points = {name: drawing[:, i::len(names)].T.copy() for i, name in enumerate(names)}
    energy = record["energy"].ravel()
    kinetic = record["kinetic"].ravel()
    if not (np.all(np.isfinite(energy)) and np.all(np.isfinite(drawing))):
        raise SimulationError(f"the {ph.name} phase is not finite (energy or positions): check the mechanism's "
                              "terms and parameters")
    return Phase(ph.name, t, ph.mechanism.coordinates, X[:, :nq].copy(), X[:, nq:].copy(), points, com, energy,
                 kinetic, forces, drift)


def _refined_extreme(prop: Propagator, fn, P, t: np.ndarray, X: np.ndarray, values: np.ndarray, sign: float,
                     stiff: bool) -> float:
    """The extreme (sign -1: minimum, +1: maximum) of a history, refined between the grid
    samples around the grid's extreme by golden-section search on the integrated state."""
    k = int(np.argmax(sign * values))
    best = float(values[k])
    lo, hi = max(k - 1, 0), min(k + 1, len(t) - 1)
    if hi == lo:
        return best
    x_lo, a, b = X[lo], 0.0, float(t[hi] - t[lo])
    ratio = (math.sqrt(5) - 1) / 2

    def value(tau: float) -> float:
        return float(fn(prop.advance(x_lo, P, tau, stiff), P))

    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = value(c), value(d)
    for _ in range(EXTREME_STEPS):
        if sign * fc >= sign * fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = value(c)
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = value(d)
    return max(best, fc, fd) if sign > 0 else min(best, fc, fd)


def path_extremes(definition: ThrowDefinition, P, runs, options: IntegratorOptions,
                  refine: bool = False, cache: dict | None = None) -> dict[str, float]:
    """``max_height`` and the ``min_``/``max_`` of every history over the phases that define it
    (from the grid, or refined between its samples); ``cache``: (phase index, history) ->
    values on the phase's grid, filled as they are evaluated."""
    out: dict[str, float] = {}
    cache = {} if cache is None else cache
    for name in definition.path_quantity_names:
        prefix, history = name.split("_", 1)
        sign = 1.0 if prefix == "max" else -1.0
        phases = definition.history_phases(history)
        found = []
        for k in phases:
            ph = definition.phases[k]
            t, X = runs[k]
            if not ph.takes_place(P) or X.shape[0] < 1:
                continue
            fn = ph.histories[history]
            if (k, history) not in cache:
                cache[(k, history)] = _mapped(fn, X, P).ravel()
            values = cache[(k, history)]
            if refine and X.shape[0] > 2:
                prop = propagator(ph.ode, options)
                found.append(_refined_extreme(prop, fn, P, t, X, values, sign, prop.stiff(X[0], P)))
            else:
                found.append(float(np.max(sign * values)) * sign)
        out[name] = (max(found) if sign > 0 else min(found)) if found else math.nan
    return out


def _state(t: float, b: np.ndarray) -> State:
    return State(float(t), float(b[0]), float(b[1]), float(b[2]), float(b[3]))


def simulate(throw: Throw | ThrowDefinition, options: IntegratorOptions | None = None,
             flight_time: float | None = None, histories: bool = True, inputs=None,
             refine_extremes: bool = False) -> Trajectory:
    """Simulate one throw.

    Parameters
    ----------
    throw
        A numeric :class:`~launchopt.throw.Throw`, or a definition with its ``inputs``.
    options
        Integrator and tolerances (default: CVODES, rtol = atol = 1e-12).
    flight_time
        An expected flight time, when one is known (e.g. an optimizer's): the flight is then
        integrated in one window that ends just after it. It changes the cost, not the result.
    histories
        False leaves out the drawing points and energies of the phases (``points`` empty,
        ``energy`` and ``kinetic`` of length 0): quicker, when only the quantities matter.
    inputs
        The input vector of a definition.
    refine_extremes
        Refine the extremes of the histories (``min_sling_tension``, ...) between the output
        samples (a dense check, for verifications).

    Returns
    -------
    Trajectory
        Phases, events, release and landing states, range, flight time, revolutions, ...

    Raises
    ------
    InvalidThrow
        For inputs that make no physical sense.
    SimulationError
        When the throw cannot be completed (e.g. never lands within the time limit).
    """
    options = options or IntegratorOptions()
    if isinstance(throw, ThrowDefinition):
        definition, P = throw, np.asarray(inputs, dtype=float).ravel()
    else:
        definition, P = compile_throw(throw)
    validate(definition, P)
    runs = run_phases(definition, P, options, flight_time)
    return trajectory(definition, P, runs, options, histories, refine_extremes)


def trajectory(definition: ThrowDefinition, P, runs, options: IntegratorOptions, histories: bool = True,
               refine_extremes: bool = False) -> Trajectory:
    """The :class:`Trajectory` of integrated phases (see :func:`run_phases`)."""
    model, phases = definition.model, definition.phases
    starts = [X[0] for _, X in runs]
    ends = [X[-1] for _, X in runs]
    times = [float(t[-1]) for t, _ in runs]
    point = numeric(definition.quantities).values(*starts, *ends, *times, P)[0]
    values = dict(zip(definition.point_quantity_names, map(float, point)))
    raw = [_evaluate_record(ph, X, P, histories) for ph, (_, X) in zip(phases, runs)]
    evaluated = {(k, name.split(":", 1)[1]): v.ravel() for k, record in enumerate(raw)
                 for name, v in record.items() if name.startswith("history:")}
    values.update(path_extremes(definition, P, runs, options, refine_extremes, evaluated))
    records = tuple(_phase_record(ph, t, X, P, histories, record)
                    for ph, (t, X), record in zip(phases, runs, raw))
    flight = phases[-1]
    body = numeric(flight.body)
    departure = _state(times[-2] if len(phases) > 1 else 0.0, body.values(starts[-1], P)[0])
    landing = _state(times[-1], body.values(ends[-1], P)[0])
    ground = numeric(definition.ground).scalar(P)
    warnings = []
    if model.kind == "trebuchet":
        low = values.get("min_payload_height", math.nan)
        scale = max(1.0, abs(ground))
        if math.isfinite(low) and low < ground - 1e-6 * scale:
            warnings.append(f"the payload passes below the ground during the launch (down to {low:.6g}, "
                            f"ground {ground:.6g})")
    p = numeric(definition.parameters).values(P)[0]
    origin = numeric(definition.origin).scalar(starts[0], P)
    terrain = None
    if definition.terrain_varies:
        xs = np.concatenate([[origin, landing.x]] + [pts[:, 0] for rec in records for pts in rec.points.values()])
        lo, hi = float(np.min(xs)), float(np.max(xs))
        pad = 0.15 * max(hi - lo, 1e-9)
        terrain = terrain_profile(definition, P, origin, lo - pad, hi + pad)
    return Trajectory(
        model=model.name,
        kind=model.kind,
        title=model.title,
        loads=tuple(pt.name for pt in model.mechanism.points),
        parameters={n: float(v) for n, v in zip(definition.parameter_names, p)},
        phases=records,
        links=model.links,
        release=departure if model.kind == "trebuchet" else None,
        departure=departure,
        landing=landing,
        ground=ground,
        origin=origin,
        range=values["range"],
        flight_time=values["flight_time"],
        revolutions=values["revolutions"],
        spin_rate=values["spin_rate"],
        max_height=values["max_height"],
        drag=definition.drag_info(P),
        events={ph.event_name: t for ph, t in zip(phases, times)},
        values=values,
        warnings=tuple(warnings),
        terrain=terrain,
    )


#: Samples of a terrain profile, and the bisections that place each of its jumps.
TERRAIN_SAMPLES, TERRAIN_BISECTIONS = 801, 48


def terrain_profile(definition: ThrowDefinition, P, origin: float, lo: float, hi: float) -> np.ndarray:
    """Samples (world x, height) of the ground from ``lo`` to ``hi``, the range's origin at
    ``origin``; a jump (a step) gets two samples either side of it, placed by bisection, so
    that a wall is drawn vertical."""
    def height(x: np.ndarray) -> np.ndarray:
        return np.asarray(mapped(definition.terrain, x.size)(x[None, :] - origin, P)).ravel()

    x = np.linspace(lo, hi, TERRAIN_SAMPLES)
    y = height(x)
    # a jump: the change over one interval far larger than over its neighbours (a slope or a
    # kink changes by about as much over each)
    dy = np.abs(np.diff(y))
    around = np.maximum(np.concatenate([[0.0], dy[:-1]]), np.concatenate([dy[1:], [0.0]]))
    jumps = np.nonzero(dy > 4 * around + 1e-9 * max(1.0, float(np.max(np.abs(y)))))[0]
    extra_x, extra_y = [], []
    for k in jumps:
        a, b = x[k], x[k + 1]
        ya = y[k]
        for _ in range(TERRAIN_BISECTIONS):
            m = 0.5 * (a + b)
            if abs(float(height(np.array([m]))[0]) - ya) <= 0.5 * dy[k]:
                a = m
            else:
                b = m
        extra_x += [a, b]
        extra_y += list(height(np.array([a, b])))
    xs, ys = np.concatenate([x, extra_x]), np.concatenate([y, extra_y])
    order = np.argsort(xs, kind="stable")
    return np.column_stack([xs[order], ys[order]])


def simulate_launch(throw: Throw, options: IntegratorOptions | None = None) -> tuple[Phase, ...]:
    """Only the launch phases of a trebuchet, up to the release.

    Useful to study the machine itself (phase portraits, rates) whether or not a release at
    that moment would land.
    """
    options = options or IntegratorOptions()
    definition, P = compile_throw(throw)
    if definition.model.kind != "trebuchet":
        raise InvalidThrow(f"{definition.model.name!r} is a free body: it has no launch phase")
    validate(definition, P)
    runs = run_phases(definition, P, options, upto=len(definition.phases) - 1)
    return tuple(_phase_record(ph, t, X, P, True) for ph, (t, X) in zip(definition.phases, runs))


def landing_height(throw: Throw) -> float:
    """The ground height of a numeric throw (its own, the model's rule, or the launch height
    of the payload or of the centre of mass)."""
    definition, P = compile_throw(throw)
    return float(definition.ground(P))


def start_state(throw: Throw) -> np.ndarray:
    """The state a numeric throw starts from (a body's rates set by its pulses)."""
    definition, P = compile_throw(throw)
    return np.asarray(definition.phases[0].start(P)).ravel()


def named_values(throw: Throw) -> Mapping[str, float]:
    """The model parameters of a numeric throw, by name."""
    definition, P = compile_throw(throw)
    return dict(zip(definition.parameter_names, map(float, np.asarray(definition.parameters(P)).ravel())))
