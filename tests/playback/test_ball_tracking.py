"""Stereo ball observations and the EMA / Kalman filters."""
from __future__ import annotations

import numpy as np

from playback import ball as B
from playback.ball import Pitcher


def test_triangulation_of_exact_pixels_is_exact():
    cams = B.default_stereo()
    pts = np.array([[0.2, 0.1, 0.3], [-0.3, 0.4, 0.25], [1.0, -0.5, 0.5]])
    uv = np.stack([c.project(pts) for c in cams])
    np.testing.assert_allclose(B.triangulate(cams, uv), pts, atol=1e-9)


def _serves(n=3, seed=4):
    serves = Pitcher().serve(n, seed=seed)
    return serves, serves.fly(1.0, dt=2e-3)


def test_observations_noise_latency_and_dropouts():
    _, fl = _serves()
    tracker = B.StereoTracker(rate_hz=120.0, pixel_noise=0.5, latency=0.012, dropout=0.05)
    ob = tracker.observe(fl, seed=1)
    assert np.allclose(np.diff(ob.t), 1 / 120.0)
    err = (ob.p - ob.truth)[ob.valid()]
    assert 0.0003 < np.std(err) < 0.005                          # mm-level stereo noise
    assert (ob.available >= ob.t[None, :] + 0.012).all()
    exact = B.StereoTracker(pixel_noise=0.0, dropout=0.0).observe(fl, seed=1)
    v = exact.valid()
    np.testing.assert_allclose(exact.p[v], exact.truth[v], atol=1e-9)
    assert ob.valid().mean() < exact.valid().mean()              # dropouts remove frames


def test_ema_is_exact_on_a_noise_free_vacuum_parabola():
    p0, v0 = np.array([2.0, 0.1, 0.4]), np.array([-4.0, 0.3, 1.2])
    t = np.arange(30) / 150.0
    p = p0 + v0 * t[:, None] + 0.5 * B.GRAVITY * t[:, None] ** 2
    ph, vh = B.EMAFilter().run(t, p)
    np.testing.assert_allclose(ph[3:], p[3:], atol=1e-9)
    np.testing.assert_allclose(vh[3:], v0 + B.GRAVITY * t[3:, None], atol=1e-6)


def test_kalman_filter_beats_the_raw_observations():
    _, fl = _serves(1, seed=7)
    ob = B.StereoTracker(pixel_noise=1.0, dropout=0.0).observe(fl, seed=2)
    t, p = ob.for_ball(0)
    tb = fl.bounce_times(0)[0]
    pre = t < tb - 0.01
    truth, vtruth = fl.state_at(t[pre])
    ph, vh = B.KalmanFilter(position_noise=0.004).run(t[pre], p[pre])
    raw = np.sqrt(np.mean((p[pre][10:] - truth[0, 10:]) ** 2))
    filt = np.sqrt(np.mean((ph[10:] - truth[0, 10:]) ** 2))
    assert filt < 0.8 * raw
    assert np.sqrt(np.mean((vh[20:] - vtruth[0, 20:]) ** 2)) < 0.3


def test_detect_bounce_finds_the_first_post_bounce_frame():
    _, fl = _serves(1, seed=8)
    ob = B.StereoTracker().observe(fl, seed=3)
    t, p = ob.for_ball(0)
    k = B.detect_bounce(t, p)
    tb = fl.bounce_times(0)[0]
    assert t[k - 1] < tb + 1e-9 or t[k - 1] - tb < 0.01
    assert t[k] > tb
    assert B.detect_bounce(t[t < tb], p[t < tb]) is None


def _hand_written_ekf(t, z, sigma=0.003, q_accel=3.0, prm=B.DEFAULT_BALL):
    """The tracker's filter before it ran on filterpy: the same model written out (simple
    covariance update P − K H P instead of filterpy's Joseph form), for the side-by-side test."""
    x, P, out = None, None, []
    for i in range(len(t)):
        if i >= 2 and B.bounce_at_end(z[i - 2:i + 1, 2]):
            x[5] = -prm.table_restitution * x[5]
            P[3:, :], P[:, 3:] = 0.0, 0.0
            P[:3, :3] += 1e-4 * np.eye(3)
            P[3:, 3:] = np.diag([0.5, 0.5, 1.0]) ** 2
        if x is None:
            x, P = np.concatenate([z[i], np.zeros(3)]), np.diag([sigma ** 2] * 3 + [25.0] * 3)
        else:
            dt = t[i] - t[i - 1]
            v = x[3:]
            speed = np.linalg.norm(v)
            vm = v + 0.5 * dt * (prm.gravity - prm.k_drag * speed * v)
            x_pred = np.concatenate([x[:3] + dt * vm, v + dt * (prm.gravity - prm.k_drag * np.linalg.norm(vm) * vm)])
            F = np.eye(6)
            F[:3, 3:] = dt * np.eye(3)
            F[3:, 3:] += -dt * prm.k_drag * (speed * np.eye(3) + (np.outer(v, v) / speed if speed else 0.0))
            Q = np.block([[dt ** 3 / 3 * np.eye(3), dt ** 2 / 2 * np.eye(3)],
                          [dt ** 2 / 2 * np.eye(3), dt * np.eye(3)]]) * q_accel ** 2
            P = F @ P @ F.T + Q
            K = np.linalg.solve(P[:3, :3] + sigma ** 2 * np.eye(3), P[:3, :]).T
            x, P = x_pred + K @ (z[i] - x_pred[:3]), P - K @ P[:3, :]
        out.append(x.copy())
    return np.array(out)


def test_kalman_filter_on_filterpy_equals_the_hand_written_filter():
    """Through the bounce on 10 simulated serves: 4e-16 m / 4e-14 m/s apart when measured
    (the two covariance updates round differently); asserted to 1e-12 m, 1e-10 m/s."""
    serves = Pitcher().serve(10, seed=11)
    ob = B.StereoTracker().observe(serves.fly(1.4, dt=1e-3), seed=12)
    bounced = 0
    for b in range(10):
        t, p = ob.for_ball(b)
        ph, vh = B.KalmanFilter().run(t, p)
        ref = _hand_written_ekf(t, p)
        np.testing.assert_allclose(ph, ref[:, :3], rtol=0, atol=1e-12)
        np.testing.assert_allclose(vh, ref[:, 3:], rtol=0, atol=1e-10)
        bounced += B.detect_bounce(t, p) is not None
    assert bounced >= 8                                  # the bounce restart is compared too


def test_the_bounce_rule_is_shared():
    """The streaming test (filters, the pre-bounce cut) fires exactly where the batch rule with
    one confirming observation ends: a low local minimum followed by a rise."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        z = np.abs(rng.normal(0.1, 0.08, 6))
        fires = B.bounce_at_end(z)
        a, b, c = z[-3:]
        assert fires == (b < B.BOUNCE_Z_MAX and a > b < c)
        k = B.bounce_index(z)
        if k is not None:
            assert z[k - 1] < B.BOUNCE_Z_MAX and z[k - 1] < z[k] < z[k + 1]
            assert k == 1 or z[k - 2] > z[k - 1]


def test_ema_velocity_from_six_frames_is_exact_in_vacuum_and_less_noisy_under_drag():
    """The EMA's velocity observation from a quadratic through 6 frames (velocity_frames=6): exact on a noise-free
    vacuum parabola like the paper's two-frame difference, and on noisy flights with a constant drag-like
    deceleration its velocity's noise is smaller than the difference's, with the same bias (the EMA's own
    gravity-only steps lag the deceleration; the quadratic's slope adds none, as a line's would)."""
    g = np.asarray(B.DEFAULT_BALL.gravity)
    t = np.arange(0.0, 0.2, 1 / 179)
    p0, v0 = np.array([2.0, 0.1, 0.4]), np.array([-6.0, 0.3, 1.0])
    exact = p0 + v0 * t[:, None] + 0.5 * g * t[:, None] ** 2
    ph, vh = B.EMAFilter(velocity_frames=6).run(t, exact)
    np.testing.assert_allclose(vh[-1], v0 + g * t[-1], atol=1e-9)
    a = g + np.array([5.0, 0.0, 0.0])                            # a drag-like 5 m/s^2 against the motion
    truth_v = v0 + a * t[-1]
    err = {n: [] for n in (2, 6)}
    for seed in range(20):
        p = p0 + v0 * t[:, None] + 0.5 * a * t[:, None] ** 2 + np.random.default_rng(seed).normal(0, 1e-3, (len(t), 3))
        for n in err:
            err[n].append(B.EMAFilter(velocity_frames=n).run(t, p)[1][-1] - truth_v)
    sd = {n: np.std(e, axis=0) for n, e in err.items()}              # the noise's part, per axis
    assert np.all(sd[6] < sd[2]) and sd[6][2] < 0.85 * sd[2][2], sd   # most along z (alpha 0.25)
    bias = {n: np.mean(e, axis=0) for n, e in err.items()}            # the EMA's own lag (gravity-only steps)
    assert np.all(np.abs(bias[6] - bias[2]) < 0.02), bias             # no lag of the observation's own
