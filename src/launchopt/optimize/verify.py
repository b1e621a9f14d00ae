"""The verification of an optimum: its throw re-simulated by tight-tolerance CVODES,
independently of the transcription, each quantity the design uses compared, and the path
constraints checked densely (their extremes refined between the output samples).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..codegen import mapped, numeric
from ..errors import InvalidThrow, SimulationError
from ..simulate import IntegratorOptions, Trajectory
from ..simulate.run import simulate
from .context import Context
from .nlp import DesignNLP, RawResult
from .spec import DesignProblem, SolverOptions

#: Options of the verification re-simulation (events are located exactly whatever the
#: output grid; 0.05 is fine enough for pictures of the flight).
VERIFY_INTEGRATOR = IntegratorOptions(method="cvodes", rtol=1e-12, atol=1e-12, output_step=0.05)

#: A constraint holds when violated by at most this, relative to max(1, |right side|).
FEASIBILITY_TOL = 1e-6


@dataclass
class Verified:
    """An optimum's re-simulation: its throw, its quantities and their deviations from the
    NLP's (the worst relative one), the objective and constraint sides recomputed from it,
    and how far it breaks its path constraints."""

    trajectory: Trajectory | None
    quantities: dict[str, float]
    deviation: dict[str, float]
    worst: float
    objective: float
    lhs: np.ndarray
    path_violation: float = 0.0
    message: str = ""
    path_gaps: np.ndarray | None = None  # how far each path constraint falls short of its bound (>= 0)
    extreme_phase: dict[int, int] = field(default_factory=dict)  # path constraint -> phase of its extreme
    interior: dict[int, bool] = field(default_factory=dict)  # ... and whether it lies inside the phase


def verify(ctx: Context, nlp: DesignNLP, run: RawResult, histories: bool = True,
            options: SolverOptions | None = None) -> Verified:
    """The run's design re-simulated (see the module docstring), kept as the solve's last
    verification (a time-out reports it); ``histories``: keep the throw's histories."""
    verified = _resimulate(ctx, nlp, run, histories)
    ctx.verified = (nlp, run, verified, options or nlp.options)
    return verified


def _resimulate(ctx: Context, nlp: DesignNLP, run: RawResult, histories: bool = True) -> Verified:
    problem = ctx.problem
    design = problem.design
    P = problem.inputs(run.z)
    try:  # the NLP's flight time only sizes the first window: the landing is found independently
        traj = simulate(
            problem.definition,
            VERIFY_INTEGRATOR,
            flight_time=run.flight_time,
            histories=histories,
            inputs=P,
            refine_extremes=bool(design.path_constraints),
        )
    except (SimulationError, InvalidThrow, ValueError) as err:
        return Verified(
            None, {}, {}, math.inf, math.nan, np.full(nlp.n_user, np.nan), message=f"re-simulation failed: {err}"
        )
    q = dict(traj.values)
    used = set(design.quantities_used(nlp.quantity_names)) | {"range", "flight_time"}
    deviation = {k: abs(run.quantities[k] - q[k]) for k in nlp.quantity_names if k in used}
    worst = max((d / max(1.0, abs(q[k])) for k, d in deviation.items()), default=0.0)
    qv = np.array([q[k] for k in nlp.quantity_names])
    f, g = numeric(nlp.criteria).values(qv, run.z, ctx.setting.theta)
    path_violation = 0.0
    gaps = np.zeros(len(design.path_constraints))
    phases, interior = {}, {}
    if design.path_constraints:
        bounds = numeric(nlp.path_bounds).values(qv, run.z, ctx.setting.theta)[0]
        for i, con in enumerate(design.path_constraints):
            extreme, magnitude, phases[i], interior[i] = _phase_extreme(problem, traj, P, con)
            q[f"{con.quantity} over {'/'.join(con.phases)}"] = extreme
            gap = extreme - bounds[i] if con.op == ">=" else bounds[i] - extreme
            gaps[i] = max(0.0, -gap) if math.isfinite(gap) else math.inf
            # relative to the history's own size (a tension of a thousand newtons, a height)
            path_violation = max(path_violation, -gap / max(1.0, abs(bounds[i]), magnitude))
    return Verified(
        traj,
        q,
        deviation,
        worst,
        float(f[0]),
        g,
        path_violation,
        path_gaps=gaps,
        extreme_phase=phases,
        interior=interior,
    )


def history_samples(definition, con, states: dict, P):
    """(phase, its states, the path constraint's history on them, the sample of its extreme)
    for every phase the constraint ``con`` covers that ``states`` (phase -> sampled states,
    one row per sample) holds with two samples or more."""
    sign = -1.0 if con.op == ">=" else 1.0
    for k, ph in enumerate(definition.phases):
        X = states.get(k)
        if ph.name not in con.phases or con.history not in ph.histories or X is None or X.shape[0] < 2:
            continue
        values = np.asarray(mapped(ph.histories[con.history], X.shape[0])(X.T, P)).ravel()
        yield k, X, values, int(np.argmax(sign * values))


def _phase_extreme(problem: DesignProblem, traj: Trajectory, P, con) -> tuple[float, float, int | None, bool]:
    """The extreme a path constraint bounds over its phases, refined between the samples; the
    largest magnitude of the history there (its scale); the phase of the extreme and whether
    it lies inside that phase (not at its first or last sample)."""
    from ..simulate.run import _refined_extreme, propagator

    definition = problem.definition
    sign = -1.0 if con.op == ">=" else 1.0
    found, magnitude = [], 0.0
    states = {k: np.hstack([phase.q, phase.qdot]) for k, phase in enumerate(traj.phases)}
    for k, X, values, at in history_samples(definition, con, states, P):
        ph = definition.phases[k]
        magnitude = max(magnitude, float(np.max(np.abs(values))))
        prop = propagator(ph.ode, VERIFY_INTEGRATOR)
        extreme = _refined_extreme(prop, ph.histories[con.history], P, traj.phases[k].t, X, values, sign,
                                   prop.stiff(X[0], P))
        found.append((sign * extreme, extreme, k, 0 < at < len(values) - 1))
    if not found:
        return math.nan, magnitude, None, False
    _, extreme, k, inside = max(found)
    return extreme, magnitude, k, inside
