"""Compiled epoch updates of the measurement models (numba, ``cache=True``), for the compiled loop.

One function per kind, ``update(model, frame, p, R, P_prior, gate, P_out, dx)``: linearise the
frame's observations at the nominal state (``p``, ``R``), run the gated update
(:func:`mocap.fusion._kernels.gated_update`) and record the innovations into the model's arrays,
as the model's ``linearise`` + ``kalman_update`` + ``record`` do in Python. ``model`` is the tuple
of arrays the model class's ``kernel()`` returns. Each returns ``(status, nis, dof, n_obs,
n_gated, associated)``: status 1 updated, 0 every block gated, 2 nothing to update with, −1 the
frame needs the Python path (a covariance not positive definite, a rotation near π); ``associated``
the raw blobs the pixel model labelled by the prediction (a frame the optical tracker left unlabelled).
The loop's numba cache holds :func:`mocap.fusion._kernels.gated_update` compiled in (checked against
this file's time stamp only: see :mod:`mocap.fusion._epoch_loop`). The four updates are inlined
into the compiled loop (``inline="always"``, at numba's IR level: the only caller), so they are not
also compiled on their own, each with its own machine code of the gated update (≈ 3 s of a cold
compile); the arithmetic is the same.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._kernels import _matmul3, gated_update, pixel_linearise

_PIXEL, _MARKER, _POSE = 2, 3, 6
"""The models' observation block sizes, passed to ``gated_update`` as ``np.int64(size)``: an int64,
not a literal constant (see there: a literal would compile it once per model)."""


_TYPES = {"f": np.float64, "i": np.int64, "b": np.bool_}
KINDS = {"pixels": "i1 i i1 f3 f2 b1 f1 f2 f2 b1 b1 f3 f2 f2 f3 f4 i f3 f2 f1",
         "markers3d": "f3 f1 f3 f3 b2 f2 f3",
         "pose": "f2 f3 b1 f3 f1 f2 f2 b1 f1 f2"}
"""The array tuple each model's ``kernel()`` passes its update (:func:`update_pixels`,
:func:`update_markers`, :func:`update_pose`), in the compiled loop's order of kinds: per entry the
dtype (``f`` float64, ``i`` int64, ``b`` bool) and number of dimensions (none: a scalar), every array
C-contiguous and writable."""


def placeholder(kind: str) -> tuple:
    """The arrays of model ``kind`` (:data:`KINDS`), each empty (shape ``(0, …)``), scalars 0: what the
    compiled loop gets for the kinds it does not update with, of the types a model's ``kernel()``
    returns (so that one compiled loop serves every kind)."""
    return tuple(np.zeros((0,) * int(e[1:]), _TYPES[e[0]]) if len(e) > 1 else 0 for e in KINDS[kind].split())


@njit(cache=True)
def _gated_counts(ok, nb):
    """``(len(ok), number gated)`` as the Python path counts them."""
    n = max(nb, 1)
    gated = 0
    for b in range(n):
        if not ok[b]:
            gated += 1
    return n, gated


@njit(cache=True, inline="always")
def update_pixels(model, frame, p, R, P_prior, gate, P_out, dx):
    """Pixel model (:class:`mocap.fusion.PixelModel`); a frame without labelled pixels but with raw
    blobs is labelled by the prediction (:func:`_update_associated`)."""
    (starts, row0, sel, D, normalised, converged, rdiag, nu_rec, hph_rec, ok_rec, blob_any, cam_R, cam_t,
     markers_T, markers_skew) = model[:15]
    a, b = starts[frame], starts[frame + 1]
    if b <= a:
        if len(blob_any) and blob_any[frame]:
            return _update_associated(model, frame, p, R, P_prior, gate, P_out, dx)
        return 2, 0.0, 0, 0, 0, 0
    K = b - a
    m = 2 * K
    i, j = a - row0, b - row0
    H, nu, valid = np.empty((m, 6)), np.empty(m), np.empty(K, np.bool_)
    pixel_linearise(p, R, markers_T, markers_skew, cam_R, cam_t, sel[i:j], D[i:j], normalised[i:j], converged[i:j],
                    H, nu, valid)
    ok, hph = np.zeros(max(K, 1), np.bool_), np.empty(m)
    status, nis, dof = gated_update(P_prior, H, nu, rdiag, np.empty((0, 0)), np.int64(_PIXEL), gate, P_out, dx, ok, hph)
    if status < 0:
        return -1, 0.0, 0, 0, 0, 0
    for r in range(K):
        for c in range(2):
            nu_rec[a + r, c] = nu[2 * r + c]
            hph_rec[a + r, c] = hph[2 * r + c]
        ok_rec[a + r] = ok[r] and valid[r]
    n_obs, n_gated = _gated_counts(ok, K)
    return status, nis, dof, n_obs, n_gated, 0


@njit(cache=True, inline="always")
def _update_associated(model, frame, p, R, P_prior, gate, P_out, dx):
    """:func:`update_pixels` of a frame whose raw blobs are labelled here (as
    :meth:`mocap.fusion.PixelModel.associate` + the gated update); the pixels labelled are not recorded,
    their number is the last value returned."""
    cam_R, cam_t, markers_T, markers_skew = model[11], model[12], model[13], model[14]
    blobs, frame0, cam_K, cam_dist, sigma2_gate = model[15], model[16], model[17], model[18], model[19]
    sigma2 = sigma2_gate[0]
    if not 0 <= frame - frame0 < blobs.shape[0]:
        return -1, 0.0, 0, 0, 0, 0
    M, C = markers_T.shape[1], cam_R.shape[0]
    Hs, uv, S, z = np.empty((M, C, 2, 6)), np.empty((M, C, 2)), np.empty((M, C, 3)), np.empty((M, C))
    for mk in range(M):
        for c in range(C):
            z[mk, c] = _project_marker(p, R, P_prior, sigma2, markers_T, markers_skew, mk, cam_R[c], cam_t[c],
                                       cam_K[c], cam_dist[c], Hs[mk, c], uv[mk, c], S[mk, c])
    match = _unique_matches(blobs[frame - frame0], uv, S, z, sigma2_gate[1])
    n = np.int64(0)                     # not a literal 0: see gated_update
    for mk in range(M):
        for c in range(C):
            if match[mk, c] >= 0:
                n += 1
    if n == 0:
        return 2, 0.0, 0, 0, 0, 0
    H, nu, i = np.empty((2 * n, 6)), np.empty(2 * n), 0
    for mk in range(M):                 # in the order of np.nonzero over (marker, camera, blob)
        for c in range(C):
            bl = match[mk, c]
            if bl < 0:
                continue
            for r in range(2):
                nu[2 * i + r] = blobs[frame - frame0, c, bl, r] - uv[mk, c, r]
                for k in range(6):
                    H[2 * i + r, k] = Hs[mk, c, r, k]
            i += 1
    ok, hph = np.zeros(n, np.bool_), np.empty(2 * n)
    status, nis, dof = gated_update(P_prior, H, nu, np.full(2 * n, sigma2), np.empty((0, 0)), np.int64(_PIXEL), gate,
                                    P_out, dx, ok, hph)
    if status < 0:
        return -1, 0.0, 0, 0, 0, 0
    n_obs, n_gated = _gated_counts(ok, n)
    return status, nis, dof, n_obs, n_gated, n


@njit(cache=True)
def _project_marker(p, R, P, sigma2, markers_T, markers_skew, mk, Rc, tc, Kc, dist, H, uv, S):
    """Marker ``mk`` at the nominal state in one camera (``Rc``, ``tc``, ``Kc``, ``dist``), as
    :meth:`mocap.fusion.StackedCameras.project`: its pixel ``uv`` (2,), ``H`` (2, 6) w.r.t. ``[δp, δθ]``
    and ``S = H P Hᵀ + σ² I`` as ``(s_uu, s_uv, s_vv)``; returns its depth (m)."""
    x, xc = np.empty(3), np.empty(3)
    for r in range(3):
        x[r] = p[r] + (R[r, 0] * markers_T[0, mk] + R[r, 1] * markers_T[1, mk] + R[r, 2] * markers_T[2, mk])
    for r in range(3):
        xc[r] = (x[0] * Rc[r, 0] + x[1] * Rc[r, 1] + x[2] * Rc[r, 2]) + tc[r]
    iz = 1.0 / (1e-9 if abs(xc[2]) < 1e-9 else xc[2])
    xn, yn = xc[0] * iz, xc[1] * iz
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    r2 = xn * xn + yn * yn
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
    yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
    dradial = 2 * (k1 + 2 * k2 * r2 + 3 * k3 * (r2 * r2))
    ja = radial + dradial * xn * xn + 2 * p1 * yn + 6 * p2 * xn
    jb = dradial * xn * yn + 2 * p1 * xn + 2 * p2 * yn
    jd = radial + dradial * yn * yn + 6 * p1 * yn + 2 * p2 * xn
    fx, fy, sk = Kc[0, 0], Kc[1, 1], Kc[0, 1]
    uv[0], uv[1] = fx * xd + sk * yd + Kc[0, 2], fy * yd + Kc[1, 2]
    d00, d01, d10, d11 = fx * ja + sk * jb, fx * jb + sk * jd, fy * jb, fy * jd
    Jc, RS = np.empty((2, 3)), np.empty((3, 3))
    Jc[0, 0], Jc[0, 1], Jc[0, 2] = d00 * iz, d01 * iz, -(d00 * xn + d01 * yn) * iz
    Jc[1, 0], Jc[1, 1], Jc[1, 2] = d10 * iz, d11 * iz, -(d10 * xn + d11 * yn) * iz
    _matmul3(R, markers_skew[mk], RS)
    for a in range(2):
        for r in range(3):
            H[a, r] = Jc[a, 0] * Rc[0, r] + Jc[a, 1] * Rc[1, r] + Jc[a, 2] * Rc[2, r]
        for r in range(3):
            H[a, 3 + r] = -(H[a, 0] * RS[0, r] + H[a, 1] * RS[1, r] + H[a, 2] * RS[2, r])
    HP = np.empty((2, 6))
    for a in range(2):
        for k in range(6):
            s = 0.0
            for q in range(6):
                s += H[a, q] * P[q, k]
            HP[a, k] = s
    for e in range(3):                  # (0, 0), (0, 1), (1, 1)
        a, b = e // 2, (e + 1) // 2
        s = 0.0
        for k in range(6):
            s += HP[a, k] * H[b, k]
        S[e] = s + (sigma2 if a == b else 0.0)
    return xc[2]


@njit(cache=True)
def _unique_matches(blobs, uv, S, z, gate):
    """The blob (index, −1: none) of each (marker, camera): the one inside that projection's gate
    when the match is unique both ways (one blob per marker and camera, one marker per blob)."""
    M, C, B = uv.shape[0], uv.shape[1], blobs.shape[1]
    inside = np.zeros((M, C, B), np.bool_)
    for mk in range(M):
        for c in range(C):
            s_uu, s_uv, s_vv = S[mk, c, 0], S[mk, c, 1], S[mk, c, 2]
            for bl in range(B):
                ru, rv = blobs[c, bl, 0] - uv[mk, c, 0], blobs[c, bl, 1] - uv[mk, c, 1]
                d2 = (s_vv * ru * ru - 2 * s_uv * ru * rv + s_uu * rv * rv) / (s_uu * s_vv - s_uv * s_uv)
                inside[mk, c, bl] = math.isfinite(d2) and d2 <= gate and z[mk, c] > 1e-3
    match = np.full((M, C), -1, np.int64)
    for mk in range(M):
        for c in range(C):
            found, count = -1, 0
            for bl in range(B):
                if inside[mk, c, bl]:
                    found, count = bl, count + 1
            if count != 1:
                continue
            others = 0
            for m2 in range(M):
                if inside[m2, c, found]:
                    others += 1
            if others == 1:
                match[mk, c] = found
    return match


@njit(cache=True, inline="always")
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
        return 2, 0.0, 0, 0, 0, 0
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
    status, nis, dof = gated_update(P_prior, H, nu, rdiag[:3 * n], np.empty((0, 0)), np.int64(_MARKER), gate, P_out,
                                    dx, ok, hph)
    if status < 0:
        return -1, 0.0, 0, 0, 0, 0
    for i in range(n):
        for r in range(3):
            nu_rec[frame, idx[i], r] = nu[3 * i + r]
            hph_rec[frame, idx[i], r] = hph[3 * i + r]
        ok_rec[frame, idx[i]] = ok[i]
    n_obs, n_gated = _gated_counts(ok, n)
    return status, nis, dof, n_obs, n_gated, 0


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


@njit(cache=True, inline="always")
def update_pose(model, frame, p, R, P_prior, gate, P_out, dx):
    """Pose model (:class:`mocap.fusion.PoseModel`)."""
    position, R_meas, seen, pose_cov, rdiag, nu_rec, hph_rec, ok_rec, r_s, r_skew = model
    if not seen[frame]:
        return 2, 0.0, 0, 0, 0, 0
    nu, H = np.empty(6), np.zeros((6, 6))
    for r in range(3):
        nu[r] = position[frame, r] - (p[r] - (R[r, 0] * r_s[0] + R[r, 1] * r_s[1] + R[r, 2] * r_s[2]))
    Mt = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            Mt[r, c] = R_meas[frame, r, 0] * R[c, 0] + R_meas[frame, r, 1] * R[c, 1] + R_meas[frame, r, 2] * R[c, 2]
    rot = np.empty(3)
    if not _log_matrix(Mt, rot):
        return -1, 0.0, 0, 0, 0, 0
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
    status, nis, dof = gated_update(P_prior, H, nu, rdiag, pose_cov[frame] if use_full else np.empty((0, 0)),
                                    np.int64(_POSE), gate, P_out, dx, ok, hph)
    if status < 0:
        return -1, 0.0, 0, 0, 0, 0
    for r in range(6):
        nu_rec[frame, r] = nu[r]
        hph_rec[frame, r] = hph[r]
    ok_rec[frame] = ok[0]
    return status, nis, dof, 1, 0 if ok[0] else 1, 0
