"""Landing dispersion: how far the throw scatters when named parameters (the drag K) and design
variables (the pulses) scatter.

The listed inputs are independent normal variables about their nominal values (at the file's
optimum, solved first, or at given design values), each with a standard deviation given
absolutely or relative to the nominal value (``K=0.5``, ``J1=1%``). The spread of every
quantity is computed two ways:

* **linear propagation**: std(q)^2 = sum_k (dq/dx_k sigma_k)^2, the derivatives from the
  throw's own definition (:mod:`launchopt.simulate.sensitivity`);
* **Monte Carlo**: N sampled throws at once by the batched, compiled throws of
  :func:`launchopt.simulate.batch.throws` (a closed-form flight where the throw has one).

They agree where the spread is small (the throw is then linear over it); where they do not,
the Monte Carlo is the answer. A named parameter that other named parameters are computed
from moves them along their derivatives. ``within``: the share of samples landing within
``radius`` of the target range (of the design's ``range == target``, or the middle of its
``range >= ...`` and ``range <= ...`` window; else the nominal range); throws that do not
complete count as misses.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..messages import shorten
from ..problem import Problem
from ..sensitivities import parameter_jacobian
from ..simulate.batch import throws
from ..simulate.sensitivity import throw_sensitivity
from ..yamlfile import ProblemError, suggestion

#: Samples of the Monte Carlo by default, and at most.
DEFAULT_SAMPLES, MAX_SAMPLES = 100_000, 10_000_000

#: Quantities whose spread is reported (those the throw has).
REPORTED = ("range", "flight_time", "revolutions", "impact_speed", "spin_rate")


@dataclass(frozen=True)
class Sigma:
    """A standard deviation: ``value`` absolute, or a fraction of the nominal value when
    ``relative`` (``J1=1%`` is 0.01 relative)."""

    name: str
    value: float
    relative: bool = False

    def absolute(self, nominal: float) -> float:
        """The standard deviation about ``nominal``."""
        return self.value * abs(nominal) if self.relative else self.value


def parse_sigma(text: str) -> Sigma:
    """``NAME=VALUE`` (absolute) or ``NAME=VALUE%`` (relative to the nominal value)."""
    name, sep, value = str(text).partition("=")
    name, value = name.strip(), value.strip()
    relative = value.endswith("%")
    try:
        number = float(value[:-1] if relative else value)
    except ValueError:
        number = math.nan
    if not sep or not name or not math.isfinite(number) or number < 0:
        raise ProblemError(f"--sigma {shorten(text)!r}: expected NAME=VALUE or NAME=VALUE% with a standard deviation "
                           "VALUE >= 0, e.g. --sigma K=0.5 --sigma J1=1%")
    return Sigma(name, number / 100 if relative else number, relative)


@dataclass(frozen=True)
class Dispersion:
    """The spread of a throw's quantities.

    Attributes
    ----------
    samples
        Monte-Carlo samples.
    design
        The design variables' nominal values (the optimum, or ``--at``).
    sigmas
        Input -> its absolute standard deviation.
    nominal
        Quantities of the nominal throw.
    mean, std
        Monte-Carlo mean and standard deviation of each quantity (over the completed throws).
    linear
        Standard deviation of each quantity by linear propagation.
    target, radius, probability
        The share of samples landing within ``radius`` of ``target``.
    failed
        Samples whose throw did not complete.
    ranges
        The sampled ranges (for the picture).
    seconds
        Time of the Monte Carlo (sampling, throws, statistics).
    """

    samples: int
    design: Mapping[str, float]
    sigmas: Mapping[str, float]
    nominal: Mapping[str, float]
    mean: Mapping[str, float]
    std: Mapping[str, float]
    linear: Mapping[str, float]
    target: float
    radius: float
    probability: float
    failed: int
    seconds: float
    ranges: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    source: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``samples``, ``range`` {mean, std}, ``linear`` {range_std, ...},
        ``within`` {radius, target, probability}, and every reported quantity."""
        num = lambda v: float(v) if math.isfinite(v) else None  # noqa: E731
        return {
            "samples": self.samples,
            "design": {k: num(v) for k, v in self.design.items()},
            "source": self.source,
            "sigmas": {k: num(v) for k, v in self.sigmas.items()},
            "nominal": {k: num(v) for k, v in self.nominal.items()},
            "range": {"mean": num(self.mean["range"]), "std": num(self.std["range"])},
            "linear": {f"{q}_std": num(v) for q, v in self.linear.items()},
            "within": {"radius": num(self.radius), "target": num(self.target), "probability": num(self.probability)},
            "quantities": {q: {"mean": num(self.mean[q]), "std": num(self.std[q]), "linear_std": num(self.linear[q])}
                           for q in self.mean},
            "failed": self.failed,
            "seconds": self.seconds,
        }


def check_sigmas(problem: Problem, sigmas: Sequence[Sigma]) -> None:
    """Every ``--sigma`` names a named parameter or a design variable, once."""
    known = list(problem.variable_names) + list(problem.parameters)
    seen = set()
    for s in sigmas:
        if s.name not in known:
            raise ProblemError(f"--sigma {shorten(s.name)}: not a named parameter or design variable of "
                               f"{problem.name}{suggestion(s.name, known)}")
        if s.name in seen:
            raise ProblemError(f"--sigma {shorten(s.name)}: given twice")
        seen.add(s.name)


def _target(problem: Problem, values: Mapping[str, float], nominal_range: float) -> float:
    """The target range: of the design's ``range == E`` constraint, else the middle of its
    ``range >= A`` and ``range <= B`` window, else its one bound, else the nominal range."""
    sides: dict[str, float] = {}
    for c in problem.design.constraints if problem.design is not None else ():
        if c.lhs.text.strip() == "range" and c.op not in sides:
            try:
                sides[c.op] = float(c.rhs.evaluate(values))
            except (ValueError, ArithmeticError, KeyError):
                continue
    if "==" in sides:
        return sides["=="]
    if ">=" in sides and "<=" in sides:
        return 0.5 * (sides[">="] + sides["<="])
    return sides.get(">=", sides.get("<=", nominal_range))


def dispersion(problem: Problem, sigmas: Sequence[Sigma], design: Mapping[str, float], samples: int = DEFAULT_SAMPLES,
               radius: float = 1.0, seed: int = 0, source: str = "") -> Dispersion:
    """The dispersion of the throw of ``problem`` at the design values ``design`` (every
    design variable), for independent normal inputs ``sigmas`` (see the module docstring)."""
    check_sigmas(problem, sigmas)
    dp = problem.design_problem() if problem.design is not None else None
    definition = problem.definition()
    named = dp.named if dp is not None else tuple(n for n in problem.inputs)
    variables = dp.design.names if dp is not None else ()
    values = problem.named_values()
    P0 = problem.input_values(dict(design))
    inputs = definition.inputs
    directions, stds = [], {}
    for s in sigmas:
        direction = np.zeros(len(inputs))
        if s.name in variables:
            nominal = float(design[s.name])
            direction[inputs.index(s.name)] = 1.0
        elif s.name in problem.parameters:
            nominal = float(values[s.name])
            chain = parameter_jacobian(problem, [s.name], named)[:, 0]
            direction[: len(named)] = chain
            if not np.any(chain):
                raise ProblemError(f"--sigma {s.name}: the named parameter does not change the throw")
        else:
            check_sigmas(problem, [s])
        stds[s.name] = s.absolute(nominal)
        directions.append(direction * stds[s.name])
    A = np.array(directions).T  # inputs x sigmas: one standard deviation of each
    sens = throw_sensitivity(definition, P0)
    spin = bool(problem.model.spin)
    reported = [q for q in REPORTED if q in sens.names and (q not in ("revolutions", "spin_rate") or spin)]
    nominal_q = {q: float(sens.values[sens.names.index(q)]) for q in reported}
    linear = {q: float(np.linalg.norm(sens.jacobian[sens.names.index(q)] @ A)) for q in reported}
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    P = P0[:, None] + A @ rng.standard_normal((A.shape[1], samples))
    Q = throws(definition, P)
    ok = np.isfinite(Q["range"])
    mean = {q: float(np.mean(Q[q][ok])) if ok.any() else math.nan for q in reported}
    std = {q: float(np.std(Q[q][ok], ddof=1)) if ok.sum() > 1 else math.nan for q in reported}
    target = _target(problem, {**values, **design}, nominal_q["range"])
    within = float(np.mean(np.abs(np.where(ok, Q["range"], np.inf) - target) <= radius))
    seconds = time.perf_counter() - t0
    return Dispersion(samples, dict(design), stds, nominal_q, mean, std, linear, target, radius, within,
                      int((~ok).sum()), seconds, Q["range"], source)


def dispersion_text(problem: Problem, d: Dispersion) -> str:
    """The dispersion as ``launchopt dispersion`` prints it."""
    design = ", ".join(f"{k} = {v:.8g}" for k, v in d.design.items())
    sigmas = ", ".join(f"{k} {v:.4g}" for k, v in d.sigmas.items())
    where = f"at {design} ({d.source})" if design else f"at {d.source}"
    lines = [f"{problem.name}: landing dispersion {where}",
             f"  inputs            independent normal, standard deviations: {sigmas}",
             f"  monte carlo       {d.samples} throws in {d.seconds:.2f} s" + (f", {d.failed} did not complete"
                                                                             if d.failed else ""),
             f"  {'quantity':<17} {'nominal':>14} {'mean':>14} {'std':>12} {'linear std':>12}"]
    for q in d.mean:
        lines.append(f"  {q:<17} {d.nominal[q]:>14.8g} {d.mean[q]:>14.8g} {d.std[q]:>12.5g} {d.linear[q]:>12.5g}")
    lines.append(f"  within            {100 * d.probability:.2f} % of the throws land within {d.radius:g} of the "
                 f"target range {d.target:.6g}")
    return "\n".join(lines)
