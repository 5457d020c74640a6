"""Chan–Dubey joint-limit weights and the body-collision term."""
import numpy as np
import pytest

from playback.arm import Arm
from playback.weighting import BodyCollisionWeighting, JointLimitWeighting, Weighting


@pytest.fixture(scope="module")
def arm():
    a = Arm()
    yield a
    a.close()


def test_joint_limit_gradient_matches_finite_difference():
    lim = JointLimitWeighting([-1.0, 0.0], [2.0, 2.5])
    q = np.array([1.3, 0.4])
    g = lim.gradient(q)
    h = 1e-6
    for i in range(2):
        dq = np.zeros(2)
        dq[i] = h
        assert (lim.criterion(q + dq) - lim.criterion(q - dq)) / (2 * h) == pytest.approx(g[i], rel=1e-6)
    # zero at mid-range, growing without bound towards either limit
    assert lim.gradient(np.array([0.5, 1.25])) == pytest.approx([0.0, 0.0], abs=1e-12)
    assert abs(lim.gradient(np.array([1.999, 0.001]))).min() > 1e4


def test_joint_limit_term_only_while_moving_towards_limit():
    lim = JointLimitWeighting([-1.0], [1.0])
    assert lim.terms(np.array([0.5]))[0] > 0          # first call: counts
    assert lim.terms(np.array([0.7]))[0] > 0          # towards the limit
    assert lim.terms(np.array([0.6]))[0] == 0.0       # away from it: weight back to 1
    assert lim.terms(np.array([0.65]))[0] > 0


def test_body_term_grows_as_the_arm_approaches_the_body(arm):
    body = BodyCollisionWeighting(arm, influence=0.2)
    far = np.array([0.3, 0.9, 0.0, 0.5, 0.0, 0.0, 0.0])     # arm abducted, away from the torso
    near = np.array([0.3, 0.05, 1.2, 1.3, 0.0, 0.8, 0.0])    # forearm across the chest
    o, a, _, _ = arm.frames(far)
    g_far = np.abs(body.gradient(far, o, a))
    d_far = body.distance_
    o, a, _, _ = arm.frames(near)
    g_near = np.abs(body.gradient(near, o, a))
    assert body.distance_ < d_far
    assert g_near.max() > g_far.max()


def test_weighting_modes(arm):
    q = np.array([0.3, 0.05, 1.2, 1.3, 0.0, 0.8, 0.0])
    o, a, _, _ = arm.frames(q)
    assert np.all(Weighting(arm, "identity")(q, o, a) == 1.0)
    full = Weighting(arm, "full")(q, o, a)
    limits = Weighting(arm, "limits")(q, o, a)
    assert np.all(full >= limits) and np.all(limits >= 1.0)
    with pytest.raises(ValueError):
        Weighting(arm, "nonsense")
