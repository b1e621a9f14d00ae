"""Animations of a throw: the mechanism moving (links, pivots, loads, counterweight), the body
and its trail, a clock and the name of the phase.

Frames come at a fixed rate, in real time or slowed down by a factor (``slow = 4``: one
second of the throw lasts four seconds of the film). Each frame draws the recorded sample
nearest to its time, so that a linkage keeps its lengths. A trebuchet gets two panels, the
whole throw and the machine enlarged; after the release the machine is shown as it was at
release (the simulation follows the payload alone). GIF through Pillow, MP4 through ffmpeg
when it is installed. Figures are plain :class:`~matplotlib.figure.Figure` objects on the Agg
canvas, written frame by frame by a :mod:`matplotlib.animation` writer (no pyplot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.animation import FFMpegWriter, PillowWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..errors import ProblemError
from ..simulate.trajectory import Phase, Trajectory
from .throw import COM, PAYLOAD, UNITS, _draw_scenery, _extent, _info, _load_colours, draw_terrain

#: Frames per second of the film.
FPS = 25

#: Most frames an animation may have (a longer film: a larger --slow divides, a smaller multiplies).
MAX_FRAMES = 3000

#: Suffixes and what writes them.
FORMATS = {".gif": "Pillow", ".mp4": "ffmpeg"}


@dataclass(frozen=True)
class Animation:
    """What was written.

    Attributes
    ----------
    path
        The file.
    frames, fps
        Number of frames and their rate.
    slow
        How much slower than real time (1: real time).
    duration
        The throw's duration (time units): the film lasts ``duration * slow`` seconds.
    """

    path: Path
    frames: int
    fps: float
    slow: float
    duration: float


def check_animation_path(path: str | Path, option: str = "--animate") -> Path:
    """An animation's file name: ``.gif`` (Pillow), or ``.mp4`` when ffmpeg is installed
    (ProblemError otherwise), before any work is done."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ProblemError(f"{option} {path}: expected a file name ending in .gif or .mp4")
    if path.is_dir():
        raise ProblemError(f"{option} {path}: is a directory")
    if suffix == ".mp4" and not FFMpegWriter.isAvailable():
        raise ProblemError(f"{option} {path}: writing MP4 needs ffmpeg, which is not installed; ask for a .gif")
    return path


def frame_times(traj: Trajectory, fps: float = FPS, slow: float = 1.0) -> np.ndarray:
    """The throw's time at each frame: from the start to the landing (its last frame) every
    ``1 / (fps * slow)`` time units."""
    if not (math.isfinite(fps) and fps > 0):
        raise ProblemError(f"the frame rate must be a positive number, got {fps!r}")
    if not (math.isfinite(slow) and slow > 0):
        raise ProblemError(f"--slow {slow!r}: expected a positive factor (1 is real time, 4 four times slower)")
    t0, t1 = float(traj.phases[0].t[0]), float(traj.flight.t[-1])
    step = 1.0 / (fps * slow)
    n = int(math.floor((t1 - t0) / step + 1e-9)) + 1
    if n + 1 > MAX_FRAMES:
        raise ProblemError(f"--slow {slow:g}: the film would have {n + 1} frames, more than {MAX_FRAMES} "
                           f"(the throw lasts {t1 - t0:.4g}); use a smaller factor")
    times = t0 + step * np.arange(n)
    return times if times[-1] >= t1 - 1e-12 else np.append(times, t1)


def _nearest(phase: Phase, t: float) -> int:
    return int(np.clip(np.searchsorted(phase.t, t), 0, len(phase.t) - 1)) if len(phase.t) else 0


def _at(phase: Phase, t: float) -> int:
    """The sample of ``phase`` nearest to ``t``."""
    k = _nearest(phase, t)
    if k > 0 and abs(phase.t[k - 1] - t) <= abs(phase.t[k] - t):
        k -= 1
    return k


def _phase_at(traj: Trajectory, t: float) -> Phase:
    """The phase going on at ``t`` (a skipped phase, one sample long, never)."""
    current = traj.phases[0]
    for phase in traj.phases:
        if len(phase.t) > 1 and phase.t[0] <= t + 1e-12:
            current = phase
    return current


class _Scene:
    """The artists of one panel, updated frame by frame."""

    def __init__(self, ax, traj: Trajectory, colours: dict[str, str], dot: float):
        self.ax, self.traj = ax, traj
        launch = traj.phases[0]
        names = list(launch.points)
        self.links = [(a, b) for a, b in traj.links if a in names and b in names]
        self.link_lines = [ax.plot([], [], color="0.2", lw=2.2, solid_capstyle="round", zorder=5)[0]
                           for _ in self.links]
        self.colours = colours
        self.points = {}
        for name in names:
            load = name in colours
            self.points[name] = ax.plot([], [], "o", ms=dot if load else 0.55 * dot,
                                        color=colours.get(name, "white"), mec="black", mew=0.8,
                                        zorder=7 if load else 6)[0]

    def draw(self, pos: dict[str, np.ndarray], released: frozenset = frozenset()) -> list:
        for line, (a, b) in zip(self.link_lines, self.links):
            if a in released or b in released:  # the payload let go: its sling no longer holds it
                line.set_data([], [])
            elif a in pos and b in pos:
                line.set_data([pos[a][0], pos[b][0]], [pos[a][1], pos[b][1]])
        for name, marker in self.points.items():
            if name in pos:
                marker.set_data([pos[name][0]], [pos[name][1]])
        return [*self.link_lines, *self.points.values()]


def _positions(traj: Trajectory, t: float) -> tuple[str, dict[str, np.ndarray]]:
    """The phase's name and every point's position at ``t`` (a trebuchet in flight: the
    machine as it was at release, the payload where it flies)."""
    phase = _phase_at(traj, t)
    if traj.kind == "trebuchet" and phase is traj.flight:
        last = next(p for p in reversed(traj.phases[:-1]) if len(p.t))
        pos = {name: p[-1] for name, p in last.points.items()}
        k = _at(phase, t)
        pos.update({name: p[k] for name, p in phase.points.items()})
        return phase.name, pos
    k = _at(phase, t)
    return phase.name, {name: p[k] for name, p in phase.points.items()}


def _trail(traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """Times and positions of the flying body: the payload from its start (trebuchet), or the
    centre of mass (body)."""
    if traj.kind == "trebuchet":
        payload = next(iter(traj.flight.points))
        phases = [p for p in traj.phases if payload in p.points and len(p.t)]
        return np.concatenate([p.t for p in phases]), np.vstack([p.points[payload] for p in phases])
    return traj.flight.t, traj.flight.com


def _frame(ax, lo: np.ndarray, hi: np.ndarray, pad: float, traj: Trajectory, units: str) -> None:
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(min(lo[1], _ground_low(traj)) - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(f"x {units}")
    ax.set_ylabel(f"y {units}")
    ax.grid(True, lw=0.4, alpha=0.4)


def _ground_low(traj: Trajectory) -> float:
    return float(traj.ground) if traj.terrain is None else float(min(traj.ground, traj.terrain[:, 1].min()))


def build_animation(traj: Trajectory, units: str = UNITS, time_unit: str = "", slow: float = 1.0):
    """The figure of an animation and its ``update(t)`` (which returns the changed artists)."""
    info = _info(traj)
    payload = next(iter(traj.flight.points)) if traj.kind == "trebuchet" else None
    launch = traj.phases[0]
    loads = [n for n in launch.points if info.masses is None or n in info.masses]
    colours = _load_colours(loads, payload)
    every = [p for ph in traj.phases for p in ph.points.values() if len(p)]
    lo, hi = _extent(every)
    if traj.terrain is not None:
        inside = traj.terrain[(traj.terrain[:, 0] >= lo[0]) & (traj.terrain[:, 0] <= hi[0])]
        if inside.size:
            lo, hi = _extent([np.vstack([lo, hi]), inside])
    span = float((hi - lo).max())
    machine = traj.kind == "trebuchet"
    width = 12.0 if machine else 10.0
    aspect = (hi[1] - lo[1] + 0.1 * span) / (hi[0] - lo[0] + 0.1 * span)
    panel = width * 2.3 / 3.3 - 0.8 if machine else width - 1.0  # the whole throw's panel, inches
    height = float(np.clip(panel * aspect, 3.6 if machine else 2.6, 6.5)) + (1.6 if machine else 1.2)
    fig = Figure(figsize=(width, height), layout="constrained", dpi=100)
    FigureCanvasAgg(fig)
    if machine:
        whole, zoom = fig.subplots(1, 2, width_ratios=[2.3, 1.0])
    else:
        whole, zoom = fig.subplots(), None
    draw_terrain(whole, traj.terrain, traj.ground)
    _frame(whole, lo, hi, 0.04 * span, traj, units)
    scenes = [_Scene(whole, traj, colours, 5.0 if machine else 7.0)]
    if zoom is not None:
        draw_terrain(zoom, traj.terrain, traj.ground)
        mlo, mhi = _extent([p for ph in traj.phases[:-1] for p in ph.points.values() if len(p)])
        _draw_scenery(zoom, traj, launch, span)
        _frame(zoom, mlo, mhi, 0.08 * float((mhi - mlo).max()), traj, units)
        zoom.set_title("the machine, enlarged", fontsize=9)
        scenes.append(_Scene(zoom, traj, colours, 9.0))
    times, path = _trail(traj)
    trails = [ax.plot([], [], color=PAYLOAD if machine else COM, lw=1.4, ls="-" if machine else "--", zorder=3)[0]
              for ax in [whole] + ([zoom] if zoom is not None else [])]
    load_trails = {}
    if not machine:  # a body: its loads' paths too, faint
        for name, colour in colours.items():
            load_trails[name] = whole.plot([], [], color=colour, lw=0.9, alpha=0.45, zorder=2)[0]
    clock = whole.text(0.01, 0.97, "", transform=whole.transAxes, ha="left", va="top", fontsize=10,
                       family="monospace", bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="0.6", alpha=0.9),
                       zorder=10)
    pace = "real time" if slow == 1 else f"{slow:g} times slower than real time" if slow > 1 else \
        f"{1 / slow:g} times faster than real time"
    fig.suptitle(f"{info.title}: the throw, {pace}", fontsize=10)
    unit = f" {time_unit}" if time_unit else ""

    def update(t: float) -> list:
        phase, pos = _positions(traj, t)
        released = frozenset({payload}) if machine and phase == traj.flight.name else frozenset()
        changed = []
        for scene in scenes:
            changed += scene.draw(pos, released)
        upto = times <= t + 1e-12
        for trail in trails:
            trail.set_data(path[upto, 0], path[upto, 1])
        flight = traj.flight
        k = _at(flight, t) if t >= flight.t[0] else -1
        for name, line in load_trails.items():
            line.set_data(flight.points[name][: k + 1, 0], flight.points[name][: k + 1, 1])
        clock.set_text(f"t = {t:7.3f}{unit}\nphase: {phase}")
        return changed + trails + list(load_trails.values()) + [clock]

    return fig, update


def save_animation(traj: Trajectory, path: str | Path, fps: float = FPS, slow: float = 1.0, units: str = UNITS,
                   time_unit: str = "", dpi: int = 80) -> Animation:
    """Write the animation of a throw (what ``launchopt simulate/solve --animate PATH`` does).

    Parameters
    ----------
    traj
        The throw, with its histories.
    path
        ``.gif`` (Pillow) or ``.mp4`` (ffmpeg, when installed).
    fps
        Frames per second of the film.
    slow
        How many times slower than real time (1: real time).
    units, time_unit
        The axes' unit label and the clock's unit.
    dpi
        Resolution of the frames.

    Returns
    -------
    Animation
        The file, its frame count and rate.
    """
    path = check_animation_path(path)
    if not any(len(ph.points) for ph in traj.phases):
        raise ProblemError(f"--animate {path}: the trajectory has no point histories to draw")
    times = frame_times(traj, fps, slow)
    fig, update = build_animation(traj, units, time_unit, slow)
    writer = PillowWriter(fps=fps) if path.suffix.lower() == ".gif" else FFMpegWriter(fps=fps)
    path.parent.mkdir(parents=True, exist_ok=True)
    update(float(times[0]))
    fig.canvas.draw()
    fig.set_layout_engine("none")  # laid out once: the frames do not move
    with writer.saving(fig, str(path), dpi):
        for t in times:
            update(float(t))
            writer.grab_frame()
    return Animation(path, len(times), float(fps), float(slow), float(times[-1] - times[0]))
