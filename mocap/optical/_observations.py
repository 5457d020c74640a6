"""What optical tracking hands to fusion: :class:`OpticalObservations`, and the raw blob table.

Frames of different cameras are grouped by time (:func:`group_times`): rows within a quarter of the
nominal frame period (``optical.rate_hz``) form one multi-camera frame, whose time is the mean of
its camera times. Cameras with staggered triggers (phases more than a quarter period apart) are
grouped by trigger cycle instead (:func:`group_camera_rows`), and every camera row keeps its own
time (``OpticalObservations.camera_t``; :meth:`OpticalObservations.per_camera` splits the frames
into one per camera row for a filter that updates at each camera's own time).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..base import InputError


@dataclass
class OpticalObservations:
    """Per-frame optical measurements of the paddle (world = table frame, SI units).

    Attributes
    ----------
    t : ndarray, shape (F,)
        Frame times (s).
    p : ndarray, shape (F, 3)
        Paddle origin, world frame (m); NaN where no pose.
    q : ndarray, shape (F, 4)
        Orientation ``[w, x, y, z]`` paddle → world; NaN where no pose.
    pose_ok : ndarray of bool, shape (F,)
    markers3d : ndarray, shape (F, M, 3)
        Labelled triangulated markers, world frame (m); NaN where missing.
    pix_frame, pix_camera, pix_marker : ndarray of int, shape (K,)
        Frame index, camera index (into ``rig.cameras``) and marker index of each labelled pixel
        observation.
    pix_uv : ndarray, shape (K, 2)
        Raw (distorted) pixel coordinates.
    pose_cov : ndarray, shape (F, 6, 6) or None
        Covariance of ``[position (m), rotation vector (rad, world frame: R = exp(δθ) R̂)]``;
        NaN where no pose. None for poses.csv input.
    source : str
        ``markers``, ``markers3d`` or ``poses``.
    info : dict
        Counts and quality figures.
    camera_t : ndarray, shape (F, C) or None
        Each camera's own capture time of the frame (s; NaN where the camera delivered none).
    """

    t: np.ndarray
    p: np.ndarray
    q: np.ndarray
    pose_ok: np.ndarray
    markers3d: np.ndarray
    pix_frame: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    pix_camera: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    pix_marker: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    pix_uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    pose_cov: np.ndarray | None = None
    source: str = "markers"
    info: dict = field(default_factory=dict)
    camera_t: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)

    def time_reversed(self) -> "OpticalObservations":
        """The same observations on the reversed time axis ``τ = −t`` (frames in reverse order)."""
        n = len(self.t)
        r = slice(None, None, -1)
        return replace(self, t=-np.asarray(self.t)[r], p=np.asarray(self.p)[r], q=np.asarray(self.q)[r],
                       pose_ok=np.asarray(self.pose_ok)[r], markers3d=np.asarray(self.markers3d)[r],
                       pix_frame=n - 1 - np.asarray(self.pix_frame), pix_camera=np.asarray(self.pix_camera),
                       pix_marker=np.asarray(self.pix_marker), pix_uv=np.asarray(self.pix_uv),
                       pose_cov=None if self.pose_cov is None else np.asarray(self.pose_cov)[r], info={},
                       camera_t=None if self.camera_t is None else -np.asarray(self.camera_t)[r])

    @property
    def staggered(self) -> bool:
        """Cameras of one frame captured at different times (more than 1 µs apart)."""
        if self.camera_t is None or len(self.t) == 0:
            return False
        return bool(np.nanmax(np.abs(self.camera_t - np.asarray(self.t)[:, None]), initial=0.0) > 1e-6)

    def per_camera(self, blobs: np.ndarray | None = None) -> tuple:
        """One frame per camera row, at that camera's own time.

        The pose, its covariance and the 3-D markers of a frame go to the row nearest the frame's
        time; labelled pixels to their camera's row.

        Parameters
        ----------
        blobs : ndarray, shape (F, C, B, 2), optional
            Raw blobs per frame (NaN = none); split likewise (a row keeps only its camera's blobs).

        Returns
        -------
        (OpticalObservations, ndarray (S, C, B, 2) or None)
        """
        ct = np.asarray(self.camera_t, dtype=float)
        F, C = ct.shape
        f, c = np.nonzero(np.isfinite(ct))
        order = np.lexsort((c, ct[f, c]))
        f, c = f[order], c[order]
        row = np.full((F, C), -1, dtype=int)
        row[f, c] = np.arange(len(f))
        gap = np.where(np.isfinite(ct), np.abs(ct - np.asarray(self.t)[:, None]), np.inf)
        home = row[np.arange(F), np.argmin(gap, 1)]                       # (F,) row carrying the pose
        S = len(f)
        pose_ok = np.zeros(S, dtype=bool)
        p = np.full((S, 3), np.nan)
        q = np.full((S, 4), np.nan)
        m3 = np.full((S,) + np.asarray(self.markers3d).shape[1:], np.nan)
        has = home >= 0
        pose_ok[home[has]] = np.asarray(self.pose_ok)[has]
        p[home[has]], q[home[has]], m3[home[has]] = self.p[has], self.q[has], self.markers3d[has]
        cov = None
        if self.pose_cov is not None:
            cov = np.full((S, 6, 6), np.nan)
            cov[home[has]] = self.pose_cov[has]
        split = None
        if blobs is not None:
            split = np.full((S, C) + blobs.shape[2:], np.nan)
            split[np.arange(S), c] = blobs[f, c]
        out = replace(self, t=ct[f, c], p=p, q=q, pose_ok=pose_ok, markers3d=m3, pose_cov=cov,
                      pix_frame=row[self.pix_frame, self.pix_camera], info=dict(self.info),
                      camera_t=np.where(np.arange(C)[None] == c[:, None], ct[f, c][:, None], np.nan))
        return out, split


def group_times(t: np.ndarray, rate_hz: float):
    """Group sample times into frames (times within a quarter period are one frame).

    Returns ``(frame_index (N,), frame_times (F,))``.
    """
    t = np.asarray(t, dtype=float)
    if len(t) == 0:
        return np.zeros(0, int), np.zeros(0)
    u, inv = np.unique(t, return_inverse=True)
    new = np.concatenate([[True], np.diff(u) > 0.25 / rate_hz])
    gid = np.cumsum(new) - 1
    frame_t = np.bincount(gid, weights=u) / np.bincount(gid)
    return gid[inv], frame_t


def group_camera_rows(t: np.ndarray, cam: np.ndarray, n_cameras: int, rate_hz: float) -> tuple:
    """Group camera rows into frames, also when the cameras' triggers are staggered.

    Each camera's trigger offset from the reference camera (the first with rows) is the median
    time from its rows to the nearest reference row. When all offsets lie within a quarter period
    this is :func:`group_times`; otherwise a row joins the frame of the reference row nearest to
    its time minus its camera's offset (or a frame of its own a whole period beyond it).

    Returns
    -------
    frame : ndarray of int, shape (N,)
    frame_t : ndarray, shape (F,)
        Mean time of the frame's rows (s).
    offsets : ndarray, shape (C,)
        Trigger offset of each camera from the reference camera (s; NaN: no rows).
    """
    t = np.asarray(t, dtype=float)
    cam = np.asarray(cam, dtype=int)
    offsets = np.full(n_cameras, np.nan)
    present = np.unique(cam)
    if len(present) == 0:
        frame, frame_t = group_times(t, rate_hz)
        return frame, frame_t, offsets
    ref = np.unique(t[cam == present[0]])

    def nearest(x):
        j = np.clip(np.searchsorted(ref, x), 1, max(len(ref) - 1, 1))
        j = np.minimum(j, len(ref) - 1)
        return np.where(np.abs(ref[j - 1] - x) <= np.abs(ref[j] - x), j - 1, j)

    for c in present:                               # a handful of cameras
        tc = t[cam == c]
        offsets[c] = float(np.median(tc - ref[nearest(tc)]))
    if not (np.nanmax(np.abs(offsets), initial=0.0) > 0.25 / rate_hz):
        frame, frame_t = group_times(t, rate_hz)
        return frame, frame_t, offsets
    shifted = t - offsets[cam]
    j = nearest(shifted)
    j = j + np.round((shifted - ref[j]) * rate_hz).astype(int)      # beyond the reference camera's rows
    u, frame = np.unique(j, return_inverse=True)
    frame_t = np.bincount(frame, weights=t) / np.bincount(frame)
    return frame, frame_t, offsets


def _camera_codes(column) -> tuple:
    """Camera names of a markers table's ``camera`` column: ``(names (list of str), codes (N,) int)``.

    A categorical column (as the reader gives) is used through its codes, without one string per
    row; code -1 = missing name.
    """
    if hasattr(column, "cat"):
        return [str(c) for c in column.cat.categories], column.cat.codes.to_numpy()
    uniq, codes = np.unique(np.asarray(column).astype(str), return_inverse=True)
    return [str(c) for c in uniq], codes.reshape(-1)


def blob_table(rec, camera_times: bool = False):
    """markers.csv → padded blob arrays.

    Returns
    -------
    t : ndarray, shape (F,)
        Frame times (s).
    uv : ndarray, shape (F, C, B, 2)
        Raw pixels per frame, camera (index into ``rec.rig.cameras``) and blob slot; NaN = none.
    seen : ndarray of bool, shape (F, C)
        Whether the camera delivered that frame (possibly with no blob).
    camera_t : ndarray, shape (F, C)
        Only with ``camera_times``: each camera's own time of the frame (s; NaN = not delivered).
    """
    rig = rec.rig
    df = rec.markers
    source = (rec.path / rec.session.get("files", {}).get("markers", "markers.csv")) if rec.path else "markers.csv"
    names = rig.camera_names
    uniq, codes = _camera_codes(df["camera"])
    lookup = {n: i for i, n in enumerate(names)}
    cam = np.array([lookup.get(n, -1) for n in uniq] + [-1], dtype=np.int32)[codes]   # code -1: no name
    if (cam < 0).any():
        i = int(np.argmax(cam < 0))
        raise InputError(f"unknown camera {uniq[codes[i]] if codes[i] >= 0 else 'nan'!r} (session.json cameras: "
                         f"{', '.join(names)})", file=source, row=i + 1, field="camera")
    t = df["t"].to_numpy(dtype=float)
    u = df["u"].to_numpy(dtype=float)
    v = df["v"].to_numpy(dtype=float)
    C = len(names)
    frame, frame_t, _ = group_camera_rows(t, cam, C, rig.optical_rate_hz)
    F = len(frame_t)
    seen = np.zeros((F, C), dtype=bool)
    seen[frame, cam] = True
    has = np.isfinite(u) & np.isfinite(v)
    f, c, uu, vv = frame[has], cam[has], u[has], v[has]
    key = f * C + c
    order = np.argsort(key, kind="stable")
    key = key[order]
    counts = np.bincount(key, minlength=F * C)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.arange(len(key)) - start[key]
    B = max(int(counts.max(initial=0)), 1)
    uv = np.full((F, C, B, 2), np.nan)
    uv[f[order], c[order], rank] = np.stack([uu[order], vv[order]], 1)
    if not camera_times:
        return frame_t, uv, seen
    camera_t = np.full((F, C), np.nan)
    camera_t[frame, cam] = t
    return frame_t, uv, seen, camera_t
