"""The result of a design solve: frozen, savable (JSON) and reloadable."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..simulate.trajectory import Trajectory

Status = Literal["optimal", "out_of_reach", "failed"]


@dataclass(frozen=True)
class ConstraintReport:
    """One user constraint at the reported design (values from the verification re-simulation)."""

    text: str
    lhs: float
    rhs: float
    op: str
    active: bool
    multiplier: float

    @property
    def violation(self) -> float:
        """How far the constraint is from holding (0 when it holds)."""
        d = self.lhs - self.rhs
        return abs(d) if self.op == "==" else max(0.0, d if self.op == "<=" else -d)


@dataclass(frozen=True)
class Solution:
    """An optimal design, verified; or why there is none.

    Attributes
    ----------
    status
        ``optimal``, ``out_of_reach`` (the constraints cannot all hold in the bounds; the
        constraints then report the best achievable values) or ``failed``.
    message
        One line for a person.
    objective
        The objective at the design (from the verification re-simulation).
    variables
        Design variable -> value.
    quantities
        Quantities of the throw from the tight-tolerance CVODES re-simulation.
    verification
        Quantity -> |NLP value - re-simulated value|, for the objective's and constraints'
        quantities.
    constraints
        The user's constraints at the design.
    iterations, ipopt_status
        Of the NLP solve that produced the design: IPOPT's, or CasADi's SQP method's (its
        status then ends in ``(sqpmethod)``, see ``solver.nlp_solver``).
    setup_time, solve_time
        Seconds spent building (or loading) the NLP, and solving (scan, IPOPT, verification).
    ipopt_time
        The part of ``solve_time`` spent inside the NLP solvers (IPOPT, the SQP method).
    transcription
        Which transcription produced it, e.g. ``multiple_shooting/rk intervals=1 steps=100``.
    starts
        How many NLP solves were made.
    trajectory
        The verified throw (None when none could be simulated).
    warm
        What a warm start needs: the NLP's variable vector and the free durations.
    resimulated
        True when ``quantities`` come from the verification's CVODES re-simulation; False
        when they are the NLP's own (a failed solve whose design could not be simulated).
    sensitivities
        Of an optimum: ``parameters`` {variable: {named parameter: d variable / d parameter}}
        from the NLP's KKT system, and ``throw`` {quantity: {variable: d quantity / d
        variable}} of the re-simulated throw (see :mod:`launchopt.sensitivities`).
    scenarios
        A robust design's scenarios: {``values``: {name: value}, ``quantities``: {...},
        ``active``: [constraint texts]} each, verified one by one (empty otherwise).
    """

    status: Status
    message: str
    objective: float
    variables: Mapping[str, float]
    quantities: Mapping[str, float]
    verification: Mapping[str, float]
    constraints: tuple[ConstraintReport, ...]
    iterations: int
    ipopt_status: str
    setup_time: float
    solve_time: float
    transcription: str
    starts: int = 1
    trajectory: Trajectory | None = None
    warm: Mapping[str, Any] = field(default_factory=dict, repr=False)
    parameters: Mapping[str, float] = field(default_factory=dict)
    ipopt_time: float = 0.0
    resimulated: bool = False
    sensitivities: Mapping[str, Any] = field(default_factory=dict)
    scenarios: tuple[Mapping[str, Any], ...] = ()

    @property
    def optimal(self) -> bool:
        """True when the status is ``optimal``."""
        return self.status == "optimal"

    @property
    def active(self) -> tuple[str, ...]:
        """Texts of the active constraints."""
        return tuple(c.text for c in self.constraints if c.active)

    @property
    def max_deviation(self) -> float:
        """Largest verification deviation (0 when nothing was compared)."""
        return max(self.verification.values(), default=0.0)

    def to_dict(self, trajectory: bool = True) -> dict[str, Any]:
        """JSON-ready dictionary (``trajectory=False`` leaves out the throw's histories)."""
        d = {
            "status": self.status,
            "message": self.message,
            "objective": _num(self.objective),
            "variables": {k: _num(v) for k, v in self.variables.items()},
            "quantities": {k: _num(v) for k, v in self.quantities.items()},
            "verification": {k: _num(v) for k, v in self.verification.items()},
            "constraints": [
                {"text": c.text, "lhs": _num(c.lhs), "rhs": _num(c.rhs), "op": c.op, "active": c.active,
                 "multiplier": _num(c.multiplier)}
                for c in self.constraints
            ],
            "active": list(self.active),
            "iterations": self.iterations,
            "ipopt_status": self.ipopt_status,
            "setup_time": self.setup_time,
            "solve_time": self.solve_time,
            "ipopt_time": self.ipopt_time,
            "transcription": self.transcription,
            "starts": self.starts,
            "resimulated": self.resimulated,
            "parameters": {k: _num(v) for k, v in self.parameters.items()},
            "warm": {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in self.warm.items()},
            "sensitivities": _nested(self.sensitivities),
            "scenarios": [_nested(s) for s in self.scenarios],
        }
        if trajectory and self.trajectory is not None:
            d["trajectory"] = self.trajectory.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Solution:
        """Inverse of :meth:`to_dict`."""
        return cls(
            status=d["status"],
            message=d["message"],
            objective=_float(d["objective"]),
            variables={k: _float(v) for k, v in d["variables"].items()},
            quantities={k: _float(v) for k, v in d["quantities"].items()},
            verification={k: _float(v) for k, v in d["verification"].items()},
            constraints=tuple(
                ConstraintReport(
                    c["text"], _float(c["lhs"]), _float(c["rhs"]), c["op"], c["active"], _float(c["multiplier"])
                )
                for c in d["constraints"]
            ),
            iterations=d["iterations"],
            ipopt_status=d["ipopt_status"],
            setup_time=d["setup_time"],
            solve_time=d["solve_time"],
            transcription=d["transcription"],
            starts=d.get("starts", 1),
            trajectory=Trajectory.from_dict(d["trajectory"]) if d.get("trajectory") else None,
            warm={k: (np.asarray(v) if isinstance(v, list) else v) for k, v in d.get("warm", {}).items()},
            parameters={k: _float(v) for k, v in d.get("parameters", {}).items()},
            ipopt_time=d.get("ipopt_time", 0.0),
            resimulated=bool(d.get("resimulated", d.get("trajectory") is not None)),
            sensitivities=_unnested(d.get("sensitivities", {})),
            scenarios=tuple(_unnested(s) for s in d.get("scenarios", [])),
        )

    def save(self, path: str | Path) -> None:
        """Write the solution (with its trajectory) as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load(cls, path: str | Path) -> Solution:
        """Read a solution written by :meth:`save` (or ``launchopt solve --json``)."""
        return cls.from_dict(json.loads(Path(path).read_text()))


def _num(value: float) -> float | None:
    """JSON has no NaN / inf: None stands for them."""
    value = float(value)
    return value if math.isfinite(value) else None


def _float(value) -> float:
    return float("nan") if value is None else float(value)


def _nested(value):
    """Numbers (NaN as None), lists and mappings of them, JSON-ready."""
    if isinstance(value, Mapping):
        return {k: _nested(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_nested(v) for v in value]
    if isinstance(value, (float, np.floating, int, np.integer)) and not isinstance(value, bool):
        return _num(value)
    return value


def _unnested(value):
    """Inverse of :func:`_nested` (None back to NaN where a number stood)."""
    if isinstance(value, Mapping):
        return {k: (math.nan if v is None else _unnested(v)) for k, v in value.items()}
    if isinstance(value, list):
        return [_unnested(v) for v in value]
    return value
