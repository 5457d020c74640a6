"""The compiled flight kernels (playback.ball._kernels, through their public callers) against the numpy model:
the free flight bit for bit, the bounce (its time, the table impulse) and the plane crossing against fly()."""
import numpy as np

from playback.ball import (DEFAULT_BALL, NET_X, FlightField, fly, integrate_free, plane_crossings, rk4_step,
                           segment_positions, table_bounce)

RNG = np.random.default_rng(3)


def _states(n, speed=6.0, spin=150.0):
    p = np.column_stack([RNG.uniform(1.5, 2.8, n), RNG.uniform(-0.4, 0.4, n), RNG.uniform(0.15, 0.4, n)])
    v = np.column_stack([-RNG.uniform(0.7, 1.0, n) * speed, RNG.normal(0, 0.5, n), RNG.uniform(-1.0, 1.5, n)])
    return p, v, RNG.normal(0, spin, (n, 3))


def test_free_flight_is_the_numpy_rk4_bit_for_bit():
    p, v, w = _states(5)
    P, V = integrate_free(p, v, w, 0.01, 40, DEFAULT_BALL)
    field_ = FlightField(w, DEFAULT_BALL)
    q, u = p.copy(), v.copy()
    for k in range(40):
        q, u = rk4_step(q, u, field_, 0.01)
    assert np.array_equal(P[:, -1], q) and np.array_equal(V[:, -1], u)


def test_free_flight_stops_once_every_ball_is_down():
    p, v, w = _states(3)
    P, V = integrate_free(p, v, w, 0.01, 200, DEFAULT_BALL, stop_z=0.0)
    assert P.shape[1] < 201
    assert (P[:, -1, 2] < 0).all() and (V[:, -1, 2] < 0).all() and not (P[:, -2, 2] < 0).all()


def test_plane_crossings_match_fly_through_the_bounce():
    p, v, w = _states(20)
    dt = 1e-3
    fl = fly(p, v, w, 2.0, dt=dt, net=False)
    tb, _ = fl.first_bounce(x_max=NET_X)
    t_ref, p_ref, v_ref = fl.crossing(-0.2, after=tb)
    t, pc, vc, wc, bounce = plane_crossings(p, v, w, 0.0, -0.2, dt, bounce_x_max=NET_X)
    assert np.isfinite(t_ref).sum() >= 10
    np.testing.assert_array_equal(np.isfinite(t), np.isfinite(t_ref))
    ok = np.isfinite(t)
    np.testing.assert_allclose(t[ok], t_ref[ok], atol=1e-6)
    np.testing.assert_allclose(pc[ok], p_ref[ok], atol=1e-5)
    np.testing.assert_allclose(vc[ok], v_ref[ok], atol=1e-3)
    np.testing.assert_allclose(bounce["t"][ok], tb[ok], atol=1e-9)
    vo, wo = table_bounce(bounce["v_in"][ok], bounce["w_in"][ok])
    np.testing.assert_allclose(bounce["v_out"][ok], vo, atol=1e-12)
    np.testing.assert_allclose(bounce["w_out"][ok], wo, atol=1e-9)


def test_segment_positions_sample_the_free_flight():
    p, v, w = _states(4)
    t_obs = np.sort(RNG.uniform(0.0, 0.25, 30))
    theta = np.hstack([p, v, w])
    pos = segment_positions(theta, t_obs, 0.0, DEFAULT_BALL, 0.005)
    fl = fly(p, v, w, 0.3, dt=1e-4, table=False, net=False)
    np.testing.assert_allclose(pos, fl.state_at(t_obs)[0], atol=1e-7)
