"""Strapdown inertial navigation (paper Eqs. 1-4) against closed-form motion."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mocap.base import rotations as quat
from mocap import inertial as strapdown
from .synth import SinusoidMotion, RestThenMove

LEVER = np.array([0.012, -0.025, -0.011])
MOUNT = quat.normalize(np.array([0.00617, 0.70708, 0.70643, -0.03084]))
G = np.array([0.0, 0.0, -9.81])


def _angle(p, q):
    """Rotation angle between orientations (rad), precise for tiny angles (unlike arccos)."""
    return np.linalg.norm(quat.log(quat.multiply(quat.conjugate(p), q)), axis=-1)


def _run(motion, rate=400.0, T=2.0, lever=LEVER, mount=MOUNT):
    t = np.arange(0.0, T + 1e-12, 1.0 / rate)
    truth = motion.truth(t)
    gyro, accel = motion.imu(t, G, lever, mount)
    est = strapdown.integrate(t, gyro, accel, truth.p[0], truth.v[0], truth.q[0], G, lever, mount)
    return est, truth


@pytest.mark.parametrize("motion", [SinusoidMotion(), RestThenMove(rest=0.5, ramp=0.5)], ids=["sinusoids", "rest-then-move"])
def test_noise_free_imu_integrates_back_to_truth(motion):
    est, truth = _run(motion)
    assert np.abs(est.p - truth.p).max() <= 1e-6                        # issue target: 1e-6 m over 2 s
    assert np.abs(est.v - truth.v).max() <= 5e-6
    assert _angle(est.q, truth.q).max() <= 1e-7
    assert np.abs(est.w - truth.w).max() <= 1e-6


def test_fourth_order_convergence():
    # halving the step divides the error by ~16 (a 2nd-order scheme would give ~4)
    errs = []
    for rate in (100.0, 200.0):
        est, truth = _run(SinusoidMotion(), rate=rate)
        errs.append(np.abs(est.p - truth.p).max())
    assert errs[0] / errs[1] > 10.0


def test_backward_integration_recovers_the_start():
    t = np.arange(0.0, 2.0, 1 / 400)
    m = SinusoidMotion()
    truth = m.truth(t)
    gyro, accel = m.imu(t, G, LEVER, MOUNT)
    back = strapdown.integrate_backward(t, gyro, accel, truth.p[-1], truth.v[-1], truth.q[-1], gravity=G,
                                        imu_position=LEVER, imu_quaternion=MOUNT)
    assert np.abs(back.p - truth.p).max() <= 1e-6
    assert np.abs(back.v - truth.v).max() <= 5e-6


def test_constant_rate_and_free_fall_closed_form():
    # constant body rate: q(t) = q0 ⊗ exp(ω t); specific force 0 = free fall: p = p0 + v0 t + g t²/2
    t = np.linspace(0.0, 1.0, 301)
    w = np.array([0.3, -1.2, 2.0])
    q0 = quat.normalize(np.array([0.9, 0.1, -0.3, 0.2]))
    est = strapdown.integrate(t, np.tile(w, (len(t), 1)), np.zeros((len(t), 3)), [0, 0, 1], [1, 0, 2], q0, G)
    q_ref = quat.multiply(q0, quat.exp(np.outer(t, w)))
    assert _angle(est.q, q_ref).max() < 1e-10
    p_ref = np.array([0, 0, 1]) + np.outer(t, [1, 0, 2]) + 0.5 * np.outer(t**2, G)
    assert np.abs(est.p - p_ref).max() < 1e-10
    assert np.allclose(est.w, quat.rotate(q_ref, w), atol=1e-10)


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 70), st.integers(0, 2**31 - 1))
def test_prefix_scan_equals_sequential_product(n, seed):
    rng = np.random.default_rng(seed)
    inc = 0.3 * rng.standard_normal((n - 1, 3))
    q0 = quat.normalize(rng.standard_normal(4))
    q = strapdown.chain(q0, inc)
    ref = [q0]
    for d in inc:
        ref.append(quat.multiply(ref[-1], quat.exp(d)))
    assert _angle(q, np.array(ref)).max() < 1e-9
