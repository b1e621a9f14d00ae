"""Landing dispersion: the Monte Carlo of batched throws against linear propagation where the
spread is small, and against an independent Monte Carlo through the closed form (numpy only:
eq 14 for the centre of mass, exp(-K t / M) for the spin); the command line's contract."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import launchopt
from conftest import PROBLEMS, G, run_cli
from launchopt.study.dispersion import dispersion, parse_sigma

MIN_PULSE = PROBLEMS / "dumbbell_min_pulse.yaml"
M, H, M2 = 50.0, 5.0, 25.0


@pytest.fixture(scope="module")
def optimum():
    problem = launchopt.load(MIN_PULSE)
    sol = problem.solve(trajectory=False, sensitivities=False)
    assert sol.optimal
    return problem, dict(sol.variables)


def closed_form(J1: np.ndarray, J2: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Range and revolutions of dumbbell throws (numpy, vectorized): the centre of mass starts
    at (J1, J2) / M, the spin at J2 / (m2 h); the landing time by Newton on eq 14's height
    from the drag-free time (the height is concave, so Newton falls monotonically to the root)."""
    vx, vy, k = J1 / M, J2 / M, K / M
    t = 2 * vy / G
    for _ in range(60):
        e = np.exp(-k * t)
        y = (vy + G / k) * (1 - e) / k - G * t / k
        t = t - y / ((vy + G / k) * e - G / k)
    span = -np.expm1(-k * t) / k
    return vx * span, J2 / (M2 * H) * span / (2 * np.pi)


def test_monte_carlo_agrees_with_linear_propagation_where_the_spread_is_small(optimum):
    """Small scatter (K 0.05, pulses 0.1 %): the throw is linear over it, so the Monte-Carlo
    standard deviation is the linear one within its sampling error (1/sqrt(2N) = 0.2 %)."""
    problem, design = optimum
    sigmas = [parse_sigma(s) for s in ("K=0.05", "J1=0.1%", "J2=0.1%")]
    d = dispersion(problem, sigmas, design, samples=100_000, seed=4)
    for q in ("range", "revolutions", "flight_time"):
        assert d.std[q] == pytest.approx(d.linear[q], rel=0.012), q
        assert abs(d.mean[q] - d.nominal[q]) <= 5 * d.std[q] / np.sqrt(d.samples), q
    assert d.failed == 0
    # and a large scatter bends the throw: the linear estimate then misses by far more than that
    wide = dispersion(problem, [parse_sigma(s) for s in ("K=2", "J1=15%", "J2=15%")], design, 100_000, seed=4)
    assert abs(wide.std["range"] / wide.linear["range"] - 1) > 0.015


def test_monte_carlo_agrees_with_an_independent_closed_form_monte_carlo(optimum):
    """Large scatter (K 0.5, pulses 1 %): the batched throws and a numpy Monte Carlo through the
    closed form (other random numbers) give the same mean, std and share within 2 of 40, to
    their sampling errors."""
    problem, design = optimum
    N = 200_000
    d = dispersion(problem, [parse_sigma(s) for s in ("K=0.5", "J1=1%", "J2=1%")], design, samples=N, radius=2.0,
                   seed=11)
    rng = np.random.default_rng(2024)
    J1 = design["J1"] * (1 + 0.01 * rng.standard_normal(N))
    J2 = design["J2"] * (1 + 0.01 * rng.standard_normal(N))
    K = 5.0 + 0.5 * rng.standard_normal(N)
    ranges, turns = closed_form(J1, J2, K)
    for name, values in (("range", ranges), ("revolutions", turns)):
        std = values.std(ddof=1)
        assert d.mean[name] == pytest.approx(values.mean(), abs=6 * std / np.sqrt(N)), name
        assert d.std[name] == pytest.approx(std, rel=6 / np.sqrt(2 * N)), name
    p = np.mean(np.abs(ranges - 40) <= 2)
    assert d.probability == pytest.approx(p, abs=6 * np.sqrt(p * (1 - p) / N))
    # the nominal throw of the batched route is the closed form's
    r0, n0 = closed_form(np.array([design["J1"]]), np.array([design["J2"]]), np.array([5.0]))
    assert d.nominal["range"] == pytest.approx(r0[0], rel=1e-9)
    assert d.nominal["revolutions"] == pytest.approx(n0[0], rel=1e-9)


def test_dispersion_command_json_and_plot(tmp_path, capsys):
    code, out, err = run_cli(capsys, "dispersion", MIN_PULSE, "--sigma", "K=0.5", "--sigma", "J1=1%", "--sigma",
                             "J2=1%", "--samples", "20000", "--radius", "2", "--json", tmp_path / "d.json", "--plot",
                             tmp_path / "d.png")
    assert code == 0, err
    assert "within" in out and "linear std" in out and "(the optimum)" in out
    d = json.loads((tmp_path / "d.json").read_text())
    assert d["samples"] == 20000
    assert set(d["range"]) == {"mean", "std"} and d["range"]["std"] > 0
    assert d["linear"]["range_std"] == pytest.approx(d["range"]["std"], rel=0.05)
    assert d["within"]["radius"] == 2.0 and 0.9 < d["within"]["probability"] < 1.0
    assert d["sigmas"]["J1"] == pytest.approx(0.01 * d["design"]["J1"])
    assert (tmp_path / "d.png").stat().st_size > 20_000


def test_dispersion_at_given_design_values(capsys):
    code, out, err = run_cli(capsys, "dispersion", MIN_PULSE, "--sigma", "K=0.1", "--at", "J1=700", "--at", "J2=900",
                             "--samples", "1000")
    assert code == 0, err
    assert "J1 = 700, J2 = 900 (given design values)" in out
    r, _ = closed_form(np.array([700.0]), np.array([900.0]), np.array([5.0]))
    assert f"{r[0]:.8g}"[:7] in out


@pytest.mark.parametrize("argv, message", [
    (["--sigma", "K"], r"--sigma 'K': expected NAME=VALUE or NAME=VALUE%"),
    (["--sigma", "K=-1"], r"--sigma 'K=-1': expected NAME=VALUE"),
    (["--sigma", "K=abc%"], r"--sigma 'K=abc%': expected"),
    (["--sigma", "Q=1"], r"--sigma Q: not a named parameter or design variable"),
    ([], r"--sigma: give at least one"),
    (["--sigma", "K=1", "--samples", "1"], r"--samples 1: expected 2 to"),
    (["--sigma", "K=1", "--radius", "0"], r"--radius 0.0: expected a positive distance"),
    (["--sigma", "K=1", "--at", "J1=700"], r"--at: give every design variable \(missing J2\)"),
    (["--sigma", "K=1", "--at", "J3=700"], r"--at J3: not a design variable"),
    (["--sigma", "K=1", "--at", "J1=x"], r"--at 'J1=x': expected NAME=VALUE with a number"),
])
def test_bad_dispersion_input_is_one_line_exit_2(capsys, argv, message):
    code, out, err = run_cli(capsys, "dispersion", MIN_PULSE, *argv)
    assert code == 2, (out, err)
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert re.search(message, err), err


def test_firing_table_and_aim_carry_the_landing_precision(tmp_path, capsys):
    """Each entry's columns dR: the range is J1 times a function of J2 and K (closed form), so a
    1 % error of J1 moves the landing by exactly 1 % of the range; K +- 0.5 moves it by the
    closed form's derivative times 0.5; aim reports the same at its answer, and their root sum
    of squares."""
    store = tmp_path / "t.sqlite"
    code, out, err = run_cli(capsys, "table", MIN_PULSE, "--range", "30:50:3", "--store", store, "--workers", "1")
    assert code == 0, err
    rows = [line.split() for line in out.splitlines() if line.strip().split(" ")[0] in ("30", "40", "50")]
    assert len(rows) == 3 and "dR 1%J1" in out and "dR K+-0.5" in out
    for row in rows:
        target, J1, J2, dJ1, dK = float(row[0]), float(row[2]), float(row[3]), float(row[6]), float(row[8])
        assert dJ1 == pytest.approx(0.01 * target, rel=1e-3)  # printed to 4 digits
        h = 1e-4
        r = closed_form(np.array([J1, J1]), np.array([J2, J2]), np.array([5 + h, 5 - h]))[0]
        assert dK == pytest.approx(abs(r[0] - r[1]) / (2 * h) * 0.5, rel=1e-3)
    code, out, err = run_cli(capsys, "aim", MIN_PULSE, "--range", "45", "--table", store, "--json", tmp_path / "a.json")
    assert code == 0, err
    precision = json.loads((tmp_path / "a.json").read_text())["sensitivities"]["precision"]
    assert precision["J1"] == pytest.approx(0.45, rel=1e-6)
    assert precision["combined"] == pytest.approx(np.sqrt(precision["J1"]**2 + precision["J2"]**2
                                                          + precision["K"]**2))
    assert "precision         the landing moves by 1 % of J1 0.45" in out
