"""Free flight: drag laws, the closed-form point mass with linear drag, landing, revolutions.

The point mass with linear drag F = -K v (seed eq 14, with the sign of X corrected) has

    X(t) = X0 + (M Vx0 / K) (1 - exp(-K t / M))
    Y(t) = Y0 + (M / K) (Vy0 + M g / K) (1 - exp(-K t / M)) - M g t / K

and it returns to the height Y0 - d at t = c + W0(-(A k / B) exp(-k c)) / k with k = K/M,
A = (Vy0 + g/k)/k, B = g/k, c = (A + d)/B, W0 the principal branch of Lambert's W
(derivation in :func:`linear_drag_landing_time`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np


@dataclass(frozen=True)
class Drag:
    """Air drag in flight.

    Attributes
    ----------
    law
        ``linear`` (F_i = -c_i v_i), ``quadratic`` (F_i = -c_i |v_i| v_i) or ``none``.
    K
        Total drag coefficient (seed's K).
    split
        How K is shared between the loads of a body: ``mass`` (c_i = K m_i / sum m; then
        the centre of mass obeys eq 14 exactly) or ``equal`` (c_i = K / n).
    """

    law: Literal["none", "linear", "quadratic"] = "linear"
    K: float = 0.0
    split: Literal["mass", "equal"] = "mass"

    def __post_init__(self):
        if self.law not in ("none", "linear", "quadratic"):
            raise ValueError(f"unknown drag law {self.law!r}; expected none, linear or quadratic")
        if self.split not in ("mass", "equal"):
            raise ValueError(f"unknown drag split {self.split!r}; expected mass or equal")
        object.__setattr__(self, "K", float(self.K))

    def coefficients(self, masses: list[float]) -> list[float]:
        """Per-point coefficients c_i for points of the given masses."""
        if self.law == "none" or self.K == 0.0:
            return [0.0] * len(masses)
        if self.split == "equal":
            return [self.K / len(masses)] * len(masses)
        total = sum(masses)
        return [self.K * m / total for m in masses]

    @property
    def ode_law(self) -> str:
        """Name of the law for :meth:`Mechanism.ode` (no drag when K is zero)."""
        return "none" if self.K == 0.0 else self.law


def lambert_w0(z: float) -> float:
    """Principal branch W0 of Lambert's W function, for real z >= -1/e (Halley iteration)."""
    if z < -1 / math.e - 1e-15:
        raise ValueError(f"lambert_w0 is real only for z >= -1/e, got {z}")
    if z <= -1 / math.e:
        return -1.0
    if z < 1.0:  # series about the branch point, good start on [-1/e, 1)
        p = math.sqrt(2 * (math.e * z + 1))
        w = -1 + p - p * p / 3 + 11 / 72 * p**3
    else:
        w = math.log(z) - math.log(math.log(z) + 1) if z > 3 else 0.5
    for _ in range(50):
        ew = math.exp(w)
        f = w * ew - z
        if f == 0:
            break
        wp1 = w + 1
        step = f / (ew * wp1 - (w + 2) * f / (2 * wp1))
        w -= step
        if abs(step) <= 1e-16 * (1 + abs(w)):
            break
    return w


def _ramp(x):
    """``x - (1 - exp(-x))`` without cancellation for small x (series below 1e-2)."""
    x = np.asarray(x, dtype=float)
    series = x * x * (1 / 2 - x * (1 / 6 - x * (1 / 24 - x * (1 / 120 - x / 720))))
    return np.where(np.abs(x) < 1e-2, series, x + np.expm1(-x))


def linear_drag_position(t, x0: float, y0: float, vx0: float, vy0: float, M: float, K: float, g: float = 9.81):
    """Closed-form position (X, Y) of a point mass M with linear drag K at times t (seed eq 14).

    Written as ``Y = Y0 + Vy0 (1 - e^{-kt})/k - g (kt - (1 - e^{-kt}))/k^2`` so that small
    K t / M loses no digits to cancellation.
    """
    t = np.asarray(t, dtype=float)
    if K == 0.0:
        return x0 + vx0 * t, y0 + vy0 * t - 0.5 * g * t**2
    k = K / M
    decay = -np.expm1(-k * t)  # 1 - exp(-k t)
    return x0 + vx0 / k * decay, y0 + vy0 / k * decay - g / k**2 * _ramp(k * t)


def linear_drag_velocity(t, vx0: float, vy0: float, M: float, K: float, g: float = 9.81):
    """Closed-form velocity of a point mass M with linear drag K at times t."""
    t = np.asarray(t, dtype=float)
    if K == 0.0:
        return vx0 + 0 * t, vy0 - g * t
    k = K / M
    e = np.exp(-k * t)
    return vx0 * e, vy0 * e + g / k * np.expm1(-k * t)


def linear_drag_landing_time(vy0: float, M: float, K: float, drop: float = 0.0, g: float = 9.81) -> float:
    """Time for a point mass launched with vertical speed vy0 to fall ``drop`` below its start.

    Solves ``A (1 - exp(-k t)) - B t + d = 0`` (A = (vy0 + g/k)/k, B = g/k, k = K/M, d = drop):
    with t = c + z/k and c = (A + d)/B it becomes ``z exp(z) = -(A k/B) exp(-k c)``. The
    branch W_{-1} gives the start (t = 0 when d = 0), W0 the landing, the later root.
    """
    disc = vy0 * vy0 + 2 * g * drop
    if disc < 0:
        raise ValueError("the point never reaches that height")
    t_vacuum = (vy0 + math.sqrt(disc)) / g
    if K == 0.0:
        return t_vacuum
    k = K / M
    if k * t_vacuum > 1e-3:
        A = (vy0 + g / k) / k
        B = g / k
        c = (A + drop) / B
        z = lambert_w0(-(A * k / B) * math.exp(-k * c))
        t = c + z / k
    else:  # W0 is ill-conditioned near -1/e: start from the drag-free time, an upper bound
        t = t_vacuum
    # Newton on the cancellation-free closed form: y is concave, so from a point at or
    # beyond the landing it converges monotonically; it also polishes the Lambert-W value
    for _ in range(60):
        y = float(linear_drag_position(t, 0.0, 0.0, 0.0, vy0, M, K, g)[1]) + drop
        vy = float(linear_drag_velocity(t, 0.0, vy0, M, K, g)[1])
        if vy == 0.0:
            break
        step = y / vy
        t -= step
        if abs(step) <= 1e-15 * max(1.0, t):
            break
    return t


def revolutions(w0: float, w1: float) -> float:
    """Number of turns |w1 - w0| / (2 pi) (DESIGN.md sec. 2)."""
    return abs(w1 - w0) / (2 * math.pi)


def descending_crossing(height: np.ndarray) -> int | None:
    """Index k of the first sample with height[k-1] > 0 >= height[k], or None."""
    above = height[:-1] > 0
    below = height[1:] <= 0
    hits = np.nonzero(above & below)[0]
    return int(hits[0]) + 1 if hits.size else None
