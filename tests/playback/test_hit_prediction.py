"""Hitting-point prediction: closed-form exactness in vacuum, accuracy on simulated serves."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from playback import ball as B
from playback.ball import Pitcher

VAC = replace(B.DEFAULT_BALL.without_air(), table_friction=0.0)


def _vacuum_flight():
    p0, v0 = np.array([[2.2, 0.0, 0.35]]), np.array([[-3.8, 0.3, 1.4]])
    fl = B.fly(p0, v0, np.zeros((1, 3)), 1.2, dt=2e-3, params=VAC)
    tb, _ = fl.first_bounce()
    th, ph, vh = fl.crossing(B.HIT_X, after=tb)
    t = np.arange(0.0, tb[0] - 0.02, 1 / 150)
    p, _ = fl.state_at(t)
    return fl, t, p[0], th[0], ph[0], vh[0]


def test_two_phase_is_exact_in_vacuum_without_friction():
    fl, t, p, th, ph, vh = _vacuum_flight()
    pred = B.TwoPhasePredictor(params=VAC).fit(fl.bounces["v_in"], fl.bounces["v_out"])
    np.testing.assert_allclose(pred.k_, [1.0, 1.0, -VAC.table_restitution], atol=1e-9)
    hp = pred.predict(t, p, t[-1])
    assert hp.phase == 1
    assert abs(hp.t_hit - th) < 1e-7
    np.testing.assert_allclose(hp.p_hit, ph, atol=1e-6)
    np.testing.assert_allclose(hp.v_hit, vh, atol=1e-5)


def test_algorithm_1_is_exact_in_vacuum_without_friction():
    fl, t, p, th, ph, vh = _vacuum_flight()
    hp = B.PlanePredictor(params=VAC, restitution=VAC.table_restitution).predict(t, p, t[-1])
    assert hp.phase == 1
    assert abs(hp.t_hit - th) < 1e-6
    np.testing.assert_allclose(hp.p_hit, ph, atol=1e-5)
    # a ball moving away from the plane is not hittable
    assert B.PlanePredictor().hittable(np.array([0.5, 0, 0.3]), np.array([3.0, 0, 0]), 0.0) is None


@pytest.fixture(scope="module")
def noisy_serves():
    serves = Pitcher().serve(4, seed=11)
    fl = serves.fly(1.1, dt=2e-3)
    tb, _ = fl.first_bounce()
    th, ph, _ = fl.crossing(B.HIT_X, after=tb)
    ob = B.StereoTracker().observe(fl, th, seed=5)
    return fl, ob, tb, th, ph


def test_drag_aware_meets_10mm_10ms_after_the_bounce(noisy_serves):
    fl, ob, tb, th, ph = noisy_serves
    pred = B.DragAwarePredictor()
    for i in range(len(th)):
        m = ob.valid()[i]
        hp = B.prediction_history(pred, ob.t[m], ob.p[i, m], ob.available[i, m], [th[i] - 0.06])[0]
        assert hp.phase == 2
        assert np.linalg.norm(hp.p_hit - ph[i]) < 0.010
        assert abs(hp.t_hit - th[i]) < 0.010


def test_predictions_improve_after_the_bounce(noisy_serves):
    fl, ob, tb, th, ph = noisy_serves
    for pred in (B.TwoPhasePredictor().fit(fl.bounces["v_in"], fl.bounces["v_out"]), B.DragAwarePredictor()):
        e1, e2 = [], []
        for i in range(len(th)):
            m = ob.valid()[i]
            h1, h2 = B.prediction_history(pred, ob.t[m], ob.p[i, m], ob.available[i, m],
                                          [tb[i] - 0.03, th[i] - 0.04])
            assert h1.phase == 1 and h2.phase == 2
            e1.append(np.linalg.norm(h1.p_hit - ph[i]))
            e2.append(np.linalg.norm(h2.p_hit - ph[i]))
        assert np.mean(e2) < np.mean(e1)


def test_drag_free_model_misses_by_centimetres():
    """The issue's premise: ignoring drag and spin costs several cm at the hit (noise-free data)."""
    serves = Pitcher().serve(3, seed=12)
    fl = serves.fly(1.1, dt=2e-3)
    tb, _ = fl.first_bounce()
    th, ph, _ = fl.crossing(B.HIT_X, after=tb)
    miss = []
    for i in range(3):
        t = np.arange(0.0, tb[i] - 0.03, 1 / 150)
        p, _ = fl.state_at(t)
        hp = B.PlanePredictor().predict(t, p[i], t[-1])
        good = B.DragAwarePredictor().predict(t, p[i], t[-1])
        miss.append(np.linalg.norm(hp.p_hit - ph[i]))
        assert np.linalg.norm(good.p_hit - ph[i]) < 0.01
    assert np.mean(miss) > 0.03


def test_warm_start_and_step_do_not_change_the_prediction(noisy_serves):
    """A warm-started fit (a predictor that has seen earlier windows) lands where a fresh one does, and the
    default RK4 step agrees with a 4x finer one to well under a millimetre."""
    fl, ob, tb, th, ph = noisy_serves
    m = ob.valid()[0]
    times = np.arange(tb[0] - 0.10, th[0] - 0.03, 0.02)
    warm = B.prediction_history(B.DragAwarePredictor(), ob.t[m], ob.p[0, m], ob.available[0, m], times)
    for k in (len(times) // 2, len(times) - 1):
        cold = B.prediction_history(B.DragAwarePredictor(), ob.t[m], ob.p[0, m], ob.available[0, m], [times[k]])[0]
        fine = B.prediction_history(B.DragAwarePredictor(dt=0.01), ob.t[m], ob.p[0, m], ob.available[0, m],
                                    [times[k]])[0]
        np.testing.assert_allclose(warm[k].p_hit, cold.p_hit, atol=2e-5)
        assert abs(warm[k].t_hit - cold.t_hit) < 2e-5
        np.testing.assert_allclose(fine.p_hit, cold.p_hit, atol=1e-4)
        assert abs(fine.t_hit - cold.t_hit) < 1e-4


def test_fit_state_recovers_a_noise_free_flight_and_its_residual():
    """Noise-free samples of a drag + Magnus flight (before the bounce): the fitted state at t[0]
    is the true one and the RMS residual is ~0; noise of sigma per coordinate leaves an RMS residual just under sigma."""
    p0, v0, w0 = np.array([2.0, 0.05, 0.40]), np.array([-4.2, 0.2, 0.5]), np.array([0.0, 25.0, 3.0])
    dt, steps = 1 / 150, 25
    P, V = B.integrate_free(p0[None], v0[None], w0[None], dt / 10, steps * 10)
    t = dt * np.arange(steps)
    p = P[0, ::10][:steps]                           # (steps, 3) at t
    pred = B.DragAwarePredictor()
    theta, rms = pred.fit_state(t, p, spin_prior=w0)
    np.testing.assert_allclose(theta[:3], p0, atol=1e-6)
    np.testing.assert_allclose(theta[3:6], v0, atol=1e-5)
    assert rms < 1e-6
    noisy = p + np.random.default_rng(0).normal(0, 2e-3, p.shape)
    _, rms_noisy = B.DragAwarePredictor().fit_state(t, noisy, spin_prior=w0)
    # least squares leaves sqrt((3K - 9) / 3K) sigma = 0.94 sigma on average
    assert 1.5e-3 < rms_noisy < 2.2e-3
