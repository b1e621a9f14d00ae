"""M4: the rigid dumbbell (seed sec. 5.2, eqs 10-13).

Load 1 (m1) at (x, y), load 2 (m2) at (x + h sin w, y - h cos w): w is measured from the
downward vertical. The seed cases start at x = y = 0, w = pi/2 (rod horizontal, load 2 at
+x) and are thrown by two pulses: in the paper's convention Px = Dx(0), Py = Dw(0), Dy(0) = 0;
as physical impulses, J1 on load 1 along +x and J2 on load 2 along +y.
"""

from __future__ import annotations

from math import pi

import casadi as ca

from ..mechanics import Mechanism, Point, Symbols
from ..throw.spec import Model, Preset, PulseScheme

START = dict(x=0.0, y=0.0, w=pi / 2)


def _case(description: str, h: float, m1: float, m2: float, Px: float, Py: float, K: float) -> Preset:
    return Preset(description, dict(h=h, m1=m1, m2=m2), dict(START), dict(Px=Px, Py=Py, K=K))


def build() -> Model:
    """Derive M4 from its geometry."""
    s = Symbols(["x", "y", "w"], ["h", "m1", "m2"])
    x, y, w = s.q.values()
    h, m1, m2 = (s.p[n] for n in ("h", "m1", "m2"))
    r1 = ca.vertcat(x, y)
    r2 = ca.vertcat(x + h * ca.sin(w), y - h * ca.cos(w))
    mechanism = Mechanism("dumbbell", s, [Point("load1", r1, m1), Point("load2", r2, m2)])
    presets = {
        "paper": _case("seed 5.2 five-step example: h = 5, m1 = m2 = 25, Px = Py = 8.23", 5, 25, 25, 8.23, 8.23, 0),
        "example1": _case("seed 5.2 example 1: m1 = 25, m2 = 50, Px = Py = 16", 5, 25, 50, 16, 16, 0.05),
        "example1_swapped_masses": _case("seed 5.2 example 1 with m1 = 50, m2 = 25", 5, 50, 25, 16, 16, 0.05),
        "example2": _case("seed 5.2 example 2: m1 = m2 = 50, Px = 16, Py = 8.24", 5, 50, 50, 16, 8.24, 0.05),
        "example2_swapped": _case("seed 5.2 example 2, pulses swapped: Px = 8.24, Py = 16", 5, 50, 50, 8.24, 16, 0.05),
        "example3": _case("seed 5.2 example 3: m1 = m2 = 50, Px = 27, Py = 5, K = 15", 3, 50, 50, 27, 5, 15),
    }
    return Model(
        name="dumbbell",
        title="M4 rigid dumbbell",
        section="seed 5.2",
        mechanism=mechanism,
        kind="body",
        defaults=dict(h=5.0, m1=25.0, m2=25.0, g=9.81),
        initial=dict(START),
        presets=presets,
        spin="w",
        pulses=PulseScheme(paper={"Px": "x", "Py": "w"}, impulse={"J1": ("load1", 0.0), "J2": ("load2", pi / 2)}),
        ground=None,
        range_from="launch",
        links=(("load1", "load2"),),
    )
