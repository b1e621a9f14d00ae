"""Numerical propagation of a mechanism's ODE: CVODES or a fixed-step RK4 in CasADi.

A :class:`Propagator` integrates ``x' = f(x, p, c)`` on a uniform output grid and advances a
state by an arbitrary time (used to locate landings). Both methods share that interface, so
the simulation never knows which one runs.

CVODES runs on normalized time s in [0, 1] with the duration as a parameter,
``dx/ds = T f(x, p, c)``, so that one integrator object serves every duration. Adams with
functional iteration is the default: the throws are not stiff, and it is faster and more
accurate than BDF/Newton there (DESIGN.md sec. 5).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from .errors import InvalidThrow, SimulationError
from .mechanics import Mechanism

METHODS = ("cvodes", "rk")

#: Most output samples of one integration call (a guard against absurd durations or steps).
MAX_SAMPLES = 200_000

#: Longest flight the simulation will follow, in time units.
MAX_FLIGHT_TIME = 10_000.0


@dataclass(frozen=True)
class IntegratorOptions:
    """How to integrate.

    Attributes
    ----------
    method
        ``cvodes`` (variable step, error-controlled) or ``rk`` (classical RK4, fixed step).
    rtol, atol
        CVODES tolerances (default 1e-12: as fast as 1e-10 on these throws, and landings
        good to about 1e-11).
    step
        RK4 step (time units); RK results are reported at every step.
    output_step
        Spacing of the reported CVODES grid (landing is located exactly regardless).
    max_flight_time
        Give up on a landing after this long in flight.
    """

    method: Literal["cvodes", "rk"] = "cvodes"
    rtol: float = 1e-12
    atol: float = 1e-12
    step: float = 1e-3
    output_step: float = 0.01
    max_flight_time: float = 120.0

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"unknown integrator {self.method!r}; expected one of {METHODS}")
        values = (self.step, self.output_step, self.rtol, self.atol, self.max_flight_time)
        if not all(np.isfinite(v) and v > 0 for v in values):
            raise ValueError("integrator steps, tolerances and max_flight_time must be positive and finite")
        if self.max_flight_time > MAX_FLIGHT_TIME:
            raise ValueError(f"max_flight_time must be at most {MAX_FLIGHT_TIME:g}")


class Propagator:
    """Integrates one mechanism's ODE under one drag law with one method."""

    def __init__(self, mechanism: Mechanism, law: str, options: IntegratorOptions):
        self.options = options
        self.f = mechanism.ode(law)
        x, p, c = (ca.SX.sym(n, self.f.size1_in(i)) for i, n in enumerate(("x", "p", "c")))
        T = ca.SX.sym("T")
        self._x, self._params = x, ca.vertcat(p, c, T)
        self._scaled = T * self.f(x, p, c)
        self._cvodes: dict[tuple[int, bool], ca.Function] = {}
        if options.method == "rk":
            h = T
            k1 = self.f(x, p, c)
            k2 = self.f(x + h / 2 * k1, p, c)
            k3 = self.f(x + h / 2 * k2, p, c)
            k4 = self.f(x + h * k3, p, c)
            self._rk4 = ca.Function("rk4_step", [x, p, c, T], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
            self._rk_grids: dict[int, ca.Function] = {}

    def _cvodes_grid(self, n: int, stiff: bool) -> ca.Function:
        if (n, stiff) not in self._cvodes:
            opts = dict(abstol=self.options.atol, reltol=self.options.rtol, disable_internal_warnings=True,
                        show_eval_warnings=False)
            if stiff:  # BDF with Newton iterations: large drag coefficients make the flight stiff
                opts.update(max_num_steps=1_000_000)
            else:
                opts.update(max_num_steps=20_000, linear_multistep_method="adams", nonlinear_solver_iteration="functional")
            dae = {"x": self._x, "p": self._params, "ode": self._scaled}
            grid = np.linspace(0.0, 1.0, n + 1)[1:]
            self._cvodes[n, stiff] = ca.integrator(f"cvodes_{n}", "cvodes", dae, 0.0, grid, opts)
        return self._cvodes[n, stiff]

    def _run_cvodes(self, n: int, x0, params, stiff: bool) -> ca.DM:
        """Adams/functional unless told the flight is stiff; BDF/Newton when Adams fails."""
        if not stiff:
            try:
                return self._cvodes_grid(n, False)(x0=x0, p=params)["xf"]
            except RuntimeError:
                pass
        try:
            return self._cvodes_grid(n, True)(x0=x0, p=params)["xf"]
        except RuntimeError as err:
            found = re.search(r'CVode returned "(\w+)"', str(err))
            reason = found.group(1) if found else str(err).strip().splitlines()[-1]
            raise SimulationError(f"CVODES failed ({reason}); check the parameters, or loosen rtol/atol") from None

    def _rk_grid(self, n: int) -> ca.Function:
        if n not in self._rk_grids:
            self._rk_grids[n] = self._rk4.mapaccum(n)
        return self._rk_grids[n]

    def samples(self, duration: float) -> int:
        """Number of output intervals for a span of this duration (at least 1)."""
        spacing = self.options.step if self.options.method == "rk" else self.options.output_step
        n = abs(duration) / spacing
        if not n <= MAX_SAMPLES:
            raise InvalidThrow(
                f"a span of {duration:.6g} time units at a spacing of {spacing:.6g} needs more than "
                f"{MAX_SAMPLES} samples; shorten it or raise the integrator's step / output_step"
            )
        return max(1, int(np.ceil(n - 1e-9)))

    def grid(self, x0, p, c, duration: float, n: int | None = None, stiff: bool = False) -> np.ndarray:
        """States at ``n + 1`` evenly spaced times over ``[0, duration]``, shape (n+1, nx).

        ``stiff`` (CVODES) starts with BDF/Newton, e.g. when drag is fast against the time
        scale of the throw; the choice never depends on earlier calls.
        """
        n = self.samples(duration) if n is None else n
        x0 = np.asarray(x0, dtype=float).ravel()
        if self.options.method == "cvodes":
            out = self._run_cvodes(n, x0, np.concatenate([p, c, [duration]]), stiff)
        else:
            out = self._rk_grid(n)(x0, p, c, duration / n)
        states = np.asarray(out).T
        return np.vstack([x0, states])

    def advance(self, x0, p, c, dt: float, stiff: bool = False) -> np.ndarray:
        """The state after a time ``dt``, which may be negative (for ``rk``: steps of at most
        ``step``)."""
        if dt == 0.0:
            return np.asarray(x0, dtype=float).ravel()
        n = 1 if self.options.method == "cvodes" else None
        return self.grid(x0, p, c, dt, n, stiff)[-1]

    def rate(self, x, p, c) -> np.ndarray:
        """The right-hand side f(x, p, c)."""
        return np.asarray(self.f(x, p, c)).ravel()


def propagator(mechanism: Mechanism, law: str, options: IntegratorOptions) -> Propagator:
    """The propagator of a mechanism for a drag law and options, built once and kept on it."""
    cache = mechanism.__dict__.setdefault("_propagators", {})
    key = (law, options)
    if key not in cache:
        cache[key] = Propagator(mechanism, law, options)
    return cache[key]
