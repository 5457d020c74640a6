"""Compiled epoch updates of the measurement models (numba, ``cache=True``), for the compiled loop.

One function per kind, ``update(model, frame, p, R, P_prior, gate, P_out, dx)``: linearise the
frame's observations at the nominal state (``p``, ``R``), run the gated update
(:func:`mocap.fusion._kernels.gated_update`) and record the innovations into the model's arrays,
as the model's ``linearise`` + ``kalman_update`` + ``record`` do in Python. ``model`` is the tuple
of arrays the model class's ``kernel()`` returns. Each returns ``(status, nis, dof, n_obs,
n_gated)``: status 1 updated, 0 every block gated, 2 nothing to update with, −1 the frame needs the
Python path (raw blobs to label, a covariance not positive definite, a rotation near π).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._kernels import _matmul3, gated_update, pixel_linearise

_NO_FULL = np.zeros((0, 0))


@njit(cache=True)
def _gated_counts(ok, nb):
    """``(len(ok), number gated)`` as the Python path counts them."""
    n = max(nb, 1)
    gated = 0
    for b in range(n):
        if not ok[b]:
            gated += 1
    return n, gated


@njit(cache=True)
def update_pixels(model, frame, p, R, P_prior, gate, P_out, dx):
    """Pixel model (:class:`mocap.fusion.PixelModel`)."""
    (starts, row0, sel, D, normalised, converged, rdiag, nu_rec, hph_rec, ok_rec, blob_any, cam_R, cam_t,
     markers_T, markers_skew) = model
    a, b = starts[frame], starts[frame + 1]
    if b <= a:
        return (-1 if len(blob_any) and blob_any[frame] else 2), 0.0, 0, 0, 0
    K = b - a
    m = 2 * K
    i, j = a - row0, b - row0
    H, nu, valid = np.empty((m, 6)), np.empty(m), np.empty(K, np.bool_)
    pixel_linearise(p, R, markers_T, markers_skew, cam_R, cam_t, sel[i:j], D[i:j], normalised[i:j], converged[i:j],
                    H, nu, valid)
    ok, hph = np.zeros(max(K, 1), np.bool_), np.empty(m)
    status, nis, dof = gated_update(P_prior, H, nu, rdiag, _NO_FULL, False, 2, gate, P_out, dx, ok, hph)
    if status < 0:
        return -1, 0.0, 0, 0, 0
    for r in range(K):
        for c in range(2):
            nu_rec[a + r, c] = nu[2 * r + c]
            hph_rec[a + r, c] = hph[2 * r + c]
        ok_rec[a + r] = ok[r] and valid[r]
    n_obs, n_gated = _gated_counts(ok, K)
    return status, nis, dof, n_obs, n_gated


@njit(cache=True)
def update_markers(model, frame, p, R, P_prior, gate, P_out, dx):
    """3-D marker model (:class:`mocap.fusion.MarkerModel`)."""
    markers3d, rdiag, nu_rec, hph_rec, ok_rec, markers_T, markers_skew = model
    M = markers3d.shape[1]
    idx = np.empty(M, np.int64)
    n = 0
    for mk in range(M):
        if np.isfinite(markers3d[frame, mk, 0]) and np.isfinite(markers3d[frame, mk, 1]) and \
                np.isfinite(markers3d[frame, mk, 2]):
            idx[n] = mk
            n += 1
    if n == 0:
        return 2, 0.0, 0, 0, 0
    H, nu = np.zeros((3 * n, 6)), np.empty(3 * n)
    RS = np.empty((3, 3))
    for i in range(n):
        mk = idx[i]
        _matmul3(R, markers_skew[mk], RS)
        for r in range(3):
            H[3 * i + r, r] = 1.0
            for c in range(3):
                H[3 * i + r, 3 + c] = -RS[r, c]
            world = p[r] + R[r, 0] * markers_T[0, mk] + R[r, 1] * markers_T[1, mk] + R[r, 2] * markers_T[2, mk]
            nu[3 * i + r] = markers3d[frame, mk, r] - world
    ok, hph = np.zeros(n, np.bool_), np.empty(3 * n)
    status, nis, dof = gated_update(P_prior, H, nu, rdiag[:3 * n], _NO_FULL, False, 3, gate, P_out, dx, ok, hph)
    if status < 0:
        return -1, 0.0, 0, 0, 0
    for i in range(n):
        for r in range(3):
            nu_rec[frame, idx[i], r] = nu[3 * i + r]
            hph_rec[frame, idx[i], r] = hph[3 * i + r]
        ok_rec[frame, idx[i]] = ok[i]
    n_obs, n_gated = _gated_counts(ok, n)
    return status, nis, dof, n_obs, n_gated


@njit(cache=True)
def _log_matrix(M, out):
    """SO(3) logarithm into ``out`` (as :func:`mocap.base.rotations.log_matrix`); False near π."""
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    out[0] = 0.5 * (M[2, 1] - M[1, 2])
    out[1] = 0.5 * (M[0, 2] - M[2, 0])
    out[2] = 0.5 * (M[1, 0] - M[0, 1])
    s = math.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2])
    a = math.atan2(s, max(min(c, 1.0), -1.0))
    if s < 1e-9:
        return True
    if a > 3.0:
        return False
    for k in range(3):
        out[k] *= a / s
    return True


@njit(cache=True)
def update_pose(model, frame, p, R, P_prior, gate, P_out, dx):
    """Pose model (:class:`mocap.fusion.PoseModel`)."""
    position, R_meas, seen, pose_cov, rdiag, nu_rec, hph_rec, ok_rec, r_s, r_skew = model
    if not seen[frame]:
        return 2, 0.0, 0, 0, 0
    nu, H = np.empty(6), np.zeros((6, 6))
    for r in range(3):
        nu[r] = position[frame, r] - (p[r] - (R[r, 0] * r_s[0] + R[r, 1] * r_s[1] + R[r, 2] * r_s[2]))
    Mt = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            Mt[r, c] = R_meas[frame, r, 0] * R[c, 0] + R_meas[frame, r, 1] * R[c, 1] + R_meas[frame, r, 2] * R[c, 2]
    rot = np.empty(3)
    if not _log_matrix(Mt, rot):
        return -1, 0.0, 0, 0, 0
    RS = np.empty((3, 3))
    _matmul3(R, r_skew, RS)
    for r in range(3):
        nu[3 + r] = rot[r]
        H[r, r] = 1.0
        for c in range(3):
            H[r, 3 + c] = RS[r, c]
            H[3 + r, 3 + c] = R[r, c]
    use_full = len(pose_cov) > 0 and np.isfinite(pose_cov[frame]).all()
    ok, hph = np.zeros(1, np.bool_), np.empty(6)
    status, nis, dof = gated_update(P_prior, H, nu, rdiag, pose_cov[frame] if use_full else _NO_FULL, use_full,
                                    6, gate, P_out, dx, ok, hph)
    if status < 0:
        return -1, 0.0, 0, 0, 0
    for r in range(6):
        nu_rec[frame, r] = nu[r]
        hph_rec[frame, r] = hph[r]
    ok_rec[frame] = ok[0]
    return status, nis, dof, 1, 0 if ok[0] else 1
