"""Cheap global exploration before IPOPT polishes: the release scan, Halton starts.

When a design variable is the release — its time, or the level of its event (the velocity
angle the payload falls through) — and nothing before the release depends on it, one dense
CVODES run of the launch gives the machine's state at every candidate release, and every
candidate's flight is then integrated at once by the batched RK4 of
:mod:`launchopt.simulate.batch` (the throw's own flight phase). A thousand releases cost
milliseconds, and every local optimum (forward and backward throws, early and late whips) is
seen, so the optimum IPOPT returns is the best in the bounds, not the nearest one.

For the other variables the starts are the guess and points of a Halton sequence in the
bounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..codegen import hot, mapped
from ..errors import InvalidThrow, SimulationError
from ..simulate import IntegratorOptions, propagator
from ..simulate.batch import to_event
from ..simulate.run import run_phases, validate
from .spec import DesignProblem

#: RK4 step of the scanned flights (time units): the scan ranks candidates, IPOPT polishes.
#: On the HCW's Cd(Re) flights at its optimum, ranges deviate from those at a step of 0.025
#: by 7e-7 (0.05), 3e-6 (0.1), 1.1e-5 (0.2) and 2.7e-5 (0.4): far inside the 1 % that seeds
#: IPOPT. At 0.2 rather than 0.1 the HCW designs took 3.7 and 7.8 s rather than 4.2 and 8.5,
#: to the same optima.
FLIGHT_STEP = 0.2

#: Levels of a release event scanned at most (an event release is smooth in its level, unlike
#: the whip peaks of a release time, which need the full ``scan`` samples).
EVENT_LEVELS = 48

#: Integration of the launch for the scan: it ranks candidates (the best within 1 % seed IPOPT)
#: and climbs to a start; IPOPT polishes, CVODES at 1e-12 verifies. At 1e-6 rather than 1e-8
#: the M1 design's 630 launches took 4.8 s rather than 6.4, to the same optimum.
SCAN_INTEGRATOR = IntegratorOptions(rtol=1e-6, atol=1e-6)


@dataclass
class Scan:
    """The throw at each candidate release.

    Attributes
    ----------
    values
        The release variable's value of each candidate (a time, or the event's level).
    quantities
        Every quantity of the throw per candidate (NaN where it does not land).
    durations
        Duration of each phase per candidate (phases x candidates).
    """

    values: np.ndarray
    quantities: dict[str, np.ndarray]
    durations: np.ndarray


def scannable(problem: DesignProblem) -> bool:
    """Whether the release variable can be scanned: a trebuchet whose phases up to the
    release do not depend on it, but through the release itself."""
    name = problem.release_variable
    definition = problem.definition
    if name is None or definition.model.kind != "trebuchet":
        return False
    P = definition.P
    v = P[len(problem.named) + problem.design.names.index(name)]
    release = len(definition.phases) - 2
    for k, ph in enumerate(definition.phases[: release + 1]):
        x = ph.mechanism.state
        fns = [ph.ode(x, P), ph.drift(x, P)] + [f(x, P) for f in ph.forces.values()]
        fns.append(ph.start(P) if k == 0 else ph.start(x, P))
        if ph.active is not None:
            fns.append(ph.active(P))
        if k < release:
            fns.append(ph.end_time(P) if ph.end == "time" else ph.event(x, P))
        if any(ca.depends_on(f, v) for f in fns):
            return False
    return True


@dataclass
class Launch:
    """The launch of one design, run once, up to the latest candidate release: what every
    set of candidate releases is read off (:func:`scan_at`)."""

    problem: DesignProblem
    P: np.ndarray              # the inputs, the release variable at its upper bound
    index: int                 # the release variable's entry of P
    release: int               # the phase that ends at the release
    pre: list                  # (times, states) of each phase before it
    t0: float                  # the release phase's start time ...
    x0: np.ndarray             # ... and state
    dense: tuple               # (times, states) of the release phase, densely sampled
    needed: frozenset          # the path quantities the design uses
    histories: dict = field(default_factory=dict)  # (history, phase) -> its values along the run, once
    events: tuple | None = None  # a release event's values at level 0 and its guard's along the run


#: A release scan's launch run holds at most this many times ``samples`` (a release window far
#: narrower than the launch is read between them, by the cubic Hermite interpolant).
MAX_DENSE = 20


def scan_launch(problem: DesignProblem, z: np.ndarray, lo: float, hi: float, samples: int) -> Launch:
    """The launch of the design ``z`` run far enough for every release with the release
    variable in ``[lo, hi]`` (a time, or the level of the release event: ``samples`` levels
    must all be crossed, or the phase's time limit reached)."""
    definition = problem.definition
    names = problem.design.names
    r = names.index(problem.release_variable)
    z = np.asarray(z, float).copy()
    z[r] = hi
    P = problem.inputs(z)
    index = len(problem.named) + r
    try:
        validate(definition, P)
    except InvalidThrow as err:
        raise SimulationError(str(err)) from None
    release = len(definition.phases) - 2
    ph = definition.phases[release]
    pre = run_phases(definition, P, SCAN_INTEGRATOR, upto=release)
    t0 = float(pre[-1][0][-1]) if pre else 0.0
    x0 = np.asarray(ph.start(P) if release == 0 else ph.start(pre[-1][1][-1], P)).ravel()
    if not ph.takes_place(P):
        raise SimulationError(f"the release phase {ph.name!r} does not take place")
    prop = propagator(ph.ode, SCAN_INTEGRATOR)
    events = None
    if ph.end == "time":
        # one run up to hi, sampled so that [max(lo, t0), hi] holds `samples` points
        first = max(lo, t0)
        if hi > first:
            n = max(samples, int(math.ceil(samples * (hi - t0) / max(hi - first, 1e-12))))
            n = min(n, MAX_DENSE * samples)  # a narrow window is interpolated (release_grid)
            dense = (t0 + np.linspace(0.0, hi - t0, n + 1), prop.grid(x0, P, hi - t0, n))
        else:
            dense = (np.array([t0]), x0[None, :])
    else:
        *dense, events = _event_run(prop, ph, P, index, x0, t0, np.linspace(lo, hi, samples))
    return Launch(problem, P, index, release, pre, t0, x0, tuple(dense), _needed(problem), events=events)


def _needed(problem: DesignProblem) -> frozenset:
    """The path quantities (``min_H``, ``min_H@PHASE``...) that the design block uses."""
    design = problem.design
    names = set(problem.definition.path_quantity_names)
    used = set(design.quantities_used(tuple(names)))
    for con in design.path_constraints:
        used.add(con.quantity)
        used.update(f"{con.quantity}@{phase}" for phase in con.phases)
    return frozenset(used)


def release_grid(launch: Launch, lo: float, hi: float, samples: int) -> np.ndarray:
    """The candidate releases of a first scan: the launch's samples in [lo, hi] for a release
    time, ``samples`` levels for an event."""
    ph = launch.problem.definition.phases[launch.release]
    if ph.end == "time":
        T, first = launch.dense[0], max(lo, launch.t0)
        inside = T[(T >= first - 1e-12) & (T > launch.t0)]
        if inside.size >= samples or not hi > first:
            return inside
        values = np.linspace(first, hi, samples)  # a window narrower than the run's samples
        return values[values > launch.t0]
    return np.linspace(lo, hi, samples)


def scan_at(launch: Launch, values: np.ndarray) -> Scan:
    """Quantities of the throw for the candidate releases ``values`` of the release variable
    (times, or levels of the release event) along the launch."""
    problem, P, index = launch.problem, launch.P, launch.index
    definition = problem.definition
    ph = definition.phases[launch.release]
    values = np.asarray(values, float)
    if ph.end == "time":
        times, X, values = _at_times(ph, P, launch.dense, values)
    else:
        times, X, values = _crossings(ph, P, index, launch.dense, values, events=launch.events)
    n = len(values)
    if n == 0:
        raise SimulationError("no candidate release in the bounds")
    pre = launch.pre
    flight = definition.phases[-1]
    if _flight_depends(definition, index):  # each candidate its own inputs
        Pc = np.repeat(P[:, None], n, axis=1)
        Pc[index] = values
    else:  # the same inputs for every candidate: passed once (Functions broadcast them)
        Pc = P[:, None]
    F0 = np.asarray(mapped(hot(flight.start), n)(X, Pc))
    fly = to_event(flight, F0, Pc, FLIGHT_STEP, SCAN_INTEGRATOR.max_flight_time, history="height")
    starts = [np.repeat(np.asarray(X_k[0])[:, None], n, axis=1) for _, X_k in pre] + \
        [np.repeat(launch.x0[:, None], n, axis=1), F0]
    ends = [np.repeat(np.asarray(X_k[-1])[:, None], n, axis=1) for _, X_k in pre] + [X, fly["end"]]
    pre_times = [np.full(n, float(t_k[-1])) for t_k, _ in pre]
    all_times = pre_times + [times, times + fly["time"]]
    Q = np.asarray(mapped(hot(definition.quantities), n)(*starts, *ends, *[t[None, :] for t in all_times], Pc))
    quantities = {name: Q[i] for i, name in enumerate(definition.point_quantity_names)}
    landed = np.isfinite(fly["time"])
    for name in quantities:
        quantities[name] = np.where(landed, quantities[name], np.nan)
    quantities["max_height"] = np.where(landed, fly["max"], np.nan)
    quantities.update(_launch_extremes(launch, times))
    durations = np.vstack([np.full(n, float(t_k[-1] - t_k[0])) for t_k, _ in pre] + [times - launch.t0, fly["time"]])
    return Scan(values, quantities, durations)


def release_scan(problem: DesignProblem, z: np.ndarray, lo: float, hi: float, samples: int) -> Scan:
    """Quantities of the throw for ``samples`` releases with the release variable in
    ``[lo, hi]`` and the other design variables at ``z``."""
    samples = samples if problem.definition.phases[-2].end == "time" else min(samples, EVENT_LEVELS)
    launch = scan_launch(problem, z, lo, hi, samples)
    return scan_at(launch, release_grid(launch, lo, hi, samples))


_DEPENDS: dict[tuple[int, int], bool] = {}


def _flight_depends(definition, index: int) -> bool:
    """Whether the flight or the quantities depend on the input ``index`` (the release
    variable) other than through the release state and time."""
    key = (id(definition), index)
    if key not in _DEPENDS:
        v = definition.P[index]
        flight = definition.phases[-1]
        x = flight.mechanism.state
        fns = [flight.ode(x, definition.P), flight.event(x, definition.P), flight.heights["height"](x, definition.P)]
        xs = [ca.SX.sym("x", ph.nx) for ph in definition.phases]
        ts = [ca.SX.sym("t") for _ in definition.phases]
        fns.append(definition.quantities(*xs, *xs, *ts, definition.P))
        fns.append(flight.start(definition.phases[-2].mechanism.state, definition.P) if len(definition.phases) > 1
                   else flight.start(definition.P))
        _DEPENDS[key] = any(ca.depends_on(f, v) for f in fns)
    return _DEPENDS[key]


def _at_times(ph, P, dense, times: np.ndarray):
    """The states at release ``times`` inside the launch's run (cubic Hermite between its
    samples; a time on a sample is that sample)."""
    T, X = dense
    keep = (times > T[0]) & (times <= T[-1] + 1e-12)
    times = times[keep]
    k = np.clip(np.searchsorted(T, times, side="left") - 1, 0, max(len(T) - 2, 0))
    if len(T) < 2 or times.size == 0:
        return np.zeros(0), np.zeros((X.shape[1], 0)), np.zeros(0)
    dt = T[k + 1] - T[k]
    s = np.clip((times - T[k]) / dt, 0.0, 1.0)
    if np.all((s == 0.0) | (s == 1.0)):  # the run's own samples (a first scan): no interpolation
        return times, np.where(s == 1.0, X[k + 1].T, X[k].T), times
    states = _hermite(ph, P, X[k].T, X[k + 1].T, dt, s)
    return times, states, times


def _event_run(prop, ph, P, index: int, x0, t0: float, levels: np.ndarray):
    """The release phase run densely, window by window, until every level of its event has
    been crossed (or the phase's time limit): (times, states, event samples), the event
    samples those of :func:`_event_samples` (each window's evaluated once, as it is run)."""
    step = min(SCAN_INTEGRATOR.launch_step, 1e-3)
    window, limit = 1.0, SCAN_INTEGRATOR.max_phase_time
    T, X = np.array([t0]), x0[None, :]
    events = _event_samples(ph, P, index, X)
    while T[-1] - t0 < limit:
        n = max(2, int(round(window / step)))
        Xw = prop.grid(X[-1], P, window, n)
        if not np.all(np.isfinite(Xw)):
            break
        T = np.concatenate([T, T[-1] + np.linspace(0.0, window, n + 1)[1:]])
        X = np.vstack([X, Xw[1:]])
        if events is not None:
            more = _event_samples(ph, P, index, Xw[1:])
            events = (np.concatenate([events[0], more[0]]),
                      None if events[1] is None else np.hstack([events[1], more[1]]))
        if len(_crossings(ph, P, index, (T, X), levels, states=False, events=events)[2]) == len(levels):
            break
    return T, X, events


def _event_samples(ph, P, index: int, X: np.ndarray) -> tuple[np.ndarray, np.ndarray | None] | None:
    """The release event at level 0 and its guard (guards x samples, or None) at the states
    ``X`` (samples x states), where the event is affine in its level and the guard ignores it
    (every level's crossings are then read off these); else None."""
    slope, guard_fixed = _level_structure(ph, index)
    if slope is None or not guard_fixed:
        return None
    return _event_at_zero(ph, P, index, X), _fixed_guard(ph, P, X)


def _event_at_zero(ph, P, index: int, X: np.ndarray) -> np.ndarray:
    """The release event at level 0 at the states ``X`` (samples x states)."""
    P0 = P.copy()
    P0[index] = 0.0
    return np.asarray(mapped(hot(ph.event), X.shape[0])(X.T, P0)).ravel()


def _fixed_guard(ph, P, X: np.ndarray) -> np.ndarray | None:
    """The guard, which ignores the level, at the states ``X``: guards x samples (None: no guard)."""
    if ph.guard is None:
        return None
    return np.asarray(mapped(hot(ph.guard), X.shape[0])(X.T, P)).reshape(-1, X.shape[0])


def _crossings(ph, P, index: int, dense, levels: np.ndarray, states: bool = True, events=None):
    """The first crossing of the release event at each of its ``levels`` along the launch's
    run (in the event's direction, where its guard holds): (times, states, levels) of the
    levels crossed (linear in the event between samples, cubic Hermite in the state).
    ``events``: the run's event samples (:func:`_event_samples`), evaluated already."""
    T, X = dense
    m = len(levels)
    if len(T) < 2 or m == 0:
        return np.zeros(0), np.zeros((X.shape[1], 0)), np.zeros(0)
    slope, guard_fixed = _level_structure(ph, index)
    if events is None:
        events = _event_samples(ph, P, index, X)
    if events is not None:  # g(x, level) = g(x, 0) + slope * level, g(x, 0) read off the run
        G = events[0][:, None] + slope * levels[None, :]
    elif slope is not None:  # one evaluation per sample (the guard depends on the level)
        G = _event_at_zero(ph, P, index, X)[:, None] + slope * levels[None, :]
    else:
        Pl = np.repeat(P[:, None], m, axis=1)
        Pl[index] = levels
        G = np.asarray(mapped(hot(ph.event), X.shape[0] * m)(np.repeat(X.T, m, axis=1),
                                                            np.tile(Pl, (1, X.shape[0]))))
        G = G.reshape(X.shape[0], m)
    d = ph.direction
    guard = None
    if ph.guard is not None:  # crossings where the guard fails do not count
        if events is not None:
            guard = events[1][:, :, None]
        elif guard_fixed:
            guard = _fixed_guard(ph, P, X)[:, :, None]
        else:
            Pl = np.repeat(P[:, None], m, axis=1)
            Pl[index] = levels
            guard = np.asarray(mapped(ph.guard, X.shape[0] * m)(np.repeat(X.T, m, axis=1),
                                                                 np.tile(Pl, (1, X.shape[0]))))
            guard = guard.reshape(-1, X.shape[0], m)
    if d:  # an event that holds at once (its guard strictly, as the simulator has it): past
        at_once = (G[0] * d >= 0) & (np.all(guard[:, 0] > 0, axis=0) if guard is not None else True)
        G[0] = np.where(at_once, -d * np.inf, np.where(G[0] * d < 0, G[0], d * np.inf))
    a, b = G[:-1], G[1:]
    hit = ((a > 0) & (b <= 0)) if d < 0 else ((a < 0) & (b >= 0)) if d > 0 else (np.sign(a) != np.sign(b))
    if guard is not None:
        hit &= np.all(guard >= 0, axis=0)[1:]
    rows = np.where(hit.any(axis=0), hit.argmax(axis=0), -1)
    js = np.nonzero(rows >= 0)[0]
    if js.size == 0 or not states:
        return np.zeros(js.size), np.zeros((X.shape[1], 0)), levels[js]
    k = rows[js]
    ga, gb = G[k, js], G[k + 1, js]
    ok = np.isfinite(ga) & (ga != gb)
    s = np.where(ok, ga / np.where(ok, ga - gb, 1.0), 1.0)
    times = T[k] + s * (T[k + 1] - T[k])
    return times, _hermite(ph, P, X[k].T, X[k + 1].T, T[k + 1] - T[k], s), levels[js]


_LEVELS: dict[tuple[int, int], tuple] = {}


def _level_structure(ph, index: int) -> tuple[float | None, bool]:
    """(slope, guard_fixed): the event's constant slope in the level input ``index`` when it
    is affine in it (None otherwise), and whether its guard does not depend on the level."""
    key = (id(ph.event), index)
    if key not in _LEVELS:
        x, P = ca.SX.sym("x", ph.nx), ca.SX.sym("P", ph.event.size1_in(1))
        g = ph.event(x, P)
        slope = ca.jacobian(g, P[index])
        affine = not ca.depends_on(slope, ca.vertcat(x, P))
        fixed = ph.guard is None or not ca.depends_on(ph.guard(x, P), P[index])
        _LEVELS[key] = (ph.event, float(ca.evalf(slope)) if affine else None, fixed)
    return _LEVELS[key][1:]


def _hermite(ph, P, xa: np.ndarray, xb: np.ndarray, dt, s) -> np.ndarray:
    """Cubic Hermite interpolation of states (columns) at the fractions s of their steps."""
    fa = np.asarray(mapped(hot(ph.ode), xa.shape[1])(xa, P))
    fb = np.asarray(mapped(hot(ph.ode), xb.shape[1])(xb, P))
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * xa + h10 * dt * fa + h01 * xb + h11 * dt * fb


def _launch_extremes(launch: Launch, times: np.ndarray) -> dict[str, np.ndarray]:
    """The extremes of the launch phases' histories up to each candidate's release (on the
    release phase's dense run) that the design uses: ``min_H`` / ``max_H`` over every phase
    that defines H, and ``min_H@PHASE`` / ``max_H@PHASE`` over each."""
    definition, P, release = launch.problem.definition, launch.P, launch.release
    out: dict[str, np.ndarray] = {}
    n = len(times)
    if n == 0:
        return out
    T = launch.dense[0]
    upto = np.searchsorted(T, times, side="right")  # samples at or before each release
    for name in definition.path_quantity_names:
        prefix, history = name.split("_", 1)
        phases = definition.history_phases(history)
        wanted = [name in launch.needed] + [f"{name}@{definition.phases[k].name}" in launch.needed for k in phases]
        if history == "height" or not any(wanted):
            continue
        sign = 1.0 if prefix == "max" else -1.0
        overall = np.full(n, -np.inf)
        for k in phases:
            phase = definition.phases[k]
            if k < release and phase.takes_place(P):
                best = np.full(n, float(np.max(sign * _history(launch, history, k))))
            elif k == release:
                H = np.maximum.accumulate(sign * _history(launch, history, k))
                best = H[np.clip(upto - 1, 0, len(H) - 1)]
            else:
                continue
            out[f"{name}@{phase.name}"] = sign * best
            overall = np.maximum(overall, best)
        out[name] = sign * overall
    return out


def _history(launch: Launch, history: str, k: int) -> np.ndarray:
    """The history ``history`` along launch phase ``k``'s run (the release phase's dense run),
    evaluated once per launch (a scan reads it for its first and its finer candidates)."""
    key = (history, k)
    if key not in launch.histories:
        X = launch.dense[1] if k == launch.release else launch.pre[k][1]
        fn = launch.problem.definition.phases[k].histories[history]
        launch.histories[key] = np.asarray(mapped(hot(fn), X.shape[0])(X.T, launch.P)).ravel()
    return launch.histories[key]


def halton(n: int, dim: int) -> np.ndarray:
    """The first ``n`` points (after the origin) of the Halton sequence in [0, 1)^dim."""
    primes = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53][:dim]
    out = np.zeros((n, dim))
    for j, base in enumerate(primes):
        for i in range(n):
            f, r, k = 1.0, 0.0, i + 1
            while k > 0:
                f /= base
                r += f * (k % base)
                k //= base
            out[i, j] = r
    return out


def local_optima(merit: np.ndarray, count: int) -> list[int]:
    """Indices of up to ``count`` best local minima of ``merit`` along the scan (NaN/inf skipped)."""
    m = np.where(np.isfinite(merit), merit, np.inf)
    if not np.isfinite(m).any():
        return []
    left = np.append(np.inf, m[:-1])
    right = np.append(m[1:], np.inf)
    idx = np.nonzero((m <= left) & (m <= right) & np.isfinite(m))[0]
    idx = idx[np.argsort(m[idx], kind="stable")]
    picked: list[int] = []
    for k in idx:  # one per basin: skip plateaus next to a pick
        if all(abs(int(k) - j) > 2 for j in picked):
            picked.append(int(k))
        if len(picked) == count:
            break
    return picked
