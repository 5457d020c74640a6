"""Orientation priors of weakly observed frames from their neighbours (mocap.optical)."""
import numpy as np

from mocap.base import rotations as quat
from mocap.optical import acceleration_scale, orientation_prior, run_priors


def _trajectory(F=60, rate=100.0, alpha=20.0):
    """Rotation about a fixed world axis with constant angular acceleration ``alpha`` (rad/s²)."""
    t = np.arange(F) / rate
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    angle = 2.0 * t + 0.5 * alpha * t ** 2
    return t, quat.exp(angle[:, None] * axis), axis


def test_acceleration_scale_of_a_constant_acceleration():
    t, q, _ = _trajectory(alpha=20.0)
    ok = np.ones(len(t), bool)
    assert abs(acceleration_scale(t, q, ok, np.zeros(len(t)), k=1.0) - 20.0) < 0.5


def test_run_prior_pools_the_run_and_leaves_each_frame_out():
    """A run of 8 frames whose pixels fix one rotation axis poorly (σ 2°): each frame's prior from its
    neighbours in the run (not itself) is better than the prior from the two ends alone, and near the truth."""
    rng = np.random.default_rng(3)
    t, q_true, _ = _trajectory(alpha=5.0)
    F = len(t)
    run = np.zeros(F, bool)
    run[20:28] = True
    weak = np.array([1.0, 0.0, 0.0])                        # world axis the pixels hardly see
    cov = np.repeat((np.eye(3) * np.deg2rad(0.1) ** 2)[None], F, 0)
    cov[run] += np.deg2rad(2.0) ** 2 * np.outer(weak, weak)
    noise = rng.multivariate_normal(np.zeros(3), cov[20], size=F)
    q = quat.multiply(quat.exp(np.where(run[:, None], noise, 0.0)), q_true)
    ok = ~run
    qp, P = run_priors(t, q, ok, cov, run, acceleration=15.0, max_gap=10)
    q2, P2 = orientation_prior(t, q, ok, cov, run, acceleration=15.0, max_gap=10)
    assert np.isfinite(qp[run]).all() and not np.isfinite(qp[~run]).any()
    sd_run = np.sqrt(np.trace(P[run], axis1=1, axis2=2))
    sd_ends = np.sqrt(np.trace(P2[run], axis1=1, axis2=2))
    assert (sd_run[2:-2] < sd_ends[2:-2]).all()
    err = quat.angle_between(qp[run], q_true[run])
    assert (err < 3 * sd_run + 1e-6).all() and np.rad2deg(err).max() < 1.5
    # a frame's own (noisy) pose does not enter its prior: moving it leaves the prior unchanged
    q_moved = q.copy()
    q_moved[23] = quat.multiply(quat.exp(0.1 * weak), q[23])
    qm, _ = run_priors(t, q_moved, ok, cov, run, acceleration=15.0, max_gap=10)
    assert quat.angle_between(qm[23:24], qp[23:24])[0] < 1e-9
    assert quat.angle_between(qm[22:23], qp[22:23])[0] > 1e-4
