"""Drag forces on the points of a flying body, relative to the air, as SX expressions.

* ``linear``: F_i = -c_i (v_i - w), c_i the point's share of K;
* ``quadratic``: F_i = -c_i |v_i - w| (v_i - w);
* quadratic from physics: c = density Cd A / 2 (A = area, or pi diameter^2 / 4), Cd a
  number, an expression of the Reynolds number ``Re = |v - w| diameter / viscosity`` and of
  ``speed = |v - w|``, or a table of (Re, Cd) interpolated linearly.

``w = (wind, 0)`` is the air's velocity. The share of a point is m_i / M (``split: mass``:
the centre of mass then feels exactly the drag of the whole body) or 1 / n (``equal``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import casadi as ca

from .spec import CdTable, Drag

#: Added under the square root of |v|^2 so that |v| v stays differentiable at rest.
SPEED_FLOOR = 1e-30


def table_cd(table: CdTable, Re: ca.SX, below: ca.SX | None) -> ca.SX:
    """Cd(Re) of a table: linear in Re between its points, ``below`` under the first (default:
    the first value), the last value above the last."""
    re, cd = table.re, table.cd
    value = ca.SX(cd[-1])
    for k in range(len(re) - 2, -1, -1):  # from the top: each segment replaces what lies below it
        slope = (cd[k + 1] - cd[k]) / (re[k + 1] - re[k])
        value = ca.if_else(Re < re[k + 1], cd[k] + slope * (Re - re[k]), value)
    return ca.if_else(Re < re[0], below if below is not None else ca.SX(cd[0]), value)


def drag_forces(drag: Drag, velocities: Sequence[ca.SX], masses: Sequence[ca.SX],
                value: Callable[[object, Mapping[str, ca.SX]], ca.SX]) -> list[ca.SX]:
    """The drag force on each point (2-vectors), for point velocities and masses.

    ``value(v, extra)`` builds a value of the drag (a number or an expression) with the extra
    names ``extra`` (``Re``, ``speed``) in scope.
    """
    n = len(velocities)
    if drag.law == "none":
        return [ca.SX.zeros(2) for _ in range(n)]
    total = sum(masses)
    shares = [m / total for m in masses] if drag.split == "mass" else [1.0 / n] * n
    wind = value(drag.wind, {})
    forces = []
    for v, share in zip(velocities, shares):
        rel = v - ca.vertcat(wind, 0)
        speed = ca.sqrt(ca.dot(rel, rel) + SPEED_FLOOR)
        if drag.physical:
            if drag.area is not None:
                area = value(drag.area, {})
            else:
                area = ca.pi * value(drag.diameter, {}) ** 2 / 4
            extra = {"speed": speed}
            if drag.diameter is not None and drag.viscosity is not None:
                extra["Re"] = speed * value(drag.diameter, {}) / value(drag.viscosity, {})
            if isinstance(drag.Cd, CdTable):
                below = value(drag.Cd.below, extra) if drag.Cd.below is not None else None
                cd = table_cd(drag.Cd, extra["Re"], below)
            else:
                cd = value(drag.Cd, extra)
            c = share * value(drag.density, {}) * cd * area / 2
            forces.append(-c * speed * rel)
        else:
            c = share * value(drag.K, {})
            forces.append(-c * rel if drag.law == "linear" else -c * speed * rel)
    return forces
