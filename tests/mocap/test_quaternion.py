"""Closed-form and property checks of the vectorised quaternion module."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from mocap.base import rotations as quat

from tests.helpers.examples import examples, full_in_slow

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
rotvecs = arrays(float, (3,), elements=st.floats(-3.0, 3.0, allow_nan=False))


def test_rotate_matches_scipy():
    r = Rotation.random(50, random_state=0)
    q = quat.from_scipy(r)
    v = np.random.default_rng(1).normal(size=(50, 3))
    np.testing.assert_allclose(quat.rotate(q, v), r.apply(v), atol=1e-14)
    np.testing.assert_allclose(quat.to_matrix(q), r.as_matrix(), atol=1e-14)
    np.testing.assert_allclose(quat.rotate_inverse(q, quat.rotate(q, v)), v, atol=1e-13)


def test_multiply_composes_like_scipy():
    a, b = Rotation.random(20, random_state=2), Rotation.random(20, random_state=3)
    got = quat.multiply(quat.from_scipy(a), quat.from_scipy(b))
    assert np.all(quat.angle_between(got, quat.from_scipy(a * b)) < 1e-7)


def test_quarter_turn_about_z():
    q = quat.exp(np.array([0, 0, np.pi / 2]))
    np.testing.assert_allclose(quat.rotate(q, [1.0, 0, 0]), [0, 1, 0], atol=1e-15)


@full_in_slow
@given(rotvecs)
@settings(max_examples=examples(100, fast=30), deadline=None)
def test_exp_log_round_trip(rv):
    angle = np.linalg.norm(rv)
    if angle > np.pi - 1e-6:
        return
    np.testing.assert_allclose(quat.log(quat.exp(rv)), rv, atol=1e-10)


def test_small_angle_exp_is_exact():
    rv = np.array([1e-9, -2e-9, 3e-9])
    np.testing.assert_allclose(quat.exp(rv), Rotation.from_rotvec(rv).as_quat()[[3, 0, 1, 2]], atol=1e-18)


def test_make_continuous_removes_sign_flips():
    q = quat.from_scipy(Rotation.from_rotvec(np.linspace(0, 1, 10)[:, None] * [0, 0, 1.0]))
    flipped = q * np.where(np.arange(10) % 2, -1, 1)[:, None]
    fixed = quat.make_continuous(flipped)
    assert np.all(np.sum(fixed[1:] * fixed[:-1], axis=1) > 0)


def test_skew_is_cross_product():
    a, b = np.array([1.0, 2, 3]), np.array([-4.0, 0.5, 2])
    np.testing.assert_allclose(quat.skew(a) @ b, np.cross(a, b))


def test_from_matrix_matches_scipy():
    """The compiled conversion equals scipy's, also for near-orthogonal matrices (projected by
    SVD), half turns and a left-handed matrix (an error)."""
    m = Rotation.random(200, random_state=4).as_matrix()
    m[:5] += 1e-7 * np.random.default_rng(5).normal(size=(5, 3, 3))
    m[5], m[6], m[7] = np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])
    want = quat.from_scipy(Rotation.from_matrix(m))
    np.testing.assert_allclose(quat.from_matrix(m), want, atol=1e-15)
    np.testing.assert_allclose(quat.from_matrix(m.reshape(20, 10, 3, 3)), want.reshape(20, 10, 4), atol=1e-15)
    assert quat.from_matrix(np.eye(3)).tolist() == [1.0, 0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="determinant"):
        quat.from_matrix(np.diag([1.0, 1, -1]))


def test_slerp_matches_scipy():
    """The compiled slerp equals scipy's Slerp at, between and on the key times, with a repeated
    and a sign-flipped key (the shortest rotation is taken), for queries in any order."""
    from scipy.spatial.transform import Slerp
    rng = np.random.default_rng(6)
    t = np.cumsum(rng.uniform(0.01, 0.03, 300))
    q = quat.from_scipy(Rotation.random(300, random_state=7))
    q[10], q[20] = q[9], -q[19]
    tq = np.concatenate([rng.uniform(t[0], t[-1], 500), t[[0, 5, 10, 20, -1]]])
    want = quat.from_scipy(Slerp(t, quat.to_scipy(q))(tq))
    np.testing.assert_allclose(quat.slerp(t, q, tq), want, atol=1e-14)
    np.testing.assert_allclose(quat.slerp(t, q, np.sort(tq)), want[np.argsort(tq)], atol=1e-14)
    with pytest.raises(ValueError, match="outside"):
        quat.slerp(t, q, [t[-1] + 1.0])


def test_compiled_pose_kernels_are_the_vectorised_formulas():
    """The compiled passes of the rally's stitching and the IK's feed-forward (``exp_times_into``,
    ``geodesic_blend_into``, ``step_rotvecs_into``) are the numpy compositions they replace, to
    rounding (1e-14), on random poses, a repeated and an opposite-sign quaternion, zero and tiny
    rotation vectors."""
    from mocap.base import exp_times_into, geodesic_blend_into, step_rotvecs_into
    rng = np.random.default_rng(5)
    r = rng.normal(size=(40, 3)) * 1.2
    r[3], r[4] = 0.0, 3e-6
    q_ref = quat.normalize(rng.normal(size=4))
    out = np.empty((40, 4))
    exp_times_into(r, q_ref, out)
    np.testing.assert_allclose(out, quat.normalize(quat.multiply(quat.exp(r), q_ref)), rtol=0, atol=1e-14)
    P, Q = rng.normal(size=(40, 3)), quat.normalize(rng.normal(size=(40, 4)))
    p, q = rng.normal(size=(40, 3)), quat.normalize(rng.normal(size=(40, 4)))
    q[5], q[6] = Q[5], -Q[6]
    b = np.linspace(0.0, 1.0, 40)
    P1, Q1 = P.copy(), Q.copy()
    geodesic_blend_into(P1, Q1, p, q, b)
    dq = quat.log(quat.multiply(q, quat.conjugate(Q)))
    np.testing.assert_allclose(P1, P + b[:, None] * (p - P), rtol=0, atol=1e-14)
    np.testing.assert_allclose(Q1, quat.normalize(quat.multiply(quat.exp(b[:, None] * dq), Q)), rtol=0, atol=1e-14)
    w = np.zeros((40, 3))
    step_rotvecs_into(Q1, 0.005, w[:-1])
    np.testing.assert_allclose(w[:-1], quat.log(quat.multiply(Q1[1:], quat.conjugate(Q1[:-1]))) / 0.005,
                               rtol=0, atol=1e-11)
    assert not w[-1].any()
