"""Put every claim of the seed paper beside launchopt's value, and say why they differ.

Run from the repository root (``make paper``); writes markdown to stdout, committed as
problems/paper/COMPARISON.md. Every launchopt value comes from a problem file of
problems/paper/ simulated with CVODES at rtol = atol = 1e-12; best release times come from a
dense scan of the release time with the closed-form flight of eq 14, checked by a full
simulation.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

import launchopt
from launchopt import flight

PAPER = Path(__file__).resolve().parents[1] / "problems" / "paper"
rows: list[str] = []


def load(name: str, **values) -> launchopt.Problem:
    problem = launchopt.load(PAPER / f"{name}.yaml")
    return problem.with_parameters(values) if values else problem


def fine(problem: launchopt.Problem, step: float = 1e-5) -> launchopt.Problem:
    """The same problem reported on a fine output grid (maxima read off to ~step)."""
    return replace(problem, integrator=replace(problem.integrator, output_step=step))


def fmt(x: float, digits: int = 4) -> str:
    return f"{x:.{digits}g}" if isinstance(x, float) else str(x)


def table(title: str, intro: str, body: list[tuple[str, str, str, str]]) -> None:
    rows.append(f"## {title}\n\n{intro}\n")
    rows.append("| claim | paper | launchopt | why they differ |")
    rows.append("| --- | --- | --- | --- |")
    rows.extend(f"| {a} | {b} | {c} | {d} |" for a, b, c, d in body)
    rows.append("")


def release_scan(name: str, K: float, t_max: float, step: float = 2e-4):
    """Range against release time on a dense grid: the launch phase once, closed-form flights."""
    problem = fine(load(name, t_release=t_max, K=K), step)
    (launch,) = problem.simulate_launch()
    definition, P = problem.definition(), problem.input_values()
    p = np.asarray(definition.parameters(P)).ravel()
    params = dict(zip(definition.parameter_names, p))
    ground = float(definition.ground(P))
    mech = problem.model.mechanism
    i = mech.point(problem.model.payload)
    m, g = mech.point_masses(p)[i], params["g"]
    states = np.hstack([launch.q, launch.qdot])
    n, npts = len(states), len(mech.points)
    r, v = (np.asarray(a).reshape(2, n, npts)[:, :, i] for a in mech.kinematics.map(n)(states.T, p))
    rng = np.full(n, np.nan)
    for j in range(n):
        (x0, y0), (vx, vy) = r[:, j], v[:, j]
        try:
            T = flight.linear_drag_landing_time(vy, m, K, drop=y0 - ground, g=g)
        except ValueError:
            continue
        rng[j] = flight.linear_drag_position(T, x0, y0, vx, vy, m, K, g)[0]
    return launch.t, rng


def best_release(name: str, K: float, t_max: float):
    """Best forward release time: scan, then golden-section polish on full simulations."""
    t, rng = release_scan(name, K, t_max)
    k = int(np.nanargmax(rng))
    a, b = t[max(k - 2, 0)], t[min(k + 2, len(t) - 1)]
    f = lambda tr: load(name, t_release=tr, K=K).simulate().range  # noqa: E731
    phi = (math.sqrt(5) - 1) / 2
    c, d = b - phi * (b - a), a + phi * (b - a)
    fc, fd = f(c), f(d)
    while b - a > 1e-7:
        if fc > fd:
            b, d, fd = d, c, fc
            c = b - phi * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + phi * (b - a)
            fd = f(d)
    tr = 0.5 * (a + b)
    return tr, f(tr)


def section_41() -> None:
    (launch,) = fine(load("vehicle_trebuchet", t_release=1.25)).simulate_launch()
    w_rate = launch.rate("w")
    k = int(np.argmax(w_rate))
    kabs = int(np.argmax(np.abs(w_rate)))
    at62 = load("vehicle_trebuchet", t_release=0.62).simulate()
    at_max = load("vehicle_trebuchet", t_release=float(launch.t[k])).simulate()
    body = [
        (
            "max dw/dt over 0 < t < 1.25",
            "80",
            f"{w_rate[k]:.4g} (max abs {abs(w_rate[kabs]):.4g} at t = {launch.t[kabs]:.3f})",
            "The paper's figure 3 value does not follow from its own model (DESIGN.md); launchopt integrates the Lagrangian derived from the geometry, energy conserved to 1e-8.",
        ),
        ("time of max dw/dt", "0.62", f"{launch.t[k]:.4g}", "as above"),
        (
            "the paper's rule, release at max dw/dt, K = 0: range",
            "(recommended)",
            f"{at_max.range:.4g}",
            "The sling's relative rate peaks long after the best release: the rule loses most of the range (best below).",
        ),
        (
            "container speed at release t = 0.62",
            "(80, read as the speed)",
            f"{at62.release.speed:.4g}",
            "dw/dt is an angular rate of the sling relative to the lever, not the container's speed.",
        ),
    ]
    for K in (0.0, 5.0, 10.0):
        r62 = load("vehicle_trebuchet", t_release=0.62, K=K).simulate().range
        tr, rb = best_release("vehicle_trebuchet", K, 1.25)
        body.append(
            (
                f"release at t = 0.62, K = {K:g}: range",
                "(the recommended moment)",
                f"{r62:.4g}",
                f"Released at 0.62 the container flies backwards (-x) in this frame; the best forward release in 0 < t < 1.25 is t = {tr:.5f} with range {rb:.6g}.",
            )
        )
    table(
        "Sec. 4.1 - M1 trebuchet with a vehicle as counterweight",
        "Paper case m1 = 4000, m2 = 50, l1 = 0.65, l2 = 4.2, l3 = 2.5, l4 = 1.5, u0 = pi/2 - 2, v0 = 2, w0 = pi/8; ground y = -l2 "
        "(`vehicle_trebuchet.yaml`).",
        body,
    )


def section_42() -> None:
    (launch,) = fine(load("floating_arm", t_release=2.0)).simulate_launch()
    u_rate, v_rate = launch.rate("u"), launch.rate("v")
    k = int(np.argmax(u_rate))
    kv = int(np.argmax(v_rate))
    body = [
        ("time of max du/dt", "1.1", f"{launch.t[k]:.4g}", "agrees"),
        (
            "u at max du/dt",
            "3.4",
            f"{launch.coordinate('u')[k]:.4g}",
            "The paper's value does not follow from its eqs 4-6 (DESIGN.md).",
        ),
        (
            "dv/dt at that moment",
            "about 12.5 (its maximum)",
            f"{v_rate[k]:.4g} (max {v_rate[kv]:.4g} at t = {launch.t[kv]:.3f})",
            "dv/dt is not at its maximum when du/dt is.",
        ),
    ]
    for K in (0.0, 5.0, 10.0):
        r = load("floating_arm", t_release=1.1, K=K).simulate().range
        tr, rb = best_release("floating_arm", K, 2.0)
        body.append(
            (
                f"release at t = 1.1, K = {K:g}: range",
                "(no range given)",
                f"{r:.4g}",
                f"best release in 0 < t < 2: t = {tr:.6f}, range {rb:.6g}",
            )
        )
    table(
        "Sec. 4.2 - M2 Floating-Arm Trebuchet",
        "Paper case m1 = 2000, m3 = 50 (printed as m2), l1 = 3, l2 = 2.57, l3 = 3.6, u0 = pi/4, v0 = 0; ground at the payload's start "
        "height (`floating_arm.yaml`).",
        body,
    )


def section_51() -> None:
    cases = [("fig10", 2.5), ("fig12", 3.4), ("fig14", 1.4), ("pendulum_dumbbell", 2.17), ("fig17", None)]
    body = []
    for name, T in cases:
        file = name if name.startswith("pendulum") else f"pendulum_dumbbell_{name}"
        correct = load(file)
        values = {k: e.evaluate({}) for k, e in correct.parameters.items() if k in ("h", "Du", "Dv", "Dw")}
        c = correct.simulate()
        w = load("pendulum_dumbbell_paper_potential", **values).simulate()
        label = ", ".join(f"{k} = {v:g}" for k, v in values.items())
        why = f"eq 8 reproduces the paper's T; range {c.range:.4g} (eq 8: {w.range:.4g}), revolutions {c.revolutions:.4g} (eq 8: {w.revolutions:.4g})"
        body.append(
            (
                f"flight time T, {label}",
                fmt(T) if T else "-",
                f"{c.flight_time:.4g} (paper's eq 8: {w.flight_time:.4g})",
                why,
            )
        )
    table(
        "Sec. 5.1 - pendulum dumbbell (M3)",
        "h = 2 (h = 4 in fig. 17), m1 = m2 = 1, w0 = pi/2; T is the flight time back to the launch height of the centre of mass "
        "(`pendulum_dumbbell*.yaml`). The paper integrated its eq 8, P = -y g (2 m1 + m2) with y = h cos w - v: that is "
        "g (2 m1 + m2) times load 2's height, a pull of (2 m1 + m2)/(m1 + m2) g = 1.5 g on the centre of mass. The custom mechanism "
        "with that potential (`pendulum_dumbbell_paper_potential.yaml`) reproduces the paper's times; with the correct potential "
        "g (m1 y1 + m2 y2) the centre of mass falls at g, so every flight is exactly 1.5 times longer and 1.5 times farther.",
        body,
    )


def section_52() -> None:
    def throw(file, **kw):
        return load(file, **kw).simulate()

    five = [throw("dumbbell", K=K) for K in (0.0, 5.0, 10.0, 15.0)]
    t0 = five[0]
    vx, vy = t0.departure.vx, t0.departure.vy
    M = t0.parameters["m1"] + t0.parameters["m2"]
    T5 = flight.linear_drag_landing_time(vy, M, 5.0)
    x5 = flight.linear_drag_position(T5, 0, 0, vx, vy, M, 5.0)[0]
    body = [
        (
            "range, K = 0 / 5 / 10",
            "52 / 42 / 33",
            " / ".join(f"{t.range:.4g}" for t in five[:3]),
            f"The centre of mass leaves at {t0.departure_speed:.4g} at {math.degrees(t0.departure_angle):.3g} deg (Px along x, m2 h Py/M up), so the drag-free range is 2 vx vy/g = {2 * vx * vy / 9.81:.4g}; the paper's graph reading is not consistent with its own model.",
        ),
        (
            "flight time, K = 0 / 10 / 15",
            "4.2 / 3.7 / 3.5",
            " / ".join(f"{t.flight_time:.4g}" for t in (five[0], five[2], five[3])),
            "The drag-free time 2 vy/g agrees; with drag the paper's times are not those of eq 14.",
        ),
        (
            "departure angle",
            "A = 1.2 rad (step 2); later 'about 45 deg'",
            f"{t0.departure_angle:.4g} rad = {math.degrees(t0.departure_angle):.4g} deg",
            "1.2 rad is close; 45 deg is not the centre of mass's angle.",
        ),
        ("departure speed", "24", f"{t0.departure_speed:.4g}", "The paper fitted V0 by eye (step 3)."),
        (
            "five-step method done exactly (eq 14 for the centre of mass, K = 5)",
            "-",
            f"range {x5:.8g}, time {T5:.8g} vs simulated {five[1].range:.8g}, {five[1].flight_time:.8g}",
            "With drag split by mass the centre of mass obeys eq 14 exactly: the five-step idea is right when V0 and A are the centre of mass's. Landing time from the Lambert-W closed form.",
        ),
        (
            "revolutions, K = 0 / 5 / 10",
            "(not given)",
            " / ".join(f"{t.revolutions:.4g}" for t in five[:3]),
            "spin decays as exp(-K t / M)",
        ),
    ]
    table(
        "Sec. 5.2 - rigid dumbbell (M4), the five-step example",
        "h = 5, m1 = m2 = 25, Px = Py = 8.23 (paper convention), drag split by mass (`dumbbell.yaml`).",
        body,
    )

    e1 = [throw("dumbbell_example1", K=K) for K in (0.05, 5.0, 10.0, 15.0)]
    e1s = [throw("dumbbell_example1_swapped_masses", K=K) for K in (0.05, 5.0, 10.0)]
    body = [
        (
            "range, K = 0.05 / 5 / 10",
            "42 / 32 / 28",
            " / ".join(f"{t.range:.4g}" for t in e1[:3]),
            "not consistent with the model (see the five-step example)",
        ),
        (
            "flight time, K = 0.05 / 10 / 15",
            "3.6 / 3.3 / 3.2",
            " / ".join(f"{t.flight_time:.4g}" for t in (e1[0], e1[2], e1[3])),
            "as above",
        ),
        (
            "departure angle, speed",
            "44.8 deg, 21",
            f"{math.degrees(e1[0].departure_angle):.4g} deg, {e1[0].departure_speed:.4g}",
            "centre of mass velocity (Px, m2 h Py/M)",
        ),
        (
            "masses swapped (m1 = 50, m2 = 25): range, K = 0.05 / 5 / 10",
            "'similar results'",
            " / ".join(f"{t.range:.4g}" for t in e1s),
            "Swapping the masses changes m2 h Py/M, the vertical launch speed of the centre of mass, so the throw changes.",
        ),
    ]
    table(
        "Sec. 5.2 example 1",
        "h = 5, m1 = 25, m2 = 50, Px = Py = 16 (`dumbbell_example1.yaml`, `dumbbell_example1_swapped_masses.yaml`).",
        body,
    )

    e2 = [throw("dumbbell_example2", K=K) for K in (0.05, 10.0, 15.0)]
    e2s = [throw("dumbbell_example2_swapped", K=K) for K in (0.05, 10.0, 15.0)]
    e2k5 = throw("dumbbell_example2", K=5.0)
    body = [
        (
            "range, K = 0.05 / 10 / 15",
            "60 / 48 / 42",
            " / ".join(f"{t.range:.4g}" for t in e2),
            "not consistent with the model",
        ),
        (
            "flight time, K = 0.05 / 10 / 15",
            "4.24 / 4 / 3.8",
            " / ".join(f"{t.flight_time:.4g}" for t in e2),
            "as above",
        ),
        (
            "departure angle, speed",
            "45 deg, 25",
            f"{math.degrees(e2[0].departure_angle):.4g} deg, {e2[0].departure_speed:.4g}",
            "",
        ),
        (
            "pulses swapped: range, K = 0.05 / 10 / 15",
            "same as unswapped",
            " / ".join(f"{t.range:.4g}" for t in e2s),
            "Without drag the range 2 Px (m2 h Py/M)/g is symmetric in Px, Py, so it nearly agrees at K = 0.05; with drag it does not.",
        ),
        (
            "pulses swapped: flight time",
            "same as unswapped",
            " / ".join(f"{t.flight_time:.4g}" for t in e2s),
            "The vertical speed doubles, so the time does too.",
        ),
        (
            "pulses swapped: revolutions, K = 0.05",
            "'more revolutions'",
            f"{e2s[0].revolutions:.4g} vs {e2[0].revolutions:.4g}",
            "agrees",
        ),
        (
            "conclusions: range, K = 0.05 / 5 / 10",
            "60 / 52 / 45",
            f"{e2[0].range:.4g} / {e2k5.range:.4g} / {e2[1].range:.4g}",
            "The conclusions contradict the example itself (48 at K = 10 there).",
        ),
    ]
    table(
        "Sec. 5.2 example 2",
        "h = 5, m1 = m2 = 50, Px = 16, Py = 8.24 (`dumbbell_example2.yaml`, `dumbbell_example2_swapped.yaml`).",
        body,
    )

    e3 = [throw("dumbbell_example3", h=h) for h in (3.0, 9.0, 15.0)]
    body = [
        (
            "range for h = 3 / 9 / 15",
            "40 regardless of h",
            " / ".join(f"{t.range:.4g}" for t in e3),
            "The vertical launch speed of the centre of mass is m2 h Py/M: it grows with h, and so do range and time.",
        ),
        (
            "flight time for h = 3 / 9 / 15",
            "3.8 regardless of h",
            " / ".join(f"{t.flight_time:.4g}" for t in e3),
            "as above",
        ),
        (
            "departure angle, speed (h = 3)",
            "45 deg, 25",
            f"{math.degrees(e3[0].departure_angle):.4g} deg, {e3[0].departure_speed:.4g}",
            "",
        ),
    ]
    table("Sec. 5.2 example 3", "m1 = m2 = 50, Px = 27, Py = 5, K = 15 (`dumbbell_example3.yaml`).", body)


def section_design() -> None:
    """The shipped design problems (problems/*.yaml) solved by IPOPT, beside the paper's rule."""
    root = PAPER.parent
    (launch,) = fine(load("vehicle_trebuchet", t_release=1.25)).simulate_launch()
    t_rule = float(launch.t[int(np.argmax(launch.rate("w")))])
    m1 = launchopt.load(root / "vehicle_trebuchet_release.yaml")
    body = []
    for K in (0.0, 5.0, 10.0):
        sol = m1.with_parameters({"K": K}).solve()
        best = sol.quantities["range"]
        rule = load("vehicle_trebuchet", t_release=t_rule, K=K).simulate().range
        at62 = load("vehicle_trebuchet", t_release=0.62, K=K).simulate().range
        body.append(
            (
                f"M1 best release, K = {K:g}",
                f"release at max dw/dt: t = 0.62 as printed ({at62:.4g}); t = {t_rule:.4g} in fact ({rule:.4g})",
                f"t = {sol.variables['t_release']:.6f}, range {best:.6g}",
                f"the rule loses {best - rule:.4g} ({100 * (best - rule) / best:.3g} % of the best range); "
                "IPOPT after a release-time scan, verified by CVODES",
            )
        )
    m2 = launchopt.load(root / "floating_arm_release.yaml")
    for K in (0.0, 5.0, 10.0):
        sol = m2.with_parameters({"K": K}).solve()
        at11 = load("floating_arm", t_release=1.1, K=K).simulate().range
        body.append(
            (
                f"M2 best release, K = {K:g}",
                f"(release near max du/dt, t = 1.1: {at11:.4g})",
                f"t = {sol.variables['t_release']:.6f}, range {sol.quantities['range']:.6g}",
                "`floating_arm_release.yaml`",
            )
        )
    table(
        "Optimal release times (`launchopt solve`)",
        "`vehicle_trebuchet_release.yaml` and `floating_arm_release.yaml`: maximize range over the release time in [0.05, 2]. "
        "The same optima come out of the golden-section searches of the sections above, a different route.",
        body,
    )


def main() -> None:
    for section in (section_41, section_42, section_51, section_52, section_design):
        section()
    print("# The seed paper beside launchopt\n")
    print(
        "Generated by `scripts/paper_table.py` (`make paper`); do not edit by hand. The paper's values are shown, never used as "
        "expected values: launchopt's come from the problem files of this folder, derived from geometry and integrated with "
        "CVODES (rtol = atol = 1e-12), with the conventions of README.md.\n"
    )
    print("\n".join(rows))


if __name__ == "__main__":
    main()
