"""The "scipy way" of simulating a throw: ``solve_ivp`` phase by phase with terminal events.

The baseline the benchmarks measure launchopt against. It simulates any
:class:`~launchopt.throw.ThrowDefinition` the way an engineer would without launchopt's
simulator: each phase's right-hand side is the phase's CasADi ``ode(x, P)`` called from
Python (the same physics, so the comparison is of the machinery, not of the equations),
integrated by ``scipy.integrate.solve_ivp`` (DOP853, rtol = atol = 1e-10 by default) with the
phase's end as a terminal event in the phase's direction. A guard is handled the way
pytrebuchet handles its release condition: while the guard fails, the event function is held
away from zero on the side it crosses from (+1 for a falling event, -1 for a rising one), so
that no crossing counts there.

The phases chain as in launchopt's ``run_phases``: the first starts at ``start(P)``, each
later one at ``start(x_end_of_previous, P)``; a phase that does not take place
(``takes_place(P)`` false) ends where it starts, at the same time; a launch phase whose
event already holds at its start (beyond zero in its direction, or on it) ends at once where
its guard holds strictly. The quantities are the definition's own ``quantities(starts...,
ends..., times..., P)``.

Run ``python benchmarks/scipy_way.py`` for the self-check: the quantities of every
benchmarked problem against launchopt's ``simulate`` (CVODES at rtol = atol = 1e-12).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

import launchopt
from launchopt.throw import PhaseDefinition, ThrowDefinition

ROOT = Path(__file__).resolve().parents[1]

#: The problems the simulation benchmark runs (and this module checks itself on).
SIMULATED = ("paper/dumbbell.yaml", "paper/vehicle_trebuchet.yaml", "peers/pytrebuchet_hcw.yaml",
             "peers/virtual_trebuchet.yaml")

#: Longest flight and longest launch phase followed (launchopt's IntegratorOptions defaults).
MAX_FLIGHT_TIME = 120.0
MAX_PHASE_TIME = 60.0

#: Spacing of the samples on which a history's extreme is taken from the dense output.
HISTORY_STEP = 1e-3


class ScipyWayError(RuntimeError):
    """A throw the scipy way could not complete (an event that never happens, a failed step)."""


@dataclass
class PhaseRun:
    """One integrated phase: start and end times and states, and solve_ivp's dense output
    (None for a phase that did not take place or ended at once)."""

    name: str
    t0: float
    t1: float
    x0: np.ndarray
    x1: np.ndarray
    dense: object | None = None

    def states(self, times: np.ndarray) -> np.ndarray:
        """States at ``times`` inside the phase, shape (len(times), nx)."""
        if self.dense is None:
            return np.repeat(self.x1[None, :], len(times), axis=0)
        return np.asarray(self.dense(times)).T


@dataclass
class ScipyThrow:
    """A throw simulated the scipy way: its point quantities, its phases, and how many
    right-hand-side calls it took."""

    quantities: dict[str, float]
    phases: list[PhaseRun]
    nfev: int = 0
    events: dict[str, float] = field(default_factory=dict)

    def history(self, definition: ThrowDefinition, P: np.ndarray, name: str, phases: tuple[str, ...] | None = None,
                step: float = HISTORY_STEP) -> tuple[np.ndarray, np.ndarray]:
        """Times and values of the history ``name`` (a force or height Function of the phases)
        over the named phases (default: every phase that defines it), sampled every ``step``
        on the dense output, each phase's start and end included."""
        times, values = [], []
        for ph, run in zip(definition.phases, self.phases):
            if name not in ph.histories or (phases is not None and ph.name not in phases):
                continue
            n = max(2, math.ceil((run.t1 - run.t0) / step) + 1)
            t = np.linspace(run.t0, run.t1, n) if run.t1 > run.t0 else np.array([run.t0])
            X = run.states(t)
            fn = ph.histories[name]
            times.append(t)
            values.append(np.asarray(fn.map(len(t))(X.T, P)).ravel())
        if not times:
            raise KeyError(f"no phase {'among ' + ', '.join(phases) + ' ' if phases else ''}defines {name!r}")
        return np.concatenate(times), np.concatenate(values)


def _numbers(fn, *args) -> np.ndarray:
    return np.asarray(fn(*args)).ravel()


def _event_function(ph: PhaseDefinition, P):
    """The phase's event as a solve_ivp event: terminal, in the phase's direction, held away
    from zero on the side it crosses from while the guard fails (pytrebuchet's way)."""
    event, guard = ph.event, ph.guard
    hold = -1.0 if ph.direction > 0 else 1.0

    def g(t, x):
        if guard is not None and np.any(_numbers(guard, x, P) < 0):
            return hold
        return float(event(x, P))

    g.terminal = True
    g.direction = ph.direction
    return g


def _integrate(ph: PhaseDefinition, P, x0: np.ndarray, t0: float, t1: float, rtol: float, atol: float,
               events=None):
    ode = ph.ode
    sol = solve_ivp(lambda t, x: _numbers(ode, x, P), (t0, t1), x0, method="DOP853", rtol=rtol, atol=atol,
                    events=events, dense_output=True)
    if sol.status < 0:
        raise ScipyWayError(f"phase {ph.name!r}: {sol.message}")
    return sol


def simulate(definition: ThrowDefinition, P, rtol: float = 1e-10, atol: float | None = None) -> ScipyThrow:
    """Simulate a throw of ``definition`` at the inputs ``P`` with solve_ivp (DOP853).

    Parameters
    ----------
    definition
        The throw's phases.
    P
        Its input vector (``problem.input_values(design)``).
    rtol, atol
        solve_ivp's tolerances (atol defaults to rtol).

    Returns
    -------
    ScipyThrow
        The point quantities (``definition.point_quantity_names``), the phases with their
        dense output, and the number of right-hand-side calls.

    Raises
    ------
    ScipyWayError
        When an event does not happen within the time limit or an integration fails.
    """
    P = np.asarray(P, dtype=float).ravel()
    atol = rtol if atol is None else atol
    runs: list[PhaseRun] = []
    t, x_prev, nfev = 0.0, None, 0
    for k, ph in enumerate(definition.phases):
        x = _numbers(ph.start, P) if k == 0 else _numbers(ph.start, x_prev, P)
        if not ph.takes_place(P):
            run = PhaseRun(ph.name, t, t, x, x)
        elif ph.end == "time":
            T = float(ph.end_time(P))
            sol = _integrate(ph, P, x, t, T, rtol, atol)
            nfev += sol.nfev
            run = PhaseRun(ph.name, t, T, x, sol.y[:, -1].copy(), sol.sol)
        else:
            g0 = float(ph.event(x, P))
            d = ph.direction
            strict = ph.guard is None or bool(np.all(_numbers(ph.guard, x, P) > 0))
            if not ph.is_flight and (g0 * d > 0 or g0 == 0) and strict:  # the event holds already
                run = PhaseRun(ph.name, t, t, x, x)
            else:
                limit = MAX_FLIGHT_TIME if ph.is_flight else MAX_PHASE_TIME
                sol = _integrate(ph, P, x, t, t + limit, rtol, atol, _event_function(ph, P))
                nfev += sol.nfev
                if not sol.t_events[0].size:
                    raise ScipyWayError(f"the {ph.event_name} event of phase {ph.name!r} does not happen "
                                        f"within {limit:g} time units")
                run = PhaseRun(ph.name, t, float(sol.t_events[0][0]), x, sol.y_events[0][0].copy(), sol.sol)
        runs.append(run)
        t, x_prev = run.t1, run.x1
    starts = [r.x0 for r in runs]
    ends = [r.x1 for r in runs]
    times = [r.t1 for r in runs]
    values = _numbers(definition.quantities, *starts, *ends, *times, P)
    return ScipyThrow(dict(zip(definition.point_quantity_names, map(float, values))), runs, nfev,
                      {ph.event_name: r.t1 for ph, r in zip(definition.phases, runs)})


def simulate_problem(problem: launchopt.Problem, design: dict | None = None, rtol: float = 1e-10) -> ScipyThrow:
    """:func:`simulate` of a problem file's throw (at the design variables' values ``design``,
    else at their guesses)."""
    return simulate(problem.definition(), problem.input_values(design), rtol)


def deviation(mine: dict[str, float], theirs: dict[str, float]) -> tuple[float, str]:
    """Largest ``|a - b| / max(1, |b|)`` over the quantities both have, and its quantity."""
    worst, where = 0.0, ""
    for name, b in theirs.items():
        if name not in mine or not math.isfinite(b):
            continue
        d = abs(mine[name] - b) / max(1.0, abs(b))
        if d >= worst:
            worst, where = d, name
    return worst, where


def self_check(paths=SIMULATED, rtol: float = 1e-10, out=sys.stdout) -> float:
    """Print the agreement of the scipy way with launchopt's simulate on each problem; returns
    the worst deviation (relative to max(1, |value|))."""
    worst = 0.0
    for rel in paths:
        problem = launchopt.load(ROOT / "problems" / rel)
        theirs = problem.simulate(histories=False).values
        mine = simulate_problem(problem, rtol=rtol).quantities
        d, where = deviation(mine, theirs)
        worst = max(worst, d)
        print(f"scipy way vs launchopt simulate, {rel:32s} range {mine['range']:.10g} vs {theirs['range']:.10g}; "
              f"worst deviation {d:.1e} ({where})", file=out)
    return worst


if __name__ == "__main__":
    worst = self_check()
    print(f"worst deviation {worst:.1e}: {'agrees (<= 1e-7)' if worst <= 1e-7 else 'DOES NOT AGREE'}")
    sys.exit(0 if worst <= 1e-7 else 1)
