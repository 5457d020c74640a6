"""Chan–Dubey joint-limit weights and the body-collision term."""
import numpy as np
import pytest

from playback.robot import BodyCollisionWeighting, JointLimitWeighting, Weighting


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


def test_carried_witness_points_track_the_pybullet_distance(arm):
    # between pybullet queries the contacts of the last query move rigidly with their links; over
    # motions within the re-query tolerance the estimate stays within 1 mm of a fresh query, and
    # beyond the tolerance pybullet is asked again
    body = BodyCollisionWeighting(arm, influence=0.2, tolerance=0.05)
    q0 = np.array([0.3, 0.2, 1.0, 1.2, 0.0, 0.8, -0.2])
    step = np.array([0.004, -0.003, 0.005, 0.003, -0.004, 0.002, 0.003])   # Σ|Δq| = 0.024 rad
    for i in range(4):
        q = q0 + i * step
        o, a, _, _ = arm.frames(q)
        g = body.gradient(q, o, a, arm.link_transforms(q))
        exact = arm.body_distance(q, max_distance=0.26)
        assert body.distance_ == pytest.approx(exact, abs=1e-3)
        assert np.isfinite(g).all()
    assert body.queries_ == 2 and body.calls_ == 4          # at i = 0 and once Σ|q − q₀| > 0.05
    assert arm.link_transforms(q0)[6, :3, 3] == pytest.approx(arm.frames(q0)[0][6], abs=1e-12)


def test_body_criterion_matches_its_gradient_and_continues_through_contact(arm):
    # P(q) (criterion_) and ∂P/∂q from the same pybullet contacts: central differences agree
    body = BodyCollisionWeighting(arm, influence=0.2, tolerance=0.0)

    def P(q):
        o, a, _, _ = arm.frames(q)
        g = body.gradient(q, o, a)
        return body.criterion_, g, body.distance_

    q = np.array([0.3, 0.05, 1.2, 1.3, 0.0, 0.8, 0.0])          # forearm ~4 cm from the chest
    value, g, d = P(q)
    assert 0.005 < d < 0.2 and value >= (1 / d - 1 / 0.2) ** 2 * (1 - 1e-9)   # the nearest pair's share
    h = 1e-5
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        assert (P(q + dq)[0] - P(q - dq)[0]) / (2 * h) == pytest.approx(g[i], rel=1e-4, abs=1e-6 * np.abs(g).max())
    # pushed into the body along ∇P: P stays finite and keeps growing (its tangent continues below
    # the 5 mm contact distance), so a descent can lead the arm out of a penetration
    direction = g / np.linalg.norm(g)
    values, dists = [], []
    for s in np.linspace(0.0, 0.3, 16):
        v, _, dd = P(q + s * direction)
        values.append(v)
        dists.append(dd)
    dists = np.array(dists)
    assert dists.min() < 0.0 and np.all(np.isfinite(values))
    inside = dists < 0.005
    assert np.all(np.diff(np.array(values)[inside]) > 0)
