"""The standard hinged-counterweight trebuchet (HCW) that the peer tools model.

The lever of M1 (seed 4.1) with everything a built machine has: the lever pivots at the
height ``h`` above the ground y = 0 (pivot at x = 0, the throw towards +x); the arm has a
mass ``ma`` with its centre of gravity ``la`` from the pivot on the long side and an inertia
``Ia`` about that centre; the counterweight ``m1`` hangs on a hinge ``l4`` from the short end
and has its own inertia ``Iw`` about its centre (0: a point); the projectile ``m2`` is a point
at the end of the sling ``l3``. Coordinates as M1: ``u`` the lever from the vertical (long
arm down at 0), ``v`` the hanger and ``w`` the sling relative to the lever.

The throw has three phases:

- ``ground``: the projectile starts on the ground and slides on it (frictionless,
  ``y = 0`` held by a Lagrange multiplier, the ``normal_force``) until the normal force
  falls through zero: ``lift_off``;
- ``sling``: the projectile swings free in the sling until the release: by default when its
  velocity angle above the horizontal falls through ``release_angle`` while it moves forwards
  and upwards, or at a time;
- ``flight``: the projectile flies as a point with the file's drag and lands on y = 0.

The start rule is the peer tools' (``pytrebuchet``): at rest, the long arm's tip on the
ground (u = asin(h / l2) - pi/2), or at 55 degrees from the horizontal when the arm cannot
reach the ground (l2 <= h); the counterweight hangs; the sling lies on the ground pointing
forwards when it reaches it, otherwise it hangs and the ground phase is skipped. Distance is
the landing x, from the pivot. ``sling_tension`` (the force in the sling, from the
projectile's equation of motion with gravity and the ground's force) is reported along the
ground and sling phases.
"""

from __future__ import annotations

import casadi as ca

from ..expr import parse
from ..mechanics import Mechanism, Point, Symbols
from ..throw.spec import Condition, Contact, LaunchPhase, Model, OnEvent, Preset, Tension
from .vehicle_trebuchet import lever

#: The arm's angle from the horizontal when it cannot reach the ground (pytrebuchet).
HIGH_ARM = "55*pi/180"

#: The arm's start angle from the horizontal, and the height of its long end above the ground.
ARM_ANGLE = f"if(l2 > h, asin(h/l2), {HIGH_ARM})"
TIP_HEIGHT = f"h - l2*sin({ARM_ANGLE})"

#: pytrebuchet's test case (tests/test_simulation.py, the projectile touching the ground).
PYTREBUCHET = dict(l1=1.75, l2=6.8, l3=6.83, l4=2.0, h=5.0, m1=100.0, m2=4.0, ma=10.7, Ia=65.0, la=2.52, Iw=0.0)

#: Virtual Trebuchet's default machine (SI, as its simulator receives it).
VIRTUAL_TREBUCHET = dict(l1=0.5334, l2=2.0702016, l3=2.0826984, l4=0.6096, h=1.524, m1=44.493624, m2=0.1487808,
                         ma=4.83084, Ia=2.72903943481344, la=0.768096, Iw=0.042140818944)


def build() -> Model:
    """Derive the HCW from its geometry."""
    s = Symbols(["u", "v", "w"], ["m1", "m2", "ma", "Ia", "la", "Iw", "l1", "l2", "l3", "l4", "h"])
    u = s.q["u"]
    Du, Dv = s.qdot["u"], s.qdot["v"]
    m1, m2, ma, Ia, la, Iw, h = (s.p[n] for n in ("m1", "m2", "ma", "Ia", "la", "Iw", "h"))
    pivot = ca.vertcat(0, h)
    geo = lever(s, pivot)
    arm_cg = pivot + ca.vertcat(la * ca.sin(u), -la * ca.cos(u))
    mechanism = Mechanism(
        "hinged_counterweight",
        s,
        [Point("counterweight", geo["r1"], m1), Point("projectile", geo["r2"], m2), Point("arm", arm_cg, ma)],
        kinetic_extra=0.5 * Ia * Du**2 + 0.5 * Iw * (Du + Dv) ** 2,
        markers=[("pivot", pivot), ("short_end", geo["short_end"]), ("long_end", geo["long_end"])],
    )
    u0 = parse(f"{ARM_ANGLE} - pi/2")
    # the sling lies on the ground pointing forwards (its angle from the horizontal is
    # asin(-tip / l3)), or hangs when it does not reach the ground
    w0 = parse(f"{ARM_ANGLE} - pi/2 + if(l3 > {TIP_HEIGHT}, pi/2 + asin(({TIP_HEIGHT})/l3), pi)")
    sling = Tension("projectile", "long_end")
    phases = (
        LaunchPhase("ground", end=OnEvent(parse("normal_force"), -1, "lift_off"),
                    contacts=(Contact("normal_force", "projectile", parse("y")),),
                    forces={"sling_tension": sling},
                    when=Condition(parse("l3"), ">", parse(TIP_HEIGHT))),
        LaunchPhase("sling", forces={"sling_tension": sling}),
    )
    presets = {
        "pytrebuchet": Preset("pytrebuchet's test case (tests/test_simulation.py): released at 45 degrees",
                              parameters=PYTREBUCHET, launch=dict(release_angle=0.7853981633974483)),
        "virtual_trebuchet": Preset("Virtual Trebuchet's default machine, released at 45 degrees",
                                    parameters=VIRTUAL_TREBUCHET, launch=dict(release_angle=0.7853981633974483)),
    }
    return Model(
        name="hinged_counterweight",
        title="hinged-counterweight trebuchet",
        section="peer tools",
        mechanism=mechanism,
        kind="trebuchet",
        defaults=dict(PYTREBUCHET, g=9.81),
        initial={"u": u0, "v": parse(f"pi/2 - ({ARM_ANGLE})"), "w": w0},
        presets=presets,
        payload="projectile",
        ground=parse("0"),
        range_from="origin",
        links=(("short_end", "long_end"), ("short_end", "counterweight"), ("long_end", "projectile")),
        phases=phases,
        release="angle",
    )
