"""Many throws of one phase at once: a fixed-step RK4, compiled, over columns of states and
inputs, each integrated to its own event.

The release scan flies a thousand candidate releases this way, and a Monte Carlo a hundred
thousand throws. The ODE, the event and the histories are the phase's own Functions (the
throw's definition); the steps run in compiled blocks of :data:`BLOCK` columns and
:data:`STEPS` steps, the crossing of the event is located inside its step by regula falsi
on a partial RK4 step, and the state there is that partial step's. Accuracy is RK4's at the
step ``h`` (good to about 1e-8 at h = 0.01 on a flight); the optimizer polishes what a scan
finds and the verification is CVODES's.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..codegen import Evaluator, compiled_function, mapped
from ..throw import PhaseDefinition
from .integrators import rk4_step

#: Columns of one compiled block (a call pads the last block), at most; fewer columns run in
#: the smallest of BLOCKS that holds them, a multiple of 16 (a scan's 48 release levels do not
#: pay for 64, nor its few candidates for 256: a map of compiled code compiles nothing new).
BLOCK = 256
BLOCKS = tuple(range(16, BLOCK + 1, 16))

#: RK4 steps of one compiled call.
STEPS = 32

#: Newton steps that locate an event inside its step (on the cubic Hermite interpolant).
LOCATE_ITERATIONS = 8

_FUNCTIONS: dict[tuple, ca.Function] = {}


def _block_functions(ph: PhaseDefinition, history: str | None):
    """(steps, event, partial step) of a phase, compiled once and mapped over BLOCK columns.

    ``steps(x, P, h, g)`` takes STEPS RK4 steps from ``x`` (whose event value is ``g``) and
    returns the last state and its event value, whether the event crossed in its direction
    (0/1), the step of the first crossing, the state before it and the event's values on
    both sides, and the extremes of ``history`` up to the crossing — the selection is made
    inside the compiled code, so that only a few numbers per column come back.
    """
    key = (id(ph.ode), history)
    if key not in _FUNCTIONS:
        nx, npar, d = ph.nx, ph.ode.size1_in(1), ph.direction
        step = rk4_step(ph.ode, f"{ph.name}_batch")
        x, P, h, g0 = ca.SX.sym("x", nx), ca.SX.sym("P", npar), ca.SX.sym("h"), ca.SX.sym("g0")
        found, k = ca.SX(0), ca.SX(STEPS)
        xa, xb, ga, gb = x, x, g0, g0
        value = ph.histories[history](x, P) if history is not None else ca.SX(0)
        hmax, hmin = value, value
        xk, gk = x, g0
        for s in range(STEPS):
            x_next = step(xk, P, h)
            g_next = ph.event(x_next, P)
            if d < 0:
                cross = ca.logic_and(gk > 0, g_next <= 0)
            elif d > 0:
                cross = ca.logic_and(gk < 0, g_next >= 0)
            else:
                cross = ca.logic_or(ca.logic_and(gk > 0, g_next <= 0), ca.logic_and(gk < 0, g_next >= 0))
            first = ca.logic_and(cross, found == 0)
            xa, xb = ca.if_else(first, xk, xa), ca.if_else(first, x_next, xb)
            ga, gb = ca.if_else(first, gk, ga), ca.if_else(first, g_next, gb)
            k = ca.if_else(first, s, k)
            if history is not None:  # the extremes up to (not beyond) the first crossing
                value = ph.histories[history](x_next, P)
                hmax = ca.if_else(found == 0, ca.fmax(hmax, value), hmax)
                hmin = ca.if_else(found == 0, ca.fmin(hmin, value), hmin)
            found = ca.logic_or(found, cross)
            xk, gk = x_next, g_next
        steps = ca.Function(f"batch_{ph.name}_steps", [x, P, h, g0],
                            [xk, gk, found, k, xa, xb, ga, gb, hmax, hmin])
        event = ca.Function(f"batch_{ph.name}_event", [x, P], [ph.event(x, P)])
        # one column compiled to C (cached on disk by its code), mapped over each block size
        single = [compiled_function(f) for f in (steps, event, _hermite_locate(ph))]
        fns = {size: tuple(Evaluator(f.map(size)) for f in single) for size in BLOCKS}  # called through buffers
        _FUNCTIONS[key] = (ph.ode, fns)
    return _FUNCTIONS[key][1]


def _block_size(n: int) -> int:
    """The smallest block that holds ``n`` columns (BLOCK beyond)."""
    return next((size for size in BLOCKS if size >= n), BLOCK)


def _hermite_locate(ph: PhaseDefinition) -> ca.Function:
    """``(xa, xb, P, h) -> (tau, x(tau))``: the crossing of the event inside a step from ``xa``
    to ``xb``, on the cubic Hermite interpolants of the state and of the event (their rates
    from the ODE), by Newton steps from the secant; the state there by the same interpolant
    (RK4's continuous extension is of that order)."""
    nx, npar = ph.nx, ph.ode.size1_in(1)
    xa, xb, P, h = ca.SX.sym("xa", nx), ca.SX.sym("xb", nx), ca.SX.sym("P", npar), ca.SX.sym("h")
    fa, fb = ph.ode(xa, P), ph.ode(xb, P)
    ga, gb = ph.event(xa, P), ph.event(xb, P)
    da, db = h * ph.event_rate(xa, P), h * ph.event_rate(xb, P)

    def cubic(s, y0, y1, d0, d1):
        return (2 * s**3 - 3 * s**2 + 1) * y0 + (s**3 - 2 * s**2 + s) * d0 + (-2 * s**3 + 3 * s**2) * y1 \
            + (s**3 - s**2) * d1

    def slope(s, y0, y1, d0, d1):
        return (
            (6 * s**2 - 6 * s) * y0 + (3 * s**2 - 4 * s + 1) * d0 + (-6 * s**2 + 6 * s) * y1 + (3 * s**2 - 2 * s) * d1
        )

    s = ca.fmin(ca.fmax(ga / ca.if_else(ga != gb, ga - gb, 1), 0), 1)
    for _ in range(LOCATE_ITERATIONS):
        ds = slope(s, ga, gb, da, db)
        s = ca.fmin(ca.fmax(s - cubic(s, ga, gb, da, db) / ca.if_else(ds != 0, ds, 1), 0), 1)
    x = cubic(s, xa, xb, h * fa, h * fb)
    return ca.Function(f"batch_{ph.name}_locate", [xa, xb, P, h], [s * h, x])


def _pad(A: np.ndarray, n: int) -> np.ndarray:
    return A if A.shape[1] == n else np.hstack([A, np.repeat(A[:, -1:], n - A.shape[1], axis=1)])


def to_event(
    ph: PhaseDefinition, X0: np.ndarray, P: np.ndarray, h: float, max_time: float, history: str | None = None
) -> dict[str, np.ndarray]:
    """Integrate every column of ``X0`` (nx x N, inputs ``P`` np x N, or np x 1 for the same
    inputs everywhere) to the first crossing of the phase's event in its direction, with RK4
    steps of ``h``.

    Returns ``time`` (the phase's duration, NaN where the event does not come within
    ``max_time``), ``end`` (the states there, nx x N) and, with ``history``, its maximum
    ``max`` and minimum ``min`` along the way (the start and the end included).
    """
    X0, P = np.asarray(X0, float), np.asarray(P, float)
    if ph.exact_landing is not None and history in (None, "height"):
        return _exact_to_event(ph, X0, P, max_time, history)
    N = X0.shape[1]
    out = {"time": np.full(N, np.nan), "end": np.full_like(X0, np.nan)}
    if history is not None:
        out["max"], out["min"] = np.full(N, -np.inf), np.full(N, np.inf)
    functions = _block_functions(ph, history)
    size = _block_size(N)
    steps, event, _ = functions[size]
    brackets = []  # (columns, states before, event before, event after, time before): located at the end
    for b in range(0, N, size):
        cols = slice(b, min(b + size, N))
        n = cols.stop - cols.start
        x, Pb = _pad(X0[:, cols], size), (P if P.shape[1] == 1 else _pad(P[:, cols], size))
        g = np.asarray(event(x, Pb)).ravel()
        if ph.direction:  # an event that already holds at the start is not a crossing yet
            g = np.where(g * ph.direction < 0, g, -ph.direction * np.inf)
        done = np.zeros(size, bool)
        done[n:] = True
        hmax, hmin = np.full(size, -np.inf), np.full(size, np.inf)
        t = 0.0
        while not done.all() and t < max_time:
            res = [np.asarray(r) for r in steps(x, Pb, h, g[None, :])]
            x_last, g_last, found, k, xa, xb = (
                res[0],
                res[1].ravel(),
                res[2].ravel() > 0,
                res[3].ravel(),
                res[4],
                res[5],
            )
            live = ~done
            hmax = np.where(live, np.maximum(hmax, res[8].ravel()), hmax)
            hmin = np.where(live, np.minimum(hmin, res[9].ravel()), hmin)
            crossed = found & live
            if crossed.any():
                idx = np.nonzero(crossed)[0]
                brackets.append((b + idx, xa[:, idx], xb[:, idx], t + k[idx] * h))
                done[idx] = True
            x, g = x_last, g_last
            t += STEPS * h
            done |= ~np.all(np.isfinite(x), axis=0)
        if history is not None:
            out["max"][cols], out["min"][cols] = hmax[:n], hmin[:n]
    if brackets:
        idx = np.concatenate([c[0] for c in brackets])
        xa, xb = np.hstack([c[1] for c in brackets]), np.hstack([c[2] for c in brackets])
        Pi = P if P.shape[1] == 1 else P[:, idx]
        tau, xe = _blocked(functions, xa, xb, Pi, h)
        out["time"][idx] = np.concatenate([c[3] for c in brackets]) + tau
        out["end"][:, idx] = xe
        if history is not None:
            at_end = np.asarray(mapped(ph.histories[history], len(idx))(xe, Pi)).ravel()
            out["max"][idx] = np.maximum(out["max"][idx], at_end)
            out["min"][idx] = np.minimum(out["min"][idx], at_end)
    return out


def _exact_to_event(
    ph: PhaseDefinition, X0: np.ndarray, P: np.ndarray, max_time: float, history: str | None
) -> dict[str, np.ndarray]:
    """The landing of a flight that has a closed form (a point under linear drag), for every
    column in one call of its compiled landing Function (Newton on the closed form): its quick
    version first, the full one for the columns it leaves NaN (the same landings: the quick
    one is NaN unless its Newton steps land the height to 1e-13)."""
    N = X0.shape[1]
    quick = ph.quick_landing is not None
    t, end, apex = (np.asarray(a, float) for a in mapped(_compiled_landing(ph, quick), N)(X0, P))
    t = t.ravel()
    again = np.nonzero(np.isnan(t))[0] if quick else np.zeros(0, int)
    if again.size:
        Pa = P if P.shape[1] == 1 else P[:, again]
        ta, ea, aa = (np.asarray(a, float) for a in mapped(_compiled_landing(ph), again.size)(X0[:, again], Pa))
        t[again], end[:, again], apex.reshape(-1)[again] = ta.ravel(), ea, aa.ravel()
    t = np.where(t <= max_time, t, np.nan)
    out = {"time": t, "end": np.where(np.isfinite(t)[None, :], end, np.nan)}
    if history is not None:
        out["max"] = apex.ravel()
        height = mapped(ph.heights["height"], N)
        out["min"] = np.minimum(np.asarray(height(X0, P)).ravel(), np.asarray(height(out["end"], P)).ravel())
    return out


_LANDINGS: dict[int, tuple] = {}


def _compiled_landing(ph: PhaseDefinition, quick: bool = False):
    fn = ph.quick_landing if quick else ph.exact_landing
    if id(fn) not in _LANDINGS:
        _LANDINGS[id(fn)] = (fn, compiled_function(fn))  # the Function is kept: its id stays its own
    return _LANDINGS[id(fn)][1]


def _blocked(functions: dict, xa: np.ndarray, xb: np.ndarray, P: np.ndarray, h: float):
    """The block-mapped event location over any number of columns (padded block by block)."""
    n = xa.shape[1]
    size = _block_size(n)
    fn = functions[size][2]
    taus, xs = [], []
    for s in range(0, n, size):
        cols = slice(s, min(s + size, n))
        m = cols.stop - cols.start
        Pb = P if P.shape[1] == 1 else _pad(P[:, cols], size)
        tau, x = fn(_pad(xa[:, cols], size), _pad(xb[:, cols], size), Pb, h)
        taus.append(np.asarray(tau).ravel()[:m])
        xs.append(np.asarray(x)[:, :m])
    return np.concatenate(taus), np.hstack(xs)


def steps_for(duration: float, h: float) -> int:
    """Number of RK4 steps of about ``h`` in a span."""
    return max(1, math.ceil(duration / h - 1e-9))


#: RK4 steps of the launch phases of batched throws (time units; the sling whips just before
#: release) and of flights without a closed form.
LAUNCH_STEP, FLIGHT_STEP = 1e-3, 0.01

_TIMED: dict[int, tuple] = {}


def _timed_steps(ph: PhaseDefinition) -> ca.Function:
    """``(x, P, h) -> x after STEPS RK4 steps of h``, compiled once per phase."""
    if id(ph.ode) not in _TIMED:
        step = rk4_step(ph.ode, f"{ph.name}_timed")
        x, P, h = ca.SX.sym("x", ph.nx), ca.SX.sym("P", ph.ode.size1_in(1)), ca.SX.sym("h")
        xk = x
        for _ in range(STEPS):
            xk = step(xk, P, h)
        _TIMED[id(ph.ode)] = (ph.ode, compiled_function(ca.Function(f"batch_{ph.name}_timed", [x, P, h], [xk])))
    return _TIMED[id(ph.ode)][1]


def to_time(ph: PhaseDefinition, X0: np.ndarray, P: np.ndarray, durations: np.ndarray, h: float) -> np.ndarray:
    """Integrate every column of ``X0`` over its own duration (RK4, the same number of steps
    for every column, each of at most about ``h``); returns the end states (nx x N)."""
    durations = np.asarray(durations, float).ravel()
    N = X0.shape[1]
    longest = float(np.nanmax(durations)) if durations.size else 0.0
    calls = max(1, math.ceil(steps_for(max(longest, 0.0), h) / STEPS))
    hc = np.where(np.isfinite(durations), np.maximum(durations, 0.0), 0.0) / (calls * STEPS)
    fn = mapped(_timed_steps(ph), N)
    x = np.asarray(X0, float)
    for _ in range(calls):
        x = np.asarray(fn(x, P, hc[None, :]))
    return np.where(np.isfinite(durations)[None, :], x, np.nan)


def throws(
    definition, P: np.ndarray, flight_step: float = FLIGHT_STEP, launch_step: float = LAUNCH_STEP, max_time: float = 1e4
) -> dict[str, np.ndarray]:
    """Many whole throws at once: every column of the inputs ``P`` (np x N), phase after
    phase (compiled RK4 blocks, a flight's closed form where it has one), each event located
    in its step; returns every point quantity of the definition per column (NaN where a
    throw does not complete).

    Phases that do not take place in a column keep its state; start rules (``if`` in an
    initial state) are evaluated column by column by the definition's own Functions.
    """
    P = np.asarray(P, float)
    N = P.shape[1]
    phases = definition.phases
    if len(phases) == 1 and phases[0].exact_landing is not None:  # a body whose flight has a closed form
        return _closed_form_throws(definition, P)
    starts, ends, times = [], [], []
    t = np.zeros(N)
    for k, ph in enumerate(definition.phases):
        start = mapped(ph.start, N)
        x0 = np.asarray(start(P) if k == 0 else start(ends[-1], P))
        if ph.active is not None:
            margin = np.asarray(mapped(ph.active, N)(P)).ravel()
            active = margin >= 0 if ph.active_inclusive else margin > 0
        else:
            active = np.ones(N, bool)
        h = flight_step if ph.is_flight else launch_step
        if ph.end == "time":
            duration = np.asarray(mapped(ph.end_time, N)(P)).ravel() - t
            duration = np.where(duration >= 0, duration, np.nan)
            xe = to_time(ph, x0, P, np.where(active, duration, 0.0), h)
        else:
            out = to_event(ph, x0, P, h, max_time)
            duration, xe = out["time"], out["end"]
        duration = np.where(active, duration, 0.0)
        xe = np.where(active[None, :], xe, x0)
        t = t + duration
        starts.append(x0)
        ends.append(xe)
        times.append(t.copy())
    Q = np.asarray(mapped(definition.quantities, N)(*starts, *ends, *[tk[None, :] for tk in times], P))
    done = np.all(np.isfinite(ends[-1]), axis=0) & np.isfinite(t)
    return {name: np.where(done, Q[i], np.nan) for i, name in enumerate(definition.point_quantity_names)}


#: Columns of one call of a closed-form throw.
CLOSED_BLOCK = 4096

_CLOSED: dict[int, tuple] = {}


def _closed_form_function(definition):
    """``P -> quantities`` of a throw that is one closed-form flight, compiled and mapped over
    CLOSED_BLOCK columns, with a buffer that reads and writes numpy memory directly."""
    key = id(definition)
    if key not in _CLOSED:
        ph = definition.phases[0]
        P = ca.SX.sym("P", definition.P.numel())
        x0 = ph.start(P)
        t, x1, _ = ph.exact_landing(x0, P)
        q = definition.quantities(x0, x1, t, P)
        fn = compiled_function(ca.Function(f"closed_throw_{ph.mechanism.name}", [P], [q])).map(CLOSED_BLOCK)
        buffer, run = fn.buffer()
        _CLOSED[key] = (definition, buffer, run, len(definition.point_quantity_names))
    return _CLOSED[key][1:]


def _closed_form_throws(definition, P: np.ndarray) -> dict[str, np.ndarray]:
    """:func:`throws` of a body whose flight has a closed form: one compiled call per block."""
    buffer, run, nq = _closed_form_function(definition)
    N = P.shape[1]
    columns = np.ascontiguousarray(P.T)  # C order (N x np): CasADi's column-major np x N
    out = np.empty((N, nq))
    block_in = np.empty((CLOSED_BLOCK, P.shape[0]))
    block_out = np.empty((CLOSED_BLOCK, nq))
    for b in range(0, N, CLOSED_BLOCK):
        n = min(CLOSED_BLOCK, N - b)
        if n == CLOSED_BLOCK:  # whole blocks are read and written in place
            src, dst = columns[b : b + n], out[b : b + n]
        else:
            block_in[:n], block_in[n:] = columns[b : b + n], columns[b + n - 1]
            src, dst = block_in, block_out
        buffer.set_arg(0, memoryview(src))
        buffer.set_res(0, memoryview(dst))
        run()
        if dst is block_out:
            out[b : b + n] = block_out[:n]
    done = np.all(np.isfinite(out), axis=1)
    return {name: np.where(done, out[:, i], np.nan) for i, name in enumerate(definition.point_quantity_names)}
