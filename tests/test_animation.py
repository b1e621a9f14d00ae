"""Animations of throws (``--animate PATH``, ``--slow F``): files read back with Pillow."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image, ImageChops

from conftest import PAPER, PEERS, run_cli
from launchopt.plots import animation
from launchopt.plots.animation import frame_times, save_animation
from launchopt.problem import load


@pytest.fixture(scope="module")
def short_dumbbell():
    """The seed's dumbbell with small pulses: a short flight (few frames)."""
    return load(PAPER / "dumbbell.yaml", {"Px": "3", "Py": "6"}).simulate()


def frames_of(path):
    with Image.open(path) as im:
        durations = []
        for k in range(im.n_frames):
            im.seek(k)
            durations.append(im.info.get("duration"))
        return im.n_frames, im.size, durations


def test_frame_times_are_real_time_or_slowed(short_dumbbell):
    """Frames every 1 / (fps * slow) time units from the start, the landing the last one."""
    T = short_dumbbell.flight.t[-1]
    for fps, slow in ((25, 1.0), (10, 4.0)):
        t = frame_times(short_dumbbell, fps, slow)
        assert t[0] == 0 and t[-1] == pytest.approx(T, abs=1e-12)
        assert np.allclose(np.diff(t)[:-1], 1 / (fps * slow))
        assert np.all(np.diff(t) > 0) and np.all(np.diff(t) <= 1 / (fps * slow) + 1e-12)


def test_dumbbell_gif_read_back(short_dumbbell, tmp_path):
    info = save_animation(short_dumbbell, tmp_path / "db.gif", fps=5, slow=2.0, dpi=60)
    count, size, durations = frames_of(info.path)
    assert count == info.frames == len(frame_times(short_dumbbell, 5, 2.0))
    assert size[0] > 300 and size[1] > 150
    assert all(d == 200 for d in durations[:-1])  # 5 frames a second, whatever the slowing
    with Image.open(info.path) as im:  # the body moves: the first and the middle frames differ
        im.seek(0)
        first = im.convert("RGB")
        im.seek(count // 2)
        assert ImageChops.difference(first, im.convert("RGB")).getbbox() is not None


def test_trebuchet_gif_read_back(tmp_path):
    """pytrebuchet's machine: launch phases and the flight, two panels."""
    traj = load(PEERS / "pytrebuchet_hcw.yaml").simulate()
    info = save_animation(traj, tmp_path / "tr.gif", fps=4, dpi=50)
    count, size, _ = frames_of(info.path)
    assert count == info.frames == len(frame_times(traj, 4, 1.0))
    assert size[0] > size[1] > 100
    assert info.duration == pytest.approx(traj.flight.t[-1])


def test_animate_on_the_command_line(tmp_path, capsys, monkeypatch):
    path = tmp_path / "db.gif"
    code, out, _ = run_cli(capsys, "simulate", PAPER / "dumbbell.yaml", "--set", "Px=3", "--set", "Py=6",
                           "--animate", path, "--slow", "0.5")
    assert code == 0 and f"wrote {path}" in out
    traj = load(PAPER / "dumbbell.yaml", {"Px": "3", "Py": "6"}).simulate()
    assert frames_of(path)[0] == len(frame_times(traj, animation.FPS, 0.5))
    # MP4 needs ffmpeg: without it, one line and exit 2 before any work
    monkeypatch.setattr(animation.FFMpegWriter, "isAvailable", classmethod(lambda cls: False))
    code, _, err = run_cli(capsys, "simulate", PAPER / "dumbbell.yaml", "--animate", tmp_path / "db.mp4")
    assert code == 2 and "needs ffmpeg" in err


@pytest.mark.parametrize("args, pattern", [
    (["--slow", "2"], "--slow: goes with --animate"),
    (["--animate", "x.gif", "--slow", "0"], "--slow 0"),
    (["--animate", "x.avi"], "--animate x.avi: expected a file name ending in .gif or .mp4"),
    (["--animate", "x.gif", "--slow", "1e4"], "more than 3000"),
])
def test_animation_bad_input_is_one_line_exit_2(args, pattern, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(capsys, "simulate", PAPER / "dumbbell.yaml", *args)
    assert code == 2 and pattern in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.skipif(not animation.FFMpegWriter.isAvailable(), reason="ffmpeg is not installed")
def test_mp4_when_ffmpeg_is_there(short_dumbbell, tmp_path):
    info = save_animation(short_dumbbell, tmp_path / "db.mp4", fps=10, dpi=50)
    assert info.path.stat().st_size > 1000 and info.frames == len(frame_times(short_dumbbell, 10, 1.0))
