"""What optical tracking hands to fusion: :class:`OpticalObservations`, and the raw blob table.

Frames of different cameras are grouped by time (:func:`group_times`): rows within a quarter of the
nominal frame period (``optical.rate_hz``) form one multi-camera frame, whose time is the mean of
its camera times.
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
                       pose_cov=None if self.pose_cov is None else np.asarray(self.pose_cov)[r], info={})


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


def blob_table(rec):
    """markers.csv → padded blob arrays.

    Returns
    -------
    t : ndarray, shape (F,)
        Frame times (s).
    uv : ndarray, shape (F, C, B, 2)
        Raw pixels per frame, camera (index into ``rec.rig.cameras``) and blob slot; NaN = none.
    seen : ndarray of bool, shape (F, C)
        Whether the camera delivered that frame (possibly with no blob).
    """
    rig = rec.rig
    df = rec.markers
    source = (rec.path / rec.session.get("files", {}).get("markers", "markers.csv")) if rec.path else "markers.csv"
    names = rig.camera_names
    cam_names = df["camera"].astype(str).to_numpy()
    lookup = {n: i for i, n in enumerate(names)}
    cam = np.array([lookup.get(n, -1) for n in np.unique(cam_names)])
    uniq, inv = np.unique(cam_names, return_inverse=True)
    cam = cam[inv] if len(cam_names) else np.zeros(0, int)
    if (cam < 0).any():
        i = int(np.argmax(cam < 0))
        raise InputError(f"unknown camera {cam_names[i]!r} (session.json cameras: {', '.join(names)})",
                         file=source, row=i + 1, field="camera")
    t = df["t"].to_numpy(dtype=float)
    u = df["u"].to_numpy(dtype=float)
    v = df["v"].to_numpy(dtype=float)
    frame, frame_t = group_times(t, rig.optical_rate_hz)
    F, C = len(frame_t), len(names)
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
    return frame_t, uv, seen
