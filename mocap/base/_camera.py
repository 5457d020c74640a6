"""The camera model: pinhole projection with Brown–Conrady (OpenCV) distortion, and its inverse.

Cameras use OpenCV axes (x right, y down, z forward), ``x_cam = R x_world + t``; normalised
coordinates are ``(x/z, y/z)`` in the camera frame; pixels follow the OpenCV convention. The
distortion ``dist = [k1, k2, p1, p2, k3]`` (Brown 1966, Conrady 1919; OpenCV's five-parameter
model) maps normalised coordinates ``(x, y)`` to distorted ones; the intrinsics ``K`` map those to
pixels. This module is the only place the model is written down.
"""
from __future__ import annotations

import cv2
import numpy as np


def distort(x, y, dist) -> tuple:
    """Brown–Conrady distortion of normalised coordinates (all arguments broadcast).

    Returns the distorted normalised coordinates ``xd, yd``.
    """
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xd, yd


def distort_jacobian(x, y, dist) -> tuple:
    """``∂(xd, yd)/∂(x, y)`` of :func:`distort` as ``a, b, d`` (the matrix ``[[a, b], [b, d]]`` is symmetric)."""
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    r4 = r2 * r2
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    dradial = 2 * (k1 + 2 * k2 * r2 + 3 * k3 * r4)      # (d radial / d r²) · 2: d radial / dx = dradial x
    a = radial + dradial * x * x + 2 * p1 * y + 6 * p2 * x
    b = dradial * x * y + 2 * p1 * x + 2 * p2 * y
    d = radial + dradial * y * y + 6 * p1 * y + 2 * p2 * x
    return a, b, d


def to_pixels(xd, yd, K) -> tuple:
    """Distorted normalised coordinates → pixels ``u, v`` with intrinsics ``K`` (3, 3) (skew allowed)."""
    return K[0, 0] * xd + K[0, 1] * yd + K[0, 2], K[1, 1] * yd + K[1, 2]


def project_pixels(K, dist, R, t, points_world) -> np.ndarray:
    """World points ``(..., 3)`` → distorted pixels ``(..., 2)``; points behind the camera give NaN."""
    pc = np.asarray(points_world, dtype=float) @ R.T + t
    z = pc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = pc[..., 0] / z
        y = pc[..., 1] / z
    u, v = to_pixels(*distort(x, y, dist), K)
    uv = np.stack([u, v], axis=-1)
    return np.where((z > 1e-9)[..., None], uv, np.nan)


# cv2's fixed-point iteration gets within ~1e-13 in 10 steps on our lenses (at most 1e-9 in 5);
# the Newton polish below then lands at float precision (the same to 2e-16 as 100 steps)
_CRITERIA_STEPS, _CRITERIA_EPS = 10, 1e-13


def undistort_pixels(K, dist, uv: np.ndarray) -> np.ndarray:
    """Raw (distorted) pixels ``(..., 2)`` → normalised undistorted coordinates ``(..., 2)``.

    ``cv2.undistortPoints`` for the start, then Newton steps on the analytic 2×2 Jacobian of
    :func:`distort` (:func:`polish_undistorted`). NaN passes through.
    """
    uv = np.asarray(uv, dtype=float)
    flat = uv.reshape(-1, 2)
    out = np.full(flat.shape, np.nan)
    ok = np.isfinite(flat).all(1)
    if ok.any():
        src = np.ascontiguousarray(flat[ok].reshape(-1, 1, 2))
        criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, _CRITERIA_STEPS, _CRITERIA_EPS)
        out[ok] = cv2.undistortPoints(src, K, dist, None, None, criteria=criteria).reshape(-1, 2)
        out[ok] = polish_undistorted(K, dist, out[ok], flat[ok])
    return out.reshape(uv.shape)


def polish_undistorted(K, dist, xy, uv, iterations=3, converged=1e-10) -> np.ndarray:
    """Newton steps so that :func:`distort` of ``xy`` (N, 2) reproduces the pixels ``uv`` (N, 2).

    After the first step only points whose last step exceeded ``converged`` (normalised units)
    take further steps: from cv2's start one step already lands at float precision.
    """
    target = np.stack([(uv[:, 0] - K[0, 2] - K[0, 1] * (uv[:, 1] - K[1, 2]) / K[1, 1]) / K[0, 0],
                       (uv[:, 1] - K[1, 2]) / K[1, 1]], 1)
    xy = np.array(xy, dtype=float)
    act = np.arange(len(xy))
    for _ in range(iterations):
        if len(act) == 0:
            break
        x, y = xy[act, 0], xy[act, 1]
        xd, yd = distort(x, y, dist)
        rx, ry = xd - target[act, 0], yd - target[act, 1]
        a, b, d = distort_jacobian(x, y, dist)
        det = a * d - b * b
        dx = (rx * d - b * ry) / det
        dy = (a * ry - rx * b) / det
        xy[act, 0] = x - dx
        xy[act, 1] = y - dy
        act = act[~(np.maximum(np.abs(dx), np.abs(dy)) <= converged)]
    return xy
