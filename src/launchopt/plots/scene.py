"""The picture of a battery: the launchers, every shot's trajectory, the impact points over
the fire area (points no launcher reaches marked)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..simulate.trajectory import Trajectory
from ..study.battery import Battery
from .throw import DPI, GROUND, _num, draw_terrain

#: Colours of the launchers, in order.
LAUNCHER_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive",
                    "tab:cyan")
FIRE = "#d62728"


def _shift(traj: Trajectory, position: float) -> float:
    """What to add to a trajectory's x so that its range's origin sits at the launcher."""
    return position - traj.origin


def _path(traj: Trajectory) -> np.ndarray:
    """The flying body's path: the payload from its start (trebuchet), or the centre of mass."""
    if traj.kind == "trebuchet":
        payload = next(iter(traj.flight.points))
        return np.vstack([traj.launch.points[payload], traj.flight.points[payload]])
    return traj.flight.com


def _machine(ax, traj: Trajectory, dx: float, colour: str) -> None:
    """The machine at its start (links and points), moved by ``dx``."""
    phase = traj.phases[0]
    pos = {name: p[0] + [dx, 0.0] for name, p in phase.points.items()}
    for a, b in traj.links:
        if a in pos and b in pos:
            ax.plot(*np.transpose([pos[a], pos[b]]), color="0.25", lw=1.6, solid_capstyle="round", zorder=5)
    for name, xy in pos.items():
        massive = not traj.loads or name in traj.loads
        ax.plot(*xy, "o", ms=4.5 if massive else 3, color=colour if massive else "white", mec="0.2", mew=0.6,
                zorder=6)


def plot_battery(battery: Battery, trajectories: Sequence[Trajectory | None], path: str | Path | None = None,
                 units: str = "(conditional units)") -> Figure:
    """The battery's scene.

    Parameters
    ----------
    battery
        The solved battery.
    trajectories
        The verified throw of each shot, None where no launcher reaches the point (see
        :func:`launchopt.study.battery.shot_trajectories`).
    path
        Where to write a PNG; None draws only.
    units
        The axes' unit label.

    Returns
    -------
    Figure
    """
    fig = Figure(figsize=(11.0, 5.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    shown = [t for t in trajectories if t is not None]
    ground = float(shown[0].ground) if shown else 0.0
    xs = [*battery.launchers, *battery.targets, *(battery.area or ())]
    ys = [ground]
    for shot, traj in zip(battery.shots, trajectories):
        if traj is None:
            continue
        p = _path(traj) + [_shift(traj, shot.position), 0.0]
        xs += [float(p[:, 0].min()), float(p[:, 0].max())]
        ys += [float(p[:, 1].min()), float(p[:, 1].max())]
    lo, hi = min(xs), max(xs)
    pad = 0.04 * max(hi - lo, 1.0)
    top = max(ys) + 0.08 * max(max(ys) - min(ys), 1.0)
    depth = 0.08 * max(top - ground, 1.0)
    draw_terrain(ax, None, ground, label=f"ground (y = {_num(ground)})")
    if battery.area is not None:
        a, b = battery.area
        ax.axvspan(a, b, color=FIRE, alpha=0.08, lw=0, zorder=0)
        ax.plot([a, b], [ground, ground], color=FIRE, lw=5, alpha=0.6, solid_capstyle="butt", zorder=2,
                label=f"fire area {a:.4g} .. {b:.4g}")
    used: set[int] = set()
    for shot, traj in zip(battery.shots, trajectories):
        if traj is None:
            continue
        colour = LAUNCHER_COLOURS[shot.launcher % len(LAUNCHER_COLOURS)]
        p = _path(traj) + [_shift(traj, shot.position), 0.0]
        ax.plot(p[:, 0], p[:, 1], color=colour, lw=1.3, alpha=0.85, zorder=3)
        ax.plot(shot.target, traj.landing.y, "v", ms=8, color=colour, mec="black", mew=0.7, zorder=7)
        used.add(shot.launcher)
    for k, position in enumerate(battery.launchers):
        colour = LAUNCHER_COLOURS[k % len(LAUNCHER_COLOURS)]
        count = sum(s.launcher == k for s in battery.shots)
        traj = next((t for s, t in zip(battery.shots, trajectories) if t is not None and s.launcher == k), None) \
            or (shown[0] if shown else None)
        if traj is not None:
            _machine(ax, traj, _shift(traj, position), colour)
        ax.plot(position, ground - 0.35 * depth, "^", ms=11, color=colour, mec="black", mew=0.8, zorder=7,
                label=f"launcher {k} at x = {position:g}: {count} shot{'s' * (count != 1)}")
    missed = battery.unreachable
    if missed:
        ax.plot([s.target for s in missed], [ground] * len(missed), "X", ms=10, color=FIRE, mec="black", mew=0.6,
                zorder=8, ls="none", label=f"unreachable: {', '.join(f'{s.target:g}' for s in missed[:6])}"
                                           + (", ..." if len(missed) > 6 else ""))
    if len(battery.shots) <= 16:
        for shot in battery.shots:
            ax.annotate(f"{shot.target:g}", (shot.target, ground), xytext=(0, -12), textcoords="offset points",
                        ha="center", va="top", fontsize=7, color="0.25")
    ax.plot([], [], "v", color="0.6", mec="black", ms=8, ls="none", label="impact point (colour: its launcher)")
    if shown:
        what = "centre of mass" if shown[0].kind == "body" else next(iter(shown[0].flight.points))
        ax.plot([], [], color="0.5", lw=1.3, label=f"trajectory of the {what} (colour: its launcher)")
    ax.set_xlim(lo - pad, hi + pad)
    ax.set_ylim(ground - 2.2 * depth, top)
    ax.set_xlabel(f"x along the battery {units}")
    ax.set_ylabel(f"height {units}")
    ax.grid(True, lw=0.4, alpha=0.5)
    ax.spines[["top", "right"]].set_visible(False)
    ax.tick_params(axis="x", colors="0.2")
    ax.axhline(ground, color=GROUND, lw=0)  # keeps the ground in the autoscale (no ink)
    reached = len(battery.shots) - len(missed)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncols=3, fontsize=8, frameon=False)
    fig.suptitle(f"{battery.problem}: {len(battery.launchers)} launcher{'s' * (len(battery.launchers) != 1)}, "
                 f"{reached} of {len(battery.shots)} impact points reached, each by the launcher with the "
                 f"{'least' if battery.sense == 'minimize' else 'greatest'} {battery.objective} "
                 f"(total {battery.total:.6g})", fontsize=10)
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=DPI)
    return fig
