"""C3D import: labelled 3-D markers from a commercial optical system → a v1 recording.

Reader: the maintained pure-Python ``c3d`` package (PyPI ``c3d``, BSD/MIT, numpy only).

Handling of odd files (each a one-line :class:`InputError` or a documented fall-back):

* not a C3D / corrupt header or parameter section → InputError;
* ``POINT:RATE`` missing → the header frame rate (the reader's fall-back); neither positive →
  InputError (the reader cannot lay out such a file's frames); a ``rate`` argument overrides a
  present rate;
* ``POINT:SCALE`` missing → the header scale factor (only integer data uses it; float data is read
  as stored);
* ``POINT:UNITS`` missing or empty → millimetres (the C3D default), noted in ``info``; unknown unit
  → InputError;
* missing samples (negative residual, the C3D convention, or non-finite values) → no row;
* labels are compared after stripping blanks; a requested label that occurs more than once →
  InputError (ambiguous); a requested label absent → InputError listing what is there. A name
  without a ``SUBJECT:`` prefix also matches a unique ``SUBJECT:name`` label.

World frame = the capture system's lab frame (C3D axes, converted to metres). The body frame of the
imported rigid body is estimated from its first rest period (see :func:`body_frame`).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..base import InputError
from ._recording import Recording
from ._rig import Paddle, Rig

UNITS = {"mm": 1e-3, "millimeter": 1e-3, "millimeters": 1e-3, "millimetre": 1e-3, "cm": 1e-2, "m": 1.0,
         "meter": 1.0, "meters": 1.0, "metre": 1.0}


@dataclass
class C3DPoints:
    """3-D point data of a C3D file.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Frame times (s) from the first frame.
    labels : list of str
        Point labels (stripped).
    points : ndarray, shape (N, L, 3)
        Positions (m), capture frame; NaN where missing.
    rate_hz : float
    info : dict
        Units, scale, fall-backs used.
    """

    t: np.ndarray
    labels: list
    points: np.ndarray
    rate_hz: float
    info: dict = field(default_factory=dict)

    def select(self, names, source=None) -> np.ndarray:
        """Column indices of ``names`` (see the module docstring for the matching rules)."""
        idx = []
        for name in names:
            name = name.strip()
            hits = [i for i, l in enumerate(self.labels) if l == name]
            if not hits and ":" not in name:
                hits = [i for i, l in enumerate(self.labels) if l.split(":", 1)[-1] == name]
            if len(hits) > 1:
                raise InputError(f"marker label {name!r} is ambiguous: it occurs {len(hits)} times "
                                 f"(point columns {', '.join(map(str, hits))})", file=source, field="POINT:LABELS")
            if not hits:
                shown = ", ".join(self.labels[:12]) + (", ..." if len(self.labels) > 12 else "")
                raise InputError(f"no marker labelled {name!r} (labels: {shown})", file=source, field="POINT:LABELS")
            idx.append(hits[0])
        if len(set(idx)) != len(idx):
            raise InputError("the same marker is named twice", file=source, field="--markers")
        return np.array(idx, dtype=int)


def read_c3d(path: str | Path, rate: float | None = None) -> C3DPoints:
    """Read the 3-D points of a C3D file.

    Parameters
    ----------
    path : str or Path
    rate : float, optional
        Point rate (Hz) overriding the file's.

    Returns
    -------
    C3DPoints

    Raises
    ------
    InputError
        Unreadable file, no points, no usable rate, unknown units.
    """

    import c3d   # optional dependency: only C3D import needs it

    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", file=path)
    info = {}
    try:
        with open(path, "rb") as fh, warnings.catch_warnings():
            warnings.simplefilter("ignore")              # e.g. "No analog data found in file."
            reader = c3d.Reader(fh)
            n_points = int(reader.point_used)
            if n_points <= 0:
                raise InputError("the file has no 3-D points", file=path, field="POINT:USED")
            try:
                labels = [str(l).strip() for l in reader.point_labels]
            except AttributeError:
                labels = []
            if len(labels) < n_points:
                info["unlabelled_points"] = n_points - len(labels)
                labels = labels + [f"point{i}" for i in range(len(labels), n_points)]
            labels = labels[:n_points]
            file_rate = float(reader.point_rate)
            unit_param = reader.get("POINT:UNITS")
            unit = (unit_param.string_value.strip().lower() if unit_param is not None else "")
            first = int(reader.first_frame)
            frames, pts = [], []
            for fno, p, _ in reader.read_frames(copy=True):
                frames.append(fno)
                pts.append(p[:, :5])
    except InputError:
        raise
    except Exception as exc:  # the reader raises assorted errors on corrupt files
        rate_seen = locals().get("file_rate")
        if rate_seen is not None and not (np.isfinite(rate_seen) and rate_seen > 0):
            raise InputError(f"no usable point rate (POINT:RATE / header rate = {rate_seen!r}): the file cannot be "
                             "read", file=path, field="POINT:RATE") from None
        raise InputError(f"not a readable C3D file ({type(exc).__name__}: {exc})", file=path) from None
    if not frames:
        raise InputError("the file has no frames", file=path)
    if rate is not None:
        if not rate > 0:
            raise InputError("must be a positive number", field="--rate")
        use_rate = float(rate)
        info["rate_source"] = "argument"
    elif np.isfinite(file_rate) and file_rate > 0:
        use_rate = file_rate
        info["rate_source"] = "file"
    else:
        raise InputError(f"no usable point rate (POINT:RATE / header rate = {file_rate!r}); pass the rate explicitly",
                         file=path, field="POINT:RATE")
    if unit == "":
        unit = "mm"
        info["units_fallback"] = "POINT:UNITS missing: millimetres assumed (C3D default)"
    if unit not in UNITS:
        raise InputError(f"unknown point unit {unit!r} (expected mm, cm or m)", file=path, field="POINT:UNITS")
    data = np.stack(pts).astype(float)                         # (N, L, 5)
    xyz = data[..., :3] * UNITS[unit]
    missing = (data[..., 3] < 0) | ~np.isfinite(xyz).all(-1)
    xyz[missing] = np.nan
    t = (np.asarray(frames, dtype=float) - first) / use_rate
    info.update({"units": unit, "rate_hz": use_rate, "frames": len(t), "missing_fraction": float(missing.mean())})
    return C3DPoints(t, labels, xyz, use_rate, info)


def rest_window(points: np.ndarray, t: np.ndarray, speed: float = 0.01, min_duration: float = 0.3) -> tuple:
    """First period (frame slice) where all markers are present and none moves faster than ``speed`` (m/s).

    Parameters
    ----------
    points : ndarray, shape (N, M, 3)
        Marker positions (m).
    t : ndarray, shape (N,)
    speed : float
        Largest marker speed at rest (m/s), from differences over ~0.1 s.
    min_duration : float
        Shortest accepted rest (s).

    Returns
    -------
    (start, stop) frame indices, or None.
    """
    N = len(t)
    if N < 3:
        return None
    lag = max(1, int(round(0.1 / np.median(np.diff(t)))))
    present = np.isfinite(points).all((-1, -2))
    v = np.full(N, np.inf)
    if N > lag:
        d = np.linalg.norm(points[lag:] - points[:-lag], axis=-1).max(-1) / (t[lag:] - t[:-lag])
        v[lag:] = d
        v[:lag] = d[0]
    still = present & (v < speed)
    runs = np.flatnonzero(np.diff(np.concatenate([[0], still.astype(int), [0]])))
    for a, b in zip(runs[::2], runs[1::2]):
        if t[b - 1] - t[a] >= min_duration:
            return int(a), int(b)
    return None


def body_frame(rest_points: np.ndarray):
    """Body (paddle) frame of a rigid marker set from its rest pose.

    Origin at the markers' centroid; axes = principal axes of the marker set (x the largest spread,
    z the smallest — the face normal for markers on a blade), signs chosen so that at rest z points
    up (+z of the capture frame) and x towards +x of the capture frame; right-handed.

    Parameters
    ----------
    rest_points : ndarray, shape (M, 3)
        Mean rest positions (m), capture frame.

    Returns
    -------
    markers : ndarray, shape (M, 3)
        Marker positions in the body frame (m).
    R : ndarray, shape (3, 3)
        Body → capture rotation at rest; ``c`` : ndarray (3,) the origin (centroid).
    c : ndarray, shape (3,)
    """
    c = rest_points.mean(0)
    X = rest_points - c
    _, _, Vt = np.linalg.svd(X)
    x, y, z = Vt[0], Vt[1], Vt[2]
    if z[2] < 0:
        z = -z
    if x[0] < 0:
        x = -x
    y = np.cross(z, x)
    R = np.column_stack([x, y, z])
    return X @ R, R, c


def import_c3d(path: str | Path, markers, rate: float | None = None, rest_speed: float = 0.01):
    """A v1 recording (in memory) with markers3d.csv from named markers of a C3D file.

    Parameters
    ----------
    path : str or Path
        The C3D file.
    markers : sequence of str
        Labels of the rigid body's markers (at least 3), in the order they get indices 0, 1, ...
    rate : float, optional
        Point rate (Hz) overriding the file's.
    rest_speed : float
        Marker speed (m/s) below which the body counts as at rest (for the geometry).

    Returns
    -------
    Recording
        ``markers3d`` stream (rows only where a marker is present), ``paddle.markers`` estimated in
        the body frame of :func:`body_frame`, ``optical.rate_hz`` = the point rate, no cameras.

    Raises
    ------
    InputError
        Bad file (see :func:`read_c3d`), unknown or ambiguous labels, fewer than 3 markers, no rest
        period with all markers visible, degenerate marker geometry.
    """

    path = Path(path)
    names = [m.strip() for m in markers if m.strip()]
    if len(names) < 3:
        raise InputError(f"need at least 3 marker names for a rigid body, got {len(names)}", field="--markers")
    data = read_c3d(path, rate)
    idx = data.select(names, source=path)
    P = data.points[:, idx]                                    # (N, M, 3)
    win = rest_window(P, data.t, rest_speed)
    if win is None:
        raise InputError(f"no rest period (≥ 0.3 s, all {len(names)} markers visible, slower than {rest_speed} m/s) "
                         "to estimate the marker geometry from", file=path)
    rest = np.nanmean(P[win[0]:win[1]], axis=0)
    model, _, _ = body_frame(rest)
    Paddle(model).check_geometry(path)
    f, m = np.nonzero(np.isfinite(P).all(-1))
    frame = pd.DataFrame({"t": data.t[f], "marker": m.astype(int), "x": P[f, m, 0], "y": P[f, m, 1], "z": P[f, m, 2]})
    session = {
        "format": "strokelab-recording", "version": 1, "gravity": [0.0, 0.0, -9.81],
        "description": f"imported from {path.name} (C3D) by strokelab import-c3d",
        "paddle": {"markers": model.tolist()},
        "optical": {"rate_hz": data.rate_hz},
        "files": {"markers3d": "markers3d.csv"},
        "c3d": {"file": path.name, "markers": names, "labels": [data.labels[i] for i in idx],
                "rest_s": [float(data.t[win[0]]), float(data.t[win[1] - 1])],
                "world_frame": "capture (C3D lab) frame, metres", **data.info},
    }
    rig = Rig.from_session(session)
    return Recording(session=session, rig=rig, streams={"markers3d": frame})
