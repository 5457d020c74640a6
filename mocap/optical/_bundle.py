"""Session bundle adjustment: camera extrinsics refined with the paddle's markers as calibration object.

The paddle's marker layout (paddle frame) is known exactly, so every frame in which cameras saw
labelled markers is a view of a calibration object: the unknowns are the extrinsics of the cameras
to refine (``free``) and the paddle pose of every used frame; the other cameras stay fixed and define
the world frame (camera 0 by convention, as the calibration defines it), the marker layout gives the
scale. The cost is the robust (Huber) sum of squared pixel residuals ``uv_observed − project(X)``,
minimised by Gauss–Newton with Levenberg damping on the reduced camera system (the per-frame 6×6
pose blocks eliminated by the Schur complement), vectorised over all observations (analytic
derivatives: the camera model's pixel Jacobian in the camera frame, then the chain rule to the
camera's and the frame's increments).
With three or more cameras the tracker drops the pixels of a camera the others outvote;
:func:`associated_observations` gives every camera's blobs near the projected markers back.

Parametrisation (SI units): a camera's rotation ``R = exp([δθ]×) R₀`` (δθ in the camera frame,
rad) and its centre ``c = c₀ + δc`` (world frame, m; ``t = −R c``); a frame's orientation
``q = exp(δφ) ⊗ q₀`` (δφ world frame, rad) and position ``p = p₀ + δp`` (world frame, m).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..base import distort, distort_jacobian, even_indices, project_pixels, row_norms, to_pixels
from ..base import rotations as quat
from ._tracking import OpticalTracker

def _camera_pose(R0, c0, d):
    """(R, t) of a camera perturbed by ``d = [δθ (3), δc (3)]``."""
    R = quat.exp_matrix(d[:3]) @ R0
    return R, -R @ (c0 + d[3:])


def _left_jacobian(phi) -> np.ndarray:
    """SO(3) left Jacobian (3, 3) of the rotation vector ``phi``: ``exp(phi + δ) ≈ exp(J δ) exp(phi)``."""
    th = float(np.linalg.norm(phi))
    S = quat.skew(phi)
    if th < 1e-6:
        return np.eye(3) + 0.5 * S + S @ S / 6.0
    return np.eye(3) + (1 - np.cos(th)) / th ** 2 * S + (th - np.sin(th)) / th ** 3 * S @ S


def _project(cam, R, t, X) -> tuple:
    """Pixels (K, 2) of world points ``X (K, 3)`` in ``cam`` posed ``(R, t)`` (as
    :func:`mocap.base.project_pixels`), their camera-frame points (K, 3) and ``∂uv/∂x_cam`` (K, 2, 3)."""
    xc = X @ R.T + t
    z = xc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = xc[:, 0] / z, xc[:, 1] / z
        iz = np.where(z > 1e-9, 1.0 / z, np.nan)
    u, v = to_pixels(*distort(x, y, cam.dist), cam.K)
    a, b, d = distort_jacobian(x, y, cam.dist)
    fx, sk, fy = cam.K[0, 0], cam.K[0, 1], cam.K[1, 1]
    d00, d01, d10, d11 = fx * a + sk * b, fx * b + sk * d, fy * b, fy * d       # ∂uv/∂(x, y)
    J = np.stack([np.stack([d00, d01, -(d00 * x + d01 * y)], -1),
                  np.stack([d10, d11, -(d10 * x + d11 * y)], -1)], -2) * iz[:, None, None]
    return np.where((z > 1e-9)[:, None], np.stack([u, v], -1), np.nan), xc, J


def _points(p, q, markers, f, m):
    """World points (K, 3) of observations (frame ``f``, marker ``m``) for poses ``p (F, 3)``, ``q (F, 4)``."""
    return p[f] + quat.rotate(q[f], markers[m])


class _Problem:
    """Observations, fixed data and the residual function of one bundle adjustment."""

    def __init__(self, cams, free, markers, f, c, m, uv):
        self.cams, self.free, self.markers = cams, list(free), np.asarray(markers, float)
        self.f, self.c, self.m, self.uv = f, c, m, uv
        self.R0 = [cams[i].R for i in self.free]
        self.c0 = [cams[i].center for i in self.free]
        self.slot = {i: s for s, i in enumerate(self.free)}
        self.starts = np.flatnonzero(np.r_[True, np.diff(f) != 0])      # f is sorted, every frame present

    def residuals(self, p, q, dcam):
        """Pixel residuals (K, 2) of poses ``p (F, 3)``, ``q (F, 4)`` and camera increments ``dcam (n_free, 6)``."""
        return self.residuals_at(_points(p, q, self.markers, self.f, self.m), dcam)

    def residuals_at(self, X, dcam):
        """Pixel residuals (K, 2) of the observed points ``X (K, 3)`` (world frame)."""
        r = np.empty((len(self.f), 2))
        for j, cam in enumerate(self.cams):
            sel = self.c == j
            if not sel.any():
                continue
            if j in self.slot:
                s = self.slot[j]
                R, t = _camera_pose(self.R0[s], self.c0[s], dcam[s])
            else:
                R, t = cam.R, cam.t
            r[sel] = project_pixels(cam.K, cam.dist, R, t, X[sel]) - self.uv[sel]
        return r

    def jacobians(self, p, q, dcam, cameras=True):
        """Residual derivatives: poses (K, 2, 6) and free cameras (K, 2, 6·n_free; None unless ``cameras``).

        With ``J = ∂uv/∂x_cam`` of the camera model: the pose part ``J R · [−[a]×, I]`` with
        ``a = X − p`` (world frame); a free camera's ``J · [−[x_cam]× J_l(δθ), −R]`` (``J_l`` the
        SO(3) left Jacobian of its rotation increment).
        """
        K, n = len(self.f), len(self.free)
        X = _points(p, q, self.markers, self.f, self.m)
        dX = np.empty((K, 2, 3))
        Jc = np.zeros((K, 2, 6 * n)) if cameras else None
        for j, cam in enumerate(self.cams):
            sel = self.c == j
            if not sel.any():
                continue
            s = self.slot.get(j)
            R, t = _camera_pose(self.R0[s], self.c0[s], dcam[s]) if s is not None else (cam.R, cam.t)
            _, xc, J = _project(cam, R, t, X[sel])
            dX[sel] = J @ R
            if cameras and s is not None:
                Jc[sel, :, 6 * s:6 * s + 3] = -J @ quat.skew(xc) @ _left_jacobian(dcam[s, :3])
                Jc[sel, :, 6 * s + 3:6 * s + 6] = -dX[sel]
        Jp = np.concatenate([-_rows_times(dX, quat.skew(X - p[self.f])), dX], axis=2)
        return Jp, Jc


def _sum_by_frame(starts, A):
    """Sums of ``A (K, ...)`` over the runs of observations of each frame (observations sorted by frame)."""
    return np.add.reduceat(A, starts, axis=0)


def _rows_times(A, B):
    """``einsum("kab,kbi->kai", A, B)`` (per observation ``A[k] @ B[k]``, ``A`` (K, a, b), ``B`` (K,
    b, i)) as the ``b`` products summed in einsum's order, the same values (the inner dimension is 2
    or 3: a few broadcast products are 2-4× faster than einsum's general loop)."""
    out = A[:, :, 0, None] * B[:, None, 0, :]
    for b in range(1, A.shape[2]):
        out += A[:, :, b, None] * B[:, None, b, :]
    return out


def _outer_sum(A, B):
    """``einsum("kai,kaj->kij", A, B)`` (per observation ``A[k]ᵀ B[k]``, ``A`` (K, a, i), ``B`` (K,
    a, j)) as :func:`_rows_times` computes it: the same values."""
    out = A[:, 0, :, None] * B[:, 0, None, :]
    for a in range(1, A.shape[1]):
        out += A[:, a, :, None] * B[:, a, None, :]
    return out


def _blocks(Jp, Jc, r, w, starts, W=None):
    """Weighted normal-equation blocks: H_ff (F,6,6), H_fc (F,6,6n), H_cc, g_f (F,6), g_c; the
    gradient weighted by ``w`` (K,), the curvature by ``W`` (K, 2, 2) when given (else by ``w``).
    ``Jc`` None (the poses alone): H_fc, H_cc and g_c are None."""
    g_f = _sum_by_frame(starts, -np.einsum("kai,ka->ki", Jp, r * w[:, None]))
    JpW = Jp * w[:, None, None] if W is None else _rows_times(W, Jp)
    Hff = _sum_by_frame(starts, _outer_sum(JpW, Jp))
    if Jc is None:
        return Hff, None, None, g_f, None
    g_c = -np.einsum("kai,ka->i", Jc, r * w[:, None])
    JcW = Jc * w[:, None, None] if W is None else _rows_times(W, Jc)
    Hfc = _sum_by_frame(starts, _outer_sum(JpW, Jc))
    return Hff, Hfc, np.einsum("kai,kaj->ij", JcW, Jc), g_f, g_c


def _weights(r, k):
    """Huber weights (K,) on the residual norms, threshold ``k`` px."""
    a = row_norms(r)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))


def _curvatures(r, w):
    """The Huber cost's curvature per observation (K, 2, 2): ``I`` inside the threshold, beyond it
    ``w (I − r̂ r̂ᵀ)`` (flat along the residual; Triggs et al. 2000), so that Gauss–Newton converges
    in a few steps where reweighting alone creeps (the same minimum)."""
    a = np.maximum(row_norms(r), 1e-12)
    u = r / a[:, None]
    out = np.eye(2) - np.where(w < 1.0, 1.0, 0.0)[:, None, None] * np.einsum("ka,kb->kab", u, u)
    return out * w[:, None, None]


def _cost(r, k):
    a = row_norms(r)
    return float(np.sum(np.where(a <= k, 0.5 * a ** 2, k * a - 0.5 * k ** 2)))


def _solve(Hff, Hfc, Hcc, gf, gc, lam, cameras):
    """Damped Gauss–Newton step (camera increment (6n,), None unless ``cameras``; pose increments
    (F, 6)) by the Schur complement."""
    A = Hff + lam * (np.einsum("kii->ki", Hff)[:, :, None] * np.eye(6) + 1e-12 * np.eye(6))
    Ainv = np.linalg.inv(A)
    if not cameras:
        return None, np.einsum("kij,kj->ki", Ainv, gf)
    AinvB = Ainv @ Hfc                                             # (F, 6, 6n)
    S = Hcc + lam * np.diag(np.diag(Hcc)) - np.einsum("kia,kib->ab", Hfc, AinvB)     # reduced camera system
    b = gc - np.einsum("kia,ki->a", AinvB, gf)
    dc = np.linalg.solve(S, b)
    dp = np.einsum("kij,kj->ki", Ainv, gf) - np.einsum("kia,a->ki", AinvB, dc)
    return dc, dp


def _adjust(prob, p, q, dcam, k, cameras, iterations):
    """Levenberg–Marquardt on poses (and the free cameras when ``cameras``). Returns the final
    (p, q, dcam, residuals)."""
    lam = 1e-3
    r = prob.residuals(p, q, dcam)
    cost = _cost(r, k)
    for _ in range(iterations):
        w = _weights(r, k)
        Jp, Jc = prob.jacobians(p, q, dcam, cameras)
        blocks = _blocks(Jp, Jc, r, w, prob.starts, _curvatures(r, w))
        for _ in range(8):
            dc, dp = _solve(*blocks, lam, cameras)
            q1 = quat.multiply(quat.exp(dp[:, :3]), q)
            p1, d1 = p + dp[:, 3:], dcam if dc is None else dcam + dc.reshape(dcam.shape)
            r1 = prob.residuals(p1, q1, d1)
            c1 = _cost(r1, k)
            if c1 <= cost:
                break
            lam *= 10.0
        else:
            break
        done = cost - c1 < 1e-7 * cost
        p, q, dcam, r, cost, lam = p1, q1, d1, r1, c1, max(lam / 10.0, 1e-7)
        if done:
            break
    return p, q, dcam, r


def _camera_information(prob, p, q, dcam, k):
    """Reduced (poses eliminated) information matrix (6n, 6n) of the free cameras, in px⁻²·σ²."""
    r = prob.residuals(p, q, dcam)
    return _reduced(*_blocks(*prob.jacobians(p, q, dcam), r, _weights(r, k), prob.starts)[:3])


def _reduced(Hff, Hfc, Hcc):
    """The cameras' block of the normal equations with the poses eliminated (Schur complement)."""
    return Hcc - np.einsum("kia,kib->ab", Hfc, np.linalg.solve(Hff, Hfc))


def _significances(dcam, cov) -> np.ndarray:
    """Per free camera the χ² (6 dof) of its increment ``dcam (n, 6)`` against its block of ``cov (6n, 6n)``."""
    out = np.zeros(len(dcam))
    for s, d in enumerate(dcam):
        block = cov[6 * s:6 * s + 6, 6 * s:6 * s + 6]
        out[s] = float(d @ np.linalg.solve(block, d)) if np.isfinite(block).all() else 0.0
    return out


def _one_step(prob, p, q, dcam, r, k, limit):
    """One undamped Gauss–Newton step of cameras and poses from the adjusted poses ``p``, ``q``
    (residuals ``r``; one linearisation gives the step and the cameras' information): ``(dcam,
    residuals, sigma_px, covariance)`` when every camera's χ² stays below ``limit`` and the cost
    drops, else None (the caller adjusts to convergence)."""
    w = _weights(r, k)
    Jp, Jc = prob.jacobians(p, q, dcam)
    dc, dp = _solve(*_blocks(Jp, Jc, r, w, prob.starts, _curvatures(r, w)), 0.0, True)
    d1 = dcam + dc.reshape(dcam.shape)
    r1 = prob.residuals(p + dp[:, 3:], quat.multiply(quat.exp(dp[:, :3]), q), d1)
    if not _cost(r1, k) <= _cost(r, k):
        return None
    sigma = _noise_px(r1)
    cov = np.linalg.pinv(_reduced(*_blocks(Jp, Jc, r, w, prob.starts)[:3])) * sigma ** 2
    if not np.all(_significances(d1, cov) < limit):
        return None
    return d1, r1, sigma, cov


NOISE_FLOOR_PX = 1e-3
"""The least pixel noise (px) the adjustment assumes: noise-free (simulated) pixels would make the
cameras' covariance zero and every increment infinitely significant."""


def _noise_px(r):
    """Per-coordinate pixel noise (px) from residuals (K, 2): the median residual norm of a 2-D
    Gaussian is σ·√(2 ln 2); at least :data:`NOISE_FLOOR_PX`."""
    return max(float(np.median(row_norms(r))) / np.sqrt(2 * np.log(2)), NOISE_FLOOR_PX)


def _observations(obs, free, max_frames=None, min_views=2, min_observations=5):
    """Frames (indices) and labelled pixel observations of the frames seen by a free camera and another
    (at most ``max_frames``, spread evenly over the session)."""
    F = len(obs.t)
    f, c = np.asarray(obs.pix_frame, int), np.asarray(obs.pix_camera, int)
    C = max(int(c.max()) + 1 if len(c) else 0, max(free) + 1)
    seen = np.bincount(f * C + c, minlength=F * C).reshape(F, C)       # pixels per (frame, camera)
    views = (seen >= 2).sum(1)
    by_free = (seen[:, list(free)] >= 2).any(1)
    frames = np.flatnonzero(np.asarray(obs.pose_ok, bool) & (views >= min_views) & by_free
                            & (seen.sum(1) >= min_observations) & np.isfinite(obs.p).all(1))
    if max_frames is not None and len(frames) > max_frames:
        frames = frames[even_indices(len(frames), max_frames)]
    index = np.full(F, -1)
    index[frames] = np.arange(len(frames))
    k = np.flatnonzero(index[f] >= 0)
    k = k[np.argsort(index[f[k]], kind="stable")]
    return frames, index[f[k]], c[k], np.asarray(obs.pix_marker, int)[k], np.asarray(obs.pix_uv, float)[k]


def refine_extrinsics(rig, obs, free, max_frames: int | None = None, iterations: int = 20,
                      huber_sigmas: float = 3.0, score_test: float | None = None) -> dict:
    """Bundle adjustment of the extrinsics of cameras ``free`` over a session's labelled pixels.

    Parameters
    ----------
    rig : Rig
        Cameras (the ones not in ``free`` stay fixed: they define the world frame) and the paddle's
        marker layout (paddle frame, m).
    obs : OpticalObservations
        Labelled pixel observations (``pix_*``) and start poses (``p``, ``q``, ``pose_ok``; world frame).
    free : sequence of int
        Indices into ``rig.cameras`` of the cameras to refine.
    max_frames : int, optional
        Use at most this many frames (spread evenly over the session); default all.
    huber_sigmas : float
        Huber threshold of the robust cost, in pixel-noise standard deviations.
    score_test : float, optional
        A check, not a refinement: when one Gauss–Newton step of the cameras from the stated ones
        (poses adjusted) moves every free camera by a χ² below this and lowers the cost, that step is
        the result (``method`` ``"one step"``; on a small change the problem is linear and the
        iterations move it by a few per cent), else the cameras are adjusted to convergence as without it.

    Returns
    -------
    dict
        ``cameras``: {index: (R (3,3) world → camera, t (3,) m)}; ``sigma_rotation_deg`` and
        ``sigma_centre_m``: {index: (3,)} one-sigma uncertainties; ``shift_m``, ``angle_deg``: {index:
        float} change from the stated extrinsics; ``significance``: {index: float} that change's
        Mahalanobis distance squared (χ², 6 degrees of freedom); ``rms_px_stated`` / ``rms_px_refined``: RMS pixel
        residual with the poses adjusted and the stated / refined cameras; ``chi2_gain``: the drop
        of the robust cost in units of the pixel noise variance; ``sigma_px``; ``frames``,
        ``observations``; ``method``: ``"adjusted"`` or ``"one step"`` (``score_test``). Empty
        ``cameras`` when no frame is usable.
    """
    free = [int(i) for i in free]
    frames, f, c, m, uv = _observations(obs, free, max_frames)
    out = {"frames": int(len(frames)), "observations": int(len(f)), "cameras": {}}
    if len(frames) < 20 or not free:
        return out
    prob = _Problem(rig.cameras, free, rig.paddle.markers, f, c, m, uv)
    p0, q0 = np.asarray(obs.p, float)[frames], quat.normalize(np.asarray(obs.q, float)[frames])
    zero = np.zeros((len(free), 6))
    # the stated cameras, poses adjusted: the reference cost (a robust threshold from its residuals)
    k = huber_sigmas * _noise_px(prob.residuals(p0, q0, zero))
    p, q, _, r0 = _adjust(prob, p0, q0, zero, k, False, iterations)
    cost0 = _cost(r0, k)
    step = _one_step(prob, p, q, zero, r0, k, score_test) if score_test is not None else None
    if step is None:
        p, q, dcam, r1 = _adjust(prob, p, q, zero, k, True, iterations)
        sigma = _noise_px(r1)
        cov = np.linalg.pinv(_camera_information(prob, p, q, dcam, k)) * sigma ** 2
    else:
        dcam, r1, sigma, cov = step
    rms = lambda x: float(np.sqrt(np.mean(np.sum(x ** 2, axis=1))))
    out.update(method="adjusted" if step is None else "one step", sigma_px=sigma, rms_px_stated=rms(r0),
               rms_px_refined=rms(r1),
               chi2_gain=(cost0 - _cost(r1, k)) / sigma ** 2, sigma_rotation_deg={}, sigma_centre_m={},
               shift_m={}, angle_deg={}, significance={})
    chi2 = _significances(dcam, cov)
    for s, j in enumerate(free):
        R, t = _camera_pose(prob.R0[s], prob.c0[s], dcam[s])
        sd = np.sqrt(np.diag(cov[6 * s:6 * s + 6, 6 * s:6 * s + 6]))
        out["significance"][j] = float(chi2[s])
        out["cameras"][j] = (R, t)
        out["sigma_rotation_deg"][j], out["sigma_centre_m"][j] = np.rad2deg(sd[:3]), sd[3:]
        out["shift_m"][j] = float(np.linalg.norm(dcam[s, 3:]))
        out["angle_deg"][j] = float(np.rad2deg(np.linalg.norm(dcam[s, :3])))
    return out


def associated_observations(rig, obs, blobs, gate: float = 25.0):
    """``obs`` with its labelled pixels replaced by every camera's blobs nearest the markers
    projected from the frame's pose (posed frames; within ``gate`` px, the next blob at least twice
    as far, one marker per blob): a camera whose pixels the tracker rejected as outliers (outvoted
    by the others) keeps them for the bundle adjustment.

    Parameters
    ----------
    rig : Rig
    obs : OpticalObservations
        Poses (world frame) per frame.
    blobs : ndarray, shape (F, C, B, 2)
        Raw blob pixels of ``obs``' frames (NaN = none), cameras in ``rig.cameras`` order.
    gate : float
        Largest blob distance from a projected marker (px).
    """
    tracker = OpticalTracker(pixel_gate=gate)
    tracker._led_axis, tracker._led_half_angle = rig.paddle.led_axis, rig.paddle.led_half_angle
    F, C = blobs.shape[:2]
    obs_blob = np.full((F, C, len(rig.paddle.markers)), -1, dtype=int)
    posed = np.flatnonzero(np.asarray(obs.pose_ok, bool) & np.isfinite(obs.p).all(1))
    tracker._pixel_observations(rig.cameras, blobs, obs_blob, obs.p, obs.q, posed, rig.paddle.markers)
    f, c, m = np.nonzero(obs_blob >= 0)
    return replace(obs, pix_frame=f, pix_camera=c, pix_marker=m, pix_uv=blobs[f, c, obs_blob[f, c, m]])


def with_extrinsics(rig, cameras: dict):
    """The rig with the extrinsics ``{index: (R, t)}`` replacing those of its cameras."""
    cams = list(rig.cameras)
    for j, (R, t) in cameras.items():
        cams[j] = replace(cams[j], R=np.asarray(R, float), t=np.asarray(t, float))
    return replace(rig, cameras=cams)
