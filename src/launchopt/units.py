"""Units of a problem's figures: SI, or the seed paper's conditional units.

A problem file says ``units: SI`` when its numbers are metres, kilograms and seconds (the
peer machines'); without it (or with ``units: conditional``) they are the seed paper's
*conditional units*: consistent, but unnamed. Angles are radians in both. The computation
never depends on the units: they only label what is printed, written and drawn.

In SI, every name a problem uses gets its unit from what it is:

- the quantities of a throw (``range`` m, ``flight_time`` s, ``release_speed`` m/s,
  ``release_angle`` rad, ``spin_rate`` rad/s, ``revolutions`` rev, forces N, ...);
- the model's parameters: a point's mass kg, ``g`` m/s^2, a moment of inertia (a name
  starting with ``I``) kg m^2, anything a point's position depends on m;
- the coordinates: an angle (the points come back after a turn of 2 pi) rad, else m, and
  their rates rad/s or m/s;
- the pulses: an impulse (``J1``) N s, a paper-convention pulse the rate it sets;
- the drag's values (``K``: kg/s for linear drag, kg/m for quadratic; density kg/m^3,
  diameter m, area m^2, viscosity m^2/s, wind m/s), the release time s and angle rad;
- a named parameter that is compared with a quantity (``range == target``) gets the
  quantity's unit, a named parameter that sets a value above gets that value's.

A name none of these reaches is shown without a unit rather than with a guessed one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from .expr import Expression
from .mechanics import RATE_PREFIX

if TYPE_CHECKING:
    from .problem import Problem

#: The unit systems a problem file may name.
SYSTEMS = ("SI", "conditional")

#: What the seed paper's units are called.
CONDITIONAL = "conditional units"

#: SI units of the quantities of every throw, and of what pictures and reports show.
QUANTITY_UNITS = {
    "range": "m", "flight_time": "s", "revolutions": "rev", "release_time": "s", "release_speed": "m/s",
    "release_angle": "rad", "impact_speed": "m/s", "spin_rate": "rad/s", "max_height": "m", "landing_x": "m",
    "landing_y": "m", "departure_speed": "m/s", "departure_angle": "rad", "x": "m", "y": "m", "t": "s",
    "time": "s", "length": "m", "height": "m", "speed": "m/s", "energy": "J", "force": "N",
    "payload_height": "m", "ground": "m", "vx": "m/s", "vy": "m/s", "origin": "m",
}

#: Units that hold in conditional units too (angles, turns).
DIMENSIONLESS = {"rad", "rev", "deg"}

#: SI units of the drag's values (``K`` depends on the law).
DRAG_UNITS = {"density": "kg/m^3", "diameter": "m", "area": "m^2", "viscosity": "m^2/s", "wind": "m/s",
              "Cd": ""}


@dataclass(frozen=True)
class Units:
    """The units of one problem's names.

    Attributes
    ----------
    system
        ``SI`` or ``conditional``.
    names
        Name -> unit (``m``, ``N s``, ...) of every name whose unit is known.
    """

    system: str = "conditional"
    names: Mapping[str, str] = field(default_factory=dict)

    @property
    def si(self) -> bool:
        """True for SI."""
        return self.system == "SI"

    def of(self, name: str) -> str:
        """The unit of ``name`` ('' when unknown; in conditional units only angles and turns)."""
        unit = self.names.get(name, QUANTITY_UNITS.get(name, ""))
        return unit if self.si or unit in DIMENSIONLESS else ""

    def suffix(self, name: str) -> str:
        """`` m`` after a printed value of ``name`` (nothing when its unit is unknown)."""
        unit = self.of(name)
        return f" {unit}" if unit else ""

    def axis(self, name: str = "length") -> str:
        """An axis label's unit: ``(m)``; in conditional units ``(conditional units)``, angles
        ``(rad)``."""
        unit = self.names.get(name, QUANTITY_UNITS.get(name, ""))
        if unit in DIMENSIONLESS:
            return f"({unit})"
        if not self.si:
            return f"({CONDITIONAL})"
        return f"({unit})" if unit else ""

    def label(self, name: str) -> str:
        """``name (unit)`` for an axis or a heading (the name alone when its unit is unknown)."""
        unit = self.of(name)
        return f"{name} ({unit})" if unit else name

    @property
    def title(self) -> str:
        """One phrase: ``SI (m, kg, s, N, N s, rad)`` or ``conditional units``."""
        if self.si:
            return "SI (m, kg, s, N, N s for impulses, rad)"
        return f"{CONDITIONAL} (the seed paper's; angles in rad)"

    def describe(self, names: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The JSON description of the fields' units: ``system``, a ``note`` and ``fields``
        (name -> unit) for the given names (default: every known one)."""
        keys = list(names) if names is not None else sorted(set(QUANTITY_UNITS) | set(self.names))
        fields = {}
        for k in keys:
            unit = self.names.get(k, QUANTITY_UNITS.get(k, ""))
            if unit:
                fields[k] = unit if self.si or unit in DIMENSIONLESS else CONDITIONAL
        return {"system": self.system, "note": self.title, "fields": fields}


def _periodic(mech, k: int, p: np.ndarray) -> bool:
    """Whether the points come back when coordinate ``k`` turns by 2 pi (an angle)."""
    f = ca.Function("positions", [mech.q, mech.p], [ca.vertcat(*[pt.position for pt in mech.points])])
    rng = np.random.default_rng(7)
    q = rng.uniform(-1.0, 1.0, mech.nq)
    q2 = q.copy()
    q2[k] += 2 * math.pi
    a, b = np.asarray(f(q, p)).ravel(), np.asarray(f(q2, p)).ravel()
    return bool(np.all(np.isfinite(a)) and np.allclose(a, b, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(a).max())))


def _model_units(model) -> dict[str, str]:
    """Units of a model's parameters, coordinates and rates, and of its pulses."""
    mech = model.mechanism
    out: dict[str, str] = {"g": "m/s^2"}
    masses = {str(pt.mass) for pt in mech.points if pt.mass.is_symbolic()}
    positions = ca.vertcat(*[pt.position for pt in mech.points], *[r for _, r in mech.markers])
    for i, name in enumerate(mech.parameters):
        if name == "g":
            continue
        if name in masses:
            out[name] = "kg"
        elif name.startswith("I"):
            out[name] = "kg m^2"
        elif ca.depends_on(positions, mech.p[i]):
            out[name] = "m"
    p = np.array([model.defaults.get(n, 1.0) for n in mech.parameters], dtype=float)
    for k, c in enumerate(mech.coordinates):
        angle = _periodic(mech, k, p)
        out[c] = "rad" if angle else "m"
        out[RATE_PREFIX + c] = "rad/s" if angle else "m/s"
    if model.pulses is not None:
        for name, coordinate in model.pulses.paper.items():
            out[name] = out[RATE_PREFIX + coordinate]
        for name in model.pulses.impulse:
            out[name] = "N s"
    for name in model.force_names():
        out[name] = "N"
        out[f"min_{name}"] = out[f"max_{name}"] = "N"
    out["min_payload_height"] = out["max_payload_height"] = "m"
    return out


def units_of(problem: Problem) -> Units:
    """The units of a problem's names (see the module docstring)."""
    system = getattr(problem, "units", "conditional") or "conditional"
    names: dict[str, str] = dict(QUANTITY_UNITS)
    names.update(_model_units(problem.model))
    for event in problem.model.event_names():
        names[f"{event}_time"] = "s"
    names.update(t_release="s", release_angle="rad")
    drag = problem.drag
    if drag.law != "none":
        names["K"] = "kg/s" if drag.law == "linear" else "kg/m"
    bare = {}  # a named parameter or variable that IS a value with a unit: its unit
    for key, unit in [("K", names.get("K", ""))] + list(DRAG_UNITS.items()):
        value = getattr(drag, key, None)
        if isinstance(value, Expression) and value.text.strip() in problem.parameters:
            bare[value.text.strip()] = unit
    for key, expr in problem.model_parameters.items():
        if key in names and isinstance(expr, Expression) and expr.text.strip().isidentifier():
            bare.setdefault(expr.text.strip(), names[key])
    for where, expr in problem.launch.expressions().items():
        key = where.split(".")[-1]
        if key in names and expr.text.strip().isidentifier():
            bare.setdefault(expr.text.strip(), names[key])
    if problem.design is not None:
        for c in problem.design.constraints:  # range == target: target is a distance
            lhs, rhs = c.lhs.text.strip(), c.rhs.text.strip()
            if lhs in names and rhs.isidentifier() and rhs not in names:
                bare.setdefault(rhs, names[lhs])
        objective = problem.design.objective.text.strip()
        if objective in names:
            names["objective"] = names[objective]
    for name, unit in bare.items():
        names.setdefault(name, unit)
    return Units("SI" if system == "SI" else "conditional", {k: v for k, v in names.items() if v})
