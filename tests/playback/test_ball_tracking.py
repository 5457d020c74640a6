"""Stereo ball observations and the EMA / Kalman filters."""
from __future__ import annotations

import numpy as np

from playback import ball as B
from playback import ball as T
from playback.ball import Pitcher


def test_triangulation_of_exact_pixels_is_exact():
    cams = T.default_stereo()
    pts = np.array([[0.2, 0.1, 0.3], [-0.3, 0.4, 0.25], [1.0, -0.5, 0.5]])
    uv = np.stack([c.project(pts) for c in cams])
    np.testing.assert_allclose(T.triangulate(cams, uv), pts, atol=1e-9)


def _serves(n=3, seed=4):
    serves = Pitcher().serve(n, seed=seed)
    return serves, serves.fly(1.0, dt=2e-3)


def test_observations_noise_latency_and_dropouts():
    _, fl = _serves()
    tracker = T.StereoTracker(rate_hz=120.0, pixel_noise=0.5, latency=0.012, dropout=0.05)
    ob = tracker.observe(fl, seed=1)
    assert np.allclose(np.diff(ob.t), 1 / 120.0)
    err = (ob.p - ob.truth)[ob.valid()]
    assert 0.0003 < np.std(err) < 0.005                          # mm-level stereo noise
    assert (ob.available >= ob.t[None, :] + 0.012).all()
    exact = T.StereoTracker(pixel_noise=0.0, dropout=0.0).observe(fl, seed=1)
    v = exact.valid()
    np.testing.assert_allclose(exact.p[v], exact.truth[v], atol=1e-9)
    assert ob.valid().mean() < exact.valid().mean()              # dropouts remove frames


def test_ema_is_exact_on_a_noise_free_vacuum_parabola():
    p0, v0 = np.array([2.0, 0.1, 0.4]), np.array([-4.0, 0.3, 1.2])
    t = np.arange(30) / 150.0
    p = p0 + v0 * t[:, None] + 0.5 * B.GRAVITY * t[:, None] ** 2
    ph, vh = T.EMAFilter().run(t, p)
    np.testing.assert_allclose(ph[3:], p[3:], atol=1e-9)
    np.testing.assert_allclose(vh[3:], v0 + B.GRAVITY * t[3:, None], atol=1e-6)


def test_kalman_filter_beats_the_raw_observations():
    _, fl = _serves(1, seed=7)
    ob = T.StereoTracker(pixel_noise=1.0, dropout=0.0).observe(fl, seed=2)
    t, p = ob.for_ball(0)
    tb = fl.bounce_times(0)[0]
    pre = t < tb - 0.01
    truth, vtruth = fl.state_at(t[pre])
    ph, vh = T.KalmanFilter(position_noise=0.004).run(t[pre], p[pre])
    raw = np.sqrt(np.mean((p[pre][10:] - truth[0, 10:]) ** 2))
    filt = np.sqrt(np.mean((ph[10:] - truth[0, 10:]) ** 2))
    assert filt < 0.8 * raw
    assert np.sqrt(np.mean((vh[20:] - vtruth[0, 20:]) ** 2)) < 0.3


def test_detect_bounce_finds_the_first_post_bounce_frame():
    _, fl = _serves(1, seed=8)
    ob = T.StereoTracker().observe(fl, seed=3)
    t, p = ob.for_ball(0)
    k = T.detect_bounce(t, p)
    tb = fl.bounce_times(0)[0]
    assert t[k - 1] < tb + 1e-9 or t[k - 1] - tb < 0.01
    assert t[k] > tb
    assert T.detect_bounce(t[t < tb], p[t < tb]) is None
