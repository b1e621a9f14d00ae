"""A point mass (the released payload of a trebuchet; seed eq 14 with linear drag).

Coordinates X, Y; mass m. Its closed form under linear drag lives in
:mod:`launchopt.flight`; this model runs the same point through the Lagrangian machinery.
"""

from __future__ import annotations

from math import cos, sin

import casadi as ca

from ..mechanics import Mechanism, Point, Symbols
from ..throw.spec import Model, Preset


def build() -> Model:
    """The point mass as a mechanism."""
    s = Symbols(["X", "Y"], ["m"])
    mechanism = Mechanism("point_mass", s, [Point("body", ca.vertcat(s.q["X"], s.q["Y"]), s.p["m"])])
    return Model(
        name="point_mass",
        title="point mass with drag",
        section="seed eq 14",
        mechanism=mechanism,
        kind="body",
        defaults=dict(m=50.0, g=9.81),
        initial=dict(X=0.0, Y=0.0),
        presets={
            "paper": Preset(
                "seed fig. 22: M = 50, V0 = 24 at 1.2 rad (the five-step example), K = 5",
                parameters=dict(m=50.0),
                initial=dict(X=0.0, Y=0.0, DX=24 * cos(1.2), DY=24 * sin(1.2)),
                launch=dict(K=5.0),
            )
        },
        ground=None,
        range_from="launch",
    )
