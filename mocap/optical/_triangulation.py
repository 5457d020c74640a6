"""Multi-camera correspondence and triangulation of IR blobs.

Pixels are undistorted (:func:`mocap.base.undistort_pixels`) into normalized image coordinates
(``x = X_cam / Z_cam``, ``y = Y_cam / Z_cam``, camera frame, OpenCV axes); all geometry below works
on those. Points are triangulated by a linear N-view DLT (for two views the same homogeneous
system ``cv2.triangulatePoints`` solves point by point, vectorised here), then refined by
Gauss–Newton on the reprojection error (px). Everything is vectorised over points / frames.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from ..base import rotations as quat
from ..base import solve_spd_batch, undistort_pixels


def undistort(camera, uv: np.ndarray) -> np.ndarray:
    """Raw (distorted) pixels ``(..., 2)`` of ``camera`` → normalised undistorted coordinates ``(X/Z, Y/Z)``
    (:func:`mocap.base.undistort_pixels`); NaN passes through."""
    return undistort_pixels(camera.K, camera.dist, uv)


def _extrinsics(cameras):
    Rc = np.stack([c.R for c in cameras])
    tc = np.stack([c.t for c in cameras])
    fc = np.array([0.5 * (c.K[0, 0] + c.K[1, 1]) for c in cameras])
    return Rc, tc, fc


def reprojection_error(cameras, X: np.ndarray, xy: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per-view reprojection error (px, undistorted image) of points ``X``.

    Parameters
    ----------
    cameras : list of Camera, length C
    X : ndarray, shape (N, 3)
        World points (m).
    xy : ndarray, shape (N, C, 2)
        Observed normalized coordinates.
    mask : ndarray of bool, shape (N, C)

    Returns
    -------
    ndarray, shape (N, C)
        Error (px); NaN where not observed.
    """
    Rc, tc, fc = _extrinsics(cameras)
    Xc = np.einsum("cij,nj->nci", Rc, X) + tc
    dx = Xc[..., 0] / Xc[..., 2] - xy[..., 0]                 # (N,C), coordinate by coordinate
    dy = Xc[..., 1] / Xc[..., 2] - xy[..., 1]
    e = np.sqrt(dx * dx + dy * dy) * fc
    return np.where(mask, e, np.nan)


def triangulate_dlt(cameras, xy: np.ndarray, mask: np.ndarray, unit_rows: bool = False) -> np.ndarray:
    """Linear N-view triangulation (homogeneous DLT), vectorised over points.

    Parameters
    ----------
    cameras : list of Camera, length C
    xy : ndarray, shape (N, C, 2)
        Normalized image coordinates.
    mask : ndarray of bool, shape (N, C)
        Views to use (at least 2 per point, else NaN).
    unit_rows : bool
        Scale every row of the DLT system to unit length (equal weight per view and axis; the
        same system as the pixel DLT with unit rows, whatever the focal lengths).

    Returns
    -------
    ndarray, shape (N, 3)
        World points (m).
    """
    Rc, tc, _ = _extrinsics(cameras)
    P = np.concatenate([Rc, tc[..., None]], axis=-1)          # (C,3,4)
    mask = np.asarray(mask, dtype=bool)
    x = np.where(mask[..., None], xy, 0.0)
    # rows x·P₃ − P₁ and y·P₃ − P₂ of A per camera, as length-N coordinate arrays (masked views → 0)
    rows = []
    for c in range(P.shape[0]):
        mk = mask[:, c].astype(float)
        for k in (0, 1):
            xc = x[:, c, k]
            rows.append([(xc * P[c, 2, i] - P[c, k, i]) * mk for i in range(4)])
    if unit_rows:
        for r in rows:
            norm = np.maximum(np.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3]), 1e-12)
            r[:] = [ri / norm for ri in r]
    # S = AᵀA (4×4, symmetric), entry by entry
    S = [[None] * 4 for _ in range(4)]
    for i in range(4):
        for j in range(i, 4):
            acc = rows[0][i] * rows[0][j]
            for r in rows[1:]:
                acc = acc + r[i] * r[j]
            S[i][j] = S[j][i] = acc
    # right singular vector of A's smallest singular value = null direction of S
    Xh = _null_vector4(S)
    with np.errstate(divide="ignore", invalid="ignore"):
        X = Xh[:, :3] / Xh[:, 3:4]
    return np.where((mask.sum(1) >= 2)[:, None], X, np.nan)


def _adjugate4(a):
    """Adjugate ``det(a) a⁻¹`` of 4×4 matrices given entry-wise (``a[i][j]``: arrays of shape (N,)).

    By 2×2 complementary minors; returns the adjugate in the same nested-list form.
    """
    (a00, a01, a02, a03), (a10, a11, a12, a13), (a20, a21, a22, a23), (a30, a31, a32, a33) = a
    s0, s1, s2 = a00 * a11 - a10 * a01, a00 * a12 - a10 * a02, a00 * a13 - a10 * a03
    s3, s4, s5 = a01 * a12 - a11 * a02, a01 * a13 - a11 * a03, a02 * a13 - a12 * a03
    c5, c4, c3 = a22 * a33 - a32 * a23, a21 * a33 - a31 * a23, a21 * a32 - a31 * a22
    c2, c1, c0 = a20 * a33 - a30 * a23, a20 * a32 - a30 * a22, a20 * a31 - a30 * a21
    return [[a11 * c5 - a12 * c4 + a13 * c3, -a01 * c5 + a02 * c4 - a03 * c3,
             a31 * s5 - a32 * s4 + a33 * s3, -a21 * s5 + a22 * s4 - a23 * s3],
            [-a10 * c5 + a12 * c2 - a13 * c1, a00 * c5 - a02 * c2 + a03 * c1,
             -a30 * s5 + a32 * s2 - a33 * s1, a20 * s5 - a22 * s2 + a23 * s1],
            [a10 * c4 - a11 * c2 + a13 * c0, -a00 * c4 + a01 * c2 - a03 * c0,
             a30 * s4 - a31 * s2 + a33 * s0, -a20 * s4 + a21 * s2 - a23 * s0],
            [-a10 * c3 + a11 * c1 - a12 * c0, a00 * c3 - a01 * c1 + a02 * c0,
             -a30 * s3 + a31 * s1 - a32 * s0, a20 * s3 - a21 * s1 + a22 * s0]]


def _null_vector4(S, iterations: int = 4, tol: float = 1e-11) -> np.ndarray:
    """Unit eigenvectors ``(N, 4)`` of the smallest eigenvalue of symmetric PSD 4×4 matrices.

    ``S`` is given entry-wise (``S[i][j]``: arrays of shape (N,)). ``adj(S) = Σ_i (Π_{j≠i} λ_j) v_i v_iᵀ``
    is dominated by ``v_1 v_1ᵀ`` when ``λ_1`` is far below the others (a triangulation's algebraic
    residual against its geometry), so a few products with the adjugate (inverse iteration without
    a solve) converge to ``v_1`` geometrically with ratio ``λ_1 / λ_2``, vectorised over N — many
    times faster than a batched LAPACK eigensolver on tiny matrices. Starting vector ``e_4`` (a
    finite point has a non-zero homogeneous coordinate). Matrices whose last step still moved the
    vector by more than ``tol`` go to ``np.linalg.eigh``. Rank-deficient ``S`` (fewer than two
    views) gives a meaningless vector, masked by the caller.
    """
    adj = _adjugate4(S)
    v = [adj[i][3] for i in range(4)]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        def unit(v):
            n = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2] + v[3] * v[3])
            return [vi / n for vi in v]
        v = unit(v)
        for _ in range(iterations - 1):
            prev = v
            v = unit([adj[i][0] * v[0] + adj[i][1] * v[1] + adj[i][2] * v[2] + adj[i][3] * v[3]
                      for i in range(4)])
        v, prev = np.stack(v, 1), np.stack(prev, 1)
        v = v * np.where(np.sum(v * prev, axis=1) < 0, -1.0, 1.0)[:, None]
        slow = ~(np.linalg.norm(v - prev, axis=1) <= tol)
    if slow.any():
        Sm = np.stack([np.stack([S[i][j][slow] for j in range(4)], -1) for i in range(4)], -2)
        v[slow] = np.linalg.eigh(Sm)[1][..., 0]
    return v


def refine_points(cameras, X: np.ndarray, xy: np.ndarray, mask: np.ndarray, iterations: int = 3) -> np.ndarray:
    """Gauss–Newton refinement of world points on the reprojection error (vectorised).

    Shapes as in :func:`reprojection_error`; returns refined ``X`` ``(N, 3)``.
    """
    Rc, tc, fc = _extrinsics(cameras)
    X = np.array(X, dtype=float)
    w = mask.astype(float) * fc[None]                        # (N,C)
    obs = np.where(mask[..., None], xy, 0.0)
    ok = np.isfinite(X).all(1) & (mask.sum(1) >= 2)
    X = np.where(ok[:, None], X, 0.0)
    # points on the last axis (structure of arrays): long contiguous rows for every step
    N, C = mask.shape
    wT = np.ascontiguousarray(w.T)                            # (C,N)
    ox = np.ascontiguousarray(obs[..., 0].T)                  # (C,N)
    oy = np.ascontiguousarray(obs[..., 1].T)
    Rrow = np.ascontiguousarray(Rc.transpose(1, 2, 0))[..., None]   # (3 rows, 3 cols, C, 1)
    J = np.empty((3, 2, C, N))
    eye = 1e-12 * np.eye(3)
    for _ in range(iterations):
        Xc = np.einsum("cij,nj->cin", Rc, X) + tc[:, :, None]  # (C,3,N)
        z = np.where(np.abs(Xc[:, 2]) > 1e-12, Xc[:, 2], 1e-12)
        inv = 1.0 / z
        px = Xc[:, 0] * inv
        py = Xc[:, 1] * inv
        r = np.stack([(px - ox) * wT, (py - oy) * wT])        # (2,C,N)
        s = inv * wT                                          # d proj / d X, weighted
        for k, p in ((0, px), (1, py)):
            Jk = J[:, k]                                      # (3,C,N)
            np.multiply(p, Rrow[2], out=Jk)
            np.subtract(Rrow[k], Jk, out=Jk)
            Jk *= s
        Jf = J.reshape(3, -1, N)
        # H = Jᵀ J from its 6 distinct entries, each a sum over long rows: faster here than a
        # batched (3×2C)(2C×3) matmul per point (not so for the 6×6 pose normal matrices)
        H = np.empty((N, 3, 3))
        for i in range(3):
            for j in range(i, 3):
                H[:, i, j] = H[:, j, i] = np.einsum("kn,kn->n", Jf[i], Jf[j])
        H += eye
        g = np.einsum("jkn,kn->nj", Jf, r.reshape(-1, N))
        H[~ok] = np.eye(3)
        step = solve_spd_batch(H, np.where(ok[:, None], g, 0.0))
        X = X - np.where(np.abs(step) < 1e-15, 0.0, step)        # no denormals (slow) once converged
    return np.where(ok[:, None], X, np.nan)


def triangulate(cameras, xy: np.ndarray, mask: np.ndarray, refine: bool = True):
    """Triangulate points seen in two or more views.

    The N-view DLT (:func:`triangulate_dlt`; for two views the system of ``cv2.triangulatePoints``,
    equal to it within 1e-15 m), then Gauss–Newton on the reprojection error.

    Parameters
    ----------
    cameras : list of Camera, length C
    xy : ndarray, shape (N, C, 2)
        Normalized undistorted image coordinates (see :func:`undistort`).
    mask : ndarray of bool, shape (N, C)
        Which views observe each point.
    refine : bool

    Returns
    -------
    X : ndarray, shape (N, 3)
        World points (m); NaN with fewer than two views.
    rms : ndarray, shape (N,)
        RMS reprojection error over the views used (px).
    """
    xy = np.asarray(xy, dtype=float)
    mask = np.asarray(mask, dtype=bool) & np.isfinite(xy).all(-1)
    N, C = mask.shape
    X = np.full((N, 3), np.nan)
    nview = mask.sum(1)
    many = nview >= 2
    if many.any():
        X[many] = triangulate_dlt(cameras, xy[many], mask[many])
    if refine:
        X = refine_points(cameras, X, xy, mask)
    e = reprojection_error(cameras, X, xy, mask)
    used = mask & ~np.isnan(e)                                 # (nanmean without its copies)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.sqrt(np.sum(np.where(used, e ** 2, 0.0), axis=1) / used.sum(1)) if C else np.zeros(N)
    return X, np.where(nview >= 2, rms, np.nan)


def epipolar_distance(cam_a, cam_b, xa: np.ndarray, xb: np.ndarray) -> np.ndarray:
    """Symmetric epipolar distance (px) between normalized points of two calibrated cameras.

    Parameters
    ----------
    cam_a, cam_b : Camera
    xa : ndarray, shape (..., 2)
        Normalized coordinates in camera a.
    xb : ndarray, shape (..., 2)
        Normalized coordinates in camera b (broadcast against ``xa``).

    Returns
    -------
    ndarray, shape (...)
        Mean of the point-to-epipolar-line distances in both images (px).
    """
    R = cam_b.R @ cam_a.R.T                  # a → b
    t = cam_b.t - R @ cam_a.t
    E = quat.skew(t) @ R                     # essential matrix [t×] R
    # on coordinate arrays (numpy's inner loops stay long): la = E [xa; 1] is the epipolar line of
    # xa in image b, lb = Eᵀ [xb; 1] that of xb in image a; hbᵀ la = 0 for a perfect match
    xa0, xa1, xb0, xb1 = xa[..., 0], xa[..., 1], xb[..., 0], xb[..., 1]
    la0 = E[0, 0] * xa0 + E[0, 1] * xa1 + E[0, 2]
    la1 = E[1, 0] * xa0 + E[1, 1] * xa1 + E[1, 2]
    la2 = E[2, 0] * xa0 + E[2, 1] * xa1 + E[2, 2]
    lb0 = E[0, 0] * xb0 + E[1, 0] * xb1 + E[2, 0]
    lb1 = E[0, 1] * xb0 + E[1, 1] * xb1 + E[2, 1]
    num = np.abs(xb0 * la0 + xb1 * la1 + la2)
    fa = 0.5 * (cam_a.K[0, 0] + cam_a.K[1, 1])
    fb = 0.5 * (cam_b.K[0, 0] + cam_b.K[1, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        da = num / np.sqrt(lb0 * lb0 + lb1 * lb1) * fa
        db = num / np.sqrt(la0 * la0 + la1 * la1) * fb
    return 0.5 * (da + db)


def _frame_pairs(blobs_a, blobs_b, n_frames):
    """All same-frame pairs of two cameras' blobs, in (frame, slot a, slot b) lexicographic order.

    ``blobs_a = (frame, slot)`` arrays sorted by frame then slot (``np.nonzero`` of a presence
    mask); likewise ``blobs_b``. Only present blobs are paired (Σ n_a n_b pairs, not F·B²).
    """
    fa, sa = blobs_a
    fb, sb = blobs_b
    nb = np.bincount(fb, minlength=n_frames)
    start_b = np.concatenate([[0], np.cumsum(nb)[:-1]])
    rep = nb[fa]                                              # partners of each a-blob
    k = np.repeat(np.arange(len(fa)), rep)
    first = np.cumsum(rep) - rep
    j = start_b[fa[k]] + (np.arange(len(k)) - first[k])       # index into blobs_b
    return fa[k], sa[k], sb[j]


@dataclass
class Candidates:
    """Candidate 3-D points of a sequence of multi-camera frames.

    Attributes
    ----------
    frame : ndarray of int, shape (K,)
        Frame index of each candidate.
    X : ndarray, shape (K, 3)
        Triangulated position, world frame (m).
    views : ndarray of int, shape (K, C)
        Blob index used in each camera (-1 = not seen in that camera).
    rms : ndarray, shape (K,)
        RMS reprojection error (px).
    """

    frame: np.ndarray
    X: np.ndarray
    views: np.ndarray
    rms: np.ndarray


def correspond(cameras, xy: np.ndarray, epipolar_gate: float = 2.0, reprojection_gate: float = 2.5,
               max_rms: float = 2.0) -> Candidates:
    """Match blobs across cameras and triangulate every consistent match.

    Every pair of blobs from two cameras within ``epipolar_gate`` of each other's epipolar line is a
    candidate; with more cameras each candidate collects the nearest blob of every other camera
    whose reprojection is within ``reprojection_gate`` and is re-triangulated from all its views.
    Candidates seen through the same blobs are merged; those with RMS reprojection error above
    ``max_rms`` are dropped. Ambiguous matches (ghost points) are kept: the labelling step, which
    knows the marker geometry, chooses among them.

    Parameters
    ----------
    cameras : list of Camera, length C (≥ 2)
    xy : ndarray, shape (F, C, B, 2)
        Normalized undistorted blob coordinates per frame, camera and blob slot; NaN = no blob.
    epipolar_gate, reprojection_gate, max_rms : float
        Thresholds (px).

    Returns
    -------
    Candidates
    """
    F, C, B, _ = xy.shape
    present = np.isfinite(xy).all(-1)                         # (F,C,B)
    frames, views = [], []
    blobs = [np.nonzero(present[:, c]) for c in range(C)]    # (frame, slot) of each blob, sorted
    for a, b in combinations(range(C), 2):
        f, ia, ib = _frame_pairs(blobs[a], blobs[b], F)
        d = epipolar_distance(cameras[a], cameras[b], xy[f, a, ia], xy[f, b, ib])
        ok = d < epipolar_gate
        f, ia, ib = f[ok], ia[ok], ib[ok]
        v = np.full((len(f), C), -1, dtype=int)
        v[:, a] = ia
        v[:, b] = ib
        frames.append(f)
        views.append(v)
    frame = np.concatenate(frames) if frames else np.zeros(0, int)
    views = np.concatenate(views) if views else np.zeros((0, C), int)
    cam_idx = np.arange(C)

    def gather(frame, views):
        idx = np.where(views >= 0, views, 0)
        pts = xy[frame[:, None], cam_idx[None], idx]           # (K,C,2)
        return pts, views >= 0

    pts, m = gather(frame, views)
    if C > 2 and len(frame):
        # Extend each candidate with the nearest consistent blob in the other cameras. The pair's
        # point here only locates the blob to collect (it is re-triangulated from all its views
        # below), so the vectorised linear DLT serves (the same linear system cv2.triangulatePoints
        # solves point by point, and a marker seen by three cameras comes from three pairs).
        X = triangulate_dlt(cameras, pts, m)
        xs, ys = np.ascontiguousarray(xy[..., 0]), np.ascontiguousarray(xy[..., 1])   # (F,C,B)
        Rc, tc, fc = _extrinsics(cameras)
        Xc = np.einsum("cij,kj->kci", Rc, X) + tc
        proj = Xc[..., :2] / Xc[..., 2:3]                     # (K,C,2)
        dx = xs[frame] - proj[:, :, None, 0]                  # (K,C,B)
        dy = ys[frame] - proj[:, :, None, 1]
        d = np.sqrt(dx ** 2 + dy ** 2) * fc[None, :, None]   # (K,C,B) px
        d = np.where(present[frame], d, np.inf)
        best = np.argmin(d, -1)
        close = np.take_along_axis(d, best[..., None], -1)[..., 0] < reprojection_gate
        pair_views = views
        views = np.where((views < 0) & close, best, views)
        # merge duplicates (same blob set)
        # one integer per (frame, blob set): views are -1..B-1, so base B + 1 digits (exact while
        # F (B + 1)^C < 2^63); np.unique on rows (axis=0) is several times slower
        key = frame.astype(np.int64)
        for c in range(C):
            key = key * (B + 1) + (views[:, c] + 1)
        _, first = np.unique(key, return_index=True)
        first = np.sort(first)
        frame, views, pair_views = frame[first], views[first], pair_views[first]
        pts, m = gather(frame, views)
        X, rms = triangulate(cameras, pts, m)
        # an extension that spoils the fit (a stray blob in the third view) falls back to the pair
        spoilt = ~(rms <= max_rms) & ((views >= 0).sum(1) > 2)
        if spoilt.any():
            pp, pm = gather(frame[spoilt], pair_views[spoilt])
            Xs, rs = triangulate(cameras, pp, pm)
            X[spoilt], rms[spoilt], views[spoilt] = Xs, rs, pair_views[spoilt]
    else:
        X, rms = triangulate(cameras, pts, m, refine=False)
    keep = np.isfinite(X).all(1) & (rms <= max_rms)
    # in front of every camera that saw it
    Rc, tc, _ = _extrinsics(cameras)
    depth = (np.einsum("cij,kj->kci", Rc, np.nan_to_num(X)) + tc)[..., 2]
    keep &= np.all((depth > 0) | (views < 0), axis=1)
    return Candidates(frame[keep], X[keep], views[keep], rms[keep])
