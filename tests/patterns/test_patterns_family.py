"""The parametric stroke family of tests/helpers/stroke_family.py is what it claims to be."""
import numpy as np
from scipy.interpolate import CubicHermiteSpline

from mocap.base import rotations as quat
from tests.helpers.stroke_family import CENTRE, SPREAD, make_strokes


def test_family_velocities_are_derivatives_of_the_poses():
    s = make_strokes(3, seed=1, n=400)
    for i in range(len(s)):
        t, p, q = s.times[i], s.records[i, :, :3], s.quaternions[i]
        v_num = np.gradient(p, t, axis=0)
        assert np.abs(v_num[2:-2] - s.velocities[i, 2:-2]).max() < 2e-3 * np.abs(s.velocities[i]).max()
        # ω from quaternion differences: q_{j+1} ≈ exp(ω dt) q_j (world frame)
        dq = quat.multiply(q[1:], quat.conjugate(q[:-1]))
        w_num = quat.log(dq) / np.diff(t)[:, None]
        w_mid = 0.5 * (s.angular_velocities[i, 1:] + s.angular_velocities[i, :-1])
        assert np.abs(w_num - w_mid).max() < 5e-3 * np.abs(s.angular_velocities[i]).max()


def test_family_hit_is_at_the_hitting_point():
    s = make_strokes(4, seed=2, n=200)
    for i in range(len(s)):
        p_hit = CubicHermiteSpline(s.times[i], s.records[i, :, :3], s.velocities[i])(s.hit_times[i])
        assert np.all(np.abs(p_hit - CENTRE) <= SPREAD + 0.01)
