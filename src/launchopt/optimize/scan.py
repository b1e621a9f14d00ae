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
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..codegen import mapped
from ..errors import InvalidThrow, SimulationError
from ..simulate import IntegratorOptions, propagator
from ..simulate.batch import to_event
from ..simulate.run import run_phases, validate
from .spec import DesignProblem

#: RK4 step of the scanned flights (time units): the scan ranks candidates, IPOPT polishes.
FLIGHT_STEP = 0.03

#: Levels of a release event scanned at most (an event release is smooth in its level, unlike
#: the whip peaks of a release time, which need the full ``scan`` samples).
EVENT_LEVELS = 240

#: Integration of the launch for the scan.
SCAN_INTEGRATOR = IntegratorOptions(rtol=1e-10, atol=1e-10)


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


def release_scan(problem: DesignProblem, z: np.ndarray, lo: float, hi: float, samples: int) -> Scan:
    """Quantities of the throw for ``samples`` releases with the release variable in
    ``[lo, hi]`` and the other design variables at ``z``."""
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
    if ph.end == "time":
        times, X, values, dense = _time_candidates(prop, P, x0, t0, lo, hi, samples)
    else:
        times, X, values, dense = _event_candidates(prop, ph, P, index, x0, t0, lo, hi, min(samples, EVENT_LEVELS))
    n = len(values)
    if n == 0:
        raise SimulationError("no candidate release in the bounds")
    flight = definition.phases[-1]
    if _flight_depends(definition, index):  # each candidate its own inputs
        Pc = np.repeat(P[:, None], n, axis=1)
        Pc[index] = values
    else:  # the same inputs for every candidate: passed once (Functions broadcast them)
        Pc = P[:, None]
    F0 = np.asarray(mapped(flight.start, n)(X, Pc))
    fly = to_event(flight, F0, Pc, FLIGHT_STEP, SCAN_INTEGRATOR.max_flight_time, history="height")
    starts = [np.repeat(np.asarray(X_k[0])[:, None], n, axis=1) for _, X_k in pre] + \
        [np.repeat(x0[:, None], n, axis=1), F0]
    ends = [np.repeat(np.asarray(X_k[-1])[:, None], n, axis=1) for _, X_k in pre] + [X, fly["end"]]
    pre_times = [np.full(n, float(t_k[-1])) for t_k, _ in pre]
    all_times = pre_times + [times, times + fly["time"]]
    Q = np.asarray(mapped(definition.quantities, n)(*starts, *ends, *[t[None, :] for t in all_times], Pc))
    quantities = {name: Q[i] for i, name in enumerate(definition.point_quantity_names)}
    landed = np.isfinite(fly["time"])
    for name in quantities:
        quantities[name] = np.where(landed, quantities[name], np.nan)
    quantities["max_height"] = np.where(landed, fly["max"], np.nan)
    quantities.update(_launch_extremes(definition, P, pre, ph, release, times, dense))
    durations = np.vstack([np.full(n, float(t_k[-1] - t_k[0])) for t_k, _ in pre] + [times - t0, fly["time"]])
    return Scan(values, quantities, durations)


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


def _time_candidates(prop, P, x0, t0: float, lo: float, hi: float, samples: int):
    """Release times on a grid over [lo, hi] (after the phase's start), and the states there."""
    first = max(lo, t0)
    if not hi > first:
        return np.zeros(0), np.zeros((len(x0), 0)), np.zeros(0), (np.array([t0]), x0[None, :])
    # one launch run up to hi, sampled so that [first, hi] holds `samples` points
    n = max(samples, int(math.ceil(samples * (hi - t0) / max(hi - first, 1e-12))))
    X = prop.grid(x0, P, hi - t0, n)
    times = t0 + np.linspace(0.0, hi - t0, n + 1)
    keep = (times >= first - 1e-12) & (times > t0)
    return times[keep], X[keep].T, times[keep], (times, X)


def _event_candidates(prop, ph, P, index: int, x0, t0: float, lo: float, hi: float, samples: int):
    """Levels of the release event on a grid over [lo, hi], the first crossing of each along
    one dense run of the phase, and the states there (cubic Hermite between the samples)."""
    levels = np.linspace(lo, hi, samples)
    step = min(SCAN_INTEGRATOR.launch_step, 1e-3)
    window, limit = 1.0, SCAN_INTEGRATOR.max_phase_time
    Pl = np.repeat(P[:, None], samples, axis=1)
    Pl[index] = levels
    found_t = np.full(samples, np.nan)
    found_x = np.full((len(x0), samples), np.nan)
    x, t = x0, t0
    g_prev = None
    d = ph.direction
    slope, guard_fixed = _level_structure(ph, index)
    dense_t, dense_x = [np.array([t0])], [x0[None, :]]
    while np.isnan(found_t).any() and t - t0 < limit:
        n = max(2, int(round(window / step)))
        X = prop.grid(x, P, window, n)
        if not np.all(np.isfinite(X)):
            break
        T = t + np.linspace(0.0, window, n + 1)
        # the event of every level at every sample: (samples x levels)
        if slope is not None:  # g(x, level) = g(x, 0) + slope * level: one evaluation per sample
            P0 = P.copy()
            P0[index] = 0.0
            G = np.asarray(mapped(ph.event, X.shape[0])(X.T, P0)).reshape(-1, 1) + slope * levels[None, :]
        else:
            Xr = np.repeat(X.T, samples, axis=1)
            Pr = np.tile(Pl, (1, X.shape[0]))
            G = np.asarray(mapped(ph.event, Xr.shape[1])(Xr, Pr)).reshape(X.shape[0], samples)
        if g_prev is not None:
            G = np.vstack([g_prev, G[1:]])
        elif d:
            G[0] = np.where(G[0] * d < 0, G[0], -d * np.inf)  # an event that holds at once: past
        a, b = G[:-1], G[1:]
        hit = ((a > 0) & (b <= 0)) if d < 0 else ((a < 0) & (b >= 0)) if d > 0 else (np.sign(a) != np.sign(b))
        if ph.guard is not None:  # crossings where the guard fails do not count
            if guard_fixed:
                guard = np.asarray(mapped(ph.guard, X.shape[0])(X.T, P)).reshape(-1, X.shape[0], 1)
            else:
                Xr = np.repeat(X.T, samples, axis=1)
                Pr = np.tile(Pl, (1, X.shape[0]))
                guard = np.asarray(mapped(ph.guard, Xr.shape[1])(Xr, Pr)).reshape(-1, X.shape[0], samples)
            hit &= np.all(guard >= 0, axis=0)[1:]
        hit &= np.isnan(found_t)[None, :]
        rows = np.where(hit.any(axis=0), hit.argmax(axis=0), -1)
        js = np.nonzero(rows >= 0)[0]
        if js.size:
            k = rows[js]
            ga, gb = G[k, js], G[k + 1, js]
            ok = np.isfinite(ga) & (ga != gb)
            s = np.where(ok, ga / np.where(ok, ga - gb, 1.0), 1.0)
            found_t[js] = T[k] + s * (T[k + 1] - T[k])
            found_x[:, js] = _hermite(ph, P, X[k].T, X[k + 1].T, T[k + 1] - T[k], s)
        g_prev = G[-1]
        x, t = X[-1], T[-1]
        dense_t.append(T[1:])
        dense_x.append(X[1:])
    keep = np.isfinite(found_t)
    return found_t[keep], found_x[:, keep], levels[keep], (np.concatenate(dense_t), np.vstack(dense_x))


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
    fa = np.asarray(mapped(ph.ode, xa.shape[1])(xa, P))
    fb = np.asarray(mapped(ph.ode, xb.shape[1])(xb, P))
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * xa + h10 * dt * fa + h01 * xb + h11 * dt * fb


def _launch_extremes(definition, P, pre, ph, release: int, times, dense) -> dict[str, np.ndarray]:
    """The extremes of the launch phases' histories up to each candidate's release (on the
    release phase's dense run ``dense``): ``min_H`` / ``max_H`` over every phase that defines
    H, and ``min_H@PHASE`` / ``max_H@PHASE`` over each."""
    out: dict[str, np.ndarray] = {}
    n = len(times)
    if n == 0:
        return out
    T, X = dense
    upto = np.searchsorted(T, times, side="right")  # samples at or before each release
    for name in definition.path_quantity_names:
        prefix, history = name.split("_", 1)
        if history == "height":
            continue
        sign = 1.0 if prefix == "max" else -1.0
        overall = np.full(n, -np.inf)
        for k in definition.history_phases(history):
            phase = definition.phases[k]
            if k < release and phase.takes_place(P):
                Xk = pre[k][1]
                values = mapped(phase.histories[history], Xk.shape[0])(Xk.T, P)
                best = np.full(n, float(np.max(sign * np.asarray(values).ravel())))
            elif k == release:
                H = sign * np.asarray(mapped(ph.histories[history], X.shape[0])(X.T, P)).ravel()
                best = np.maximum.accumulate(H)[np.clip(upto - 1, 0, len(H) - 1)]
            else:
                continue
            out[f"{name}@{phase.name}"] = sign * best
            overall = np.maximum(overall, best)
        out[name] = sign * overall
    return out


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
