"""The result of a simulated throw: named, frozen, savable (JSON) and reloadable.

Field names follow scipy's ``OdeResult`` where they overlap (``t``); everything a reader
needs to judge a throw is a plain attribute: the phases' time grids, coordinates, rates,
point and centre-of-mass paths and energies, the release, launch and landing states, range,
flight time, revolutions, departure and impact speeds.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True)
class State:
    """Position and velocity of the flying body (payload or centre of mass) at time t."""

    t: float
    x: float
    y: float
    vx: float
    vy: float

    @property
    def speed(self) -> float:
        """|v|."""
        return math.hypot(self.vx, self.vy)

    @property
    def angle(self) -> float:
        """Direction of the velocity above the horizontal, radians."""
        return math.atan2(self.vy, self.vx)

    def to_dict(self) -> dict[str, float]:
        """Plain floats by name."""
        return {k: float(getattr(self, k)) for k in ("t", "x", "y", "vx", "vy")}


@dataclass(frozen=True)
class Phase:
    """One phase of a throw (``launch`` of a trebuchet, or ``flight``).

    Attributes
    ----------
    t
        Time grid, shape (N,), absolute (flight starts at the release time).
    coordinates
        Names of the columns of ``q`` and ``qdot``.
    q, qdot
        Generalized coordinates and rates, shape (N, nq).
    points
        Path of every named point (loads and drawing markers), each shape (N, 2).
    com
        Path of the centre of mass, shape (N, 2).
    energy
        Total mechanical energy, shape (N,): the Jacobi integral q'.dL/dq' - L, which is
        T + V whenever T is quadratic in the rates (every built-in model).
    kinetic
        Kinetic energy T, shape (N,): the scale against which energy drift is judged.
    forces
        Force histories of the phase by name (``normal_force``, ``sling_tension``), each
        shape (N,).
    drift
        Largest |c| and |c'| of the phase's constraints along it (0 without constraints).

    The arrays are read-only: a result is a record, not a workspace.
    """

    name: str
    t: np.ndarray
    coordinates: tuple[str, ...]
    q: np.ndarray
    qdot: np.ndarray
    points: Mapping[str, np.ndarray]
    com: np.ndarray
    energy: np.ndarray
    kinetic: np.ndarray
    forces: Mapping[str, np.ndarray] = field(default_factory=dict)
    drift: float = 0.0

    def __post_init__(self):
        for array in (self.t, self.q, self.qdot, self.com, self.energy, self.kinetic, *self.points.values(),
                      *self.forces.values()):
            array.flags.writeable = False

    def coordinate(self, name: str) -> np.ndarray:
        """Column of ``q`` for the coordinate ``name``."""
        return self.q[:, self.coordinates.index(name)]

    def rate(self, name: str) -> np.ndarray:
        """Column of ``qdot`` for the coordinate ``name``."""
        return self.qdot[:, self.coordinates.index(name)]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (arrays as lists)."""
        return {
            "name": self.name,
            "t": self.t.tolist(),
            "coordinates": list(self.coordinates),
            "q": self.q.tolist(),
            "qdot": self.qdot.tolist(),
            "points": {k: v.tolist() for k, v in self.points.items()},
            "com": self.com.tolist(),
            "energy": self.energy.tolist(),
            "kinetic": self.kinetic.tolist(),
            "forces": {k: v.tolist() for k, v in self.forces.items()},
            "drift": float(self.drift),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Phase:
        """Inverse of :meth:`to_dict`."""
        nq = len(d["coordinates"])
        arr = lambda v, *shape: np.asarray(v, dtype=float).reshape(*shape)  # noqa: E731
        return cls(
            name=d["name"],
            t=arr(d["t"], -1),
            coordinates=tuple(d["coordinates"]),
            q=arr(d["q"], -1, nq),
            qdot=arr(d["qdot"], -1, nq),
            points={k: arr(v, -1, 2) for k, v in d["points"].items()},
            com=arr(d["com"], -1, 2),
            energy=arr(d["energy"], -1),
            kinetic=arr(d["kinetic"], -1),
            forces={k: arr(v, -1) for k, v in d.get("forces", {}).items()},
            drift=float(d.get("drift", 0.0)),
        )


#: Scalar quantities of a throw, in the order they are reported.
QUANTITIES = (
    "range",
    "flight_time",
    "revolutions",
    "departure_speed",
    "departure_angle",
    "impact_speed",
    "spin_rate",
    "max_height",
)


@dataclass(frozen=True)
class Trajectory:
    """A simulated throw: launch (trebuchets), release, flight and landing.

    Attributes
    ----------
    model, kind, title
        Model name, kind (``trebuchet`` or ``body``) and a title for pictures.
    loads
        Names of the massive points (the other entries of ``Phase.points`` are markers).
    parameters
        Every parameter value used.
    phases
        ``(launch, flight)`` for a trebuchet, ``(flight,)`` for a body.
    release
        Payload state at release (trebuchets), else None.
    departure
        State of the flying body when free flight starts (release, or just after the pulses).
    landing
        State at the first descending crossing of the ground height.
    ground, origin
        Landing height (under the range's origin) and the x that range is measured from.
    terrain
        Where the ground is not level: samples (x, height) of it, shape (N, 2), over the
        throw's extent (jumps of a step kept sharp); None on level ground.
    range, flight_time, revolutions
        Landing x minus origin; landing time minus flight start; |w(T) - w(0)| / 2 pi
        (0 for a point-mass payload).
    spin_rate
        Rate of the spin coordinate at impact (0 for a point mass).
    max_height
        Highest point of the flying body (payload or centre of mass) in flight.
    events
        Time of every event that ended a phase (``lift_off``, ``release``, ``landing``).
    values
        Every quantity of the throw by name (those above, the events' times
        ``lift_off_time``, ..., and the extremes of the force histories ``min_sling_tension``,
        ...), as the optimizer names them.
    warnings
        What the simulation noticed and could not fix (the payload below the ground during
        the launch, energy drift, ...).
    """

    model: str
    kind: str
    parameters: Mapping[str, float]
    phases: tuple[Phase, ...]
    links: tuple[tuple[str, str], ...]
    release: State | None
    departure: State
    landing: State
    ground: float
    origin: float
    range: float
    flight_time: float
    revolutions: float
    spin_rate: float
    max_height: float
    drag: Mapping[str, Any] = field(default_factory=dict)
    title: str = ""
    loads: tuple[str, ...] = ()
    events: Mapping[str, float] = field(default_factory=dict)
    values: Mapping[str, float] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    terrain: np.ndarray | None = None

    def __post_init__(self):
        if self.terrain is not None:
            object.__setattr__(self, "terrain", np.asarray(self.terrain, dtype=float).reshape(-1, 2))
            self.terrain.flags.writeable = False

    def ground_at(self, x) -> np.ndarray | float:
        """The ground height at ``x`` (world x): the terrain's samples interpolated, or the
        level ground."""
        if self.terrain is None:
            return np.full_like(np.asarray(x, dtype=float), self.ground) if np.ndim(x) else float(self.ground)
        return np.interp(x, self.terrain[:, 0], self.terrain[:, 1])

    @property
    def flight(self) -> Phase:
        """The free-flight phase."""
        return self.phases[-1]

    @property
    def launch(self) -> Phase:
        """The phases before the flight joined into one (a trebuchet's ground and sling phases:
        its machine from the start to the release), named ``launch`` when there are several; a
        force history that a phase lacks is NaN there. A free body's only phase is itself."""
        launch = [ph for ph in self.phases[:-1] if len(ph.t)] or [self.phases[0]]
        if len(launch) == 1:
            return launch[0]
        parts = launch
        cut = [slice(None)] + [slice(1, None) if len(ph.t) > 1 else slice(None) for ph in parts[1:]]

        def join(get):
            return np.concatenate([np.asarray(get(ph))[c] for ph, c in zip(parts, cut)])

        names = [n for n in parts[0].points if all(n in ph.points for ph in parts)]
        forces = {}
        for name in dict.fromkeys(n for ph in parts for n in ph.forces):
            forces[name] = join(lambda ph, name=name: ph.forces.get(name, np.full(len(ph.t), np.nan)))
        return Phase("launch", join(lambda ph: ph.t), parts[0].coordinates, join(lambda ph: ph.q),
                     join(lambda ph: ph.qdot), {n: join(lambda ph, n=n: ph.points[n]) for n in names},
                     join(lambda ph: ph.com), join(lambda ph: ph.energy), join(lambda ph: ph.kinetic), forces,
                     max(ph.drift for ph in parts))

    def phase(self, name: str) -> Phase:
        """The phase called ``name``."""
        for ph in self.phases:
            if ph.name == name:
                return ph
        raise KeyError(f"no phase {name!r}; phases: {[p.name for p in self.phases]}")

    @property
    def departure_speed(self) -> float:
        """Speed of the flying body when free flight starts."""
        return self.departure.speed

    @property
    def departure_angle(self) -> float:
        """Departure angle above the horizontal, radians."""
        return self.departure.angle

    @property
    def impact_speed(self) -> float:
        """Speed at landing."""
        return self.landing.speed

    def quantities(self) -> dict[str, float]:
        """The scalar quantities of :data:`QUANTITIES` as plain floats."""
        return {name: float(getattr(self, name)) for name in QUANTITIES}

    def to_dict(self, arrays: bool = True) -> dict[str, Any]:
        """JSON-ready dictionary; ``arrays=False`` leaves out the phases' histories."""
        d: dict[str, Any] = {"model": self.model, "kind": self.kind, "title": self.title, "loads": list(self.loads)}
        d.update(self.quantities())
        d["landing"] = self.landing.to_dict()
        d["release"] = self.release.to_dict() if self.release else None
        d["departure"] = self.departure.to_dict()
        d["ground"] = float(self.ground)
        d["origin"] = float(self.origin)
        d["parameters"] = {k: float(v) for k, v in self.parameters.items()}
        d["drag"] = dict(self.drag)
        d["links"] = [list(link) for link in self.links]
        d["events"] = {k: float(v) for k, v in self.events.items()}
        d["quantities"] = {k: _num(v) for k, v in self.values.items()}
        d["warnings"] = list(self.warnings)
        d["terrain"] = self.terrain.tolist() if self.terrain is not None else None
        if arrays:
            d["phases"] = [ph.to_dict() for ph in self.phases]
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Trajectory:
        """Inverse of :meth:`to_dict` (with arrays)."""
        return cls(
            model=d["model"],
            kind=d["kind"],
            parameters=dict(d["parameters"]),
            phases=tuple(Phase.from_dict(p) for p in d["phases"]),
            links=tuple(tuple(link) for link in d["links"]),
            release=State(**d["release"]) if d.get("release") else None,
            departure=State(**d["departure"]),
            landing=State(**d["landing"]),
            ground=d["ground"],
            origin=d["origin"],
            range=d["range"],
            flight_time=d["flight_time"],
            revolutions=d["revolutions"],
            spin_rate=d["spin_rate"],
            max_height=d["max_height"],
            drag=dict(d.get("drag", {})),
            title=d.get("title", ""),
            loads=tuple(d.get("loads", ())),
            events=dict(d.get("events", {})),
            values={k: (math.nan if v is None else float(v)) for k, v in d.get("quantities", {}).items()},
            warnings=tuple(d.get("warnings", ())),
            terrain=np.asarray(d["terrain"], dtype=float) if d.get("terrain") is not None else None,
        )

    def save(self, path: str | Path) -> None:
        """Write the whole trajectory as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a trajectory written by :meth:`save` (or ``launchopt simulate --json``)."""
        return cls.from_dict(json.loads(Path(path).read_text()))


def _num(value: float) -> float | None:
    """JSON has no NaN / inf: None stands for them."""
    value = float(value)
    return value if math.isfinite(value) else None
