"""Drag-coefficient correlations, as floats and as CasADi expressions (one definition each).

``clift_grace_weber(Re)``: the smooth-sphere drag curve of Clift, Grace and Weber (*Bubbles,
Drops and Particles*, 1978, Table 5.2), ten pieces in ``w = log10(Re)``; pytrebuchet's
default. Its first piece (Re <= 0.01) is ``3/16 + 24/Re`` as published (pytrebuchet writes
``9/2 + 24/Re``; the two differ only below 0.01, a speed of micrometres per second for a
ball, never reached in a throw).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import casadi as ca

#: (upper Reynolds number of the piece, Cd(Re, w)) from low to high Re; the last piece has no
#: upper end. Each piece holds up to and including its upper Reynolds number.
_CGW_PIECES: tuple[tuple[float, Callable], ...] = (
    (1e-2, lambda re, w, pw, e10: 3 / 16 + 24 / re),
    (20.0, lambda re, w, pw, e10: 24 / re * (1 + 0.1315 * pw(re, 0.82 - 0.05 * w))),
    (260.0, lambda re, w, pw, e10: 24 / re * (1 + 0.1935 * pw(re, 0.6305))),
    (1.5e3, lambda re, w, pw, e10: e10(1.6435 - 1.1242 * w + 0.1558 * w * w)),
    (1.2e4, lambda re, w, pw, e10: e10(-2.4571 + 2.5558 * w - 0.9295 * w * w + 0.1049 * w * w * w)),
    (4.4e4, lambda re, w, pw, e10: e10(-1.9181 + 0.6370 * w - 0.0636 * w * w)),
    (3.38e5, lambda re, w, pw, e10: e10(-4.3390 + 1.5809 * w - 0.1546 * w * w)),
    (4e5, lambda re, w, pw, e10: 29.78 - 5.3 * w),
    (1e6, lambda re, w, pw, e10: 0.1 * w - 0.49),
    (math.inf, lambda re, w, pw, e10: 0.19 - 8e4 / re),
)


def clift_grace_weber(re: float) -> float:
    """Drag coefficient of a smooth sphere at the Reynolds number ``re`` (> 0)."""
    if not re > 0:
        raise ValueError(f"the Reynolds number must be positive, got {re}")
    w = math.log10(re)
    for upper, piece in _CGW_PIECES:
        if re <= upper:
            return piece(re, w, math.pow, lambda e: 10.0**e)
    raise AssertionError("unreachable")


def clift_grace_weber_sx(re):
    """:func:`clift_grace_weber` as a CasADi expression (SX or MX)."""
    w = ca.log10(re)
    pw = lambda a, b: a**b  # noqa: E731
    e10 = lambda e: 10**e  # noqa: E731
    value = _CGW_PIECES[-1][1](re, w, pw, e10)
    for upper, piece in reversed(_CGW_PIECES[:-1]):
        value = ca.if_else(re <= upper, piece(re, w, pw, e10), value)
    return value
