"""Undistortion, triangulation and correspondence against exact projections."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from mocap.io import Camera, load_rig, look_at
from mocap.optical import correspond, epipolar_distance, triangulate, triangulate_dlt, undistort


def three_camera_rig():
    rig = load_rig()
    c = rig.cameras[0]
    R, t = look_at([-0.2, 1.6, 1.3], [-0.3, 0.15, 0.25])
    rig.cameras.append(Camera("ir2", c.K.copy(), np.array([-0.075, 0.013, 0.0002, 0.0001, 0.0]), R, t))
    return rig


RIG2 = load_rig()
RIG3 = three_camera_rig()
coord = st.tuples(st.floats(-0.6, 0.1), st.floats(-0.15, 0.45), st.floats(0.0, 0.5))


def _normalized(rig, X):
    uv = np.stack([c.project(X) for c in rig.cameras], 1)
    return np.stack([undistort(c, uv[:, i]) for i, c in enumerate(rig.cameras)], 1), uv


@settings(max_examples=40, deadline=None)
@given(st.lists(coord, min_size=1, max_size=20), st.sampled_from([2, 3]))
def test_exact_projections_triangulate_back(points, n_cams):
    rig = RIG2 if n_cams == 2 else RIG3
    X = np.array(points)
    xy, _ = _normalized(rig, X)
    Xt, rms = triangulate(rig.cameras, xy, np.ones(xy.shape[:2], bool))
    assert np.abs(Xt - X).max() < 1e-9
    assert np.nanmax(rms) < 1e-6


def test_undistort_inverts_projection_across_the_image():
    cam = RIG2.cameras[0]
    u, v = np.meshgrid(np.linspace(0, cam.width - 1, 25), np.linspace(0, cam.height - 1, 19))
    uv = np.stack([u.ravel(), v.ravel()], 1)
    xy = undistort(cam, uv)
    X = np.column_stack([xy, np.ones(len(xy))])           # camera frame rays at z = 1
    world = (X - cam.t) @ cam.R                             # x_w = Rᵀ (x_c − t)
    assert np.abs(cam.project(world) - uv).max() < 1e-8
    assert np.isnan(undistort(cam, np.array([[np.nan, 1.0]]))).all()


def test_dlt_matches_two_view_and_needs_two_views():
    X = np.array([[-0.3, 0.1, 0.3], [0.0, 0.2, 0.1]])
    xy, _ = _normalized(RIG3, X)
    mask = np.ones((2, 3), bool)
    assert np.abs(triangulate_dlt(RIG3.cameras, xy, mask) - X).max() < 1e-9
    mask[1, 1:] = False
    out = triangulate_dlt(RIG3.cameras, xy, mask)
    assert np.isnan(out[1]).all()


def _svd_dlt(cameras, xy, mask):
    """Reference homogeneous DLT by a full SVD of the stacked (2C, 4) system."""
    P = np.stack([np.column_stack([c.R, c.t]) for c in cameras])
    x = np.where(mask[..., None], xy, 0.0)
    A = np.concatenate([x[..., 0:1] * P[None, :, 2] - P[None, :, 0], x[..., 1:2] * P[None, :, 2] - P[None, :, 1]], 1)
    A = A * np.concatenate([mask, mask], 1)[..., None]
    Xh = np.linalg.svd(A)[2][:, -1]
    return Xh[:, :3] / Xh[:, 3:4]


def test_dlt_equals_svd_solution_with_noise_and_wrong_matches():
    """The adjugate-iteration DLT gives the SVD's least-squares point, also for wrong matches
    (poorly separated smallest eigenvalues take the eigh fallback)."""
    rng = np.random.default_rng(5)
    X = np.column_stack([rng.uniform(-0.6, 0.1, 300), rng.uniform(-0.15, 0.45, 300), rng.uniform(0, 0.5, 300)])
    xy, _ = _normalized(RIG3, X)
    noisy = xy + rng.normal(0, 0.5 / 850, xy.shape)             # 0.5 px
    wrong = noisy.copy()
    wrong[:, 2] = rng.permutation(wrong[:, 2])                   # third view from another point
    mask = np.ones((300, 3), bool)
    mask[::3, 2] = False                                         # two-view rows too
    for obs in (noisy, wrong):
        ref = _svd_dlt(RIG3.cameras, obs, mask)
        assert np.abs(triangulate_dlt(RIG3.cameras, obs, mask) - ref).max() < 1e-9


def test_triangulation_error_scales_with_pixel_noise():
    rng = np.random.default_rng(0)
    X = rng.uniform([-0.5, -0.1, 0.1], [0.0, 0.4, 0.4], (2000, 3))
    _, uv = _normalized(RIG2, X)
    errs = []
    for sigma in (0.1, 0.4):
        noisy = uv + rng.normal(0, sigma, uv.shape)
        xy = np.stack([undistort(c, noisy[:, i]) for i, c in enumerate(RIG2.cameras)], 1)
        Xt, rms = triangulate(RIG2.cameras, xy, np.ones((len(X), 2), bool))
        errs.append(np.sqrt(np.mean(np.sum((Xt - X) ** 2, 1))))
    assert errs[1] / errs[0] == pytest.approx(4.0, rel=0.15)      # linear in the noise
    assert errs[0] < 1e-3


def test_epipolar_distance_separates_true_and_false_matches():
    X = np.array([[-0.3, 0.1, 0.3], [-0.1, 0.3, 0.2]])
    xy, _ = _normalized(RIG2, X)
    a, b = RIG2.cameras
    d_true = epipolar_distance(a, b, xy[:, 0], xy[:, 1])
    d_false = epipolar_distance(a, b, xy[:, 0], xy[::-1, 1])
    assert d_true.max() < 1e-9 and d_false.min() > 5.0


def test_correspond_keeps_true_points_and_rejects_ghosts_with_three_cameras():
    rig = RIG3
    X = np.array([[-0.30, 0.15, 0.25], [-0.25, 0.05, 0.26], [-0.37, 0.10, 0.24]])
    xy, _ = _normalized(rig, X)                              # (3, C, 2)
    blobs = np.full((1, 3, 4, 2), np.nan)
    blobs[0, :, :3] = xy.transpose(1, 0, 2)
    blobs[0, 0, 3] = [0.05, -0.02]                           # a spurious reflection in camera 0
    cand = correspond(rig.cameras, blobs)
    d = np.linalg.norm(cand.X[:, None] - X[None], axis=-1)
    assert (d.min(0) < 1e-9).all()                           # every marker found exactly
    three_view = (cand.views >= 0).sum(1) == 3
    assert three_view.sum() == 3 and (d[three_view].min(1) < 1e-9).all()
    assert (cand.rms[three_view] < 1e-6).all()


def test_stray_blob_in_third_view_falls_back_to_the_pair():
    rig = RIG3
    X = np.array([[-0.30, 0.15, 0.25]])
    xy, _ = _normalized(rig, X)
    blobs = np.full((1, 3, 1, 2), np.nan)
    blobs[0, :, 0] = xy[0]
    f2 = rig.cameras[2].K[0, 0]
    blobs[0, 2, 0] += [8.0 / f2, 0.0]                       # 8 px off in camera 2
    cand = correspond(rig.cameras, blobs, reprojection_gate=10.0, max_rms=2.0)
    good = np.linalg.norm(cand.X - X, axis=1) < 1e-9
    assert good.any()                                        # kept from the clean pair
    assert ((cand.views[good] >= 0).sum(1) == 2).all() and (cand.views[good][:, :2] == 0).all()
