"""Cheap global exploration before IPOPT polishes.

A trebuchet's launch does not depend on its release time: one dense CVODES run of the launch
gives the payload's state at every candidate release time, and each release is then flown
as a point mass - in closed form for linear drag (seed eq 14; landing by Newton from the
drag-free time, which bounds it from above) or by a vectorized RK4 for quadratic drag.
This evaluates a thousand release times in milliseconds and finds every local optimum
(forward and backward throws, early and late whips), so the optimum IPOPT returns is the
best in the bounds, not the nearest one.

For the other variables the starts are the guess and points of a Halton sequence in the
bounds.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import SimulationError
from ..integrators import IntegratorOptions, propagator
from ..simulate import Release, Throw, _setup, landing_height
from .spec import QUANTITY_NAMES

#: Time step of the vectorized RK4 flights under quadratic drag.
QUADRATIC_STEP = 2e-3


def _drift(k: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(1 - exp(-k t)) / k, and t where k = 0."""
    safe = np.where(k > 0, k, 1.0)
    return np.where(k > 0, -np.expm1(-safe * t) / safe, t)


def _fall(k: np.ndarray, t: np.ndarray, g: float) -> np.ndarray:
    """(g / k) ((1 - exp(-k t)) / k - t): the fall under gravity with linear drag, without
    cancellation for small k t (series)."""
    kt = k * t
    safe = np.where(k > 0, k, 1.0)
    exact = g / safe * (-np.expm1(-safe * t) / safe - t)
    series = -g * t * t * (0.5 - kt / 6 + kt * kt / 24)
    return np.where(kt > 1e-3, exact, series)


def linear_flights(y0, vx0, vy0, mass, K, ground, g):
    """Closed-form point-mass flights under linear drag F = -K v (vectorized).

    Returns landing time, landing x offset, landing speed, apex height (NaN where the
    payload never comes down to ``ground``).
    """
    k = np.full_like(vy0, K / mass)
    d = y0 - ground
    disc = vy0 * vy0 + 2 * g * d
    ok = disc >= 0
    t = np.where(ok, (vy0 + np.sqrt(np.where(ok, disc, 0.0))) / g, np.nan)  # drag-free: an upper bound
    for _ in range(60):
        y = d + vy0 * _drift(k, t) + _fall(k, t, g)
        vy = vy0 * np.exp(-k * t) - g * _drift(k, t)
        step = np.where(vy < 0, y / vy, 0.0)
        t = t - step
        if np.all(~np.isfinite(step) | (np.abs(step) <= 1e-14 * np.maximum(1.0, np.abs(t)))):
            break
    decay = np.exp(-k * t)
    dx = vx0 * _drift(k, t)
    speed = np.hypot(vx0 * decay, vy0 * decay - g * _drift(k, t))
    rising = vy0 > 0
    safe = np.where(k > 0, k, 1.0)
    t_apex = np.where(rising, np.where(k > 0, np.log1p(safe * np.maximum(vy0, 0) / g) / safe, np.maximum(vy0, 0) / g), 0.0)
    apex = y0 + vy0 * _drift(k, t_apex) + _fall(k, t_apex, g)
    valid = ok & np.isfinite(t) & (t > 0)
    return [np.where(valid, a, np.nan) for a in (t, dx, speed, apex)]


def quadratic_flights(y0, vx0, vy0, mass, K, ground, g, max_time: float):
    """Point-mass flights under quadratic drag F = -K |v| v by a vectorized RK4 (crossing
    interpolated linearly: precise enough to rank candidates, which IPOPT then polishes)."""
    k = K / mass
    state = np.array([np.zeros_like(y0), y0, vx0, vy0])
    n = len(y0)
    t_land, x_land, speed, apex = (np.full(n, np.nan) for _ in range(4))
    apex = y0.copy()
    done = np.zeros(n, bool)
    risen = y0 > ground

    def rate(s):
        v = np.hypot(s[2], s[3])
        return np.array([s[2], s[3], -k * v * s[2], -g - k * v * s[3]])

    h, t = QUADRATIC_STEP, 0.0
    while t < max_time and not done.all():
        k1 = rate(state)
        k2 = rate(state + h / 2 * k1)
        k3 = rate(state + h / 2 * k2)
        k4 = rate(state + h * k3)
        new = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        apex = np.maximum(apex, new[1])
        risen |= new[1] > ground
        cross = ~done & risen & (state[1] > ground) & (new[1] <= ground) | ~done & (t == 0) & (y0 == ground) & (new[1] <= ground)
        if cross.any():
            a = (state[1] - ground) / np.where(state[1] != new[1], state[1] - new[1], 1.0)
            mid = state + a * (new - state)
            t_land[cross] = t + a[cross] * h
            x_land[cross] = mid[0, cross]
            speed[cross] = np.hypot(mid[2, cross], mid[3, cross])
            done |= cross
        state, t = new, t + h
    apex[~done] = np.nan
    return t_land, x_land, speed, apex


def release_scan(throw: Throw, t_low: float, t_high: float, samples: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Quantities of a trebuchet's throw for ``samples`` release times in ``[t_low, t_high]``.

    Returns
    -------
    times, quantities
        Release times, and every quantity of :data:`QUANTITY_NAMES` per time (NaN where the
        payload would not land).
    """
    model, mech = throw.model, throw.model.mechanism
    params, p, x0 = _setup(throw, check=True)
    prop = propagator(mech, "none", IntegratorOptions())
    # one launch run up to t_high, sampled so that [t_low, t_high] holds `samples` points
    n = max(samples, int(math.ceil(samples * t_high / max(t_high - t_low, 1e-12))))
    X = prop.grid(x0, p, [0.0] * len(mech.points), t_high, n)
    times = np.linspace(0.0, t_high, n + 1)
    keep = times >= t_low - 1e-12
    times, X = times[keep], X[keep]
    i = mech.point(model.payload)
    r, v = mech.kinematics.map(X.shape[0])(X.T, p)
    r, v = np.asarray(r), np.asarray(v)
    npts = len(mech.points)
    x, y = r[0, i::npts], r[1, i::npts]
    vx, vy = v[0, i::npts], v[1, i::npts]
    ground = landing_height(Throw(model, throw.parameters, throw.initial, Release(t_high), throw.drag, throw.ground))
    mass = mech.point_masses(p)[i]
    K = throw.drag.K if throw.drag.law != "none" else 0.0
    g = params["g"]
    if throw.drag.law == "quadratic" and K > 0:
        T, dx, speed, apex = quadratic_flights(y, vx, vy, mass, K, ground, g, max_time=120.0)
    else:
        T, dx, speed, apex = linear_flights(y, vx, vy, mass, K, ground, g)
    origin = 0.0 if model.range_from == "origin" else float(np.asarray(mech.kinematics(x0, p)[0])[0, i])
    if not np.all(np.isfinite(X)):
        raise SimulationError("the launch blew up during the release-time scan")
    q = {name: np.zeros_like(times) for name in QUANTITY_NAMES}
    q.update(range=x + dx - origin, flight_time=T, release_time=times, release_speed=np.hypot(vx, vy),
             release_angle=np.arctan2(vy, vx), impact_speed=speed, max_height=apex, landing_x=x + dx,
             landing_y=np.full_like(times, ground))
    return times, q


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
