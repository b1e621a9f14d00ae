"""M3: the pendulum dumbbell (seed sec. 5.1) with the correct potential.

Load 1 (m1) at the moving reference point (u, v) (v is its height), load 2 (m2) at
(u + h sin w, v - h cos w). The potential is g (m1 y1 + m2 y2); the paper's eq 8,
P = -y g (2 m1 + m2), is physically wrong (see problems/paper/ for a custom mechanism that
integrates it and reproduces the paper's pictures). With the correct potential M3 is M4 with
other letters.
"""

from __future__ import annotations

from math import pi

import casadi as ca

from ..mechanics import Mechanism, Point, Symbols
from ..throw.spec import Model, Preset, PulseScheme

START = dict(u=0.0, v=0.0, w=pi / 2)


def _case(description: str, h: float, Dw: float, Du: float, Dv: float = 0.0) -> Preset:
    return Preset(description, dict(h=h, m1=1.0, m2=1.0), dict(START, Du=Du, Dv=Dv, Dw=Dw))


def build() -> Model:
    """Derive M3 from its geometry."""
    s = Symbols(["u", "v", "w"], ["h", "m1", "m2"])
    u, v, w = s.q.values()
    h, m1, m2 = (s.p[n] for n in ("h", "m1", "m2"))
    r1 = ca.vertcat(u, v)
    r2 = ca.vertcat(u + h * ca.sin(w), v - h * ca.cos(w))
    mechanism = Mechanism("pendulum_dumbbell", s, [Point("load1", r1, m1), Point("load2", r2, m2)])
    return Model(
        name="pendulum_dumbbell",
        title="M3 pendulum dumbbell (correct potential)",
        section="seed 5.1",
        mechanism=mechanism,
        kind="body",
        defaults=dict(h=2.0, m1=1.0, m2=1.0, g=9.81),
        initial=dict(START),
        presets={
            "fig10": _case("seed fig. 10: Dw = 18, Du = 13.5 (paper T = 2.5)", 2, 18, 13.5),
            "fig12": _case("seed fig. 12, plunging: Dw = 25, Du = 10 (paper T = 3.4)", 2, 25, 10),
            "fig14": _case("seed fig. 14, flat: Dw = 10, Du = 25 (paper T = 1.4)", 2, 10, 25),
            "fig15": _case("seed fig. 15: Dw = Du = 16 (paper T = 2.17)", 2, 16, 16),
            "fig17": _case("seed fig. 17, example 2: h = 4, Dw = Du = Dv = 9.25", 4, 9.25, 9.25, 9.25),
        },
        spin="w",
        pulses=PulseScheme(paper={"Px": "u", "Py": "w"}, impulse={"J1": ("load1", 0.0), "J2": ("load2", pi / 2)}),
        ground=None,
        range_from="launch",
        links=(("load1", "load2"),),
    )
