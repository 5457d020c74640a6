"""Ball flight: closed forms (parabola, restitution, energy), symmetry, net, pitcher aim."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from playback import ball as B
from playback.ball import Pitcher

VAC = B.DEFAULT_BALL.without_air()


def test_drag_free_flight_is_the_parabola():
    p0, v0 = np.array([[2.0, 0.3, 0.5]]), np.array([[-4.0, 0.5, 1.5]])
    fl = B.fly(p0, v0, [[10.0, 20.0, 30.0]], 0.3, dt=0.01, params=VAC, table=False, net=False)
    t = fl.t - fl.t[0]
    expect = p0[0] + v0[0] * t[:, None] + 0.5 * VAC.gravity * t[:, None] ** 2
    np.testing.assert_allclose(fl.p[0], expect, atol=1e-12)
    pq, vq = fl.state_at(np.array([0.123, 0.2555]))
    tq = np.array([0.123, 0.2555])[:, None]
    np.testing.assert_allclose(pq[0], p0[0] + v0[0] * tq + 0.5 * VAC.gravity * tq ** 2, atol=1e-12)
    np.testing.assert_allclose(vq[0], v0[0] + VAC.gravity * tq, atol=1e-12)


def test_drop_bounce_time_and_apex_follow_restitution():
    h = 0.5
    fl = B.fly([0.5, 0.0, h], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.8, dt=2e-3, params=VAC, net=False)
    r, g, e = VAC.radius, 9.81, VAC.table_restitution
    assert abs(fl.bounce_times(0)[0] - np.sqrt(2 * (h - r) / g)) < 1e-9
    tb = fl.bounce_times(0)[0]
    t_apex = tb + e * np.sqrt(2 * g * (h - r)) / g
    p, v = fl.state_at(np.array([t_apex]))
    assert abs(p[0, 0, 2] - (r + e ** 2 * (h - r))) < 1e-9
    assert abs(v[0, 0, 2]) < 1e-9


@settings(max_examples=60, deadline=None)
@given(st.floats(-6, 6), st.floats(-6, 6), st.floats(-8, -0.1),
       st.floats(-300, 300), st.floats(-300, 300), st.floats(-300, 300), st.floats(0, 0.6), st.floats(0.3, 1.0))
def test_bounce_energy_and_normal_restitution(vx, vy, vz, wx, wy, wz, mu, e):
    prm = replace(B.DEFAULT_BALL, table_friction=mu, table_restitution=e)
    v, w = np.array([[vx, vy, vz]]), np.array([[wx, wy, wz]])
    vo, wo = B.table_bounce(v, w, prm)
    assert abs(vo[0, 2] + e * vz) < 1e-12                       # normal: -e times
    inertia = prm.inertia_factor * prm.mass * prm.radius ** 2
    ke = lambda vv, ww: 0.5 * prm.mass * np.sum(vv ** 2) + 0.5 * inertia * np.sum(ww ** 2)
    ke_t = lambda vv, ww: ke(vv * [1, 1, 0], ww)
    assert ke_t(vo, wo) <= ke_t(v, w) + 1e-12                   # friction never adds energy
    assert ke(vo, wo) <= ke(v, w) + 1e-12
    # angular momentum about the contact point is conserved (friction acts at it)
    rc = np.array([0.0, 0.0, prm.radius])
    L = lambda vv, ww: prm.mass * np.cross(rc, vv[0] * [1, 1, 0]) + inertia * ww[0]
    np.testing.assert_allclose(L(vo, wo), L(v, w), atol=1e-12)


def test_frictionless_bounce_scales_normal_energy_by_e_squared():
    prm = replace(B.DEFAULT_BALL, table_friction=0.0)
    v = np.array([[-3.0, 0.4, -2.5]])
    vo, wo = B.table_bounce(v, np.array([[0.0, -50.0, 0.0]]), prm)
    np.testing.assert_allclose(vo[0, :2], v[0, :2])
    np.testing.assert_allclose(wo[0], [0.0, -50.0, 0.0])
    assert abs(vo[0, 2] ** 2 / v[0, 2] ** 2 - prm.table_restitution ** 2) < 1e-12


def test_rolling_ball_keeps_tangential_state():
    v = np.array([[-3.0, 0.0, -2.0]])
    w = np.array([[0.0, v[0, 0] / B.DEFAULT_BALL.radius, 0.0]])   # contact point at rest: rolling
    vo, wo = B.table_bounce(v, w)
    np.testing.assert_allclose(vo[0, :2], v[0, :2], atol=1e-12)
    np.testing.assert_allclose(wo, w, atol=1e-9)


def test_magnus_without_drag_conserves_energy_and_topspin_dives():
    prm = replace(B.DEFAULT_BALL, drag_coefficient=0.0)
    p0, v0 = np.array([[2.5, 0.0, 0.4]]), np.array([[-4.0, 0.3, 1.0]])
    w = B.topspin_vector(v0, [80.0])
    fl = B.fly(p0, v0, w, 0.3, dt=2e-3, params=prm, table=False, net=False)
    energy = 0.5 * np.sum(fl.v[0] ** 2, axis=1) + 9.81 * fl.p[0, :, 2]
    assert np.ptp(energy) < 1e-9
    vac = B.fly(p0, v0, w, 0.3, dt=2e-3, params=VAC, table=False, net=False)
    assert fl.p[0, -1, 2] < vac.p[0, -1, 2] - 0.01               # topspin pushes the ball down


def test_drag_slows_the_ball():
    fl = B.fly([2.5, 0.0, 0.4], [-5.0, 0.0, 1.0], [0.0, 0.0, 0.0], 0.3, table=False, net=False)
    energy = 0.5 * np.sum(fl.v[0] ** 2, axis=1) + 9.81 * fl.p[0, :, 2]
    assert (np.diff(energy) < 0).all()


def test_mirror_symmetry_in_y():
    p0, v0, w0 = np.array([2.2, 0.1, 0.35]), np.array([-4.0, 0.6, 1.6]), np.array([5.0, -30.0, 12.0])
    m = np.array([1.0, -1.0, 1.0])
    fl = B.fly(np.stack([p0, p0 * m]), np.stack([v0, v0 * m]), np.stack([w0, -w0 * m]), 1.0, dt=2e-3)
    np.testing.assert_allclose(fl.p[1], fl.p[0] * m, atol=1e-12)
    np.testing.assert_allclose(fl.bounces["t"][0], fl.bounces["t"][1], atol=1e-12)


def test_net_stops_a_low_ball_and_lets_a_high_one_pass():
    fl = B.fly([[2.2, 0.0, 0.10], [2.2, 0.0, 0.40]], [[-5.0, 0, 0.0], [-5.0, 0, 0.5]], np.zeros((2, 3)), 0.6)
    assert fl.status[0] == B.NET and abs(fl.stops["p"][0][0] - B.NET_X) < 1e-6
    assert fl.status[1] == B.FLYING


def test_pitcher_hits_its_bounce_targets():
    pitcher = Pitcher()
    serves = pitcher.serve(8, seed=3)
    assert len(serves) == 8
    assert ((serves.speed >= 4.0) & (serves.speed <= 5.0)).all()
    np.testing.assert_allclose(np.linalg.norm(serves.v0, axis=1), serves.speed)
    fl = serves.fly(1.0, dt=2e-3)
    tb, pb = fl.first_bounce()
    np.testing.assert_allclose(pb[:, :2], serves.bounce_target, atol=2e-3)
    assert (fl.status == B.FLYING).all()
    assert "U(4, 5) m/s" in pitcher.describe()


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-8, 8), min_size=6, max_size=6), st.lists(st.floats(-300, 300), min_size=6, max_size=6))
def test_integration_field_is_the_flight_acceleration(vs, ws):
    """The RK4 loops' precomputed field (Magnus as a linear operator) is the model of ``acceleration``."""
    v, w = np.reshape(vs, (2, 3)), np.reshape(ws, (2, 3))
    np.testing.assert_allclose(B.FlightField(w, B.DEFAULT_BALL)(v), B.acceleration(v, w), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(B.FlightField(w[:1], B.DEFAULT_BALL)(v[:1]), B.acceleration(v[:1], w[:1]),
                               rtol=1e-12, atol=1e-12)
    # one spin for several balls (the one-ball shortcut must not take the first ball's speed)
    np.testing.assert_allclose(B.FlightField(w[:1], B.DEFAULT_BALL)(v), B.acceleration(v, w[[0, 0]]),
                               rtol=1e-12, atol=1e-12)


def test_one_ball_acceleration_is_the_same_numbers():
    """acceleration_one (Python floats, the contact loop's) equals acceleration bit for bit, also without air."""
    rng = np.random.default_rng(4)
    for params in (B.DEFAULT_BALL, B.DEFAULT_BALL.without_air()):
        for v, w in zip(rng.normal(0, 5, (50, 3)), rng.normal(0, 150, (50, 3))):
            np.testing.assert_array_equal(B.acceleration_one(tuple(v), tuple(w), params), B.acceleration(v, w, params))


def test_spin_grid_changes_only_at_the_bounce():
    fl = B.fly([[2.0, 0.0, 0.3]], [[-4.0, 0.0, 0.5]], [[0.0, -60.0, 0.0]], 0.6, dt=2e-3, net=False)
    k = fl.bounces["step"][0]
    np.testing.assert_array_equal(fl.w[0, :k + 1], np.broadcast_to(fl.bounces["w_in"][0], (k + 1, 3)))
    np.testing.assert_array_equal(fl.w[0, k + 1:], np.broadcast_to(fl.bounces["w_out"][0], (len(fl.t) - k - 1, 3)))
    assert not np.allclose(fl.bounces["w_in"][0], fl.bounces["w_out"][0])


@settings(max_examples=40, deadline=None)
@given(st.floats(0.001, 0.5), st.floats(0.001, 0.5), st.floats(0.5, 1.5), st.floats(0.5, 1.5), st.floats(1e-4, 0.05))
def test_crossing_fraction_is_the_hermite_root(f0, f1, a0, a1, h):
    """The Horner-form Newton iteration equals the same iteration on :func:`hermite` (to rounding)
    and lands on the zero of the cubic Hermite of a step that crosses zero."""
    slope = -(f0 + f1) / h                              # a crossing from f0 > 0 to -f1 < 0 ...
    f0, f1 = np.array([f0, -f0]), np.array([-f1, f1])   # ... and the mirrored one
    df0, df1 = np.array([a0 * slope, -a0 * slope]), np.array([a1 * slope, -a1 * slope])
    s = np.clip(f0 / np.where(f0 - f1 != 0, f0 - f1, 1.0), 0.0, 1.0)
    for _ in range(6):                                  # the reference: Newton on hermite() itself
        f, df = B.hermite(f0, df0, f1, df1, h, s)
        s = np.clip(s - f / np.where(np.abs(df) > 1e-12, df * h, 1e-12), 0.0, 1.0)
    got = B.crossing_fraction(f0, df0, f1, df1, h)
    np.testing.assert_allclose(got, s, rtol=0, atol=1e-12)
    value, _ = B.hermite(f0, df0, f1, df1, h, got)
    np.testing.assert_allclose(value, 0.0, atol=1e-12)


def test_a_ball_stopped_by_the_net_just_above_the_table_does_not_bounce_in_the_same_step():
    """Net and table reached within one step: the earlier event (the net) wins at any step size."""
    p, v, w = [-0.368, 0.070, 0.285], [4.2045, -0.6846, 1.7756], [-49.41, 7.16, -68.60]
    ref = B.fly(p, v, w, 2.0, dt=1e-3, until_bounce=True)
    assert ref.status[0] == B.NET and not len(ref.bounces["t"]) and ref.stops["p"][0, 2] < 0.03
    for dt in (5e-3, 1e-2):
        fl = B.fly(p, v, w, 2.0, dt=dt, until_bounce=True)
        assert fl.status[0] == B.NET and not len(fl.bounces["t"])
        np.testing.assert_allclose(fl.stops["p"], ref.stops["p"], atol=1e-7)
