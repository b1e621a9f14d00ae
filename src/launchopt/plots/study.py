"""Pictures of a study: maps of the objective and the design over two swept parameters (cases
without an optimum marked), curves over one, and firing tables."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from ..study.store import read_store
from ..units import Units

NOT_OPTIMAL = "#bdbdbd"


def save_study_plot(store_path: str | Path, png: str | Path, units: Units | None = None) -> Path:
    """Draw the study in ``store_path`` into ``png``: a firing table, or a sweep over one or
    two parameters (more: the first two, at the first value of the others); ``units`` label
    the axes (default: none)."""
    label = units.label if units is not None else (lambda name: name)
    meta, rows = read_store(store_path)
    grid = json.loads(meta["grid"])
    variables = json.loads(meta["variables"])
    title = f"{Path(meta['problem']).stem}" + (f"  (--set {_sets(meta)})" if _sets(meta) else "")
    objective = meta.get("objective") or "objective"
    if meta["kind"] == "table":
        fig = _table_figure(rows, next(iter(grid)), variables, json.loads(meta.get("limits", "{}")), title, label)
    elif len(grid) == 1:
        fig = _curve_figure(rows, next(iter(grid)), variables, title, objective, label)
    else:
        fig = _map_figure(rows, grid, variables, title, objective, label)
    png = Path(png)
    FigureCanvasAgg(fig)
    fig.savefig(png, dpi=110)
    return png


def _subplots(nrows: int, ncols: int, figsize, **kwargs):
    """A figure (no pyplot: no global state) and its axes, as ``plt.subplots`` gives them."""
    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(nrows, ncols, **kwargs)
    return fig, axes


def _sets(meta) -> str:
    return " ".join(f"{k}={v}" for k, v in json.loads(meta.get("overrides", "{}")).items())


def _map_figure(rows, grid: dict, variables: list[str], title: str, objective: str, label=str):
    (xn, xs), (yn, ys) = list(grid.items())[:2]
    others = {k: v[0] for k, v in list(grid.items())[2:]}
    xs, ys = np.array(xs), np.array(ys)
    fields = ["objective", *variables]
    data = {f: np.full((len(ys), len(xs)), np.nan) for f in fields}
    status = np.full((len(ys), len(xs)), "missing", dtype=object)
    for r in rows:
        p = r["parameters"]
        if any(not math.isclose(p[k], v) for k, v in others.items()):
            continue
        i, j = int(np.argmin(np.abs(ys - p[yn]))), int(np.argmin(np.abs(xs - p[xn])))
        status[i, j] = r["status"]
        if r["status"] == "optimal":
            data["objective"][i, j] = r["objective"]
            for v in variables:
                data[v][i, j] = r["variables"].get(v, np.nan)
    fig, axes = _subplots(1, len(fields), (4.6 * len(fields), 4.2), squeeze=False)
    bad = status != "optimal"
    for ax, f in zip(axes[0], fields):
        z = np.ma.masked_invalid(data[f])
        mesh = ax.pcolormesh(xs, ys, z, shading="nearest", cmap="viridis")
        if np.isfinite(data[f]).sum() >= 4 and len(xs) > 1 and len(ys) > 1:
            cs = ax.contour(xs, ys, z, levels=8, colors="white", linewidths=0.7)
            ax.clabel(cs, fontsize=7, fmt="%.4g")
        if bad.any():  # every case without an optimum: grey, with its status's marker
            ax.pcolormesh(xs, ys, np.ma.masked_where(~bad, np.ones_like(data[f])), shading="nearest",
                          cmap=ListedColormap([NOT_OPTIMAL]))
            for st, marker in (("out_of_reach", "x"), ("failed", "s"), ("error", "!"), ("missing", ".")):
                ii, jj = np.nonzero(status == st)
                if ii.size:
                    ax.scatter(xs[jj], ys[ii], marker=marker if marker != "!" else "v", s=18, color="#b2182b",
                               label=st.replace("_", " "))
        fig.colorbar(mesh, ax=ax, shrink=0.9)
        ax.set_xlabel(label(xn))
        ax.set_ylabel(label(yn))
        ax.set_title(objective if f == "objective" else f"design variable {label(f)}")
    handles = [Patch(color=NOT_OPTIMAL, label="no optimum")]
    markers = axes[0][0].get_legend_handles_labels()
    fig.legend(handles + markers[0], ["no optimum"] + markers[1], loc="outside lower center", ncol=5, fontsize=8)
    sliced = ", ".join(f"{k} = {v:g}" for k, v in others.items())
    counts = f"{int((~bad).sum())} of {bad.size} cases optimal"
    fig.suptitle(f"{title}: optimum over {xn} and {yn}" + (f" at {sliced}" if sliced else "") + f" — {counts}")
    return fig


def _curve_figure(rows, name: str, variables: list[str], title: str, objective: str, label=str):
    fields = ["objective", *variables]
    rows = sorted(rows, key=lambda r: r["parameters"][name])
    x = np.array([r["parameters"][name] for r in rows])
    ok = np.array([r["status"] == "optimal" for r in rows])
    fig, axes = _subplots(len(fields), 1, (7, 2.3 * len(fields)), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, f in zip(axes, fields):
        y = np.array([r["objective"] if f == "objective" else r["variables"].get(f, np.nan) for r in rows])
        ax.plot(x[ok], y[ok], "o-", ms=3)
        for xi in x[~ok]:
            ax.axvspan(xi - 0.5 * _spacing(x), xi + 0.5 * _spacing(x), color=NOT_OPTIMAL, lw=0)
        ax.set_ylabel(objective if f == "objective" else label(f))
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel(label(name))
    fig.suptitle(f"{title}: optimum against {name}" + (f" (grey: {int((~ok).sum())} cases without an optimum)"
                                                       if (~ok).any() else ""))
    return fig


def _spacing(x: np.ndarray) -> float:
    return float(np.min(np.diff(np.unique(x)))) if np.unique(x).size > 1 else 1.0


def _table_figure(rows, name: str, variables: list[str], limits: dict, title: str, label=str):
    """The table over its own span (design above, revolutions and flight time below), and
    beneath it a strip of the launcher's reachable range with the table's span marked, so that
    limits far from the table do not squash it."""
    rows = sorted(rows, key=lambda r: r["parameters"][name])
    x = np.array([r["parameters"][name] for r in rows])
    ok = np.array([r["status"] == "optimal" for r in rows])
    fig = Figure(figsize=(7.5, 7.4), layout="constrained")
    top, bottom, reach = fig.subplots(3, 1, gridspec_kw={"height_ratios": [3, 2, 0.75]})
    bottom.sharex(top)
    for v in variables:
        y = np.array([r["variables"].get(v, np.nan) for r in rows])
        top.plot(x[ok], y[ok], "o-", ms=3, label=label(v))
    top.set_ylabel("design")
    revs = np.array([r["quantities"].get("revolutions", np.nan) for r in rows])
    bottom.plot(x[ok], revs[ok], "o-", ms=3, color="tab:purple", label="revolutions")
    bottom.set_ylabel("revolutions")
    flight = np.array([r["quantities"].get("flight_time", np.nan) for r in rows])
    twin = bottom.twinx()
    twin.plot(x[ok], flight[ok], "--", color="tab:gray", label="flight time")
    twin.set_ylabel(label("flight_time").replace("flight_time", "flight time"))
    lo, hi = (_limit(limits.get(k)) for k in ("min", "max"))
    span = float(x.max() - x.min()) if x.size > 1 else max(abs(float(x[0])) if x.size else 1.0, 1.0)
    left, right = float(x.min()) - 0.04 * span, float(x.max()) + 0.04 * span
    for ax in (top, bottom):
        for value in (lo, hi):  # a limit inside the table's span: where the table stops
            if value is not None and left <= value <= right:
                ax.axvline(value, color=LIMIT, ls=":", lw=1.2)
        for xi in x[~ok]:
            ax.axvspan(xi - 0.5 * _spacing(x), xi + 0.5 * _spacing(x), color=NOT_OPTIMAL, lw=0)
        ax.grid(alpha=0.3)
    top.set_xlim(left, right)
    top.tick_params(labelbottom=False)
    top.legend(fontsize=8, loc="best")
    lines = bottom.get_legend_handles_labels()[0] + twin.get_legend_handles_labels()[0]
    bottom.legend(lines, [h.get_label() for h in lines], fontsize=8, loc="best")
    bottom.set_xlabel(f"target range: {label(name)}")
    _reach_strip(reach, float(x.min()), float(x.max()), lo, hi)
    fig.suptitle(f"{title}: firing table" + (f" (grey: {int((~ok).sum())} without an optimum)" if (~ok).any() else ""))
    return fig


LIMIT = "#b2182b"


def _limit(value) -> float | None:
    return float(value) if value is not None and math.isfinite(value) else None


def _reach_strip(ax, a: float, b: float, lo: float | None, hi: float | None) -> None:
    """The launcher's reachable ranges as a bar on a number line, the table's span [a, b] on it."""
    known = [v for v in (lo, hi) if v is not None]
    left, right = min([a, *known]), max([b, *known])
    pad = 0.03 * max(right - left, 1e-9)
    scale = max(abs(left), abs(right), 1.0)
    fmt = lambda v: f"{0.0 if abs(v) < 1e-9 * scale else v:.5g}"  # noqa: E731 - round-off as 0
    if lo is not None and hi is not None:
        ax.barh(0, hi - lo, left=lo, height=0.5, color="0.85", ec="0.55", lw=0.8, label="reachable")
    ax.barh(0, max(b - a, 1e-3 * (right - left)), left=a, height=0.5, color="tab:blue", alpha=0.8,
            label="this table")
    for value, text, ha in ((lo, "shortest reachable", "left"), (hi, "longest reachable", "right")):
        if value is not None:
            ax.plot([value, value], [-0.35, 0.35], color=LIMIT, lw=1.5)
            ax.text(value, 0.42, f"{text} {fmt(value)}", ha=ha, va="bottom", fontsize=8, color=LIMIT)
    missing = [t for v, t in ((lo, "shortest"), (hi, "longest")) if v is None]
    if missing:
        ax.text(0.5, -0.55, f"{' and '.join(missing)} reachable range not determined", transform=ax.transAxes,
                ha="center", va="top", fontsize=8, color=LIMIT)
    ax.text(0.5 * (a + b), -0.35, f"table {fmt(a)} .. {fmt(b)}", ha="center", va="top", fontsize=8,
            color="tab:blue")
    ax.set_xlim(left - pad, right + pad)
    ax.set_ylim(-1.0, 1.2)
    ax.set_yticks([])
    ax.set_title("the launcher's reach (the table's span in blue)", fontsize=9)
    ax.spines[["left", "right", "top"]].set_visible(False)
