"""Physics of simulated throws: conservation laws, closed forms, landing, integrators.

Expected values are physics, never numbers the code produced: energy conservation without
drag (and its monotone decay with drag), the closed-form linear-drag motion of the centre
of mass and the exp(-K t / M) decay of the spin, the Lambert-W landing time, RK4's order of
convergence against a tight CVODES integration, agreement between the two integrators.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np
import pytest

from conftest import PAPER, TIGHT, G
from launchopt import flight, models
from launchopt.errors import InvalidThrow, SimulationError
from launchopt.simulate import Drag, IntegratorOptions, Propagator, Pulses, Release, Throw, Trajectory, simulate
from launchopt.simulate.integrators import rk4_step
from launchopt.simulate.run import compile_throw

ALL_MODELS = models.names()
TREBUCHETS = [n for n in ALL_MODELS if models.get(n).kind == "trebuchet"]


def options(**kw) -> IntegratorOptions:
    """IntegratorOptions (a short name for the tests)."""
    return IntegratorOptions(**kw)


COARSE = options(rtol=1e-12, atol=1e-12, step=0.05, output_step=0.05)

# The seed's example 1 (unequal loads), with a drag of K = 7.
DB = dict(h=5.0, m1=25.0, m2=50.0)
PX = PY = 16.0


def generic_throw(name: str, drag: Drag | None = None) -> Throw:
    """A sensible throw of any built-in model: release at 1.0, or a launch at rates 12."""
    model = models.get(name)
    drag = drag if drag is not None else Drag()
    if model.kind == "trebuchet":
        return Throw(model, launch=Release(1.0), drag=drag)
    if model.pulses is not None:
        return Throw(model, launch=Pulses("paper", {k: 12.0 for k in model.pulses.paper}), drag=drag)
    return Throw(model, initial={"D" + c: 12.0 for c in model.mechanism.coordinates}, drag=drag)


def dumbbell_launch(P, Dx, Dy, Dw, x=0.0, y=0.0, w=math.pi / 2):
    """Centre of mass position and velocity of the dumbbell, by hand from its geometry."""
    m1, m2, h = P["m1"], P["m2"], P["h"]
    M = m1 + m2
    r2 = (x + h * math.sin(w), y - h * math.cos(w))
    v2 = (Dx + h * math.cos(w) * Dw, Dy + h * math.sin(w) * Dw)
    rc = ((m1 * x + m2 * r2[0]) / M, (m1 * y + m2 * r2[1]) / M)
    vc = ((m1 * Dx + m2 * v2[0]) / M, (m1 * Dy + m2 * v2[1]) / M)
    return rc, vc


def com_path(phase, P) -> np.ndarray:
    """Centre of mass of the two loads from their paths, by hand."""
    m1, m2 = P["m1"], P["m2"]
    return (m1 * phase.points["load1"] + m2 * phase.points["load2"]) / (m1 + m2)


def dumbbell_throw(K: float, split: str = "mass", opts: IntegratorOptions = TIGHT, law: str = "linear"):
    model = models.get("dumbbell")
    throw = Throw(model, DB, launch=Pulses("paper", dict(Px=PX, Py=PY)), drag=Drag(law, K, split))
    return simulate(throw, opts)


# ---------------------------------------------------------------- energy
@pytest.mark.parametrize("name", ALL_MODELS)
def test_energy_is_conserved_without_drag(name):
    tr = simulate(generic_throw(name), TIGHT)
    assert tr.flight_time > 0.5  # a real flight
    for phase in tr.phases:  # launch (trebuchets) and flight
        E = phase.energy
        assert len(E) > 10
        drift = np.max(np.abs(E - E[0])) / abs(E[0])
        assert drift < 1e-8, (name, phase.name, drift)


@pytest.mark.parametrize("law, K", [("linear", 5.0), ("quadratic", 0.5)])
@pytest.mark.parametrize("name", ALL_MODELS)
def test_energy_decreases_monotonically_with_drag(name, law, K):
    tr = simulate(generic_throw(name, Drag(law, K)), TIGHT)
    E = tr.flight.energy
    scale = np.max(np.abs(E))
    assert np.all(np.diff(E) <= 1e-11 * scale), (name, np.max(np.diff(E)) / scale)
    assert E[-1] < E[0] - 1e-3 * scale  # drag did dissipate noticeably


def test_trebuchet_launch_phase_energy_is_unaffected_by_flight_drag():
    """Drag acts in flight only: the launch phase conserves energy whatever K is."""
    tr = simulate(generic_throw("vehicle_trebuchet", Drag("linear", 10.0)), TIGHT)
    E = tr.phase("launch").energy
    assert np.max(np.abs(E - E[0])) / abs(E[0]) < 1e-8


# ---------------------------------------------------------------- dumbbell with linear drag
@pytest.mark.parametrize("K", [0.0, 7.0])
def test_dumbbell_com_follows_closed_form_and_spin_decays(K):
    tr = dumbbell_throw(K, "mass")
    fl = tr.flight
    M = DB["m1"] + DB["m2"]
    rc0, vc0 = dumbbell_launch(DB, PX, 0.0, PY)
    com = com_path(fl, DB)
    X, Y = flight.linear_drag_position(fl.t, *rc0, *vc0, M, K, G)
    scale = np.max(np.abs(com))
    np.testing.assert_allclose(com[:, 0], X, rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(com[:, 1], Y, rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(fl.rate("w"), PY * np.exp(-K * fl.t / M), rtol=1e-8, atol=0)
    assert tr.spin_rate == pytest.approx(PY * math.exp(-K * tr.flight_time / M), rel=1e-8)
    assert len(fl.t) > 100 and tr.flight_time > 3


def test_dumbbell_com_with_equal_split_and_unequal_masses_leaves_closed_form():
    """The split matters: with c1 = c2 = K/2 and m1 != m2 the centre of mass feels a net drag
    different from -K v_c, so it does not follow eq 14 (and the spin does not decay as exp)."""
    K = 7.0
    M = DB["m1"] + DB["m2"]
    rc0, vc0 = dumbbell_launch(DB, PX, 0.0, PY)
    tr = dumbbell_throw(K, "equal")
    com = com_path(tr.flight, DB)
    X, Y = flight.linear_drag_position(tr.flight.t, *rc0, *vc0, M, K, G)
    deviation = max(np.abs(com[:, 0] - X).max(), np.abs(com[:, 1] - Y).max()) / np.max(np.abs(com))
    assert deviation > 1e-4
    spin_deviation = np.max(np.abs(tr.flight.rate("w") - PY * np.exp(-K * tr.flight.t / M))) / PY
    assert spin_deviation > 1e-3
    # with equal masses the two splits coincide, so the equal split then does follow eq 14
    model = models.get("dumbbell")
    P = dict(h=5.0, m1=40.0, m2=40.0)
    tr = simulate(Throw(model, P, launch=Pulses("paper", dict(Px=PX, Py=PY)), drag=Drag("linear", K, "equal")), TIGHT)
    rc0, vc0 = dumbbell_launch(P, PX, 0.0, PY)
    com = com_path(tr.flight, P)
    X, Y = flight.linear_drag_position(tr.flight.t, *rc0, *vc0, 80.0, K, G)
    np.testing.assert_allclose(com, np.column_stack([X, Y]), rtol=0, atol=1e-8 * np.max(np.abs(com)))


# ---------------------------------------------------------------- point mass and Lambert W
@pytest.mark.parametrize("z", [-1 / math.e, -0.3, -0.1, -1e-6, 0.0, 1e-3, 0.5, 1.0, 2.5, 10.0, 1e4])
def test_lambert_w0_inverts_w_exp_w(z):
    w = flight.lambert_w0(z)
    assert w >= -1.0
    assert w * math.exp(w) == pytest.approx(z, rel=1e-13, abs=1e-15)


@pytest.mark.parametrize("drop", [0.0, 15.0, -5.0])  # ground at, below, above the launch
@pytest.mark.parametrize("K", [0.0, 2.0, 5.0, 20.0])
def test_point_mass_integration_matches_closed_form_and_lambert_landing(K, drop):
    M, vx0, vy0 = 50.0, 20.0, 25.0
    model = models.get("point_mass")
    throw = Throw(model, dict(m=M), initial=dict(DX=vx0, DY=vy0), drag=Drag("linear", K), ground=-drop)
    tr = simulate(throw, TIGHT)
    fl = tr.flight
    X, Y = flight.linear_drag_position(fl.t, 0.0, 0.0, vx0, vy0, M, K, G)
    scale = np.max(np.abs(fl.q))
    np.testing.assert_allclose(fl.q, np.column_stack([X, Y]), rtol=0, atol=1e-9 * scale)
    VX, VY = flight.linear_drag_velocity(fl.t, vx0, vy0, M, K, G)
    np.testing.assert_allclose(fl.qdot, np.column_stack([VX, VY]), rtol=0, atol=1e-9 * max(vx0, vy0))
    T = flight.linear_drag_landing_time(vy0, M, K, drop, G)
    assert tr.flight_time == pytest.approx(T, rel=1e-9)
    # the Lambert-W time really is the landing: closed-form height there is -drop, descending
    XT, YT = flight.linear_drag_position(T, 0.0, 0.0, vx0, vy0, M, K, G)
    assert float(YT) == pytest.approx(-drop, abs=1e-9 * scale)
    assert float(flight.linear_drag_velocity(T, vx0, vy0, M, K, G)[1]) < 0
    assert tr.range == pytest.approx(float(XT), rel=1e-9)
    assert tr.landing.y == pytest.approx(-drop, abs=1e-9)


# ---------------------------------------------------------------- landing location
@pytest.mark.parametrize("drop", [0.0, 10.0])
@pytest.mark.parametrize("K", [0.0, 7.0])
def test_dumbbell_landing_is_located_off_grid(K, drop):
    """With a coarse output grid the landing time and height are still exact: the centre of
    mass returns to its launch height (or reaches a given ground ``drop`` below it)."""
    M = DB["m1"] + DB["m2"]
    rc0, vc0 = dumbbell_launch(DB, PX, 0.0, PY)
    model = models.get("dumbbell")
    ground = rc0[1] - drop if drop else None
    throw = Throw(model, DB, launch=Pulses("paper", dict(Px=PX, Py=PY)), drag=Drag("linear", K), ground=ground)
    tr = simulate(throw, COARSE)
    T = flight.linear_drag_landing_time(vc0[1], M, K, drop, G)
    assert tr.flight_time == pytest.approx(T, rel=0, abs=1e-9)
    assert abs(T / 0.05 - round(T / 0.05)) > 1e-3  # the landing is not a grid point
    assert len(tr.flight.t) < T / 0.05 + 3  # and the grid really was coarse
    com_end = com_path(tr.flight, DB)[-1]
    assert com_end[1] == pytest.approx(rc0[1] - drop, abs=1e-9)
    assert tr.landing.y == pytest.approx(tr.ground, abs=1e-9)
    assert tr.ground == pytest.approx(rc0[1] - drop, abs=1e-12)
    XT, _ = flight.linear_drag_position(T, *rc0, *vc0, M, K, G)
    assert tr.range == pytest.approx(float(XT) - rc0[0], rel=1e-9)


@pytest.mark.parametrize("error", [0.0, 1e-9, -1e-6, 1e-3, -0.3, 0.7])
def test_a_landing_hint_changes_the_cost_not_the_landing(error, monkeypatch):
    """An expected flight time (an optimizer's, off by ``error``) sizes the first window and
    puts a sample on it; the landing is the closed form's whatever the hint, and a hint good
    to 1e-9 costs one CVODES call: the Newton step from that sample is a checked RK4 nudge,
    not an integrator restart."""
    M, K = DB["m1"] + DB["m2"], 5.0
    rc0, vc0 = dumbbell_launch(DB, PX, 0.0, PY)
    throw = Throw(models.get("dumbbell"), DB, launch=Pulses("paper", dict(Px=PX, Py=PY)), drag=Drag("linear", K))
    T = flight.linear_drag_landing_time(vc0[1], M, K, 0.0, G)
    calls = []
    grid = Propagator.grid
    monkeypatch.setattr(Propagator, "grid", lambda self, *a, **k: calls.append(a[2]) or grid(self, *a, **k))
    tr = simulate(throw, TIGHT, flight_time=T * (1 + error))
    assert tr.flight_time == pytest.approx(T, rel=0, abs=1e-9)  # CVODES at 1e-12 over 10 s: a few 1e-11
    XT, _ = flight.linear_drag_position(T, *rc0, *vc0, M, K, G)
    assert tr.range == pytest.approx(float(XT) - rc0[0], rel=1e-10)
    assert tr.landing.y == pytest.approx(tr.ground, abs=1e-12)  # located on the integrated path exactly
    if abs(error) <= 1e-9:
        assert len(calls) == 1, calls


@pytest.mark.parametrize("K", [0.0, 5.0, 200.0])
def test_batched_closed_form_landings_are_the_full_newton_ones(K, monkeypatch):
    """A scan's closed-form landings run 8 Newton steps first and the full 24 where those
    leave NaN: every landing equals the full one's (8 already converge on M1 from K = 0 to
    200), and with the quick version cut to 1 step (under drag) the fallback still gives them all."""
    from launchopt.codegen import mapped
    from launchopt.simulate import batch

    definition, P = compile_throw(generic_throw("vehicle_trebuchet", Drag("linear", K)))
    launch, ph = definition.phases[0], definition.phases[-1]
    prop = Propagator(launch.ode, TIGHT)
    X = prop.grid(np.asarray(launch.start(P), float).ravel(), P, 1.9, 95)
    X0 = np.column_stack([np.asarray(ph.start(x, P)).ravel() for x in X[1:]])
    Pc = np.asarray(P, float).reshape(-1, 1)
    full = np.asarray(mapped(ph.exact_landing, X0.shape[1])(X0, Pc)[0]).ravel()
    assert np.isfinite(full).sum() > 50
    np.testing.assert_allclose(batch.to_event(ph, X0, Pc, 0.1, 1e9)["time"], full, rtol=1e-14, atol=0)
    if K == 0:  # in vacuum the drag-free start is the landing
        return
    one = definition._exact_landing(ph, definition._pvalues["g"], newton=1)
    assert np.isnan(np.asarray(mapped(one, X0.shape[1])(X0, Pc)[0])).sum() > 50  # one step lands few
    monkeypatch.setattr(ph, "quick_landing", one)
    np.testing.assert_allclose(batch.to_event(ph, X0, Pc, 0.1, 1e9)["time"], full, rtol=1e-14, atol=0)


def test_a_nudge_is_an_rk4_step_only_where_it_is_as_exact_as_cvodes():
    """Propagator.advance takes a short step as one RK4 step when two half steps agree with it
    to a hundredth of the tolerances; it then equals CVODES's own step, and a step too long
    for RK4 is left to CVODES."""
    definition, P = compile_throw(generic_throw("vehicle_trebuchet", Drag("linear", 3.0)))
    ph = definition.phases[0]
    prop = Propagator(ph.ode, TIGHT)
    x0 = np.asarray(ph.start(P), float).ravel()
    x1 = prop.grid(x0, P, 0.5, 1)[-1]  # mid-swing
    fine = rk4_step(ph.ode, "fine").mapaccum(64)  # 64 steps: exact to round-off
    for dt in (1e-11, -1e-7, 1e-6):
        nudged = prop._nudged(x1, P, dt)
        assert nudged is not None
        np.testing.assert_allclose(nudged, np.asarray(fine(x1, P, dt / 64))[:, -1], rtol=1e-14, atol=1e-14)
        # CVODES's own restart agrees to its tolerance (rtol = atol = 1e-12)
        np.testing.assert_allclose(nudged, prop.grid(x1, P, dt, 1)[-1], rtol=1e-11, atol=1e-11)
    assert prop._nudged(x1, P, 0.2) is None


@pytest.mark.parametrize("method", ["cvodes", "rk"])
@pytest.mark.parametrize("name", TREBUCHETS)
def test_trebuchet_payload_lands_exactly_on_ground(name, method):
    opts = options(method=method, rtol=1e-12, atol=1e-12, step=0.05, output_step=0.05)
    tr = simulate(generic_throw(name, Drag("linear", 3.0)), opts)
    P = models.get(name).parameters()
    # DESIGN.md: M1 lands at y = -l2; M2 at the payload's start height -l2 cos(u0) - l3 sin(v0), u0 = pi/4, v0 = 0
    expected = {"vehicle_trebuchet": -P["l2"], "floating_arm": -P["l2"] * math.cos(math.pi / 4),
                "hinged_counterweight": 0.0}[name]
    assert tr.ground == pytest.approx(expected, abs=1e-12)
    assert tr.landing.y == pytest.approx(tr.ground, abs=1e-9)
    assert tr.flight.q[-1, 1] == pytest.approx(tr.ground, abs=1e-9)
    assert tr.landing.vy < 0
    assert np.all(tr.flight.q[:-1, 1] > tr.ground)  # the first crossing, not a later one


def test_vehicle_trebuchet_ground_is_pivot_height_minus_l2_and_release_state_is_continuous():
    """DESIGN.md: M1's ground at y = -l2; the payload keeps its position and velocity at release."""
    model = models.get("vehicle_trebuchet")
    P = model.parameters()
    tr = simulate(Throw(model, launch=Release(1.0)), TIGHT)
    assert tr.ground == pytest.approx(-P["l2"])
    launch = tr.phase("launch")
    assert launch.t[-1] == pytest.approx(1.0, abs=1e-12)
    u, v, w = launch.q[-1]
    Du, Dv, Dw = launch.qdot[-1]
    x2 = P["l2"] * math.sin(u) - P["l3"] * math.sin(u - w)
    y2 = -P["l2"] * math.cos(u) + P["l3"] * math.cos(u - w)
    vx2 = P["l2"] * math.cos(u) * Du - P["l3"] * math.cos(u - w) * (Du - Dw)
    vy2 = P["l2"] * math.sin(u) * Du - P["l3"] * math.sin(u - w) * (Du - Dw)
    release = [tr.release.x, tr.release.y, tr.release.vx, tr.release.vy]
    np.testing.assert_allclose(release, [x2, y2, vx2, vy2], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        np.concatenate([tr.flight.q[0], tr.flight.qdot[0]]), [x2, y2, vx2, vy2], rtol=1e-12, atol=1e-12
    )
    assert tr.flight.t[0] == pytest.approx(1.0, abs=1e-12)
    assert tr.flight_time == pytest.approx(tr.landing.t - 1.0, abs=1e-12)
    # vacuum flight of the released point: closed form from the release state
    T = flight.linear_drag_landing_time(vy2, P["m2"], 0.0, y2 + P["l2"], G)
    assert tr.flight_time == pytest.approx(T, rel=1e-9)
    assert tr.range == pytest.approx(x2 + vx2 * T, rel=1e-9)


# ---------------------------------------------------------------- integrators
RK_STEP = 1e-3


# Tolerances for RK4 at step 1e-3 (global error C step^4): the dumbbell turns at 16 rad/s
# (observed difference ~3e-11); the vehicle trebuchet's sling whips at the end of the
# launch (RK4 state error ~4e-6 after 1.0 at this step, see the order test; observed
# ~1e-7 relative in range); the floating arm is gentler (observed ~4e-10, mostly
# CVODES's own error at rtol 1e-12). Each tolerance leaves a margin of 10-30x.
@pytest.mark.parametrize(
    "make, rtol",
    [
        pytest.param(
            lambda: Throw(
                models.get("dumbbell"), DB, launch=Pulses("paper", dict(Px=PX, Py=PY)), drag=Drag("linear", 7.0)
            ),
            1e-9,
            id="dumbbell",
        ),
        pytest.param(lambda: generic_throw("vehicle_trebuchet", Drag("linear", 2.0)), 2e-6, id="vehicle_trebuchet"),
        pytest.param(lambda: generic_throw("floating_arm", Drag("quadratic", 0.2)), 1e-8, id="floating_arm"),
    ],
)
def test_cvodes_and_rk_agree(make, rtol):
    throw = make()
    a = simulate(throw, TIGHT)
    b = simulate(throw, options(method="rk", step=RK_STEP))
    assert a.flight_time > 1 and abs(a.range) > 10
    for quantity in ("range", "flight_time", "revolutions"):
        va, vb = getattr(a, quantity), getattr(b, quantity)
        assert vb == pytest.approx(va, rel=rtol, abs=rtol), quantity
    if a.revolutions:
        assert a.revolutions > 2


@pytest.mark.parametrize(
    "name, law, K, duration, steps",
    [
        ("dumbbell", "linear", 7.0, 2.0, (0.04, 0.02, 0.01)),
        ("vehicle_trebuchet", "none", 0.0, 1.0, (0.002, 0.001, 0.0005)),
    ],
)
def test_rk4_converges_at_order_four(name, law, K, duration, steps):
    model = models.get(name)
    if name == "dumbbell":
        throw = Throw(model, DB, launch=Pulses("paper", dict(Px=PX, Py=PY)), drag=Drag(law, K))
    else:
        throw = Throw(model, launch=Release(1.0))
    definition, P = compile_throw(throw)
    phase = definition.phases[0]  # the dumbbell's flight, the trebuchet's launch
    x0 = np.asarray(phase.start(P)).ravel()
    ref = Propagator(phase.ode, TIGHT).grid(x0, P, duration, 1)[-1]
    errors = []
    for h in steps:
        prop = Propagator(phase.ode, options(method="rk", step=h))
        X = prop.grid(x0, P, duration)
        assert X.shape[0] == round(duration / h) + 1  # really fixed steps of h
        errors.append(np.linalg.norm(X[-1] - ref))
    ratios = [errors[i] / errors[i + 1] for i in range(len(errors) - 1)]
    assert errors[-1] > 1e3 * 1e-12 * np.linalg.norm(ref)  # well above the reference's error
    for r in ratios:
        assert 12 < r < 20, (errors, ratios)


# ---------------------------------------------------------------- revolutions
@pytest.mark.parametrize("name", ["dumbbell", "pendulum_dumbbell"])
def test_revolutions_without_drag_constant_spin(name):
    model = models.get(name)
    tr = simulate(Throw(model, DB, launch=Pulses("paper", dict(Px=PX, Py=PY))), TIGHT)
    spin = model.spin
    np.testing.assert_allclose(tr.flight.rate(spin), PY, rtol=1e-10)
    assert tr.revolutions == pytest.approx(abs(PY) * tr.flight_time / (2 * math.pi), rel=1e-9)
    w = tr.flight.coordinate(spin)
    assert tr.revolutions == pytest.approx(abs(w[-1] - w[0]) / (2 * math.pi), rel=1e-12)
    assert tr.revolutions > 2


def test_revolutions_with_mass_split_linear_drag_closed_form():
    """Spin rate Py exp(-K t / M) integrates to Py M / K (1 - exp(-K T / M)) radians."""
    K = 7.0
    M = DB["m1"] + DB["m2"]
    tr = dumbbell_throw(K)
    T = tr.flight_time
    assert tr.revolutions == pytest.approx(PY * M / K * -math.expm1(-K * T / M) / (2 * math.pi), rel=1e-9)


# ---------------------------------------------------------------- save / load
def assert_same(a, b, where="trajectory"):
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, Mapping):
        assert isinstance(b, Mapping) and set(a) == set(b), where
        for k in a:
            assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.shape == b.shape and a.dtype == b.dtype, where
        np.testing.assert_array_equal(a, b, err_msg=where)
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, (float, int, np.floating)) and not isinstance(a, bool):
        assert float(a) == float(b), (where, a, b)
    else:
        assert a == b, (where, a, b)


@pytest.mark.parametrize("name", ["vehicle_trebuchet", "dumbbell", "point_mass"])
def test_trajectory_save_load_round_trip(name, tmp_path):
    tr = simulate(generic_throw(name, Drag("linear", 2.0)), options(output_step=0.05, step=0.01))
    path = tmp_path / f"{name}.json"
    tr.save(path)
    back = Trajectory.load(path)
    assert_same(tr, back)
    assert back.quantities() == tr.quantities()
    assert (back.release is None) == (tr.release is None)


# ---------------------------------------------------------------- errors
def test_never_lands_within_max_flight_time_raises():
    """Vacuum, vy0 = 200: lands after 2 * 200 / g = 40.8, beyond a limit of 15."""
    throw = Throw(models.get("point_mass"), initial=dict(DX=1.0, DY=200.0))
    with pytest.raises(SimulationError, match="never lands"):
        simulate(throw, options(max_flight_time=15.0))


@pytest.mark.parametrize("limit", [0.5, 5.0, 15.0])
def test_landing_after_max_flight_time_raises(limit):
    """A throw that lands only 3 time units after the limit has not landed within it."""
    vy0 = 0.5 * G * (limit + 3.0)  # vacuum landing at 2 vy0 / g = limit + 3
    assert flight.linear_drag_landing_time(vy0, 50.0, 0.0) == pytest.approx(limit + 3.0)
    throw = Throw(models.get("point_mass"), initial=dict(DX=1.0, DY=vy0))
    with pytest.raises(SimulationError, match="never lands"):
        simulate(throw, options(max_flight_time=limit))
    # and just above the landing time the same throw does land
    tr = simulate(throw, options(max_flight_time=limit + 3.5))
    assert tr.flight_time == pytest.approx(limit + 3.0, rel=1e-9)


def test_tiny_max_flight_time_raises_for_a_body():
    throw = Throw(models.get("dumbbell"), DB, launch=Pulses("paper", dict(Px=PX, Py=PY)))
    with pytest.raises(SimulationError, match="never lands"):
        simulate(throw, options(max_flight_time=0.05))


class LoopGuard(Exception):
    """The flight loop kept integrating far beyond any sensible number of windows."""


@pytest.mark.parametrize("t_release, limit", [(0.6, 0.3), (0.62, 0.7)])
def test_trebuchet_short_max_flight_time_raises_instead_of_hanging(t_release, limit, monkeypatch):
    """Regression: with t0 = 0.6, max_flight_time = 0.3 the old `while t_start - t0 < limit`
    loop stayed true after the last window by rounding (0.8999999999999999 - 0.6 < 0.3) and
    then integrated zero-length windows forever. Counted integrator calls, not wall time,
    detect an endless loop (no timing assertion)."""
    grid = Propagator.grid
    calls = []

    def counted(self, *args, **kwargs):
        calls.append(1)
        if len(calls) > 1000:
            raise LoopGuard(f"{len(calls)} integrator calls for a flight limited to {limit}")
        return grid(self, *args, **kwargs)

    monkeypatch.setattr(Propagator, "grid", counted)
    with pytest.raises(SimulationError, match="never lands"):
        simulate(Throw(models.get("vehicle_trebuchet"), launch=Release(t_release)), options(max_flight_time=limit))


def test_trebuchet_without_release_time_raises():
    model = models.get("vehicle_trebuchet")
    with pytest.raises(InvalidThrow, match="release"):
        simulate(Throw(model))
    with pytest.raises(InvalidThrow, match="release"):
        simulate(Throw(model, launch=Pulses("paper", dict(Px=1.0, Py=1.0))))
    with pytest.raises(InvalidThrow, match="release time must come after 0"):
        simulate(Throw(model, launch=Release(0.0)))


@pytest.mark.parametrize(
    "pulses, expected",
    [
        (Pulses("paper", dict(Px=1.0, Pz=2.0)), r"Px.*Py"),
        (Pulses("paper", dict(Px=1.0)), r"Px.*Py"),
        (Pulses("impulse", dict(Px=1.0, Py=2.0)), r"J1.*J2"),
        (Pulses("impulse", dict(J1=1.0, J2=2.0), directions=dict(J3=0.0)), r"J3"),
    ],
)
def test_wrong_pulse_names_raise(pulses, expected):
    with pytest.raises(InvalidThrow, match=expected):
        simulate(Throw(models.get("dumbbell"), launch=pulses))


def test_pulses_on_a_body_without_pulse_scheme_raise():
    with pytest.raises(InvalidThrow, match="pulses"):
        simulate(Throw(models.get("point_mass"), launch=Pulses("paper", dict(Px=1.0, Py=1.0))))


def test_departure_speed_and_angle_of_the_dumbbell_centre_of_mass():
    """Paper convention, rod horizontal: the centre of mass leaves at (Px, m2 h Py / M)."""
    h, m1, m2, Px, Py = 5.0, 25.0, 50.0, 16.0, 8.0
    tr = simulate(
        Throw(models.get("dumbbell"), parameters=dict(h=h, m1=m1, m2=m2), launch=Pulses("paper", {"Px": Px, "Py": Py})),
        TIGHT,
    )
    vy = m2 * h * Py / (m1 + m2)
    assert tr.departure_angle == pytest.approx(math.atan2(vy, Px), rel=1e-12)
    assert tr.departure_speed == pytest.approx(math.hypot(Px, vy), rel=1e-12)
    assert tr.flight_time == pytest.approx(2 * vy / G, rel=1e-9)  # no drag: a parabola
    assert tr.range == pytest.approx(Px * 2 * vy / G, rel=1e-9)
    assert tr.max_height == pytest.approx(vy**2 / (2 * G), rel=1e-6)  # on the output grid


@pytest.mark.parametrize("K", [1e-9, 1e-6, 1e-3])
def test_landing_time_closed_form_for_tiny_drag_tends_to_vacuum(K):
    """W0 is ill-conditioned near -1/e: for K/M -> 0 the landing time must tend to 2 vy / g."""
    vy, M = 20.6, 100.0
    t = flight.linear_drag_landing_time(vy, M, K)
    t_vac = 2 * vy / G
    assert t == pytest.approx(t_vac, rel=10 * K / M + 1e-12) and t < t_vac
    t_drop = flight.linear_drag_landing_time(vy, M, K, drop=10.0)
    assert t_drop == pytest.approx((vy + math.sqrt(vy**2 + 2 * G * 10)) / G, rel=10 * K / M + 1e-12)


def test_trebuchet_max_height_is_the_payloads_apex():
    """Without drag the payload's apex is y_release + vy^2 / (2 g) (sampled on the output grid)."""
    tr = simulate(Throw(models.get("vehicle_trebuchet"), launch=Release(0.88)), options(output_step=1e-3))
    apex = tr.release.y + tr.release.vy**2 / (2 * G)
    assert tr.max_height == pytest.approx(apex, rel=1e-7)


def test_buffered_calls_give_casadis_own_numbers():
    """``codegen.numeric``: a Function called through its buffer returns what CasADi's own call
    returns (column-major, sparse outputs scattered into their zeros, a scalar broadcast); an
    integrator called by input name integrates as its own call does, and its statistics are
    the buffered call's; a wrong size is an error, not a silent truncation."""
    import casadi as ca

    from launchopt.codegen import numeric

    x, M = ca.SX.sym("x", 3), ca.SX.sym("M", 2, 2)
    f = ca.Function("f", [x, M], [ca.jacobian(ca.vertcat(x[0] * x[1], ca.sin(x[2])), x), M @ M, ca.sum1(x)])
    assert not f.sparsity_out(0).is_dense()
    xv, Mv = np.array([0.3, -1.2, 2.0]), np.array([[1.0, 2.0], [-3.0, 0.5]])
    for got, own in zip(numeric(f).values(xv, Mv), f(xv, Mv)):
        assert np.array_equal(got, np.asarray(ca.DM(own).full()).ravel(order="F"))
    assert np.array_equal(numeric(f).values(2.0, Mv)[2], [6.0])
    with pytest.raises(ValueError, match="2 numbers where 3"):
        numeric(f).values(xv[:2], Mv)
    q = ca.SX.sym("q", 2)
    F = ca.integrator("oscillator", "cvodes", {"x": q, "ode": ca.vertcat(q[1], -q[0])}, 0.0, [1.0, 2.0],
                      {"abstol": 1e-12, "reltol": 1e-12})
    buffered = numeric(F).named(x0=[1.0, 0.0])["xf"].reshape(2, 2).T
    assert np.allclose(buffered[0], np.cos([1.0, 2.0]), atol=1e-10)
    own = np.asarray(F(x0=[1.0, 0.0])["xf"])
    assert np.array_equal(buffered, own)
    assert numeric(F).stats()["nsteps"] == F.stats()["nsteps"] > 0


def test_a_hot_propagator_integrates_compiled_code_to_the_same_states(tmp_path, monkeypatch):
    """Once a phase's ODE has been integrated HOT_CALLS times, CVODES steps through its
    compiled right-hand side (and Jacobian): the same steps and the same states as CasADi's
    virtual machine gave, on M1's launch at 1e-12. A later process (a new Function of the
    same ODE) finds it in the disk cache and uses it from its first integration."""
    import casadi as ca

    from launchopt import codegen, load

    if codegen.compiler() is None:
        pytest.skip("no C compiler: CVODES keeps the interpreted right-hand side")
    monkeypatch.setenv("LAUNCHOPT_CACHE", str(tmp_path))  # an empty cache
    problem = load(PAPER / "vehicle_trebuchet.yaml")
    definition, P = problem.definition(), problem.input_values()
    launch = definition.phases[0]
    x0 = codegen.numeric(launch.start).values(P)[0]
    args = launch.ode.sx_in()

    def propagator() -> Propagator:
        ode = ca.Function("m1_launch_ode_copy", args, launch.ode.call(args))  # its own count of calls
        return Propagator(ode, IntegratorOptions(rtol=1e-12, atol=1e-12))

    prop = propagator()
    first = prop.grid(x0, P, 1.0, 50)
    steps = codegen.numeric(prop._cvodes_grid(50, False)).stats()["nsteps"]
    assert prop._dae_used.class_name() != "External"
    for _ in range(codegen.HOT_CALLS):
        hot = prop.grid(x0, P, 1.0, 50)
    assert prop._dae_used.class_name() == "External"
    assert codegen.numeric(prop._cvodes_grid(50, False)).stats()["nsteps"] == steps
    assert np.allclose(hot, first, rtol=1e-13, atol=1e-13)
    assert not np.allclose(first[-1], x0)  # it moved
    assert any(tmp_path.glob("m1_launch_ode_copy_dae_*.so"))
    later = propagator()
    assert np.allclose(later.grid(x0, P, 1.0, 50), first, rtol=1e-13, atol=1e-13)
    assert later._dae_used.class_name() == "External"
