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

import contextlib
import re
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from .. import interrupts
from ..codegen import hot, numeric
from ..errors import InvalidThrow, SimulationError

METHODS = ("cvodes", "rk")

#: Most output samples of one integration call (a guard against absurd durations or steps).
MAX_SAMPLES = 200_000

#: Largest step budget of one phase (``IntegratorOptions.max_steps``).
MAX_STEPS = 100_000_000

#: Longest flight (and longest launch phase) the simulation will follow, in time units.
MAX_FLIGHT_TIME = 10_000.0

#: A phase's step budget over the most steps one output interval may take (see :meth:`Propagator.budget`).
INTERVAL_SHARE = 100

#: Spectral radius of the ODE's Jacobian (1 / time unit) above which a phase starts with BDF.
STIFF_RATE = 1e3

#: A CVODES advance shorter than NUDGE_SPAN output spacings (an event's Newton correction,
#: often 1e-11 s) is first tried as one RK4 step, kept when two half steps agree with it to
#: NUDGE_SHARE of CVODES's own tolerance: no integrator restart for it.
NUDGE_SPAN, NUDGE_SHARE = 1e-3, 1e-2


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
    max_steps
        Most integrator steps one phase of a throw may take (CVODES steps, or RK4 steps),
        and ``max_steps / 100`` within one output interval: a throw whose rates are too high
        for the tolerances fails promptly instead of running for minutes (the shipped throws
        need at most a few thousand steps a phase).
    """

    method: Literal["cvodes", "rk"] = "cvodes"
    rtol: float = 1e-12
    atol: float = 1e-12
    step: float = 1e-3
    output_step: float = 0.01
    max_flight_time: float = 120.0
    max_phase_time: float = 60.0
    max_steps: int = 1_000_000

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"unknown integrator {self.method!r}; expected one of {METHODS}")
        if not (isinstance(self.max_steps, int) and INTERVAL_SHARE <= self.max_steps <= MAX_STEPS):
            raise ValueError(f"max_steps must be an integer from {INTERVAL_SHARE} to {MAX_STEPS}")
        values = (self.step, self.output_step, self.rtol, self.atol, self.max_flight_time, self.max_phase_time)
        if not all(np.isfinite(v) and v > 0 for v in values):
            raise ValueError("integrator steps, tolerances and time limits must be positive and finite")
        if self.max_flight_time > MAX_FLIGHT_TIME or self.max_phase_time > MAX_FLIGHT_TIME:
            raise ValueError(f"max_flight_time and max_phase_time must be at most {MAX_FLIGHT_TIME:g}")

    @property
    def interval_steps(self) -> int:
        """Most CVODES steps within one output interval under the step budget."""
        return self.max_steps // INTERVAL_SHARE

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


class TooManySteps(SimulationError):
    """A phase that needs more integrator steps than ``IntegratorOptions.max_steps`` allows
    (``phase``: set by the simulation, which knows it)."""

    def __init__(self, what: str, options: IntegratorOptions, phase: str | None = None):
        self.what, self.options, self.phase = what, options, phase
        super().__init__(self._text())

    def _text(self) -> str:
        o = self.options
        where = f"the integration of phase {self.phase!r}" if self.phase else "the integration"
        return (f"{where} {self.what}: the rates are too high for rtol {o.rtol:g} and atol {o.atol:g}; "
                "loosen rtol/atol or check the parameters (solver.max_steps raises the limit)")

    def in_phase(self, phase: str) -> TooManySteps:
        """The same error, naming its phase."""
        return TooManySteps(self.what, self.options, phase)


def _interrupted(err: RuntimeError) -> None:
    """Re-raise an interrupt that CasADi turned into an integrator failure (Ctrl-C while it ran)."""
    interrupts.check()
    if "KeyboardInterrupt" in str(err):
        raise KeyboardInterrupt from None


class Propagator:
    """Integrates one ODE Function ``f(x, P)`` with one method and its options."""

    def __init__(self, f: ca.Function, options: IntegratorOptions):
        self.options = options
        self.f = f
        x, P = ca.SX.sym("x", f.size1_in(0)), ca.SX.sym("P", f.size1_in(1))
        self._x = x
        self._cvodes: dict[tuple[int, bool, int | None], ca.Function] = {}
        self._dae = _dae(f)
        self._dae_used: ca.Function | None = None  # the DAE Function of the integrators built
        self._steps: int | None = None  # steps under the current budget (None: no budget)
        self._jacobian = ca.Function("ode_jacobian", [x, P], [ca.jacobian(f(x, P), x)])
        if options.method == "rk":
            self._rk4 = rk4_step(f, "propagator")
            self._rk_grids: dict[int, ca.Function] = {}
        self._nudge: ca.Function | None = None

    def stiff(self, x, P) -> bool:
        """Whether the ODE is stiff at ``x`` (spectral radius of its Jacobian above STIFF_RATE)."""
        J = numeric(self._jacobian).values(x, P)[0]  # column-major: J transposed, the same eigenvalues
        J = J.reshape(self.f.size1_in(0), -1)
        if not np.all(np.isfinite(J)):
            return False
        return float(np.max(np.abs(np.linalg.eigvals(J)))) > STIFF_RATE

    def _cvodes_grid(self, n: int, stiff: bool, cap: int | None = None) -> ca.Function:
        dae = hot(self._dae, jacobian=True)  # compiled once hot: CVODES's steps in C
        if dae is not self._dae_used:
            self._cvodes.clear()
            self._dae_used = dae
        key = (n, stiff, cap)
        if key not in self._cvodes:
            opts = dict(abstol=self.options.atol, reltol=self.options.rtol, disable_internal_warnings=True,
                        show_eval_warnings=False)
            if stiff:  # BDF with Newton iterations
                opts.update(max_num_steps=1_000_000)
            else:
                opts.update(max_num_steps=20_000, linear_multistep_method="adams",
                            nonlinear_solver_iteration="functional")
            if cap is not None:
                opts.update(max_num_steps=cap)
            grid = np.linspace(0.0, 1.0, n + 1)[1:]
            self._cvodes[key] = ca.integrator(f"cvodes_{n}", "cvodes", dae, 0.0, grid, opts)
        return self._cvodes[key]

    @contextlib.contextmanager
    def budget(self) -> Iterator[None]:
        """Count the integrator's steps within this block (one phase of one throw) against
        ``options.max_steps``; :class:`TooManySteps` when they exceed it.

        Under a budget, each CVODES call of n output intervals may take at most
        ``remaining / n`` steps per interval (and never more than ``options.interval_steps``),
        so that no call can run far past the budget; a call that needs more is integrated
        again in shorter chunks. The limit changes no result of a call that stays within it.
        Outside a budget (the optimizer's own scans) nothing is counted.
        """
        outer = self._steps
        self._steps = 0
        try:
            yield
        finally:
            self._steps = outer

    def _over(self, what: str) -> TooManySteps:
        return TooManySteps(what, self.options)

    def _run_cvodes(self, n: int, x0, params, stiff: bool) -> np.ndarray:
        """Adams/functional unless told the ODE is stiff; BDF/Newton when Adams fails."""
        if self._steps is None:
            out = self._attempts(n, x0, params, stiff, None)
            if out is None:
                raise SimulationError("CVODES failed (CV_TOO_MUCH_WORK); check the parameters, or loosen rtol/atol")
            return out
        return self._budgeted(n, np.asarray(x0, dtype=float), np.asarray(params, dtype=float), stiff)

    def _budgeted(self, n: int, x0: np.ndarray, params: np.ndarray, stiff: bool) -> np.ndarray:
        limit, most = self.options.max_steps, self.options.interval_steps
        remaining = limit - self._steps
        if remaining <= 0:
            raise self._over(f"needs more than {limit} steps")
        cap = min(most, 1 << (max(1, remaining // n).bit_length() - 1))  # a power of two: few integrators
        out = self._attempts(n, x0, params, stiff, cap)
        if out is not None:
            return out
        if cap >= most:
            raise self._over(f"needs more than {most} steps within one output interval")
        if n == 1:
            raise self._over(f"needs more than {limit} steps")
        # shorter calls, each with more steps per interval
        m = max(1, min(n // 2, (limit - self._steps) // most))
        pieces, done, x, chunk = [], 0, x0, params.copy()
        while done < n:
            k = min(m, n - done)
            chunk[-1] = params[-1] * k / n
            pieces.append(np.asarray(self._budgeted(k, x, chunk, stiff)))
            x = pieces[-1][:, -1]
            done += k
        return np.hstack(pieces)

    def _attempts(self, n: int, x0, params, stiff: bool, cap: int | None) -> np.ndarray | None:
        """Adams (unless stiff), then BDF; None when BDF too runs out of steps (CV_TOO_MUCH_WORK).
        Under a budget, the steps of a call that succeeds are counted, and ``cap`` for one that fails."""
        for bdf in ((True,) if stiff else (False, True)):
            F = self._cvodes_grid(n, bdf, cap)
            interrupts.check()  # one that CasADi swallowed elsewhere (in IPOPT, say) stops here
            try:
                with interrupts.noted():
                    out = numeric(F).named(x0=x0, p=params)["xf"].reshape(n, -1).T  # (nx, n)
            except RuntimeError as err:
                _interrupted(err)
                if cap is not None:
                    self._steps += cap
                if not bdf:
                    continue
                found = re.search(r'CVode returned "(\w+)"', str(err))
                reason = found.group(1) if found else str(err).strip().splitlines()[-1]
                if reason == "CV_TOO_MUCH_WORK":
                    return None
                raise SimulationError(f"CVODES failed ({reason}); check the parameters, or loosen rtol/atol") \
                    from None
            if cap is not None:
                self._steps += int(numeric(F).stats()["nsteps"])
                if self._steps > self.options.max_steps:
                    raise self._over(f"needs more than {self.options.max_steps} steps")
            return out
        return None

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
            if self._steps is not None:
                self._steps += n
                if self._steps > self.options.max_steps:
                    raise self._over(f"needs more than {self.options.max_steps} steps")
            out = self._rk_grid(n)(x0, P, duration / n)
        return np.vstack([x0, np.asarray(out).T])

    def advance(self, x0, P, dt: float, stiff: bool = False) -> np.ndarray:
        """The state after a time ``dt``, which may be negative (for ``rk``: steps of at most
        ``step``)."""
        if dt == 0.0:
            return np.asarray(x0, dtype=float).ravel()
        if self.options.method == "cvodes" and abs(dt) <= NUDGE_SPAN * self.options.output_step:
            x = self._nudged(x0, P, dt)
            if x is not None:
                return x
        n = 1 if self.options.method == "cvodes" else None
        return self.grid(x0, P, dt, n, stiff)[-1]

    def _nudged(self, x0, P, dt: float) -> np.ndarray | None:
        """The state after a short ``dt`` by one RK4 step, when two half steps agree with it
        to NUDGE_SHARE of the tolerances (else None: CVODES integrates it)."""
        if self._nudge is None:
            step = rk4_step(self.f, "nudge")
            x, P_, h = self._x, ca.SX.sym("P", self.f.size1_in(1)), ca.SX.sym("h")
            whole = step(x, P_, h)
            halves = step(step(x, P_, h / 2), P_, h / 2)
            self._nudge = ca.Function("nudge", [x, P_, h], [halves, halves - whole])
        x, gap = numeric(self._nudge).values(x0, P, dt)
        tol = NUDGE_SHARE * (self.options.atol + self.options.rtol * np.abs(x))
        return x if np.all(np.isfinite(x)) and np.all(np.abs(gap) <= tol) else None

    def rate(self, x, P) -> np.ndarray:
        """The right-hand side f(x, P)."""
        return numeric(self.f).values(x, P)[0]


_DAES: dict[int, tuple[ca.Function, ca.Function]] = {}


def _dae(f: ca.Function) -> ca.Function:
    """The DAE Function CVODES integrates for the ODE ``f``, on normalized time:
    ``(t, x, z, p = [P; T], u) -> (ode = T f(x, P), alg, quad, zero)``, one per ODE (the
    propagators of all tolerances share it, and so its compiled version)."""
    if id(f) not in _DAES:
        x, P, T = ca.SX.sym("x", f.size1_in(0)), ca.SX.sym("P", f.size1_in(1)), ca.SX.sym("T")
        t, none = ca.SX.sym("t"), ca.SX(0, 1)
        dae = ca.Function(f"{f.name()}_dae", [t, x, none, ca.vertcat(P, T), none], [T * f(x, P), none, none, none],
                          ["t", "x", "z", "p", "u"], ["ode", "alg", "quad", "zero"])
        _DAES[id(f)] = (f, dae)  # the ODE is kept: its id stays its own
    return _DAES[id(f)][1]


_PROPAGATORS: dict[tuple[int, IntegratorOptions], tuple[ca.Function, Propagator]] = {}


def propagator(f: ca.Function, options: IntegratorOptions) -> Propagator:
    """The propagator of an ODE Function for these options, built once per process."""
    key = (id(f), options)
    if key not in _PROPAGATORS:
        _PROPAGATORS[key] = (f, Propagator(f, options))  # the Function is kept: its id stays its own
    return _PROPAGATORS[key][1]
