"""Tests for launchopt.plots: files written, valid pictures, the expected artists."""

import dataclasses
import subprocess
import sys

import matplotlib.image
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from launchopt import models
from launchopt.plots import plot_energy, plot_phase_portraits, plot_trajectory, save_throw_plots
from launchopt.simulate import Drag, Pulses, Release, Throw, Trajectory, simulate

THROWS = {
    "dumbbell": Throw(models.get("dumbbell"), launch=Pulses("paper", {"Px": 8.23, "Py": 8.23}), drag=Drag(K=5)),
    "vehicle_trebuchet": Throw(models.get("vehicle_trebuchet"), launch=Release(0.9), drag=Drag(K=5)),
    "floating_arm": Throw(models.get("floating_arm"), launch=Release(1.1)),
}


@pytest.fixture(scope="module")
def trajectories() -> dict[str, Trajectory]:
    return {name: simulate(throw) for name, throw in THROWS.items()}


@pytest.fixture(scope="module", params=list(THROWS))
def traj(request, trajectories) -> Trajectory:
    return trajectories[request.param]


def assert_picture(path, min_size=(300, 400)):
    """A readable PNG of at least ``min_size`` (rows, columns) pixels, not all one colour."""
    assert path.exists() and path.stat().st_size > 10_000
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    image = matplotlib.image.imread(path)
    assert image.ndim == 3 and image.shape[0] >= min_size[0] and image.shape[1] >= min_size[1]
    assert image[..., :3].std() > 0.02


def lines(fig: Figure) -> list[Line2D]:
    return [line for ax in fig.axes for line in ax.get_lines()]


def is_ground(line: Line2D, ground: float) -> bool:
    y = np.asarray(line.get_ydata(), dtype=float)
    return y.size >= 2 and np.allclose(y, ground) and line.get_label().startswith("ground")


def massive_points(traj: Trajectory) -> int:
    return len(models.get(traj.model).mechanism.points)


# ---------------------------------------------------------------- trajectory
def test_trajectory_png(traj, tmp_path):
    fig = plot_trajectory(traj, tmp_path / "throw.png")
    assert_picture(tmp_path / "throw.png")
    assert len(lines(fig)) >= massive_points(traj) + 1
    for ax in fig.axes:  # every panel at true scale, with the ground line
        assert ax.get_aspect() == 1.0
        assert any(is_ground(line, traj.ground) for line in ax.get_lines())
        assert "conditional units" in ax.get_xlabel() and "conditional units" in ax.get_ylabel()
    assert f"range {traj.range:.4g}" in fig.get_suptitle()
    assert len(fig.axes) == (2 if traj.kind == "trebuchet" else 1)


def test_trajectory_paths_and_marks(trajectories):
    traj = trajectories["dumbbell"]
    fig = plot_trajectory(traj)
    ax = fig.axes[0]
    flight = traj.flight
    for name, path in flight.points.items():  # each load's whole path
        assert any(len(line.get_xdata()) == len(path) and np.allclose(line.get_xydata(), path)
                   for line in ax.get_lines()), name
    com = [line for line in ax.get_lines() if line.get_label() == "centre of mass"]
    assert len(com) == 1 and com[0].get_linestyle() == "--" and np.allclose(com[0].get_xydata(), flight.com)
    landing = [line for line in ax.get_lines() if line.get_label().startswith("landing")]
    assert np.allclose(landing[0].get_xydata(), [[traj.landing.x, traj.landing.y]])
    assert any(text.get_text().strip() == f"range {traj.range:.4g}" for text in ax.texts)


def test_snapshots_are_rods_between_the_loads(trajectories):
    traj = trajectories["dumbbell"]
    without = len(lines(plot_trajectory(traj, snapshots=0)))
    fig = plot_trajectory(traj, snapshots=4)
    # each snapshot: one rod and a dot per load; plus one legend entry for the snapshots
    assert len(lines(fig)) - without == 4 * (len(traj.links) + 2) + 1
    rods = [line for line in lines(fig) if len(line.get_xdata()) == 2 and not line.get_label().startswith("ground")
            and line.get_linewidth() == 2.0]
    h = traj.parameters["h"]
    assert len(rods) == 4 and all(np.isclose(np.hypot(*np.diff(rod.get_xydata(), axis=0)[0]), h) for rod in rods)
    greys = [rod.get_color()[0] for rod in rods]  # fading from light to dark
    assert greys == sorted(greys, reverse=True) and greys[0] > greys[-1]


def test_trebuchet_machine_panel(trajectories):
    traj = trajectories["vehicle_trebuchet"]
    fig = plot_trajectory(traj, snapshots=3)
    top, machine = fig.axes
    launch = traj.phases[0]
    # the zoom frames the launch phase, the whole throw shows the landing
    lo, hi = np.min([p.min(axis=0) for p in launch.points.values()], axis=0), np.max(
        [p.max(axis=0) for p in launch.points.values()], axis=0)
    (x0, x1), (y0, y1) = machine.get_xlim(), machine.get_ylim()
    assert x0 <= lo[0] and hi[0] <= x1 and y0 <= lo[1] and hi[1] <= y1
    assert x1 - x0 < 0.2 * (top.get_xlim()[1] - top.get_xlim()[0])
    assert top.get_xlim()[0] <= traj.landing.x <= top.get_xlim()[1]
    # snapshots: the machine's links at 3 times, the last one at release
    n_links = len(traj.links)
    links = [line for line in machine.get_lines() if len(line.get_xdata()) == 2 and line.get_linewidth() == 2.0]
    assert len(links) == 3 * n_links
    container = launch.points["container"][-1]
    assert any(np.allclose(line.get_xydata()[1], container) for line in links[-n_links:])
    release = [line for line in machine.get_lines() if line.get_label().startswith("release")]
    assert np.allclose(release[0].get_xydata(), [[traj.release.x, traj.release.y]])


def test_backward_throw(tmp_path):
    traj = simulate(dataclasses.replace(THROWS["vehicle_trebuchet"], launch=Release(0.62)))
    assert traj.range < 0  # released early, the container flies towards -x
    fig = plot_trajectory(traj, tmp_path / "backward.png")
    assert_picture(tmp_path / "backward.png")
    left, right = fig.axes[0].get_xlim()
    assert left < traj.landing.x < traj.origin < right
    assert f"range {traj.range:.4g}" in fig.get_suptitle()


def test_into_given_axes(trajectories):
    fig = Figure()
    ax = fig.subplots()
    assert plot_trajectory(trajectories["floating_arm"], ax=ax) is fig
    assert len(fig.axes) == 1 and ax.get_aspect() == 1.0
    assert any(is_ground(line, trajectories["floating_arm"].ground) for line in ax.get_lines())


def test_unknown_model_still_plots(trajectories, tmp_path):
    """A trajectory reloaded from JSON written without a title and load names still plots."""
    for traj in trajectories.values():
        other = Trajectory.from_dict({**traj.to_dict(), "model": "not_registered", "title": "", "loads": []})
        fig = plot_trajectory(other, tmp_path / f"{traj.model}.png")
        assert_picture(tmp_path / f"{traj.model}.png")
        assert "not_registered" in fig.get_suptitle()
        assert any(is_ground(line, traj.ground) for line in fig.axes[0].get_lines())


# ---------------------------------------------------------------- phase portraits, energy
def test_phase_portraits(traj, tmp_path):
    fig = plot_phase_portraits(traj, tmp_path / "phase.png")
    assert_picture(tmp_path / "phase.png")
    phase = traj.phases[0] if traj.kind == "trebuchet" else traj.flight
    assert len(fig.axes) == 2 * len(phase.coordinates)
    for row, name in enumerate(phase.coordinates):
        portrait, rate = fig.axes[2 * row], fig.axes[2 * row + 1]
        assert np.allclose(portrait.get_lines()[0].get_xydata(), np.column_stack([phase.coordinate(name),
                                                                                   phase.rate(name)]))
        assert np.allclose(rate.get_lines()[0].get_xydata(), np.column_stack([phase.t, phase.rate(name)]))
        marks = [line for line in rate.get_lines() if line.get_label() == "release time"]
        if traj.kind == "trebuchet":
            assert len(marks) == 1 and np.allclose(marks[0].get_xdata(), traj.release.t)
        else:
            assert not marks


def test_energy(traj, tmp_path):
    fig = plot_energy(traj, tmp_path / "energy.png")
    assert_picture(tmp_path / "energy.png", min_size=(250, 400))
    assert len(fig.axes) == len(traj.phases)
    for ax, phase in zip(fig.axes, traj.phases):
        y = ax.get_lines()[0].get_ydata()
        assert y[0] == 0 and np.allclose(y, phase.energy / phase.energy[0] - 1)


# ---------------------------------------------------------------- CLI helper
def test_save_throw_plots(trajectories, tmp_path):
    paths = save_throw_plots(trajectories["floating_arm"], tmp_path / "out" / "throw")
    assert [p.name for p in paths] == ["throw.png", "throw_phase.png", "throw_energy.png"]
    for path in paths:
        assert path.parent == tmp_path / "out"
        assert_picture(path, min_size=(250, 400))


def test_no_pyplot_state_and_only_plots_imports_matplotlib(trajectories, tmp_path):
    save_throw_plots(trajectories["dumbbell"], tmp_path / "a.png")
    if "matplotlib.pyplot" in sys.modules:
        assert sys.modules["matplotlib.pyplot"].get_fignums() == []
    code = "import sys, launchopt, launchopt.cli; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_trebuchet_of_phases_draws_its_whole_launch_and_its_forces(tmp_path):
    """The hinged-counterweight trebuchet's pictures: the machine panel follows the payload
    through the ground and sling phases up to the release, and a fourth picture draws the
    normal force and the sling tension with their least values."""
    import launchopt
    from conftest import PEERS

    traj = launchopt.load(PEERS / "pytrebuchet_hcw.yaml").simulate()
    launch = traj.launch
    assert launch.t[0] == 0.0 and launch.t[-1] == pytest.approx(traj.events["release"], rel=1e-12)
    assert np.all(np.diff(launch.t) > 0)
    np.testing.assert_allclose(launch.points["projectile"][-1], [traj.release.x, traj.release.y], atol=1e-9)
    ground = len(traj.phase("ground").t)
    assert np.all(np.isnan(launch.forces["normal_force"][ground:]))  # the sling phase has no ground
    paths = save_throw_plots(traj, tmp_path / "hcw.png")
    assert [p.name for p in paths] == ["hcw.png", "hcw_phase.png", "hcw_energy.png", "hcw_forces.png"]
    for path in paths:
        assert_picture(path, min_size=(250, 400))
