"""Racket parameters: the closed forms of Li et al. (2012), the paddle impact model and the full inverse."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from playback import ball as B

VAC = B.DEFAULT_BALL.without_air()


def test_ballistic_return_crosses_the_net_at_the_height_and_lands_on_target():
    p = np.array([-0.3, 0.15, 0.25])
    v = B.ballistic_return(p, (2.0, -0.3), net_height=0.35, params=VAC)
    fl = B.fly(p, v, np.zeros(3), 1.5, dt=1e-3, params=VAC, net=False)
    tn, pn, _ = fl.crossing(B.NET_X, direction=+1)
    assert abs(pn[0, 2] - 0.35) < 1e-9
    tb, pb = fl.first_bounce()
    np.testing.assert_allclose(pb[0, :2], [2.0, -0.3], atol=1e-9)


def test_frictionless_racket_is_exact_for_a_frictionless_paddle():
    v_in, v_out = np.array([-2.3, 0.2, -1.0]), np.array([4.0, -0.3, 2.0])
    n, speed = B.frictionless_racket(v_in, v_out, 0.85)
    model = B.PaddleModel(restitution=0.85, friction=0.0)
    vo, _ = model.outgoing(v_in[None], np.zeros((1, 3)), n[None], (speed * n)[None])
    np.testing.assert_allclose(vo[0], v_out, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.floats(-4, -1), st.floats(-1, 1), st.floats(-2, 1), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))
def test_impact_is_galilean_invariant(vx, vy, vz, ux, uy, uz):
    """Moving the whole scene by a constant velocity moves the outcome by the same velocity."""
    v, w = np.array([[vx, vy, vz]]), np.array([[10.0, -40.0, 5.0]])
    n = np.array([[0.9, -0.1, 0.42]]) / np.linalg.norm([0.9, -0.1, 0.42])
    u = np.array([[1.2, 0.0, 0.4]])
    shift = np.array([[ux, uy, uz]])
    vo1, wo1 = B.impact(v, w, n, 0.85, 0.3, surface_velocity=u)
    vo2, wo2 = B.impact(v + shift, w, n, 0.85, 0.3, surface_velocity=u + shift)
    np.testing.assert_allclose(vo2, vo1 + shift, atol=1e-12)
    np.testing.assert_allclose(wo2, wo1, atol=1e-9)


def test_paddle_model_fit_recovers_restitution_and_friction():
    rng = np.random.default_rng(0)
    n = rng.normal([1.0, 0.0, 0.3], 0.1, (30, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    v_in = rng.normal([-2.5, 0.0, -0.5], 0.5, (30, 3))
    w_in = rng.normal(0, 60, (30, 3))
    u = n * rng.uniform(0.5, 2.0, (30, 1)) + rng.normal(0, 0.8, (30, 3))
    for mu in (0.12, 0.42):
        truth = B.PaddleModel(restitution=0.87, friction=mu)
        v_out, _ = truth.outgoing(v_in, w_in, n, u)
        fitted = B.PaddleModel().fit(v_in, w_in, n, u, v_out)
        assert abs(fitted.restitution_ - 0.87) < 1e-9
        # above the friction at which every impact reaches rolling, friction is not identifiable:
        # the fitted model must reproduce the impacts, and recover mu where some impacts slide
        np.testing.assert_allclose(fitted.outgoing(v_in, w_in, n, u)[0], v_out, atol=0.02)
        if mu < 0.2:
            assert abs(fitted.friction_ - mu) < 0.011
        # scikit-learn convention: fit leaves the hyper-parameters as constructed
        assert (fitted.restitution, fitted.friction) == (B.PaddleModel().restitution, B.PaddleModel().friction)
        assert fitted.coefficients == (fitted.restitution_, fitted.friction_)


def test_solve_racket_lands_on_target_and_is_mirror_symmetric():
    p, v, w = np.array([-0.3, 0.15, 0.25]), np.array([-2.2, 0.3, -1.1]), np.array([5.0, -100.0, 8.0])
    sol = B.solve_racket(p, v, w, (1.95, 0.1))
    assert sol.error < 1e-3
    land, z_net, _ = B.return_flight(p, sol.v_out[None], sol.w_out[None])
    np.testing.assert_allclose(land[0], [1.95, 0.1], atol=1e-3)
    assert abs(z_net[0] - 0.30) < 1e-3
    m = np.array([1.0, -1.0, 1.0])
    mirror = B.solve_racket(p * m, v * m, -w * m, (1.95, -0.1))
    np.testing.assert_allclose(mirror.normal, sol.normal * m, atol=1e-4)
    np.testing.assert_allclose(mirror.v_paddle, sol.v_paddle * m, atol=1e-3)
    # with the paddle velocity fixed only the normal is solved
    fixed = B.solve_racket(p, v, w, (2.05, 0.0), paddle_velocity=sol.v_paddle)
    assert fixed.error < 2e-3
    np.testing.assert_allclose(fixed.v_paddle, sol.v_paddle)


def test_on_court():
    assert list(B.on_court(np.array([[2.0, 0.0], [1.0, 0.0], [2.8, 0.0], [2.0, 0.8]]))) == [True, False, False, False]


def test_return_landing_gives_return_flights_landing_exactly():
    rng = np.random.default_rng(5)
    landed = 0
    for _ in range(150):
        p = np.array([rng.uniform(-0.5, -0.1), rng.uniform(-0.4, 0.4), rng.uniform(0.1, 0.4)])
        v = np.array([rng.uniform(3, 8), rng.uniform(-1.5, 1.5), rng.uniform(-0.5, 3)])
        w = rng.normal(0, 60, 3)
        for dt in (0.01, B.PLAN_DT):
            full = B.return_flight(p, v[None], w[None], dt=dt)[0][0]
            np.testing.assert_array_equal(B.return_landing(p, v, w, dt=dt), full)
        landed += np.isfinite(full).all()
    assert 20 < landed < 130                     # both landings and misses (net, long, short) occur


def _random_returns(n, seed):
    rng = np.random.default_rng(seed)
    p = np.column_stack([rng.uniform(-0.5, -0.1, n), rng.uniform(-0.4, 0.4, n), rng.uniform(0.1, 0.4, n)])
    v = np.column_stack([rng.uniform(3, 8, n), rng.uniform(-1.5, 1.5, n), rng.uniform(-0.5, 3, n)])
    return p, v, rng.normal(0, 60, (n, 3))


def test_return_landing_from_a_row_of_the_batched_grid_equals_its_own_integration():
    """solve_racket's final check reuses the accepted candidate's flight from the batched
    virtual_landing integration: the landing is that of the ball integrated alone."""
    _, v, w = _random_returns(40, 6)
    p = np.array([-0.3, 0.1, 0.25])
    _, _, P, V = B.virtual_landing(p, v, w, return_grid=True)
    landed = 0
    for j in range(len(v)):
        alone = B.return_landing(p, v[j], w[j])
        batched = B.return_landing(p, v[j], w[j], grid=(P[j], V[j]))
        np.testing.assert_allclose(batched, alone, rtol=0, atol=1e-12)
        assert np.isfinite(batched).all() == np.isfinite(alone).all()
        landed += np.isfinite(alone).all()
    assert 5 < landed < 35


def test_racket_solution_is_the_public_functions_numbers():
    """The racket solve evaluates its candidates with the compiled kernels called directly: its
    solution's outgoing state is PaddleModel.outgoing's and its landing return_landing's, bit for bit
    (cold and warm-started solves, with and without a paddle direction)."""
    rng = np.random.default_rng(11)
    model = B.PaddleModel(restitution=0.84, friction=0.3)
    for i in range(6):
        p = np.array([-0.3, rng.uniform(-0.2, 0.2), rng.uniform(0.15, 0.35)])
        v_in = np.array([rng.uniform(-4.5, -2.5), rng.normal(0, 0.4), rng.uniform(0.5, 2.0)])
        w_in = rng.normal(0, 40, 3)
        direction = None if i % 2 else np.array([1.0, rng.normal(0, 0.2), 0.3])
        sol = B.solve_racket(p, v_in, w_in, (1.95, 0.1), model=model, paddle_direction=direction, net_height=0.4)
        warm = B.solve_racket(p, v_in + 0.05, w_in, (1.95, 0.1), model=model, paddle_direction=direction,
                              net_height=0.4, initial=sol)
        for s in (sol, warm):
            vo, wo = model.outgoing(v_in[None] + (0.05 if s is warm else 0.0), w_in[None], s.normal[None],
                                    s.v_paddle[None])
            np.testing.assert_array_equal(s.v_out, vo[0])
            np.testing.assert_array_equal(s.w_out, wo[0])
            np.testing.assert_array_equal(s.landing, B.return_landing(p, s.v_out, s.w_out))


def test_planning_step_lands_within_a_few_micrometres_of_the_1ms_flight():
    """The racket solve's 50 ms RK4 step against the 1 ms integration: virtual landing, net height
    and real landing within 5 um (the solve's own tolerance is 0.5 mm)."""
    p, v, w = _random_returns(60, 7)
    for j in range(len(v)):
        land, z_net = B.virtual_landing(p[j], v[j], w[j])
        ref_land, ref_z = B.virtual_landing(p[j], v[j], w[j], dt=1e-3)
        if np.isfinite(ref_land).all():
            np.testing.assert_allclose(land, ref_land, rtol=0, atol=5e-6)
        if np.isfinite(ref_z).all():
            np.testing.assert_allclose(z_net, ref_z, rtol=0, atol=5e-6)
        real = B.return_landing(p[j], v[j], w[j])
        ref = B.return_flight(p[j], v[j][None], w[j][None], dt=1e-3)[0][0]
        assert np.isfinite(real).all() == np.isfinite(ref).all()
        if np.isfinite(ref).all():
            np.testing.assert_allclose(real, ref, rtol=0, atol=5e-6)


def test_warm_started_solve_reaches_the_cold_solution():
    p, v, w = np.array([-0.3, 0.15, 0.25]), np.array([-2.2, 0.3, -1.1]), np.array([5.0, -100.0, 8.0])
    cold = B.solve_racket(p, v, w, (1.95, 0.1))
    warm = B.solve_racket(p + [0, 0.003, 0.002], v, w, (1.95, 0.1), initial=cold)
    again = B.solve_racket(p + [0, 0.003, 0.002], v, w, (1.95, 0.1))
    assert cold.error < 1e-3 and warm.error < 1e-3
    np.testing.assert_allclose(warm.normal, again.normal, atol=2e-4)
    np.testing.assert_allclose(warm.v_paddle, again.v_paddle, atol=2e-3)


def test_virtual_landing_is_flight_crossing_of_the_free_flights():
    """Both plane crossings of all candidates at once equal Flight.crossing of each free flight."""
    p, v, w = _random_returns(12, 9)
    p = p[0]
    land, z_net = B.virtual_landing(p, v, w)
    fl = B.fly(np.broadcast_to(p, v.shape), v, w, 1.5, dt=B.PLAN_DT, table=False, net=False)
    _, pl, _ = fl.crossing(B.DEFAULT_BALL.radius, direction=-1, axis=2)
    _, pn, _ = fl.crossing(B.NET_X, direction=+1, axis=0)
    np.testing.assert_allclose(land, pl[:, :2], rtol=0, atol=1e-12)
    assert np.isfinite(land).all()
    # fly stops a ball at the floor (the virtual flight does not): net crossings before that
    before = np.isfinite(pn[:, 2])
    assert before.sum() >= 6
    np.testing.assert_allclose(z_net[before], pn[before, 2], rtol=0, atol=1e-12)
