"""The firing-table picture: the table over its own span, the launcher's reach beside it."""

from __future__ import annotations

import math

from launchopt.plots.study import _table_figure


def rows(ranges):
    return [{"parameters": {"target": r}, "status": "optimal", "variables": {"J1": 18 * r, "J2": 845.0},
             "quantities": {"revolutions": 3.0, "flight_time": 3.27}} for r in ranges]


def texts(ax):
    return [t.get_text() for t in ax.texts]


def test_the_table_is_drawn_over_its_own_span_and_the_reach_beside_it():
    """Targets 20..60 of a launcher that reaches 0 (round-off 1.44e-11) to 802: the design
    panels span 20..60, not 0..802; the strip below holds both limits, the tiny one shown as 0."""
    fig = _table_figure(rows(range(20, 61, 5)), "target", ["J1", "J2"], {"min": 1.44e-11, "max": 802.015},
                        "dumbbell_min_pulse")
    top, bottom, reach = fig.axes[:3]
    lo, hi = top.get_xlim()
    assert 18 <= lo < 20 and 60 < hi <= 62
    assert bottom.get_xlim() == (lo, hi)
    assert "shortest reachable 0" in texts(reach) and "longest reachable 802.01" in texts(reach)
    assert reach.get_xlim()[0] < 0 and reach.get_xlim()[1] > 802
    assert not top.texts  # no limit labels under the legend


def test_a_limit_inside_the_table_is_marked_there_and_unknown_limits_are_said():
    fig = _table_figure(rows(range(20, 61, 5)), "target", ["J1", "J2"], {"min": math.nan, "max": 50.0}, "t")
    top, _, reach = fig.axes[:3]
    assert any(abs(line.get_xdata()[0] - 50.0) < 1e-12 for line in top.lines if len(set(line.get_xdata())) == 1)
    assert any("shortest reachable range not determined" in t for t in texts(reach))
