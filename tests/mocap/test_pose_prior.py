"""Orientation priors of weakly observed frames from their neighbours (mocap.optical)."""
import numpy as np

from mocap.base import rotations as quat
from mocap.optical import (acceleration_scale, alternative_chi2, alternative_orientations, carry_labels, orientation_prior,
                           relabelling_rotations, run_priors)
from mocap.sim import LAYOUTS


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


def test_relabellings_that_distances_allow():
    """Kite with its axis marker 2 hidden: markers 0, 1, 3 have one other labelling (1 ↔ 3), a half
    turn about the blade's symmetry axis; all four seen: the same mirror; an equilateral triangle: five
    (two thirds of a turn about the normal, three half turns)."""
    kite = LAYOUTS["kite"]
    S = relabelling_rotations(kite, np.array([True, True, False, True]), 0.012)
    assert len(S) == 1
    axis = quat.log(quat.from_matrix(S))[0]
    assert abs(np.rad2deg(np.linalg.norm(axis)) - 180) < 1e-6
    assert abs(abs(axis[1]) / np.linalg.norm(axis) - 1) < 1e-9          # about the paddle's y axis (through 0 and 2)
    assert len(relabelling_rotations(kite, np.ones(4, bool), 0.012)) == 1
    eq = relabelling_rotations(LAYOUTS["equilateral"], np.ones(3, bool), 0.012)
    angles = np.sort(np.rad2deg(quat.angle_between(quat.from_matrix(eq), np.array([1.0, 0, 0, 0]))))
    assert np.allclose(angles, [120, 120, 180, 180, 180], atol=1e-6)
    # the asymmetric 5 has a mirror relabelling within the labeller's 12 mm gate, none within 2 mm
    assert len(relabelling_rotations(LAYOUTS["asymmetric5"], np.ones(5, bool), 0.012)) == 1
    assert len(relabelling_rotations(LAYOUTS["asymmetric5"], np.ones(5, bool), 0.002)) == 0
    assert len(relabelling_rotations(kite, np.array([True, True, False, False]), 0.012)) == 0   # two markers


def test_alternative_labellings_ruled_out_by_a_narrow_prior_only():
    """Equilateral triangle: with a 2° prior the other labellings (≥ 120° away) are far beyond the gate;
    with a 90° prior they are not (the frame's labelling is then ambiguous)."""
    rng = np.random.default_rng(1)
    q = quat.normalize(rng.normal(size=(4, 4)))
    q_prior = quat.multiply(quat.exp(np.deg2rad(1.0) * rng.normal(size=(4, 3))), q)
    q_alt = alternative_orientations(q, np.ones((4, 3), bool), LAYOUTS["equilateral"], 0.012)
    assert q_alt.shape == (4, 5, 4)
    narrow = alternative_chi2(q_alt, q_prior, np.repeat(np.eye(3)[None] * np.deg2rad(2.0) ** 2, 4, 0))
    wide = alternative_chi2(q_alt, q_prior, np.repeat(np.eye(3)[None] * np.deg2rad(90.0) ** 2, 4, 0))
    assert (narrow > 1e3).all() and (wide < 16.27).all()
    none = alternative_orientations(q, np.ones((4, 5), bool), LAYOUTS["asymmetric5"], 0.002)
    assert np.isinf(alternative_chi2(none, q_prior, np.repeat(np.eye(3)[None], 4, 0))).all()


def test_labels_carried_from_a_trusted_frame_through_a_run():
    """A run of 6 re-posed frames after a trusted one, 10 ms apart, turning 1°/frame: the other labelling
    (a half turn) is ruled out frame by frame from the trusted end; a frame whose pose leaves its
    neighbour by more than a paddle can turn in 10 ms stops the carrying there."""
    t = np.arange(10) * 0.01
    axis = np.array([0.0, 0.0, 1.0])
    q_all = quat.exp(np.deg2rad(1.0) * np.arange(10)[:, None] * axis)
    ok = np.zeros(10, bool)
    ok[:2] = True
    idx = np.arange(2, 8)
    half = quat.exp(np.pi * np.array([0.0, 1.0, 0.0]))
    q_alt = quat.multiply(q_all[idx], half)[:, None]
    fits = np.ones(6, bool)
    undecided = np.zeros(6, bool)
    assert carry_labels(t, idx, fits, undecided, q_all[idx], q_alt, ok, q_all, 10).all()
    assert not carry_labels(t, idx, fits, undecided, q_all[idx], q_alt, ok, q_all, 3)[3:].any()   # 3 steps
    q = q_all[idx].copy()
    q[3] = quat.multiply(quat.exp(np.deg2rad(60.0) * axis), q[3])     # 60° in 10 ms: beyond the bound
    got = carry_labels(t, idx, fits, undecided, q, quat.multiply(q, half)[:, None], ok, q_all, 10)
    assert got[:3].all() and not got[3:].any()
    same = carry_labels(t, idx, fits, undecided, q_all[idx], q_all[idx][:, None], ok, q_all, 10)
    assert not same.any()                                              # an alternative as close: never decided
