"""M1: trebuchet with a vehicle as the counterweight (seed sec. 4.1).

Coordinates u (main lever from the vertical), v (counterweight hanger relative to the lever),
w (sling relative to the lever). m1 counterweight (the vehicle), m2 container; l1 short arm,
l2 long arm, l3 sling, l4 hanger. The paper's frame turned by 180 degrees (DESIGN.md sec. 2):
heights up, the throw goes towards +x, pivot at the origin, ground at y = -l2.
"""

from __future__ import annotations

from math import pi

import casadi as ca

from ..mechanics import Mechanism, Point, Symbols
from . import Model, Preset


def build() -> Model:
    """Derive M1 from its geometry."""
    s = Symbols(["u", "v", "w"], ["m1", "m2", "l1", "l2", "l3", "l4"])
    u, v, w = s.q.values()
    m1, m2, l1, l2, l3, l4 = (s.p[n] for n in ("m1", "m2", "l1", "l2", "l3", "l4"))
    short_end = ca.vertcat(-l1 * ca.sin(u), l1 * ca.cos(u))
    long_end = ca.vertcat(l2 * ca.sin(u), -l2 * ca.cos(u))
    r1 = short_end + ca.vertcat(l4 * ca.sin(u + v), -l4 * ca.cos(u + v))
    r2 = long_end + ca.vertcat(-l3 * ca.sin(u - w), l3 * ca.cos(u - w))
    mechanism = Mechanism(
        "vehicle_trebuchet",
        s,
        [Point("counterweight", r1, m1), Point("container", r2, m2)],
        markers=[("pivot", ca.vertcat(0, 0)), ("short_end", short_end), ("long_end", long_end)],
    )
    paper = dict(m1=4000.0, m2=50.0, l1=0.65, l2=4.2, l3=2.5, l4=1.5, g=9.81)
    return Model(
        name="vehicle_trebuchet",
        title="M1 trebuchet with a vehicle as counterweight",
        section="seed 4.1",
        mechanism=mechanism,
        kind="trebuchet",
        defaults=paper,
        initial=dict(u=pi / 2 - 2, v=2.0, w=pi / 8),
        presets={
            "paper": Preset(
                "seed 4.1 test case, released at t = 0.62 (the paper's max dw/dt rule)",
                parameters=paper,
                initial=dict(u=pi / 2 - 2, v=2.0, w=pi / 8),
                launch=dict(t_release=0.62),
            )
        },
        payload="container",
        ground=lambda p: -p["l2"],
        range_from="origin",
        links=(("short_end", "long_end"), ("short_end", "counterweight"), ("long_end", "container")),
    )
