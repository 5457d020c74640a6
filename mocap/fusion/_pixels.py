"""The pixel measurement model (tightly coupled): each labelled marker's raw pixel in each camera.

Observation: the distorted pixel ``z = π_c(p + R s_m)`` of marker ``m`` (sensor-frame offset
``s_m`` from the IMU) in camera ``c``, with the camera model of :mod:`mocap.base` (pinhole +
Brown–Conrady). Observed pixels are undistorted once, up front; per frame only the pinhole
projection into normalised coordinates is linearised, and the residual is mapped back to pixels
with the distortion Jacobian ``D`` at the observation, so the update is the pixel-space update of
the full camera model to first order in the residual (a fraction of a pixel) while costing a third
of the array operations. Frames whose blobs were not labelled by the optical tracker can be
labelled here by the filter's prediction (:meth:`PixelModel.associate`). Each (marker, camera)
pixel is gated on its own (2 dof).
"""
from __future__ import annotations

import weakref

import numpy as np

from ..base import distort, distort_jacobian, undistort_pixels
from ._kernels import pixel_linearise
from ._measurement import Linearisation, MeasurementModel
from ._model_kernels import update_pixels
from ._update import chi2_gate


_UNDISTORT_ROWS = 1 << 16
"""Pixel rows undistorted at a time (:meth:`StackedCameras.undistort`): its temporaries (~0.2 kB a
row) stay at ~10 MB instead of growing with the session (1.3 M rows an hour)."""


class StackedCameras:
    """All cameras at once, for the filter's pixel update.

    Attributes: R (C, 3, 3) world→camera rotations, Rs (3C, 3) stacked, t (C, 3); K (C, 3, 3)
    intrinsics; dist (C, 5) distortion ``[k1, k2, p1, p2, k3]``.
    """

    def __init__(self, cameras):
        self.cameras = list(cameras)
        self.n = len(self.cameras)
        self.R = np.array([c.R for c in cameras]).reshape(-1, 3, 3)
        self.Rs = self.R.reshape(-1, 3)
        self.t = np.array([c.t for c in cameras]).reshape(-1, 3)
        self.K = np.array([c.K for c in cameras]).reshape(-1, 3, 3)
        self.dist = np.array([c.dist for c in cameras]).reshape(-1, 5)

    def _pixels(self, xn, yn, K, dist) -> tuple:
        """Pixels ``u, v`` and ``∂(u, v)/∂(xn, yn)`` as ``d00, d01, d10, d11`` (arrays broadcast)."""
        fx, fy, sk, cx, cy = K[..., 0, 0], K[..., 1, 1], K[..., 0, 1], K[..., 0, 2], K[..., 1, 2]
        xd, yd = distort(xn, yn, dist)
        a, b, d = distort_jacobian(xn, yn, dist)
        return fx * xd + sk * yd + cx, fy * yd + cy, fx * a + sk * b, fx * b + sk * d, fy * b, fy * d

    def project(self, x: np.ndarray) -> tuple:
        """Pixels ``uv (M, C, 2)``, Jacobians ``J (M, C, 2, 3)`` (px/m, world) and depths ``z (M, C)``
        of world points ``x (M, 3)`` in every camera (same model as ``Camera.project``)."""
        xc = (x @ self.Rs.T).reshape(len(x), self.n, 3) + self.t
        z = xc[..., 2]
        iz = 1.0 / np.where(np.abs(z) < 1e-9, 1e-9, z)
        xn, yn = xc[..., 0] * iz, xc[..., 1] * iz
        u, v, d00, d01, d10, d11 = self._pixels(xn, yn, self.K, self.dist.T[:, None, :])
        Jc = np.stack([np.stack([d00, d01, -(d00 * xn + d01 * yn)], -1),
                       np.stack([d10, d11, -(d10 * xn + d11 * yn)], -1)], -2) * iz[..., None, None]
        return np.stack([u, v], -1), Jc @ self.R, z

    def undistort(self, cam: np.ndarray, uv: np.ndarray, tol: float = 1e-6) -> tuple:
        """Normalised coordinates of observed pixels and the distortion Jacobian there.

        Parameters
        ----------
        cam : ndarray (K,) int
        uv : ndarray (K, 2)
            Distorted pixels.

        Returns
        -------
        n : ndarray (K, 2)
            Undistorted normalised coordinates (x/z, y/z), :func:`mocap.base.undistort_pixels`.
        D : ndarray (K, 2, 2)
            ``∂uv/∂n`` at ``n`` (px).
        ok : ndarray (K,) bool
            Converged (reprojection within ``tol`` px).
        """
        n, D, ok = np.full((len(uv), 2), np.nan), np.empty((len(uv), 2, 2)), np.empty(len(uv), bool)
        for r0 in range(0, len(uv), _UNDISTORT_ROWS):     # in blocks: the temporaries stay small (per-row results)
            rows = slice(r0, r0 + _UNDISTORT_ROWS)
            n[rows], D[rows], ok[rows] = self._undistort_block(cam[rows], uv[rows], tol)
        return n, D, ok

    def _undistort_block(self, cam, uv, tol) -> tuple:
        """:meth:`undistort` of one block of rows."""
        n = np.full((len(uv), 2), np.nan)
        for c, camera in enumerate(self.cameras):
            sel = cam == c
            if sel.any():
                n[sel] = undistort_pixels(camera.K, camera.dist, uv[sel])
        u, v, d00, d01, d10, d11 = self._pixels(n[:, 0], n[:, 1], self.K[cam], self.dist[cam].T)
        ok = np.hypot(u - uv[:, 0], v - uv[:, 1]) < tol
        D = np.stack([np.stack([d00, d01], -1), np.stack([d10, d11], -1)], -2)
        return n, D, ok & np.isfinite(n).all(1)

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


def _mahalanobis2(S, r):
    """``rᵀ S⁻¹ r`` for 2×2 ``S (..., 2, 2)`` and residuals ``r (..., B, 2)`` (S broadcast over B)."""
    s_uu, s_uv, s_vv = S[..., 0, 0, None], S[..., 0, 1, None], S[..., 1, 1, None]
    r_u, r_v = r[..., 0], r[..., 1]
    return (s_vv * r_u * r_u - 2 * s_uv * r_u * r_v + s_uu * r_v * r_v) / (s_uu * s_vv - s_uv * s_uv)


_LAST_ORDER: list = [None, None]
"""The last :func:`frame_order` (a weak reference to its ``pix_frame`` array, the order)."""


def frame_order(pix_frame) -> np.ndarray:
    """Stable order (K,) of the pixel rows by frame. Every filter run (the calibration windows, the
    timing passes, the final pass) needs it; sorting every row of the session each time made the
    cost of a window grow with the session's length, so the last one is kept."""
    ref, order = _LAST_ORDER
    if ref is None or ref() is not pix_frame:
        order = np.argsort(np.asarray(pix_frame, np.int64), kind="stable")
        try:
            _LAST_ORDER[:] = [weakref.ref(pix_frame), order]
        except TypeError:           # not weak-referenceable (a list): not kept
            pass
    return order


_LAST_ROWS: list = []
"""The last few :func:`_prepared_rows` (weak references to the ``pix_*`` arrays read, key, the range
of rows ``(r0, r1)`` prepared, arrays), the newest last."""
_CACHED_ROWS, _CACHED_RANGES = 100_000, 4
"""Sessions of up to this many pixel rows are prepared whole, once, and every run's range is a slice
of that (the calibration windows, the stated-mount check's window, the innovation timing's passes
and the final pass of a short session); of longer ones each range of at most this many rows is
kept on its own (a calibration window's second round, the stated-mount check's later passes) and
a longer one is not (a long session's main pass). This many preparations are kept (the three
calibration windows and the mount check's, or a few recordings or camera sets side by side)."""
_ALONE_FRACTION = 64
"""A range of at most 1/this of the rows that no kept preparation holds is prepared on its own and
not kept: the part before the first pose, filtered on the reversed time axis (its ``pix_frame`` a new
array every time, its frames a sliver of the session), would otherwise prepare every row of a short
session for a few frames."""


def _prepared_rows(obs, cams: StackedCameras, order, row0: int, row1: int) -> tuple:
    """The pixel rows ``order[row0:row1]`` (``order``: every row, frame-ordered) prepared for the
    filter: ``(marker_camera (K,), normalised (K, 2), D (K, 2, 2), converged (K,))``
    (:meth:`StackedCameras.undistort`; each row on its own, so a slice of all rows' preparation is
    the preparation of the slice, bit for bit). The timing and calibration passes filter the rows
    of the same session with the same intrinsics several times: a session of at most
    ``_CACHED_ROWS`` rows is prepared whole once, and its slices are returned; of a longer one the
    ranges of at most ``_CACHED_ROWS`` rows are kept (read only by the filter)."""
    arrays = (obs.pix_uv, obs.pix_frame, obs.pix_camera, obs.pix_marker)
    key = (len(order), cams.n, cams.K.tobytes(), cams.dist.tobytes())
    for refs, last_key, (r0, r1), prepared in _LAST_ROWS:
        if last_key == key and r0 <= row0 and row1 <= r1 and all(r() is a for r, a in zip(refs, arrays)):
            return tuple(a[row0 - r0:row1 - r0] for a in prepared)
    sliver = (row1 - row0) * _ALONE_FRACTION <= len(order)
    whole = len(order) <= _CACHED_ROWS and not sliver
    r0, r1 = (0, len(order)) if whole else (row0, row1)
    prepared = _prepare(obs, cams, order[r0:r1])
    if sliver or r1 - r0 > _CACHED_ROWS:                # not kept: a sliver, or a long session's long range
        return prepared
    try:
        entry = ([weakref.ref(a) for a in arrays], key, (r0, r1), prepared)
    except TypeError:           # not weak-referenceable (a list): not kept
        return tuple(a[row0 - r0:row1 - r0] for a in prepared)
    _LAST_ROWS[:] = [e for e in _LAST_ROWS if all(r() is not None for r in e[0])][-(_CACHED_RANGES - 1):]
    _LAST_ROWS.append(entry)
    return tuple(a[row0 - r0:row1 - r0] for a in prepared)


def _prepare(obs, cams: StackedCameras, rows) -> tuple:
    """:func:`_prepared_rows` of the pixel rows ``rows`` (K,), computed."""
    camera = np.asarray(obs.pix_camera, np.int64)[rows]
    marker_camera = np.asarray(obs.pix_marker, np.int64)[rows] * cams.n + camera
    return (marker_camera,) + cams.undistort(camera, np.asarray(obs.pix_uv, float)[rows])


class PixelModel(MeasurementModel):
    """Labelled raw pixels of the markers (2-D blocks, pixel noise ``pixel_sigma``).

    Parameters
    ----------
    obs : OpticalObservations
        Uses ``t`` and the labelled pixels ``pix_frame``, ``pix_camera``, ``pix_marker``, ``pix_uv``.
    geometry : PaddleInSensorFrame
    cameras : list of Camera
    pixel_sigma : float
        Pixel noise (px).
    gate_prob : float
        Gate probability (chi-square quantile, 2 dof).
    blobs : ndarray (F, C, B, 2), optional
        Raw blobs of every optical frame; frames without a labelled pixel are labelled by the
        prediction.

    Recorded per labelled pixel (in frame order): ``nu``, ``hph`` (K, 2), ``ok`` (K,).
    """

    kind = "pixels"
    block = 2
    unit = "px (u, v)"
    noise_floor = (0.02, 0.02)
    uses_raw_blobs = True

    @classmethod
    def build(cls, obs, geometry, cameras, params, blobs=None, frames=None):
        return cls(obs, geometry, cameras, params.pixel_sigma, params.gate_prob, blobs, frames,
                   getattr(params, "compiled", False))

    @staticmethod
    def observation_times(obs):
        frame = np.asarray(obs.pix_frame)
        return obs.t[frame[frame_order(obs.pix_frame)]]

    @staticmethod
    def noise_parameters(sigma):
        return {"pixel_sigma": float(np.sqrt(np.mean(sigma**2)))}

    @staticmethod
    def noise_report(params):
        return {"pixel_sigma_px": params.pixel_sigma}

    def __init__(self, obs, geometry, cameras, pixel_sigma, gate_prob, blobs=None, frames=None, compiled=False):
        self.geometry = geometry
        self.cams = StackedCameras(cameras)
        self.compiled = compiled
        order = frame_order(obs.pix_frame)
        frame = np.asarray(obs.pix_frame, np.int64)[order]
        n_frames = len(obs.t)
        self.starts = np.searchsorted(frame, np.arange(n_frames + 1))
        # only the rows of the frames this run filters are prepared (undistorted once, up front; per
        # frame only the pinhole part is linearised); row r is at r - row0 in the prepared arrays
        f0, f1 = (0, n_frames) if frames is None else frames
        self.row0, row1 = int(self.starts[f0]), int(self.starts[max(f1, f0)])
        self.marker_camera, self.normalised, self.D, self.converged = _prepared_rows(obs, self.cams, order, self.row0,
                                                                                     row1)
        self.sigma2 = float(pixel_sigma) ** 2
        self.rdiag = np.full(2 * max(np.max(np.diff(self.starts[f0:max(f1, f0) + 1]), initial=0), 1), self.sigma2)
        self.gate = chi2_gate(2, gate_prob)
        self.nu = np.full((len(frame), 2), np.nan)
        self.hph = np.full((len(frame), 2), np.nan)
        self.ok = np.zeros(len(frame), bool)
        self.blobs, self.frames = None, (f0, f1)
        if blobs is not None:
            self.blobs = np.asarray(blobs, float)
            if self.blobs.shape[0] != n_frames:
                raise ValueError("blobs must have one entry per optical frame")
            self.blob_any = np.isfinite(self.blobs).all(-1).any(axis=(1, 2))

    def linearise(self, frame, x, P):
        a, b = self.starts[frame], self.starts[frame + 1]
        if b <= a:
            if self.blobs is None or not self.blob_any[frame]:
                return None
            return self.associate(x, P, self.blobs[frame])
        m = 2 * (b - a)
        i, j = a - self.row0, b - self.row0
        if self.compiled:
            H, nu, valid = np.empty((m, 6)), np.empty(m), np.empty(b - a, bool)
            g = self.geometry
            pixel_linearise(x.p, x.R, g.markers_T, g.markers_skew, self.cams.R, self.cams.t, self.marker_camera[i:j],
                            self.D[i:j], self.normalised[i:j], self.converged[i:j], H, nu, valid)
            return Linearisation(H, nu, self.rdiag[:m], where=(a, b), valid=valid)
        return self._linearise_numpy(i, j, x, (a, b))

    def _linearise_numpy(self, i, j, x, where):
        """:meth:`linearise` of the prepared rows ``i:j`` in numpy (the reference of the kernel)."""
        g = self.geometry
        sel = self.marker_camera[i:j]
        n_pred, Jn, z = self.cams.project_normalized(g.markers_world(x.p, x.R))       # (M, C, ...)
        J_rot = Jn @ (x.R @ g.markers_skew)[:, None]                                 # (M, C, 2, 3)
        D = self.D[i:j]
        H = D @ np.concatenate([Jn.reshape(-1, 2, 3)[sel], -J_rot.reshape(-1, 2, 3)[sel]], axis=2)
        nu = (D @ (self.normalised[i:j] - n_pred.reshape(-1, 2)[sel])[:, :, None])[:, :, 0]
        valid = (z.reshape(-1)[sel] > 1e-3) & self.converged[i:j]
        if not valid.all():
            nu = np.where(valid[:, None], nu, 0.0)
            H = np.where(valid[:, None, None], H, 0.0)
        m = 2 * (j - i)
        return Linearisation(H.reshape(m, 6), nu.reshape(-1), np.full(m, self.sigma2), where=where, valid=valid)

    def kernel(self) -> tuple:
        """The compiled update (:func:`mocap.fusion._model_kernels.update_pixels`) and its arrays: the
        labelled rows, and for :meth:`associate` the raw blobs of the frames ``f0 … f1-1`` this run
        filters (C-contiguous: a reversed table is copied over those frames only), ``f0``, the
        intrinsics and ``[σ², gate]``."""
        g, (f0, f1) = self.geometry, self.frames
        if self.blobs is not None:
            blob_any, blobs = self.blob_any, np.require(self.blobs[f0:max(f1, f0)], float, "CW")
        else:
            blob_any, blobs = np.zeros(0, bool), np.zeros((0, self.cams.n, 1, 2))
        return update_pixels, (self.starts, self.row0, self.marker_camera, self.D, self.normalised, self.converged,
                               self.rdiag, self.nu, self.hph, self.ok, blob_any, self.cams.R, self.cams.t,
                               g.markers_T, g.markers_skew, blobs, f0, np.ascontiguousarray(self.cams.K),
                               np.ascontiguousarray(self.cams.dist), np.array([self.sigma2, self.gate]))

    def record(self, lin, result):
        if lin.where is None:          # labelled by the filter itself: not part of the record
            return
        a, b = lin.where
        self.nu[a:b] = lin.nu.reshape(b - a, 2)
        self.hph[a:b] = result.hph.reshape(b - a, 2)
        self.ok[a:b] = result.ok & lin.valid

    def associate(self, x, P, uv_blobs) -> Linearisation | None:
        """Label a frame's raw blobs ``uv_blobs`` (C, B, 2; NaN = none) with the prediction.

        A blob is matched to a (marker, camera) when it is inside that projection's gate and the
        match is unique both ways (one blob per marker and camera, one marker per blob).
        """
        g = self.geometry
        uv, J, z = self.cams.project(g.markers_world(x.p, x.R))                 # (M, C, 2), (M, C, 2, 3)
        H = np.concatenate([J, -(J @ (x.R @ g.markers_skew)[:, None])], axis=3)  # (M, C, 2, 6)
        S = H @ P[0:6, 0:6] @ np.swapaxes(H, -1, -2) + self.sigma2 * np.eye(2)
        r = uv_blobs[None] - uv[:, :, None]                                     # (M, C, B, 2)
        d2 = _mahalanobis2(S, r)
        inside = np.isfinite(d2) & (d2 <= self.gate) & (z[..., None] > 1e-3)
        unique = inside & (inside.sum(axis=2, keepdims=True) == 1) & (inside.sum(axis=0, keepdims=True) == 1)
        m, c, blob = np.nonzero(unique)
        if len(m) == 0:
            return None
        nu = r[m, c, blob].reshape(-1)
        return Linearisation(H[m, c].reshape(-1, 6), nu, np.full(len(nu), self.sigma2), associated=len(nu) // 2)
