"""Rigid-body pose from point correspondences: Kabsch / Umeyama and reprojection refinement.

Everything is vectorised over leading (frame) axes. Conventions: a pose ``(R, t)`` maps body
(paddle) points ``m`` to world points ``x = R m + t``; ``R`` is a proper rotation matrix, so the
paddle orientation quaternion is ``quaternion.from_matrix(R)`` (paddle → world) and ``t`` is the
paddle origin in the world frame (m).

:func:`umeyama` with ``scale=False`` also serves the capture → robot frame alignment from matched
points (:func:`align_frames`).
"""
from __future__ import annotations

import numpy as np

from ..base import rotations as quat
from ..base import InputError, solve_spd_batch


def _det3(A: np.ndarray) -> np.ndarray:
    """Determinants ``(...)`` of 3×3 matrices ``(..., 3, 3)`` in closed form (no per-matrix LAPACK call)."""
    return (A[..., 0, 0] * (A[..., 1, 1] * A[..., 2, 2] - A[..., 1, 2] * A[..., 2, 1])
            - A[..., 0, 1] * (A[..., 1, 0] * A[..., 2, 2] - A[..., 1, 2] * A[..., 2, 0])
            + A[..., 0, 2] * (A[..., 1, 0] * A[..., 2, 1] - A[..., 1, 1] * A[..., 2, 0]))


def umeyama(src: np.ndarray, dst: np.ndarray, scale: bool = False, weights: np.ndarray | None = None):
    """Least-squares similarity (or rigid) transform ``dst ≈ s R src + t`` (Umeyama 1991).

    Parameters
    ----------
    src : ndarray, shape (..., M, 3)
        Points in the source frame (m). May be ``(M, 3)`` and broadcast against ``dst``.
    dst : ndarray, shape (..., M, 3)
        Matching points in the destination frame (m). NaN rows count as missing.
    scale : bool
        Also estimate a scale ``s``; otherwise ``s = 1`` (Kabsch).
    weights : ndarray, shape (..., M), optional
        Non-negative weights (0 = missing). Defaults to 1 where both points are finite.

    Returns
    -------
    R : ndarray, shape (..., 3, 3)
        Proper rotation (det = +1), source → destination. NaN where fewer than 3 points.
    t : ndarray, shape (..., 3)
        Translation (m), destination frame.
    s : ndarray, shape (...)
        Scale (1 when ``scale`` is False).
    """
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    src, dst = np.broadcast_arrays(src, dst)
    finite = np.isfinite(src).all(-1) & np.isfinite(dst).all(-1)
    w = finite.astype(float) if weights is None else np.where(finite, np.asarray(weights, dtype=float), 0.0)
    a = np.where(finite[..., None], src, 0.0)
    b = np.where(finite[..., None], dst, 0.0)
    wsum = w.sum(-1)
    safe = np.where(wsum > 0, wsum, 1.0)
    ca = (w[..., None, :] @ a)[..., 0, :] / safe[..., None]
    cb = (w[..., None, :] @ b)[..., 0, :] / safe[..., None]
    a0 = a - ca[..., None, :]
    b0 = b - cb[..., None, :]
    # Cross-covariance H = Σ w b0 a0ᵀ ; R = U diag(1, 1, d) Vᵀ
    H = np.swapaxes(w[..., None] * b0, -1, -2) @ a0
    U, S, Vt = np.linalg.svd(H)
    d = np.sign(_det3(U) * _det3(Vt))                   # U, Vt orthogonal: det = ±1
    d = np.where(d == 0, 1.0, d)
    D = np.ones(S.shape)
    D[..., 2] = d
    R = (U * D[..., None, :]) @ Vt
    if scale:
        var_a = np.sum(w[..., None] * a0 * a0, axis=(-1, -2)) / safe
        s = np.sum(S * D, -1) / safe / np.where(var_a > 0, var_a, np.nan)
    else:
        s = np.ones(wsum.shape)
    t = cb - s[..., None] * (R @ ca[..., None])[..., 0]
    bad = (finite.sum(-1) < 3) | (wsum <= 0)
    R = np.where(bad[..., None, None], np.nan, R)
    t = np.where(bad[..., None], np.nan, t)
    s = np.where(bad, np.nan, s)
    return R, t, s


def kabsch(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None):
    """Rigid transform ``dst ≈ R src + t`` (see :func:`umeyama`). Returns ``(R, t)``."""
    R, t, _ = umeyama(src, dst, scale=False, weights=weights)
    return R, t


def align_frames(points_capture: np.ndarray, points_robot: np.ndarray, scale: bool = False):
    """Capture → robot frame alignment from matched points (e.g. a calibration pattern).

    Parameters
    ----------
    points_capture : ndarray, shape (N, 3)
        Points measured by the capture system, capture (table) frame (m).
    points_robot : ndarray, shape (N, 3)
        The same points in the robot base frame (m).
    scale : bool
        Also fit a scale (normally False: both systems measure metres).

    Returns
    -------
    R : ndarray, shape (3, 3)
        Rotation capture → robot.
    t : ndarray, shape (3,)
        Translation (m), robot frame: ``x_robot = s R x_capture + t``.
    s : float
    rms : float
        RMS residual of the fit (m).
    """
    a = np.asarray(points_capture, dtype=float)
    b = np.asarray(points_robot, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise InputError(f"matched points must be two (N, 3) arrays of equal shape, got {a.shape} and {b.shape}")
    if len(a) < 3 or np.linalg.svd(a - a.mean(0), compute_uv=False)[1] < 1e-6:
        raise InputError("need at least 3 non-collinear matched points for a frame alignment")
    R, t, s = umeyama(a, b, scale=scale)
    rms = float(np.sqrt(np.mean(np.sum((s * a @ R.T + t - b) ** 2, axis=1))))
    return R, t, float(s), rms


def pose_from_markers(model: np.ndarray, markers: np.ndarray, min_markers: int = 3):
    """Paddle pose per frame from labelled 3-D markers (Kabsch).

    Parameters
    ----------
    model : ndarray, shape (M, 3)
        Marker positions in the paddle frame (m).
    markers : ndarray, shape (F, M, 3)
        Labelled marker positions, world frame (m); NaN where missing.
    min_markers : int
        Frames with fewer finite markers get no pose.

    Returns
    -------
    p : ndarray, shape (F, 3)
        Paddle origin, world frame (m); NaN where no pose.
    q : ndarray, shape (F, 4)
        Orientation ``[w, x, y, z]`` paddle → world; NaN where no pose.
    ok : ndarray of bool, shape (F,)
    rms : ndarray, shape (F,)
        RMS marker residual of the fit (m); NaN where no pose.
    """
    markers = np.asarray(markers, dtype=float)
    F = markers.shape[0]
    R, t, _ = umeyama(model, markers)
    n = np.isfinite(markers).all(-1).sum(-1)
    ok = (n >= max(3, min_markers)) & np.isfinite(R).all((-1, -2))
    fitted = np.einsum("fij,mj->fmi", np.where(ok[:, None, None], R, 0.0), model) + np.where(ok[:, None], t, 0.0)[:, None]
    res = np.linalg.norm(fitted - markers, axis=-1)
    rms = np.sqrt(np.nanmean(np.where(np.isfinite(res), res ** 2, np.nan), axis=-1)) if F else np.zeros(0)
    q = np.full((F, 4), np.nan)
    if ok.any():
        q[ok] = quat.from_matrix(R[ok])
    p = np.where(ok[:, None], t, np.nan)
    return p, q, ok, np.where(ok, rms, np.nan)


def project_normalized(cameras, X: np.ndarray) -> np.ndarray:
    """Pinhole projection (no distortion) of world points into normalized coordinates.

    Parameters
    ----------
    cameras : list of Camera, length C
    X : ndarray, shape (..., 3)
        World points (m).

    Returns
    -------
    ndarray, shape (..., C, 2)
        Normalized image coordinates ``(x/z, y/z)`` in each camera.
    """
    Rc = np.stack([c.R for c in cameras])
    tc = np.stack([c.t for c in cameras])
    Xc = np.einsum("cij,...j->...ci", Rc, X) + tc
    return Xc[..., :2] / Xc[..., 2:3]


def _cross_into(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out[...] = a × b`` (broadcast, last axis 3) without np.cross's temporaries."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def _fill_jacobian(J, px, py, scale, Rrow, rm) -> None:
    """Weighted reprojection Jacobian ``J (6, 2, C, M, n)`` w.r.t. ``[δp, δθ]``, in place.

    ``px, py`` (C, M, n) normalised projections, ``scale`` (C, M, n) weight / depth, ``Rrow`` the
    cameras' rotation rows (3, 3, C, 1, 1), ``rm`` (3, M, n) the rotated markers (world frame).
    """
    # d proj / d X = (R_c rows 0/1 − proj · R_c row 2) / z, weighted
    for k, p in ((0, px), (1, py)):
        Jk = J[:3, k]                                                        # (3,C,M,n)
        np.multiply(p, Rrow[2], out=Jk)
        np.subtract(Rrow[k], Jk, out=Jk)
        Jk *= scale
    # d X / d[δp, δθ] = [I, -[rm]×];  a ᵀ(-[r]×) = (r × a)ᵀ
    a0, a1, a2 = J[0], J[1], J[2]
    np.subtract(rm[1] * a2, rm[2] * a1, out=J[3])
    np.subtract(rm[2] * a0, rm[0] * a2, out=J[4])
    np.subtract(rm[0] * a1, rm[1] * a0, out=J[5])


def _damped_step(H, g, damping, solvable):
    """Levenberg–Marquardt steps (n, 6) from information ``H`` (n, 6, 6) and gradient ``g`` (n, 6);
    0 for frames that are not ``solvable``."""
    Hd = H.copy()
    diag = np.arange(6)
    Hd[:, diag, diag] += (damping * (1.0 + np.trace(H, axis1=1, axis2=2)) / 6.0)[:, None]
    Hd[~solvable] = np.eye(6)
    delta = -solve_spd_batch(Hd, np.where(solvable[:, None], g, 0.0))
    return np.where(np.abs(delta) < 1e-14, 0.0, delta)          # no denormals (slow) once converged


def refine_pose_reprojection(R: np.ndarray, t: np.ndarray, model: np.ndarray, cameras, xy: np.ndarray,
                             mask: np.ndarray, iterations: int = 3, damping: float = 1e-9, prior=None):
    """Refine poses by Gauss–Newton on the reprojection error over all views (vectorised over frames).

    Minimises ``Σ_c Σ_m f_c² |π(R_c (R m + t) + t_c) − xy[c, m]|²`` in undistorted pixel units.

    Parameters
    ----------
    R : ndarray, shape (F, 3, 3)
        Initial rotations paddle → world (e.g. from :func:`kabsch`); NaN frames are left alone.
    t : ndarray, shape (F, 3)
        Initial paddle origins, world frame (m).
    model : ndarray, shape (M, 3)
        Markers, paddle frame (m).
    cameras : list of Camera, length C
    xy : ndarray, shape (F, C, M, 2)
        Observed normalized (undistorted) image coordinates of each marker in each camera.
    mask : ndarray of bool, shape (F, C, M)
        Which observations exist.
    iterations : int
    damping : float
        Levenberg–Marquardt damping added to the normal equations' diagonal.
    prior : tuple, optional
        ``(R0 (F,3,3), Λ (F,3,3))``: adds ``δθ₀ᵀ Λ δθ₀`` to the cost, ``δθ₀ = log(R R0ᵀ)`` (world-frame
        rotation vector, rad) and ``Λ`` in px² rad⁻² (``σ² Σ_prior⁻¹`` for a pixel noise ``σ``).

    Returns
    -------
    R : ndarray, shape (F, 3, 3)
    t : ndarray, shape (F, 3)
    H : ndarray, shape (F, 6, 6)
        Gauss–Newton information matrix ``JᵀJ`` (pixel⁻² units; with ``prior``, ``Λ`` included) for ``[δp, δθ]``, where ``δθ`` is a
        world-frame rotation vector (``R ← exp(δθ) R``); ``σ² H⁻¹`` is the pose covariance for a
        pixel noise ``σ``.
    rms : ndarray, shape (F,)
        RMS reprojection residual (px) after refinement.
    """
    R = np.array(R, dtype=float)
    t = np.array(t, dtype=float)
    F = len(t)
    good = np.isfinite(R).all((-1, -2)) & np.isfinite(t).all(-1)
    H_out = np.zeros((F, 6, 6))
    rms_out = np.full(F, np.nan)
    R_out = np.full((F, 3, 3), np.nan)
    t_out = np.full((F, 3), np.nan)
    sel = np.flatnonzero(good)
    if len(sel) == 0:
        return R_out, t_out, H_out, rms_out
    Rc = np.stack([c.R for c in cameras])             # (C,3,3)
    tc = np.stack([c.t for c in cameras])             # (C,3)
    fc = np.array([0.5 * (c.K[0, 0] + c.K[1, 1]) for c in cameras])   # (C,)
    xy = np.asarray(xy, dtype=float)[sel]
    w = (np.asarray(mask, dtype=bool)[sel] & np.isfinite(xy).all(-1)).astype(float)   # (n,C,M)
    obs = np.where(w[..., None] > 0, xy, 0.0)
    Rs, ts = R[sel], t[sel]
    if prior is not None:
        R0p, Lp = np.asarray(prior[0], float)[sel], np.asarray(prior[1], float)[sel]
    n = len(sel)
    C, M = len(cameras), len(model)
    # Frames on the last axis (structure of arrays): every elementwise step below runs over long
    # contiguous rows instead of numpy's slow inner loops of length 2 or 3.
    wf = np.ascontiguousarray((w * fc[None, :, None]).transpose(1, 2, 0))        # (C,M,n) px per unit
    ox = np.ascontiguousarray(obs[..., 0].transpose(1, 2, 0))                    # (C,M,n)
    oy = np.ascontiguousarray(obs[..., 1].transpose(1, 2, 0))
    Rrow = np.ascontiguousarray(Rc.transpose(1, 2, 0))[:, :, :, None, None]     # (3 rows, 3 cols, C,1,1)
    tcol = tc[:, :, None, None]                                                  # (C,3,1,1)
    J = np.empty((6, 2, C, M, n))                                                # d residual / d[δp, δθ]
    H = np.zeros((n, 6, 6))
    nobs = w.sum((1, 2))
    solvable = nobs >= 3
    for it in range(iterations + 1):
        rm = np.ascontiguousarray((Rs.reshape(-1, 3) @ model.T).reshape(n, 3, M).transpose(1, 2, 0))   # (3,M,n)
        X = rm + ts.T[:, None, :]                                                # (3,M,n) world
        Xc = np.einsum("cij,jmn->cimn", Rc, X) + tcol                            # (C,3,M,n) camera frame
        z = Xc[:, 2]
        z = np.where(np.abs(z) > 1e-9, z, 1e-9)
        inv = 1.0 / z
        px = Xc[:, 0] * inv
        py = Xc[:, 1] * inv
        rx = (px - ox) * wf                                                      # (C,M,n) px
        ry = (py - oy) * wf
        if it == iterations:
            break
        _fill_jacobian(J, px, py, inv * wf, Rrow, rm)
        Jn = np.ascontiguousarray(J.reshape(6, -1, n).transpose(2, 0, 1))      # (n,6,2CM)
        H = Jn @ np.swapaxes(Jn, 1, 2)
        r = np.stack([rx, ry])                                                   # (2,C,M,n)
        g = np.einsum("jkn,kn->nj", J.reshape(6, -1, n), r.reshape(-1, n))
        if prior is not None:
            H[:, 3:, 3:] += Lp
            g[:, 3:] += np.einsum("nij,nj->ni", Lp, quat.log(quat.from_matrix(Rs @ np.swapaxes(R0p, 1, 2))))
        delta = _damped_step(H, g, damping, solvable)
        ts = ts + delta[:, :3]
        Rs = quat.to_matrix(quat.exp(delta[:, 3:])) @ Rs
    rms = np.sqrt((np.sum(rx ** 2, axis=(0, 1)) + np.sum(ry ** 2, axis=(0, 1))) / np.maximum(nobs, 1.0))
    R_out[sel], t_out[sel], H_out[sel], rms_out[sel] = Rs, ts, H, rms
    return R_out, t_out, H_out, rms_out
