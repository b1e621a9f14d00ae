"""Numerical propagation of a phase's ODE ``x' = f(x, P)``: CVODES or a fixed-step RK4.

A :class:`Propagator` integrates on a uniform output grid and advances a state by an
arbitrary (also negative) time, which is what event location needs. Both methods share that
interface, so the simulation never knows which one runs.

CVODES runs on normalized time s in [0, 1] with the duration as a parameter,
``dx/ds = T f(x, P)``, so that one integrator object serves every duration. Adams with
functional iteration is the default: the throws are not stiff, and it is faster and more
accurate than BDF/Newton there; a phase whose Jacobian is stiff at its start (strong drag,
say) starts with BDF/Newton, and Adams falls back to it when it fails.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from ..errors import InvalidThrow, SimulationError

METHODS = ("cvodes", "rk")

#: Most output samples of one integration call (a guard against absurd durations or steps).
MAX_SAMPLES = 200_000

#: Longest flight (and longest launch phase) the simulation will follow, in time units.
MAX_FLIGHT_TIME = 10_000.0

#: Spectral radius of the ODE's Jacobian (1 / time unit) above which a phase starts with BDF.
STIFF_RATE = 1e3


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
        Spacing of the reported CVODES grid (events are located exactly regardless); launch
        phases are reported at least every 1e-3 time units (the sling whips before release).
    max_flight_time
        Give up on a landing after this long in flight.
    max_phase_time
        Give up on an event that ends a launch phase (lift-off, release) after this long.
    """

    method: Literal["cvodes", "rk"] = "cvodes"
    rtol: float = 1e-12
    atol: float = 1e-12
    step: float = 1e-3
    output_step: float = 0.01
    max_flight_time: float = 120.0
    max_phase_time: float = 60.0

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"unknown integrator {self.method!r}; expected one of {METHODS}")
        values = (self.step, self.output_step, self.rtol, self.atol, self.max_flight_time, self.max_phase_time)
        if not all(np.isfinite(v) and v > 0 for v in values):
            raise ValueError("integrator steps, tolerances and time limits must be positive and finite")
        if self.max_flight_time > MAX_FLIGHT_TIME or self.max_phase_time > MAX_FLIGHT_TIME:
            raise ValueError(f"max_flight_time and max_phase_time must be at most {MAX_FLIGHT_TIME:g}")

    @property
    def launch_step(self) -> float:
        """Output spacing of launch phases (the sling whips just before release)."""
        return min(self.output_step, 1e-3) if self.method == "cvodes" else self.step


def rk4_step(f: ca.Function, name: str, inline: bool = True) -> ca.Function:
    """One classical RK4 step ``x(h) = step(x, P, h)`` of ``x' = f(x, P)``: in SX with the
    ODE inlined, or (``inline=False``) in MX calling ``f``, so that the derivatives of a
    large ODE are generated once, not for each of the four stages."""
    sym = ca.SX.sym if inline else ca.MX.sym
    x = sym("x", f.size1_in(0))
    P = sym("P", f.size1_in(1))
    h = sym("h")
    k1 = f(x, P)
    k2 = f(x + h / 2 * k1, P)
    k3 = f(x + h / 2 * k2, P)
    k4 = f(x + h * k3, P)
    return ca.Function(f"{name}_rk4", [x, P, h], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


class Propagator:
    """Integrates one ODE Function ``f(x, P)`` with one method and its options."""

    def __init__(self, f: ca.Function, options: IntegratorOptions):
        self.options = options
        self.f = f
        x, P = ca.SX.sym("x", f.size1_in(0)), ca.SX.sym("P", f.size1_in(1))
        T = ca.SX.sym("T")
        self._x, self._params = x, ca.vertcat(P, T)
        self._scaled = T * f(x, P)
        self._cvodes: dict[tuple[int, bool], ca.Function] = {}
        self._jacobian = ca.Function("ode_jacobian", [x, P], [ca.jacobian(f(x, P), x)])
        if options.method == "rk":
            self._rk4 = rk4_step(f, "propagator")
            self._rk_grids: dict[int, ca.Function] = {}

    def stiff(self, x, P) -> bool:
        """Whether the ODE is stiff at ``x`` (spectral radius of its Jacobian above STIFF_RATE)."""
        J = np.asarray(self._jacobian(x, P))
        if not np.all(np.isfinite(J)):
            return False
        return float(np.max(np.abs(np.linalg.eigvals(J)))) > STIFF_RATE

    def _cvodes_grid(self, n: int, stiff: bool) -> ca.Function:
        if (n, stiff) not in self._cvodes:
            opts = dict(abstol=self.options.atol, reltol=self.options.rtol, disable_internal_warnings=True,
                        show_eval_warnings=False)
            if stiff:  # BDF with Newton iterations
                opts.update(max_num_steps=1_000_000)
            else:
                opts.update(max_num_steps=20_000, linear_multistep_method="adams",
                            nonlinear_solver_iteration="functional")
            dae = {"x": self._x, "p": self._params, "ode": self._scaled}
            grid = np.linspace(0.0, 1.0, n + 1)[1:]
            self._cvodes[n, stiff] = ca.integrator(f"cvodes_{n}", "cvodes", dae, 0.0, grid, opts)
        return self._cvodes[n, stiff]

    def _run_cvodes(self, n: int, x0, params, stiff: bool) -> ca.DM:
        """Adams/functional unless told the ODE is stiff; BDF/Newton when Adams fails."""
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

    def samples(self, duration: float, spacing: float | None = None) -> int:
        """Number of output intervals for a span of this duration (at least 1): RK4 reports every
        step; CVODES reports on a grid of ``spacing`` (default: the output step)."""
        if self.options.method == "rk" or spacing is None:
            spacing = self.options.step if self.options.method == "rk" else self.options.output_step
        n = abs(duration) / spacing
        if not n <= MAX_SAMPLES:
            raise InvalidThrow(
                f"a span of {duration:.6g} time units at a spacing of {spacing:.6g} needs more than "
                f"{MAX_SAMPLES} samples; shorten it or raise the integrator's step / output_step"
            )
        return max(1, int(np.ceil(n - 1e-9)))

    def grid(self, x0, P, duration: float, n: int | None = None, stiff: bool = False) -> np.ndarray:
        """States at ``n + 1`` evenly spaced times over ``[0, duration]``, shape (n+1, nx)."""
        n = self.samples(duration) if n is None else n
        x0 = np.asarray(x0, dtype=float).ravel()
        P = np.asarray(P, dtype=float).ravel()
        if self.options.method == "cvodes":
            out = self._run_cvodes(n, x0, np.append(P, duration), stiff)
        else:
            out = self._rk_grid(n)(x0, P, duration / n)
        return np.vstack([x0, np.asarray(out).T])

    def advance(self, x0, P, dt: float, stiff: bool = False) -> np.ndarray:
        """The state after a time ``dt``, which may be negative (for ``rk``: steps of at most
        ``step``)."""
        if dt == 0.0:
            return np.asarray(x0, dtype=float).ravel()
        n = 1 if self.options.method == "cvodes" else None
        return self.grid(x0, P, dt, n, stiff)[-1]

    def rate(self, x, P) -> np.ndarray:
        """The right-hand side f(x, P)."""
        return np.asarray(self.f(x, P)).ravel()


_PROPAGATORS: dict[tuple[int, IntegratorOptions], tuple[ca.Function, Propagator]] = {}


def propagator(f: ca.Function, options: IntegratorOptions) -> Propagator:
    """The propagator of an ODE Function for these options, built once per process."""
    key = (id(f), options)
    if key not in _PROPAGATORS:
        _PROPAGATORS[key] = (f, Propagator(f, options))  # the Function is kept: its id stays its own
    return _PROPAGATORS[key][1]
