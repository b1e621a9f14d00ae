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

from ..codegen import compiled_function, mapped
from ..throw import PhaseDefinition
from .integrators import rk4_step

#: Columns of one compiled block (a call pads the last block).
BLOCK = 256

#: RK4 steps of one compiled call.
STEPS = 32

#: Regula-falsi iterations that locate an event inside its step.
LOCATE_ITERATIONS = 40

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
        xa, ga, gb = x, g0, g0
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
            xa = ca.if_else(first, xk, xa)
            ga, gb = ca.if_else(first, gk, ga), ca.if_else(first, g_next, gb)
            k = ca.if_else(first, s, k)
            if history is not None:  # the extremes up to (not beyond) the first crossing
                value = ph.histories[history](x_next, P)
                hmax = ca.if_else(found == 0, ca.fmax(hmax, value), hmax)
                hmin = ca.if_else(found == 0, ca.fmin(hmin, value), hmin)
            found = ca.logic_or(found, cross)
            xk, gk = x_next, g_next
        steps = ca.Function(f"batch_{ph.name}_steps", [x, P, h, g0],
                            [xk, gk, found, k, xa, ga, gb, hmax, hmin])
        after = step(x, P, h)
        partial = ca.Function(f"batch_{ph.name}_partial", [x, P, h], [after, ph.event(after, P)])
        event = ca.Function(f"batch_{ph.name}_event", [x, P], [ph.event(x, P)])
        # one column compiled to C (cached on disk by its code), mapped over a block
        fns = tuple(compiled_function(f).map(BLOCK) for f in (steps, event, partial))
        _FUNCTIONS[key] = (ph.ode, fns)
    return _FUNCTIONS[key][1]


def _pad(A: np.ndarray, n: int) -> np.ndarray:
    return A if A.shape[1] == n else np.hstack([A, np.repeat(A[:, -1:], n - A.shape[1], axis=1)])


def to_event(ph: PhaseDefinition, X0: np.ndarray, P: np.ndarray, h: float, max_time: float,
             history: str | None = None) -> dict[str, np.ndarray]:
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
    steps, event, partial = _block_functions(ph, history)
    brackets = []  # (columns, states before, event before, event after, time before): located at the end
    for b in range(0, N, BLOCK):
        cols = slice(b, min(b + BLOCK, N))
        n = cols.stop - cols.start
        x, Pb = _pad(X0[:, cols], BLOCK), (P if P.shape[1] == 1 else _pad(P[:, cols], BLOCK))
        g = np.asarray(event(x, Pb)).ravel()
        if ph.direction:  # an event that already holds at the start is not a crossing yet
            g = np.where(g * ph.direction < 0, g, -ph.direction * np.inf)
        done = np.zeros(BLOCK, bool)
        done[n:] = True
        hmax, hmin = np.full(BLOCK, -np.inf), np.full(BLOCK, np.inf)
        t = 0.0
        while not done.all() and t < max_time:
            res = [np.asarray(r) for r in steps(x, Pb, h, g[None, :])]
            x_last, g_last, found, k, xa, ga, gb = res[0], res[1].ravel(), res[2].ravel() > 0, res[3].ravel(), \
                res[4], res[5].ravel(), res[6].ravel()
            live = ~done
            hmax = np.where(live, np.maximum(hmax, res[7].ravel()), hmax)
            hmin = np.where(live, np.minimum(hmin, res[8].ravel()), hmin)
            crossed = found & live
            if crossed.any():
                idx = np.nonzero(crossed)[0]
                brackets.append((b + idx, xa[:, idx], ga[idx], gb[idx], t + k[idx] * h, idx, b))
                done[idx] = True
            x, g = x_last, g_last
            t += STEPS * h
            done |= ~np.all(np.isfinite(x), axis=0)
        if history is not None:
            out["max"][cols], out["min"][cols] = hmax[:n], hmin[:n]
    if brackets:
        idx = np.concatenate([c[0] for c in brackets])
        xa = np.hstack([c[1] for c in brackets])
        ga, gb = np.concatenate([c[2] for c in brackets]), np.concatenate([c[3] for c in brackets])
        Pi = P if P.shape[1] == 1 else P[:, idx]
        tau, xe = _locate(partial, xa, Pi, ga, gb, h, ph.direction)
        out["time"][idx] = np.concatenate([c[4] for c in brackets]) + tau
        out["end"][:, idx] = xe
        if history is not None:
            at_end = np.asarray(mapped(ph.histories[history], len(idx))(xe, Pi)).ravel()
            out["max"][idx] = np.maximum(out["max"][idx], at_end)
            out["min"][idx] = np.minimum(out["min"][idx], at_end)
    return out


def _exact_to_event(ph: PhaseDefinition, X0: np.ndarray, P: np.ndarray, max_time: float,
                    history: str | None) -> dict[str, np.ndarray]:
    """The landing of a flight that has a closed form (a point under linear drag), for every
    column in one call of its compiled landing Function (Newton on the closed form)."""
    N = X0.shape[1]
    t, end, apex = (np.asarray(a) for a in mapped(_compiled_landing(ph), N)(X0, P))
    t = t.ravel()
    t = np.where(t <= max_time, t, np.nan)
    out = {"time": t, "end": np.where(np.isfinite(t)[None, :], end, np.nan)}
    if history is not None:
        out["max"] = apex.ravel()
        out["min"] = np.minimum(X0[1], out["end"][1])
    return out


_LANDINGS: dict[int, tuple] = {}


def _compiled_landing(ph: PhaseDefinition):
    if id(ph.exact_landing) not in _LANDINGS:
        _LANDINGS[id(ph.exact_landing)] = (ph.exact_landing, compiled_function(ph.exact_landing))
    return _LANDINGS[id(ph.exact_landing)][1]


def _locate(partial, xa: np.ndarray, P: np.ndarray, ga: np.ndarray, gb: np.ndarray, h: float, d: int):
    """Regula falsi (Illinois) for the fraction of a step at which the event crosses zero."""
    n = xa.shape[1]
    a, b = np.zeros(n), np.full(n, h)
    fa, fb = ga.copy(), gb.copy()
    tau = np.full(n, h)
    for _ in range(LOCATE_ITERATIONS):
        secant = np.isfinite(fa) & np.isfinite(fb) & (fa != fb)
        denom = np.where(secant, fa - fb, 1.0)
        new = np.where(secant, a + (b - a) * np.where(secant, fa, 0.0) / denom, 0.5 * (a + b))
        new = np.clip(new, a, b)
        converged = np.abs(new - tau) <= 1e-14 * max(1.0, h)
        tau = new
        _, g = _call_partial(partial, xa, P, tau)
        before = g > 0 if d < 0 else (g < 0 if d > 0 else np.sign(g) == np.sign(fa))
        # Illinois: halve the value of the end point that stays
        fb = np.where(before, fb * 0.5, g)
        fa = np.where(before, g, fa * 0.5)
        a, b = np.where(before, tau, a), np.where(before, b, tau)
        if np.all(converged | (b - a <= 1e-14 * max(1.0, h))):
            break
    x_end, _ = _call_partial(partial, xa, P, b)
    return b, x_end


def _call_partial(partial, xa, P, tau):
    n = xa.shape[1]
    outs = [[], []]
    for s in range(0, n, BLOCK):
        cols = slice(s, min(s + BLOCK, n))
        m = cols.stop - cols.start
        Pb = P if P.shape[1] == 1 else _pad(P[:, cols], BLOCK)
        x, g = partial(_pad(xa[:, cols], BLOCK), Pb, _pad(tau[None, cols], BLOCK))
        outs[0].append(np.asarray(x)[:, :m])
        outs[1].append(np.asarray(g).ravel()[:m])
    return np.hstack(outs[0]), np.concatenate(outs[1])


def steps_for(duration: float, h: float) -> int:
    """Number of RK4 steps of about ``h`` in a span."""
    return max(1, math.ceil(duration / h - 1e-9))
