"""M1: trebuchet with a vehicle as the counterweight (seed sec. 4.1).

Coordinates u (main lever from the vertical), v (counterweight hanger relative to the lever),
w (sling relative to the lever). m1 counterweight (the vehicle), m2 container; l1 short arm,
l2 long arm, l3 sling, l4 hanger. The paper's frame turned by 180 degrees (DESIGN.md sec. 2):
heights up, the throw goes towards +x, pivot at the origin, ground at y = -l2.
"""

from __future__ import annotations

from math import pi

import casadi as ca

from ..expr import parse
from ..mechanics import Mechanism, Point, Symbols
from ..throw.spec import Model, Preset


def lever(s: Symbols, pivot: ca.SX) -> dict[str, ca.SX]:
    """The lever geometry shared by the hinged trebuchets (the paper's letters): the lever at
    ``u`` from the vertical (long arm down at u = 0) about ``pivot``, the hanger at ``v`` and
    the sling at ``w`` relative to the lever. Returns the arm ends, the counterweight ``r1``
    (hanger l4 from the short end l1) and the payload ``r2`` (sling l3 from the long end l2)."""
    u, v, w = (s.q[n] for n in ("u", "v", "w"))
    l1, l2, l3, l4 = (s.p[n] for n in ("l1", "l2", "l3", "l4"))
    short_end = pivot + ca.vertcat(-l1 * ca.sin(u), l1 * ca.cos(u))
    long_end = pivot + ca.vertcat(l2 * ca.sin(u), -l2 * ca.cos(u))
    return {"short_end": short_end, "long_end": long_end,
            "r1": short_end + ca.vertcat(l4 * ca.sin(u + v), -l4 * ca.cos(u + v)),
            "r2": long_end + ca.vertcat(-l3 * ca.sin(u - w), l3 * ca.cos(u - w))}


def build() -> Model:
    """Derive M1 from its geometry."""
    s = Symbols(["u", "v", "w"], ["m1", "m2", "l1", "l2", "l3", "l4"])
    m1, m2 = s.p["m1"], s.p["m2"]
    geo = lever(s, ca.vertcat(0, 0))
    short_end, long_end, r1, r2 = geo["short_end"], geo["long_end"], geo["r1"], geo["r2"]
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
        ground=parse("-l2"),
        range_from="origin",
        links=(("short_end", "long_end"), ("short_end", "counterweight"), ("long_end", "container")),
    )
