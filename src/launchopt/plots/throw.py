"""Pictures of a throw: trajectory with snapshots of the body, phase portraits, energy.

This is the only module of launchopt that imports matplotlib. Every figure is a plain
:class:`matplotlib.figure.Figure` drawn on the non-interactive Agg canvas (no pyplot, no
display, no global state): a figure that is not returned is freed with its last reference.

Conventions follow the seed paper: lengths, times and rates in "conditional units" unless
the problem is in SI (pass its :class:`~launchopt.units.Units`), angles in radians;
trebuchets are drawn during their launch phase (the machine) and their payload in flight,
free bodies (dumbbells) during their flight.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..simulate.trajectory import Phase, Trajectory
from ..units import Units

UNITS = "(conditional units)"
DPI = 150

#: Colours of the massive loads in drawing order; the payload of a trebuchet is PAYLOAD.
LOAD_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown")
PAYLOAD = "tab:red"
COM = "black"
GROUND = "#8c6d46"
MARKER_PATH = "0.55"


# --------------------------------------------------------------------------- helpers
@dataclass(frozen=True)
class _Info:
    """What the pictures need to know about the model beyond the trajectory itself."""

    title: str
    masses: frozenset[str] | None  # names of the massive points; None when unknown
    units: Units | None = None

    def axis(self, name: str) -> str:
        """The unit of an axis showing ``name``: ``(m)``, ``(conditional units)``, ``(rad)``."""
        return self.units.axis(name) if self.units is not None else UNITS

    def suffix(self, name: str) -> str:
        """`` m`` after a value of ``name`` (nothing in conditional units)."""
        return self.units.suffix(name) if self.units is not None else ""


def _info(traj: Trajectory, units: Units | None = None) -> _Info:
    """Title and massive points, as the trajectory records them (older JSON: names only)."""
    return _Info(traj.title or traj.model, frozenset(traj.loads) if traj.loads else None, units)


def _new_figure(width: float, height: float, layout: str = "constrained") -> Figure:
    """A figure on its own Agg canvas (no pyplot): freed with its last reference."""
    fig = Figure(figsize=(width, height), layout=layout)
    FigureCanvasAgg(fig)
    return fig


def _png_path(path: str | Path) -> Path:
    path = Path(path)
    return path if path.suffix else path.with_suffix(".png")


def _save(fig: Figure, path: str | Path) -> Path:
    path = _png_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _snapshot_indices(phase: Phase, n: int) -> np.ndarray:
    """Samples nearest to ``n`` evenly spaced times from start to end (one: the end).

    Samples, not interpolation, so that a drawn linkage keeps its lengths.
    """
    if n <= 0:
        return np.zeros(0, dtype=int)
    if n == 1:
        return np.array([len(phase.t) - 1])
    times = np.linspace(phase.t[0], phase.t[-1], n)
    return np.unique(np.abs(phase.t[None, :] - times[:, None]).argmin(axis=1))


def _is_stationary(path: np.ndarray, scale: float) -> bool:
    return bool(np.ptp(path, axis=0).max() <= 1e-9 * scale)


def _guide(path: np.ndarray, scale: float) -> tuple[int, float, float, float] | None:
    """A point sliding on a vertical or horizontal line: (axis held fixed, its value, lo, hi)."""
    spread = np.ptp(path, axis=0)
    for fixed, moving in ((0, 1), (1, 0)):
        if spread[fixed] <= 1e-9 * scale < spread[moving]:
            return fixed, float(path[0, fixed]), float(path[:, moving].min()), float(path[:, moving].max())
    return None


def _fade(n: int) -> np.ndarray:
    """Grey levels from light (early) to dark (late) for ``n`` snapshots."""
    return np.linspace(0.75, 0.0, n) if n > 1 else np.zeros(max(n, 0))


def _extent(arrays: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    pts = np.vstack([np.atleast_2d(a) for a in arrays])
    return pts.min(axis=0), pts.max(axis=0)


def _stats(traj: Trajectory, info: _Info | None = None) -> str:
    u = info.suffix if info is not None else (lambda name: "")
    parts = [f"range {traj.range:.4g}{u('range')}", f"flight time {traj.flight_time:.4g}{u('t')}"]
    if traj.kind == "body":
        parts.append(f"{traj.revolutions:.3g} revolutions")
    angle = np.degrees(traj.departure_angle)
    parts.append(f"departure {traj.departure_speed:.4g}{u('speed')} at {angle:.1f}\N{DEGREE SIGN}")
    parts.append(f"max height {traj.max_height:.4g}{u('x')}")
    return "    ".join(parts)


def _drag_text(traj: Trajectory) -> str:
    law, K = traj.drag.get("law", "none"), float(traj.drag.get("K", 0.0))
    if law != "none" and "Cd" in traj.drag:  # from a drag coefficient, an area and the air's density
        cd = traj.drag["Cd"]
        return f"quadratic drag, Cd {cd:g}" if isinstance(cd, float) else f"quadratic drag, Cd {cd}"
    return "no drag" if law == "none" or K == 0 else f"{law} drag K = {K:g}"


def _parameter_text(traj: Trajectory, per_line: int = 4) -> str:
    items = [f"{name} = {value:g}" for name, value in traj.parameters.items()]
    return "\n".join(", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line))


def _num(value: float, digits: int = 4) -> str:
    """``value`` to ``digits`` significant figures, round-off noise near zero shown as 0."""
    return f"{0.0 if abs(value) < 1e-12 else value:.{digits}g}"


def draw_terrain(ax: Axes, terrain: np.ndarray | None, ground: float, shade: bool = True,
                 label: str | None = None) -> None:
    """The ground: a level line at ``ground``, or the terrain's profile (x, height) samples,
    shaded below."""
    if terrain is None:
        ax.axhline(ground, color=GROUND, lw=1.5, zorder=1,
                   label=label or f"ground (landing height y = {_num(ground)})")
        if shade:
            ax.axhspan(ground - 1e6, ground, color=GROUND, alpha=0.12, lw=0, zorder=0)
        return
    x, y = terrain[:, 0], terrain[:, 1]
    ax.plot(x, y, color=GROUND, lw=1.5, zorder=1, label=label or "ground (terrain: the landing surface)")
    if shade:
        ax.fill_between(x, y, np.full_like(y, float(np.min(y)) - 1e6), color=GROUND, alpha=0.12, lw=0, zorder=0)


def _draw_ground(ax: Axes, traj: Trajectory, shade: bool = True) -> None:
    draw_terrain(ax, traj.terrain, traj.ground, shade)


def _low(traj: Trajectory) -> float:
    """The lowest ground height drawn (the level ground, or the terrain's lowest sample)."""
    return float(traj.ground) if traj.terrain is None else min(float(traj.ground), float(traj.terrain[:, 1].min()))


def _terrain_points(traj: Trajectory, points: Sequence[np.ndarray]) -> list[np.ndarray]:
    """The terrain's samples within the x extent of ``points`` (so that a roof is in view)."""
    if traj.terrain is None:
        return []
    lo, hi = _extent(points)
    inside = (traj.terrain[:, 0] >= lo[0]) & (traj.terrain[:, 0] <= hi[0])
    return [traj.terrain[inside]] if inside.any() else []


def _draw_range(ax: Axes, traj: Trajectory, depth: float) -> None:
    """Dimension line from the origin of range to the landing point, just below the ground."""
    base = _low(traj)
    y = base - depth
    x0, x1 = traj.origin, traj.landing.x
    ax.plot([x0, x0], [traj.ground_at(x0), y], color="0.35", lw=0.7)
    ax.plot([x1, x1], [traj.landing.y, y], color="0.35", lw=0.7)
    ax.annotate("", (x1, y), (x0, y), arrowprops=dict(arrowstyle="<|-|>", color="0.25", lw=0.9, shrinkA=0, shrinkB=0))
    ax.text(0.5 * (x0 + x1), y, f" range {traj.range:.4g} ", ha="center", va="center", fontsize=8,
            bbox=dict(boxstyle="square,pad=0.1", fc="white", ec="none"))


def _mark(ax: Axes, xy, label: str, marker: str, colour: str) -> None:
    ax.plot(*xy, marker=marker, ms=10 if marker == "*" else 8, color=colour, mec="black", mew=0.7, ls="none",
            zorder=7, label=label)


def _mark_ends(ax: Axes, traj: Trajectory) -> None:
    """Release (trebuchet) or launch (body) and landing, as legend entries."""
    if traj.release is not None:
        _mark(ax, (traj.release.x, traj.release.y), f"release, t = {traj.release.t:.4g}", "*", "gold")
    else:
        _mark(ax, (traj.departure.x, traj.departure.y), "launch (centre of mass)", "o", "white")
    _mark(ax, (traj.landing.x, traj.landing.y),
          f"landing, x = {traj.landing.x:.4g}, t = {traj.landing.t:.4g}", "v", "white")


def _load_colours(names: Sequence[str], payload: str | None) -> dict[str, str]:
    colours, k = {}, 0
    for name in names:
        if name == payload:
            colours[name] = PAYLOAD
        else:
            colours[name] = LOAD_COLOURS[k % len(LOAD_COLOURS)]
            k += 1
    return colours


def _time_label(ax: Axes, t: float, xy: np.ndarray, away: np.ndarray, grey: float):
    """Label a snapshot with its time, ``away`` (a direction) from the point ``xy``."""
    norm = float(np.hypot(*away))
    dx, dy = (away / norm if norm > 0 else np.array([0.0, 1.0])) * 13
    ink = min(grey, 0.45)
    return ax.annotate(f"{t:.2f}", xy, xytext=(dx, dy), textcoords="offset points", ha="center", va="center",
                       fontsize=7.5, color=(ink, ink, ink), zorder=8,
                       bbox=dict(boxstyle="round,pad=0.12", fc="white", ec="none", alpha=0.8))


def _draw_snapshots(ax: Axes, traj: Trajectory, phase: Phase, loads: dict[str, str], n: int,
                    sliders: Sequence[str] = (), label_at: str | None = None, dot: float = 6.0) -> None:
    """Drawings of the body at ``n`` evenly spaced times of ``phase``, light to dark.

    Links as grey lines, loads as dots of their colour, ``sliders`` (wheels on a track) as
    small open circles. Each snapshot is labelled with its time beside the point
    ``label_at`` (None: beside the middle of the first link; ``""``: no labels), unless it
    would sit on the label of an earlier snapshot (then that label gets both times).
    """
    indices = _snapshot_indices(phase, n)
    links = [(a, b) for a, b in traj.links if a in phase.points and b in phase.points]
    lo, hi = _extent(list(phase.points.values()))
    gap = 0.04 * float((hi - lo).max())
    centre = np.mean([p.mean(axis=0) for p in phase.points.values()], axis=0)
    labelled: list = []  # (anchor, text artist)
    for k, grey in zip(indices, _fade(len(indices))):
        shade = (grey, grey, grey)
        pos = {name: p[k] for name, p in phase.points.items()}
        for a, b in links:
            ax.plot(*np.transpose([pos[a], pos[b]]), color=shade, lw=2.0, solid_capstyle="round", zorder=4)
        for name in sliders:
            ax.plot(*pos[name], "o", ms=dot * 0.8, mfc="white", mec=shade, mew=1.0, zorder=5)
        for name, colour in loads.items():
            ax.plot(*pos[name], "o", ms=dot, color=to_rgba(colour, 1.0 - 0.6 * grey), mec=shade, mew=0.8, zorder=5)
        if label_at == "" or (label_at is None and not links):
            continue
        if label_at is not None:
            anchor, away = pos[label_at], pos[label_at] - centre
        else:
            a, b = links[0]
            rod = pos[b] - pos[a]
            anchor, away = 0.5 * (pos[a] + pos[b]), np.array([-rod[1], rod[0]])
            away = away if away[1] >= 0 else -away
        near = [text for other, text in labelled if np.hypot(*(anchor - other)) <= gap]
        if near:  # (nearly) the same place as an earlier snapshot: one label for both
            near[0].set_text(f"{near[0].get_text()}, {phase.t[k]:.2f}")
        else:
            labelled.append((anchor, _time_label(ax, phase.t[k], anchor, away, grey)))


def _draw_scenery(ax: Axes, traj: Trajectory, phase: Phase, scale: float) -> list[str]:
    """Fixed pivots (with a support down to the ground) and the guides of sliding points.

    Returns the names of the sliding markers (drawn in the snapshots as open circles).
    """
    sliders = []
    for name, p in phase.points.items():
        if _is_stationary(p, scale):
            x, y = p[0]
            if y > traj.ground:
                half = 0.22 * (y - traj.ground)
                ax.fill([x - half, x, x + half], [traj.ground, y, traj.ground], color="#b9a78f", alpha=0.35,
                        ec="#8c7a62", lw=1.0, zorder=1)
            ax.plot(x, y, "o", ms=7, mfc="white", mec="black", zorder=6)
            continue
        guide = _guide(p, scale)
        if guide is not None:
            fixed, value, lo, hi = guide
            pad = 0.08 * (hi - lo)
            span = [lo - pad, hi + pad]
            xy = ([value, value], span) if fixed == 0 else (span, [value, value])
            ax.plot(*xy, color="#8c7a62", lw=5, alpha=0.3, solid_capstyle="butt", zorder=1)
            sliders.append(name)
    return sliders


def _finish_xy(ax: Axes, info: _Info | None = None) -> None:
    unit = info.axis("x") if info is not None else UNITS
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(f"x {unit}")
    ax.set_ylabel(f"y {unit}")
    ax.grid(True, lw=0.4, alpha=0.5)


# --------------------------------------------------------------------------- trajectory
def _loads_of(phase: Phase, info: _Info, fallback: Sequence[str]) -> list[str]:
    if info.masses is None:
        return [n for n in phase.points if n in fallback]
    return [n for n in phase.points if n in info.masses]


def _payload(traj: Trajectory) -> str:
    return next(iter(traj.flight.points))


def _draw_body(ax: Axes, traj: Trajectory, info: _Info, snapshots: int) -> None:
    """Flight of a free body: load paths, centre of mass, snapshots, launch and landing."""
    flight = traj.flight
    colours = _load_colours(_loads_of(flight, info, list(flight.points)), None)
    _draw_ground(ax, traj)
    for name, colour in colours.items():
        ax.plot(*flight.points[name].T, color=colour, lw=1.4, label=name, zorder=3)
    ax.plot(*flight.com.T, ls="--", color=COM, lw=1.2, label="centre of mass", zorder=3)
    _draw_snapshots(ax, traj, flight, colours, snapshots)
    if snapshots > 0:
        ax.plot([], [], color="0.45", lw=2, label="body at the labelled times (light \N{RIGHTWARDS ARROW} dark)")
    _mark_ends(ax, traj)


def _draw_machine(ax: Axes, traj: Trajectory, info: _Info, snapshots: int, scale: float,
                  shade_ground: bool = True) -> None:
    """Launch phase of a trebuchet: point paths, machine snapshots, release."""
    launch = traj.launch
    payload = _payload(traj)
    colours = _load_colours(_loads_of(launch, info, [payload]), payload)
    _draw_ground(ax, traj, shade=shade_ground)
    sliders = _draw_scenery(ax, traj, launch, scale)
    drawn_marker = False
    for name, p in launch.points.items():
        if name in colours or _is_stationary(p, scale) or name in sliders:
            continue
        ax.plot(*p.T, color=MARKER_PATH, lw=0.8, ls=":", zorder=2, label=None if drawn_marker else "linkage points")
        drawn_marker = True
    for name, colour in colours.items():
        ax.plot(*launch.points[name].T, color=colour, lw=1.6, label=name, zorder=3)
    ax.plot(*launch.com.T, ls="--", color=COM, lw=1.0, label="machine centre of mass", zorder=3)
    ax.plot(*traj.flight.points[payload].T, color=PAYLOAD, lw=1.4, alpha=0.45, zorder=3)
    _draw_snapshots(ax, traj, launch, colours, snapshots, sliders=sliders, label_at=payload, dot=7)
    if snapshots > 0:
        ax.plot([], [], color="0.45", lw=2, label="machine at the labelled times\n(light \N{RIGHTWARDS ARROW} dark)")
    _mark(ax, (traj.release.x, traj.release.y), f"release, t = {traj.release.t:.4g}", "*", "gold")


def _trebuchet_figure(traj: Trajectory, info: _Info, snapshots: int) -> Figure:
    """Two panels: the whole throw above, the machine's launch phase zoomed below."""
    launch, flight = traj.launch, traj.flight
    drawn = [*flight.points.values(), *launch.points.values(), [[traj.origin, traj.ground]]]
    lo, hi = _extent(drawn + _terrain_points(traj, drawn))
    span = hi - lo
    padx, pady = 0.02 * span[0], 0.06 * span[1]
    width, machine_h = 11.0, 6.0
    throw_h = float(np.clip((width - 1.0) * (span[1] + 4 * pady) / (span[0] + 2 * padx), 1.3, 5.0)) + 1.1
    fig = _new_figure(width, throw_h + machine_h)
    top, machine = fig.subplots(2, 1, height_ratios=[throw_h, machine_h])

    # the whole throw
    _draw_ground(top, traj)
    top.plot(*launch.points[_payload(traj)].T, color=PAYLOAD, lw=1.0, alpha=0.6, zorder=3)
    top.plot(*flight.points[_payload(traj)].T, color=PAYLOAD, lw=1.6, label=f"{_payload(traj)} in flight", zorder=3)
    _draw_snapshots(top, traj, launch, {}, 1 if snapshots > 0 else 0, label_at="")  # the machine at release
    _mark_ends(top, traj)
    _draw_range(top, traj, 1.6 * pady)
    mlo, mhi = _extent([*launch.points.values(), [[launch.points[_payload(traj)][-1][0], traj.ground]]])
    mpad = 0.06 * (mhi - mlo).max()
    box = (mlo[0] - mpad, min(mlo[1], traj.ground) - mpad, mhi[0] + mpad, mhi[1] + mpad)
    top.add_patch(Rectangle(box[:2], box[2] - box[0], box[3] - box[1], fill=False, ec="0.3", lw=0.8, zorder=8,
                            label="launch phase, enlarged below"))
    top.set_xlim(lo[0] - padx, hi[0] + padx)
    top.set_ylim(_low(traj) - 3.2 * pady, hi[1] + pady)
    _finish_xy(top, info)
    top.legend(loc="best", fontsize=8, framealpha=0.9)
    fig.suptitle(f"{info.title}: released at t = {traj.release.t:.4g}, {_drag_text(traj)}\n{_stats(traj, info)}",
                 fontsize=10)

    # the machine
    below = any(p[:, 1].min() < traj.ground - 1e-9 * span.max() for p in launch.points.values())
    _draw_machine(machine, traj, info, snapshots, scale=float(span.max()), shade_ground=not below)
    machine.set_xlim(box[0], box[2])
    machine.set_ylim(box[1], box[3])
    _finish_xy(machine, info)
    machine.set_anchor("W")
    legend = machine.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, framealpha=0.9)
    legend.set_title("launch phase, t = 0 to release", prop={"size": 8})
    machine.text(1.03, 0.0, _parameter_text(traj, per_line=2), transform=machine.transAxes, fontsize=8,
                 va="bottom", ha="left", family="monospace",
                 bbox=dict(boxstyle="round,pad=0.4", fc="0.97", ec="0.7"))
    return fig


def _body_figure(traj: Trajectory, info: _Info, snapshots: int) -> Figure:
    flight = traj.flight
    drawn = [*flight.points.values(), [[traj.origin, traj.ground]]]
    lo, hi = _extent(drawn + _terrain_points(traj, drawn))
    span = hi - lo
    pad = 0.05 * span.max()
    width = 10.0
    height = float(np.clip((width - 1.0) * (span[1] + 3.2 * pad) / (span[0] + 2 * pad), 2.5, 8.0)) + 1.1
    fig = _new_figure(width, height, layout="compressed")
    ax = fig.subplots()
    _draw_body(ax, traj, info, snapshots)
    _draw_range(ax, traj, 0.9 * pad)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(_low(traj) - 1.7 * pad, hi[1] + 1.5 * pad)
    _finish_xy(ax, info)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncols=4, fontsize=8, frameon=False)
    fig.suptitle(f"{info.title}: {_drag_text(traj)};  {_parameter_text(traj, per_line=99)}\n{_stats(traj, info)}",
                 fontsize=10)
    return fig


def plot_trajectory(traj: Trajectory, path: str | Path | None = None, snapshots: int = 6, ax: Axes | None = None,
                    units: Units | None = None) -> Figure:
    """Paths of the loads and the centre of mass, with snapshots of the body.

    A free body is drawn in flight. A trebuchet gets two panels at equal axis scale: the
    whole throw, and a zoom on the machine during its launch phase.

    Parameters
    ----------
    traj
        The throw.
    path
        Where to write a PNG (``.png`` appended when there is no suffix); None draws only.
    snapshots
        Number of drawings of the body (free body: over the flight; trebuchet: over the
        launch phase), at evenly spaced times, fading from light (early) to dark (late).
    ax
        Draw into this one Axes (no zoom panel) instead of a new figure.
    units
        The problem's units (default: conditional units).

    Returns
    -------
    Figure
        The figure drawn on (``ax.figure`` when ``ax`` is given).
    """
    info = _info(traj, units)
    if ax is not None:
        fig = ax.figure
        if traj.kind == "trebuchet":
            scale = float(np.ptp(np.vstack([*traj.flight.points.values(), *traj.launch.points.values()]),
                                 axis=0).max())
            _draw_machine(ax, traj, info, snapshots, scale)
            ax.plot(*traj.flight.points[_payload(traj)].T, color=PAYLOAD, lw=1.6, zorder=3)
            _mark(ax, (traj.landing.x, traj.landing.y), f"landing, x = {traj.landing.x:.4g}", "v", "white")
        else:
            _draw_body(ax, traj, info, snapshots)
        _finish_xy(ax, info)
        ax.set_title(_stats(traj, info), fontsize=9)
    elif traj.kind == "trebuchet":
        fig = _trebuchet_figure(traj, info, snapshots)
    else:
        fig = _body_figure(traj, info, snapshots)
    if path is not None:
        _save(fig, path)
    return fig


# --------------------------------------------------------------------------- phase portraits
def _portrait_phase(traj: Trajectory) -> Phase:
    """The phase whose coordinates tell the motion: launch for a trebuchet, else flight."""
    return traj.launch if traj.kind == "trebuchet" else traj.flight


def plot_phase_portraits(traj: Trajectory, path: str | Path | None = None, units: Units | None = None) -> Figure:
    """Phase portrait (q, dq/dt) and rate against time, one row per coordinate.

    The launch phase of a trebuchet (release time marked), the flight of a free body, as in
    the seed paper's Figs. 2-3 and 6-7.

    Parameters
    ----------
    traj
        The throw.
    path
        Where to write a PNG; None draws only.
    units
        The problem's units (default: conditional units).

    Returns
    -------
    Figure
    """
    info = _info(traj, units)
    phase = _portrait_phase(traj)
    nq = len(phase.coordinates)
    fig = _new_figure(10.0, 1.0 + 2.3 * nq)
    axes = fig.subplots(nq, 2, squeeze=False)
    release = traj.release.t if traj.kind == "trebuchet" else None
    end = ("*", "release") if release is not None else ("v", "landing")
    for (portrait, rate), name in zip(axes, phase.coordinates):
        q, dq = phase.coordinate(name), phase.rate(name)
        portrait.plot(q, dq, color="tab:blue", lw=1.3)
        portrait.plot(q[0], dq[0], "o", color="tab:blue", ms=6, ls="none", label="start")
        portrait.plot(q[-1], dq[-1], end[0], color="gold", mec="black", mew=0.6, ms=10, ls="none", label=end[1])
        portrait.set_xlabel(f"{name} {info.axis(name)}")
        portrait.set_title(f"phase portrait of {name}", fontsize=9)

        rate.plot(phase.t, dq, color="tab:green", lw=1.3)
        k = int(np.argmax(np.abs(dq)))
        rate.plot(phase.t[k], dq[k], "o", color="tab:green", ms=5, ls="none", label="largest |rate|")
        if release is not None:
            rate.axvline(release, color="tab:red", ls="--", lw=1.0, label="release time")
        rate.set_xlabel(f"t {info.axis('t')}")
        rate.set_title(f"d{name}/dt against time: largest |d{name}/dt| = {abs(dq[k]):.4g}{info.suffix('D' + name)} at "
                       f"t = {phase.t[k]:.3g}{info.suffix('t')}", fontsize=9)
        for ax in (portrait, rate):
            ax.set_ylabel(f"d{name}/dt {info.axis('D' + name)}")
            ax.grid(True, lw=0.4, alpha=0.5)
            _readable_limits(ax, dq)
    handles = [h for ax in axes[0] for h in ax.get_legend_handles_labels()[0]]
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8, frameon=False)
    what = "SI units" if info.units is not None and info.units.si else "other quantities in conditional units"
    fig.suptitle(f"{info.title}: {phase.name} phase (angles in rad, {what})",
                 fontsize=10)
    if path is not None:
        _save(fig, path)
    return fig


def _readable_limits(ax: Axes, y: np.ndarray) -> None:
    """Plain tick labels, and a visible band around a (nearly) constant series."""
    ax.ticklabel_format(axis="y", useOffset=False)
    top = float(np.max(np.abs(y)))
    if np.ptp(y) <= 1e-6 * max(top, 1e-300):
        half = 0.05 * top if top > 0 else 1.0
        ax.set_ylim(float(np.mean(y)) - half, float(np.mean(y)) + half)


# --------------------------------------------------------------------------- energy
def plot_energy(traj: Trajectory, path: str | Path | None = None, units: Units | None = None) -> Figure:
    """Relative change of the total mechanical energy, E(t)/E(0) - 1, per phase.

    Without drag it measures the integration error; with drag, the energy lost to the air.
    A phase that starts at E(0) = 0 is plotted as E(t) - E(0).

    Parameters
    ----------
    traj
        The throw.
    path
        Where to write a PNG; None draws only.
    units
        The problem's units (default: conditional units).

    Returns
    -------
    Figure
    """
    info = _info(traj, units)
    n = len(traj.phases)
    fig = _new_figure(9.0, 0.8 + 2.4 * n)
    axes = fig.subplots(n, 1, squeeze=False)[:, 0]
    for ax, phase in zip(axes, traj.phases):
        e0 = float(phase.energy[0])
        if e0 != 0.0:
            change, label = phase.energy / e0 - 1.0, "E(t)/E(0) - 1"
        else:
            change, label = phase.energy - e0, "E(t) - E(0)"
        ax.plot(phase.t, change, color="tab:purple", lw=1.3)
        ax.axhline(0.0, color="0.5", lw=0.7)
        if traj.kind == "body":
            what = "whole body"
        elif phase is traj.flight:
            what = f"{', '.join(phase.points)} alone"
        else:
            what = "whole machine"
        ax.set_title(f"{phase.name} phase ({what}): E(0) = {e0:.6g}{info.suffix('energy')}, "
                     f"final change {change[-1]:.3g}", fontsize=9)
        ax.set_xlabel(f"t {info.axis('t')}")
        ax.set_ylabel(label)
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3), useOffset=False)
        ax.grid(True, lw=0.4, alpha=0.5)
    drag = _drag_text(traj)
    fig.suptitle(f"{info.title}: total mechanical energy T + V ({drag} in flight)", fontsize=10)
    if path is not None:
        _save(fig, path)
    return fig


def plot_forces(traj: Trajectory, path: str | Path | None = None, units: Units | None = None) -> Figure:
    """The force histories of the launch (the ground's normal force, the sling's tension)
    against time, one panel each, the phases' ends marked and each history's least value
    (a taut sling's dip) labelled.

    Parameters
    ----------
    traj
        The throw (with force histories: ``traj.launch.forces``).
    path
        Where to write a PNG; None draws only.
    units
        The problem's units (default: conditional units).

    Returns
    -------
    Figure
    """
    info = _info(traj, units)
    names = list(traj.launch.forces)
    fig = _new_figure(9.0, 0.8 + 2.4 * max(1, len(names)))
    axes = fig.subplots(max(1, len(names)), 1, squeeze=False)[:, 0]
    ends = [(ph.name, float(ph.t[-1])) for ph in traj.phases[:-1] if len(ph.t) > 1]
    for ax, name in zip(axes, names):
        for ph in traj.phases[:-1]:
            if name in ph.forces and len(ph.t) > 1:
                ax.plot(ph.t, ph.forces[name], lw=1.3, label=f"{ph.name} phase")
                k = int(np.nanargmin(ph.forces[name]))
                least = float(ph.forces[name][k])
                scale = float(np.nanmax(np.abs(ph.forces[name])))
                shown = 0.0 if abs(least) <= 1e-9 * scale else least  # an event's zero, to round-off
                ax.plot(ph.t[k], least, "o", ms=4, color="0.2")
                ax.annotate(f"least {shown:.4g}", (ph.t[k], least), textcoords="offset points",
                            xytext=(5, 6), fontsize=7.5)
        for phase_name, t_end in ends:
            ax.axvline(t_end, color="0.6", lw=0.8, ls="--")
            ax.annotate(f"end of {phase_name}", (t_end, 1.0), xycoords=("data", "axes fraction"),
                        textcoords="offset points", xytext=(-3, -10), ha="right", fontsize=7.5, color="0.4")
        ax.axhline(0.0, color="0.5", lw=0.7)
        ax.set_title(name.replace("_", " "), fontsize=9)
        ax.set_xlabel(f"t {info.axis('t')}")
        ax.set_ylabel(f"{name} {info.axis(name)}".strip())
        ax.grid(True, lw=0.4, alpha=0.5)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(f"{info.title}: forces in the launch", fontsize=10)
    if path is not None:
        _save(fig, path)
    return fig


# --------------------------------------------------------------------------- CLI
def save_throw_plots(traj: Trajectory, path: str | Path, units: Units | None = None) -> list[Path]:
    """Write the pictures of a throw (what ``launchopt ... --plot PATH`` does).

    The trajectory at ``path``, the phase portraits at ``<stem>_phase.png`` and the energy at
    ``<stem>_energy.png`` beside it; a throw with force histories (the hinged-counterweight
    trebuchet's normal force and sling tension) also ``<stem>_forces.png``.

    Returns
    -------
    list of Path
        The files written, in that order.
    """
    main = _png_path(path)
    sibling = lambda tag: main.with_name(f"{main.stem}_{tag}.png")  # noqa: E731
    written = [
        _save(plot_trajectory(traj, units=units), main),
        _save(plot_phase_portraits(traj, units=units), sibling("phase")),
        _save(plot_energy(traj, units=units), sibling("energy")),
    ]
    if traj.kind == "trebuchet" and traj.launch.forces:
        written.append(_save(plot_forces(traj, units=units), sibling("forces")))
    return written
