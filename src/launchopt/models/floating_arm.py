"""M2: Floating-Arm Trebuchet (seed sec. 4.2, eqs 4-6).

Coordinates u (lever from the vertical) and v (sling from the horizontal). The counterweight
m1 slides down a vertical guide at A = (0, l1 cos u); the wheel rolls on the track y = 0 at
(-l1 sin u, 0); the payload m3 hangs at the arm end plus (l3 cos v, -l3 sin v) (eq 6; eq 4
prints the opposite sign of the l3 cos v term). The beam terms of eq 5 are kept as printed.
Throw towards +x; range from the guide line x = 0; ground at the payload's start height.
"""

from __future__ import annotations

from math import pi

import casadi as ca

from ..mechanics import Mechanism, Point, Symbols
from ..throw.spec import Model, Preset


def build() -> Model:
    """Derive M2 from its geometry (eqs 4-6)."""
    s = Symbols(["u", "v"], ["m1", "m3", "l1", "l2", "l3"])
    u, v = s.q.values()
    Du = s.qdot["u"]
    m1, m3, l1, l2, l3, g = (s.p[n] for n in ("m1", "m3", "l1", "l2", "l3", "g"))
    l0 = l1 + l2
    A = ca.vertcat(0, l1 * ca.cos(u))
    wheel = ca.vertcat(-l1 * ca.sin(u), 0)
    arm_end = ca.vertcat(-l0 * ca.sin(u), -l2 * ca.cos(u))
    payload = arm_end + ca.vertcat(l3 * ca.cos(v), -l3 * ca.sin(v))
    y_b = -0.5 * (l2 - l1) * ca.cos(u)
    mechanism = Mechanism(
        "floating_arm",
        s,
        [Point("counterweight", A, m1), Point("payload", payload, m3)],
        kinetic_extra=0.5 * l0 * (l1**2 - l1 * l2 + l2**2) * Du**2,
        potential_extra=g * l0 * y_b,
        markers=[("wheel", wheel), ("arm_end", arm_end)],
    )
    paper = dict(m1=2000.0, m3=50.0, l1=3.0, l2=2.57, l3=3.6, g=9.81)
    return Model(
        name="floating_arm",
        title="M2 Floating-Arm Trebuchet",
        section="seed 4.2",
        mechanism=mechanism,
        kind="trebuchet",
        defaults=paper,
        initial=dict(u=pi / 4, v=0.0),
        presets={
            "paper": Preset(
                "seed 4.2 test case (the paper's m2 = 50 is the payload m3), released at t = 1.1",
                parameters=paper,
                initial=dict(u=pi / 4, v=0.0),
                launch=dict(t_release=1.1),
            )
        },
        payload="payload",
        ground=None,
        range_from="origin",
        links=(("counterweight", "arm_end"), ("arm_end", "payload")),
    )
