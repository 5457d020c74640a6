"""Kabsch / Umeyama, capture → robot alignment and reprojection pose refinement against closed forms."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from mocap.base import rotations as quat
from mocap.base import InputError
from mocap.base import solve_spd_batch
from mocap.optical import align_frames, kabsch, pose_from_markers, refine_pose_reprojection, umeyama
from mocap.io import load_rig

finite = st.floats(-1.0, 1.0, allow_nan=False)


def _well_spread(points):
    s = np.linalg.svd(points - points.mean(0), compute_uv=False)
    return s[1] > 0.05 and s[0] < 100


@settings(max_examples=60, deadline=None)
@given(arrays(float, (5, 3), elements=finite), arrays(float, (4,), elements=finite), arrays(float, (3,), elements=finite))
def test_kabsch_recovers_known_pose(points, qraw, t):
    if not _well_spread(points) or np.linalg.norm(qraw) < 0.1:
        return
    R = quat.to_matrix(quat.normalize(qraw))
    dst = points @ R.T + t
    Re, te = kabsch(points, dst)
    assert np.abs(Re - R).max() < 1e-12
    assert np.abs(te - t).max() < 1e-12


@settings(max_examples=40, deadline=None)
@given(arrays(float, (6, 3), elements=finite), st.floats(0.2, 5.0))
def test_umeyama_scale(points, s):
    if not _well_spread(points):
        return
    R = Rotation.from_rotvec([0.3, -0.2, 1.1]).as_matrix()
    t = np.array([0.5, -1.0, 2.0])
    Re, te, se = umeyama(points, s * points @ R.T + t, scale=True)
    assert se == pytest.approx(s, rel=1e-10)
    assert np.abs(Re - R).max() < 1e-10 and np.abs(te - t).max() < 1e-9


def test_kabsch_never_returns_a_reflection():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(50, 4, 3))
    mirrored = src * np.array([1.0, 1.0, -1.0])
    R, _ = kabsch(src, mirrored)
    assert np.allclose(np.linalg.det(R), 1.0)


def test_vectorised_over_frames_with_missing_markers():
    rng = np.random.default_rng(2)
    model = rng.normal(size=(4, 3)) * 0.1
    R = Rotation.random(20, random_state=3).as_matrix()
    t = rng.normal(size=(20, 3))
    X = np.einsum("fij,mj->fmi", R, model) + t[:, None]
    X[3, 1] = np.nan                      # still 3 markers → pose
    X[4, :2] = np.nan                     # 2 markers → no pose
    p, q, ok, rms = pose_from_markers(model, X)
    assert ok.sum() == 19 and not ok[4]
    assert np.abs(p[ok] - t[ok]).max() < 1e-12
    assert np.abs(quat.to_matrix(q[ok]) - R[ok]).max() < 1e-12
    assert np.nanmax(rms) < 1e-12


def test_align_frames_capture_to_robot():
    rng = np.random.default_rng(4)
    pts = rng.uniform(-1, 1, (8, 3))
    R = Rotation.from_euler("xyz", [5, -10, 90], degrees=True).as_matrix()
    t = np.array([1.2, -0.3, 0.8])
    noisy = pts @ R.T + t + rng.normal(0, 1e-4, pts.shape)
    Re, te, s, rms = align_frames(pts, noisy)
    assert s == 1.0 and rms < 3e-4
    assert np.rad2deg(np.arccos((np.trace(Re @ R.T) - 1) / 2)) < 0.05
    with pytest.raises(InputError):
        align_frames(np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(InputError):
        align_frames(pts[:, :2], pts[:, :2])


def _exact_views(rng, F):
    """Random paddle poses in front of the default rig and their exact normalized image points.

    Returns ``rig, R (F,3,3), t (F,3), xy (F,C,M,2), mask (F,C,M)`` (all views present)."""
    rig = load_rig()
    R = Rotation.from_rotvec(rng.normal(0, 0.5, (F, 3))).as_matrix() @ Rotation.from_euler("x", 180, degrees=True).as_matrix()
    t = rng.normal([-0.3, 0.15, 0.3], 0.05, (F, 3))
    X = np.einsum("fij,mj->fmi", R, rig.paddle.markers) + t[:, None]
    xy = np.stack([(X @ c.R.T + c.t)[..., :2] / (X @ c.R.T + c.t)[..., 2:] for c in rig.cameras], 1)
    return rig, R, t, xy, np.ones(xy.shape[:-1], bool)


def test_reprojection_refinement_converges_to_exact_pose():
    rng = np.random.default_rng(5)
    F = 50
    rig, R, t, xy, mask = _exact_views(rng, F)
    model = rig.paddle.markers
    mask[0, 1, 2] = False                 # a marker missing in one camera
    R0 = R @ Rotation.from_rotvec(rng.normal(0, 0.03, (F, 3))).as_matrix()
    t0 = t + rng.normal(0, 0.005, (F, 3))
    Re, te, H, rms = refine_pose_reprojection(R0, t0, model, rig.cameras, xy, mask, iterations=6)
    assert np.abs(te - t).max() < 1e-9
    assert np.abs(Re - R).max() < 1e-9
    assert np.nanmax(rms) < 1e-6
    assert np.allclose(H, np.swapaxes(H, 1, 2))
    assert (np.linalg.eigvalsh(H) > 0).all()


@pytest.mark.parametrize("n_sys", [5, 2000])
@pytest.mark.parametrize("dim", [3, 6])
def test_solve_spd_batch_matches_lapack(n_sys, dim):
    """Vectorised Cholesky (large batches) and its LAPACK paths agree with np.linalg.solve; a
    system that is not positive definite still gets the exact solution (fallback)."""
    rng = np.random.default_rng(dim)
    J = rng.normal(size=(n_sys, 12, dim))
    H = np.swapaxes(J, 1, 2) @ J + 1e-9 * np.eye(dim)
    H[0] = np.diag(np.arange(1.0, dim + 1)) - 2 * np.eye(dim) * (np.arange(dim) == 0)   # indefinite
    g = rng.normal(size=(n_sys, dim))
    ref = np.linalg.solve(H, g[..., None])[..., 0]
    assert np.allclose(solve_spd_batch(H, g), ref, rtol=1e-9, atol=1e-12)


def test_reprojection_refinement_with_an_orientation_prior():
    """Two markers seen: the rotation about the line through them is unobservable, the prior fixes
    it (and only it); a zero-information prior changes nothing; H includes the prior's information."""
    F = 20
    rig, R, t, xy, mask = _exact_views(np.random.default_rng(9), F)
    model = rig.paddle.markers
    mask[:, :, 2] = False                                   # marker 2 in no camera
    axis = np.einsum("fij,j->fi", R, model[1] - model[0])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)    # world frame
    R0 = Rotation.from_rotvec(0.02 * axis).as_matrix() @ R  # prior: 0.02 rad about the unobservable axis
    info = np.repeat(np.eye(3)[None], F, 0) * 1e4
    Re, te, H, rms = refine_pose_reprojection(R0, t, model, rig.cameras, xy, mask, iterations=8, prior=(R0, info))
    d = Rotation.from_matrix(Re @ np.swapaxes(R, 1, 2)).as_rotvec()
    assert np.allclose(np.sum(d * axis, 1), 0.02, atol=1e-4)           # the prior decides about the axis
    assert np.abs(d - np.sum(d * axis, 1)[:, None] * axis).max() < 1e-3   # the pixels decide the rest
    assert np.allclose(H[:, 3:, 3:] - info, np.swapaxes(H[:, 3:, 3:] - info, 1, 2))
    assert (np.linalg.eigvalsh(H) > 0).all()
    mask[:, :, 2] = True
    Rz, tz, _, _ = refine_pose_reprojection(R0, t, model, rig.cameras, xy, mask, iterations=6,
                                            prior=(R0, np.zeros((F, 3, 3))))
    Rn, tn, _, _ = refine_pose_reprojection(R0, t, model, rig.cameras, xy, mask, iterations=6)
    assert np.allclose(Rz, Rn) and np.allclose(tz, tn)
