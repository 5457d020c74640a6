"""Measurement models of the fusion filter: pixels (with distortion), 3-D markers, paddle pose.

Error state (15): ``[δp, δv, δθ, δb_g, δb_a]`` of the IMU-point nominal state; ``δθ`` is a
sensor-frame (right) perturbation, ``R_true = R Exp(δθ)``. A point fixed on the paddle at ``s``
(sensor frame, relative to the IMU origin) is at ``x = p + R s`` in the world, so
``∂x/∂δp = I`` and ``∂x/∂δθ = -R [s]×``.
"""
from __future__ import annotations

import numpy as np


class CameraSet:
    """The rig's cameras as stacked arrays, for vectorised projection.

    Attributes: R (C,3,3) world→camera rotation; t (C,3); fx, fy, skew, cx, cy (C,);
    dist (C,5) OpenCV ``[k1, k2, p1, p2, k3]``.
    """

    def __init__(self, cameras):
        self.R = np.array([c.R for c in cameras]).reshape(-1, 3, 3)
        self.t = np.array([c.t for c in cameras]).reshape(-1, 3)
        K = np.array([c.K for c in cameras]).reshape(-1, 3, 3)
        self.fx, self.fy, self.skew = K[:, 0, 0], K[:, 1, 1], K[:, 0, 1]
        self.cx, self.cy = K[:, 0, 2], K[:, 1, 2]
        self.dist = np.array([c.dist for c in cameras]).reshape(-1, 5)


def chi2_gate(dof: int, prob: float) -> float:
    """Chi-square quantile used as a Mahalanobis gate."""
    from scipy.special import chdtri
    return float(chdtri(dof, 1.0 - prob))


def distort(xn, yn, fx, fy, sk, cx, cy, k1, k2, p1, p2, k3) -> tuple:
    """OpenCV distortion + intrinsics of normalised coordinates, and its 2×2 Jacobian.

    All arguments broadcast. Returns ``u, v, d00, d01, d10, d11`` with ``d = ∂(u, v)/∂(xn, yn)``.
    """
    r2 = xn * xn + yn * yn
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    drad2 = 2 * (k1 + r2 * (2 * k2 + 3 * k3 * r2))
    xy = xn * yn
    xd = xn * rad + 2 * p1 * xy + p2 * (r2 + 2 * xn * xn)
    yd = yn * rad + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xy
    a11 = rad + xn * xn * drad2 + 2 * p1 * yn + 6 * p2 * xn
    a12 = xy * drad2 + 2 * p1 * xn + 2 * p2 * yn
    a22 = rad + yn * yn * drad2 + 6 * p1 * yn + 2 * p2 * xn
    return (fx * xd + sk * yd + cx, fy * yd + cy,
            fx * a11 + sk * a12, fx * a12 + sk * a22, fy * a12, fy * a22)


class StackedCameras:
    """All cameras at once, for the filter's pixel update.

    Observed pixels are undistorted once, up front (:meth:`undistort`, Newton iterations on the
    exact OpenCV model); per frame the filter then needs only the pinhole projection of the
    markers into normalised coordinates and its Jacobian (:meth:`project_normalized`). The
    residual is mapped back to pixels with the distortion Jacobian ``D`` at the observation, so
    the update is the pixel-space update of the full camera model to first order in the residual
    (a fraction of a pixel) while costing a third of the array operations.

    Attributes: R (C, 3, 3) world→camera rotations, Rs (3C, 3) stacked, t (C, 3); intrinsics and
    distortion per camera (C,).
    """

    def __init__(self, cameras):
        cs = CameraSet(cameras)
        self.n = len(cs.t)
        self.R = cs.R
        self.Rs = cs.R.reshape(-1, 3)
        self.t = cs.t
        self.params = np.column_stack([cs.fx, cs.fy, cs.skew, cs.cx, cs.cy, cs.dist])   # (C, 10)

    def project(self, x: np.ndarray) -> tuple:
        """Pixels ``uv (M, C, 2)``, Jacobians ``J (M, C, 2, 3)`` (px/m, world) and depths ``z (M, C)``
        of world points ``x (M, 3)`` in every camera (same model as ``Camera.project``)."""
        xc = (x @ self.Rs.T).reshape(len(x), self.n, 3) + self.t
        z = xc[..., 2]
        iz = 1.0 / np.where(np.abs(z) < 1e-9, 1e-9, z)
        xn, yn = xc[..., 0] * iz, xc[..., 1] * iz
        u, v, d00, d01, d10, d11 = distort(xn, yn, *self.params.T[:, None, :])
        Jc = np.stack([np.stack([d00, d01, -(d00 * xn + d01 * yn)], -1),
                       np.stack([d10, d11, -(d10 * xn + d11 * yn)], -1)], -2) * iz[..., None, None]
        return np.stack([u, v], -1), Jc @ self.R, z

    def undistort(self, cam: np.ndarray, uv: np.ndarray, iterations: int = 30, tol: float = 1e-6) -> tuple:
        """Normalised coordinates of observed pixels and the distortion Jacobian there.

        Parameters
        ----------
        cam : ndarray (K,) int
        uv : ndarray (K, 2)
            Distorted pixels.

        Returns
        -------
        n : ndarray (K, 2)
            Undistorted normalised coordinates (x/z, y/z).
        D : ndarray (K, 2, 2)
            ``∂uv/∂n`` at ``n`` (px).
        ok : ndarray (K,) bool
            Converged (residual below ``tol`` px).
        """
        prm = self.params[cam].T                                      # (10, K)
        fx, fy, sk, cx, cy = prm[:5]
        yn = (uv[:, 1] - cy) / fy
        xn = (uv[:, 0] - cx - sk * yn) / fx
        for _ in range(iterations):
            u, v, d00, d01, d10, d11 = distort(xn, yn, *prm)
            ru, rv = u - uv[:, 0], v - uv[:, 1]
            det = d00 * d11 - d01 * d10
            det = np.where(np.abs(det) < 1e-12, 1e-12, det)
            xn = xn - (d11 * ru - d01 * rv) / det
            yn = yn - (-d10 * ru + d00 * rv) / det
            if np.nanmax(np.abs(ru) + np.abs(rv), initial=0.0) < tol * 1e-3:
                break
        u, v, d00, d01, d10, d11 = distort(xn, yn, *prm)
        ok = np.hypot(u - uv[:, 0], v - uv[:, 1]) < tol
        D = np.stack([np.stack([d00, d01], -1), np.stack([d10, d11], -1)], -2)
        return np.column_stack([xn, yn]), D, ok & np.isfinite(xn) & np.isfinite(yn)

    def project_normalized(self, x: np.ndarray) -> tuple:
        """Normalised coordinates ``n (M, C, 2)``, ``∂n/∂x (M, C, 2, 3)`` (world) and depth ``z (M, C)``."""
        xc = (x @ self.Rs.T).reshape(len(x), self.n, 3) + self.t
        z = xc[..., 2:3]
        iz = 1.0 / np.where(np.abs(z) < 1e-9, 1e-9, z)
        n = xc[..., 0:2] * iz
        Jn = np.zeros(xc.shape[:2] + (2, 3))
        Jn[..., 0, 0] = iz[..., 0]
        Jn[..., 1, 1] = iz[..., 0]
        Jn[..., :, 2] = -n * iz
        return n, Jn @ self.R, z[..., 0]
