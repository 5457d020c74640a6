"""Arm model: URDF geometry, float64 FK/Jacobian against pybullet and finite differences."""
import numpy as np
import pytest

from mocap.base import rotations as quat
from mocap.base.rotations import cross
from playback.robot import Arm, rotation_error


def _configs(arm, n=5, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(arm.lower + 0.05, arm.upper - 0.05, size=(n, 7))


def test_model_proportions_and_limits(arm):
    origins, _, p, R = arm.frames(np.zeros(7))
    assert len(arm.joint_names) == 7
    assert np.all(arm.lower < arm.upper) and np.all(arm.velocity_limits > 0)
    # upper arm ≈ 0.36 m, forearm + hand ≈ 0.48 m, shoulder ≈ 1.4 m above the floor (z = -0.76)
    assert np.linalg.norm(origins[3] - origins[0]) == pytest.approx(0.36, abs=0.01)
    assert np.linalg.norm(origins[6] - origins[3]) + 0.19 == pytest.approx(0.48, abs=0.02)
    # shoulder 1.29 m above the floor in the crouched ready stance (1.40 m upright: 0.86 + 0.46 + 0.08 neck)
    assert origins[0][2] + 0.76 == pytest.approx(1.29, abs=0.02)
    # the shoulder is behind the end line (x < 0)
    assert arm.shoulder[0] < 0


def test_fk_matches_pybullet_link_frame(arm):
    for q in _configs(arm):
        p, qq = arm.fk(q)
        pp, pq = arm.fk_pybullet(q)
        assert np.abs(p - pp).max() < 1e-6          # pybullet is float32-rounded
        assert quat.angle_between(qq, pq) < 1e-5


def test_jacobian_against_pybullet_and_finite_differences(arm):
    h = 1e-6
    for q in _configs(arm, 3, seed=1):
        J = arm.jacobian(q)
        assert np.abs(J - arm.jacobian_pybullet(q)).max() < 1e-6
        Jf = np.empty((6, 7))
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = h
            p1, R1 = arm.fk_matrix(q + dq)
            p0, R0 = arm.fk_matrix(q - dq)
            Jf[:3, i] = (p1 - p0) / (2 * h)
            Jf[3:, i] = rotation_error(R1, R0) / (2 * h)
        assert np.abs(J - Jf).max() < 1e-7


def test_base_calibration_moves_everything(arm):
    q = _configs(arm, 1, seed=2)[0]
    turn = quat.exp(np.array([0, 0, 0.3]))
    moved = Arm(base_position=arm.base_position + [0.1, -0.2, 0.0],
                base_orientation=quat.multiply(turn, arm.base_orientation))
    p0, q0 = arm.fk(q)
    p1, q1 = moved.fk(q)
    expected = quat.rotate(turn, p0 - arm.base_position) + moved.base_position
    assert np.allclose(p1, expected, atol=1e-12)
    assert quat.angle_between(q1, quat.multiply(turn, q0)) < 1e-6   # arccos-limited precision
    pp, _ = moved.fk_pybullet(q)
    assert np.abs(pp - p1).max() < 1e-6
    moved.close()


def test_paddle_frame_convention(arm):
    # z = forehand normal on the palm side, y = handle → tip: the handle (and the hand) lie at -y
    q = np.zeros(7)
    origins, _, p, R = arm.frames(q)
    wrist_in_paddle = R.T @ (origins[-1] - p)
    assert wrist_in_paddle[1] < -0.15 and abs(wrist_in_paddle[2]) < 1e-9


def test_body_contacts_normals_give_distance_gradient(arm):
    q = np.array([0.3, 0.2, 1.0, 1.2, 0.0, 0.8, -0.2])
    contacts = arm.body_contacts(q, 0.5)
    assert contacts
    origins, axes, _, _ = arm.frames(q)
    d0 = {c[1]: c[0] for c in contacts}
    h = 1e-4
    for d, link, point, normal in contacts[:2]:
        grad = normal @ arm.point_jacobian(origins, axes, link, point)
        dq = grad / np.linalg.norm(grad) * h
        d1 = {c[1]: c[0] for c in arm.body_contacts(q + dq, 0.5)}[link]
        # moving along the gradient increases the distance at the predicted rate
        assert (d1 - d0[link]) / h == pytest.approx(np.linalg.norm(grad), rel=0.05)


def test_cross_matches_numpy():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    assert np.allclose(cross(a, b), np.cross(a, b))


def test_distance_gradient_equals_normal_times_point_jacobian(arm):
    q = np.array([0.3, 0.2, 1.0, 1.2, 0.0, 0.8, -0.2])
    origins, axes, _, _ = arm.frames(q)
    for d, link, point, normal in arm.body_contacts(q, 0.5):
        assert np.allclose(arm.distance_gradient(origins, axes, link, point, normal),
                           normal @ arm.point_jacobian(origins, axes, link, point), atol=1e-12)
