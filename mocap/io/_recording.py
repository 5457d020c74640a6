"""Capture recordings, format v1 (see docs/recording-format.md).

A :class:`Recording` is the session metadata plus one pandas DataFrame per stream. Reading
validates everything (bad input raises :class:`mocap.base.InputError` naming file, row, field);
writing is atomic (a temporary folder, then a rename). A recording is never modified in place.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from ..base import atomic_dir
from ._rig import Rig, layout_warning

STREAM_COLUMNS = {
    "imu": ["t", "gx", "gy", "gz", "ax", "ay", "az"],
    "markers": ["t", "camera", "u", "v"],
    "markers3d": ["t", "marker", "x", "y", "z"],
    "poses": ["t", "px", "py", "pz", "qw", "qx", "qy", "qz"],
    "truth": ["t", "px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz"],
    "strokes": ["stroke", "t_start", "t_end"],
    "ball": ["t"],
    "ball2d": ["t"],
}
"""Required columns of each stream role, in order (the ball stream's two forms: :mod:`mocap.io._ball`)."""

OPTICAL_ROLES = ("markers", "markers3d", "poses")
"""The optical stream roles (2-D marker pixels, 3-D marker positions, paddle poses)."""


def roles_except(*keep: str) -> tuple:
    """The stream roles of :data:`STREAM_COLUMNS` other than ``keep``: ``skip`` for
    :meth:`Recording.load` of a command that uses only the ``keep`` streams (e.g. ``roles_except()``
    for one that reads the raw frames alone)."""
    unknown = [r for r in keep if r not in STREAM_COLUMNS]
    if unknown:
        raise ValueError(f"unknown stream role {unknown[0]!r}")
    return tuple(r for r in STREAM_COLUMNS if r not in keep)


DEFAULT_FILES = {"imu": "imu.csv", "markers": "markers.csv", "markers3d": "markers3d.csv",
                 "poses": "poses.csv", "truth": "truth.csv", "strokes": "truth_strokes.csv", "ball": "ball.csv",
                 "ball2d": "ball2d.csv"}
"""File name each role gets when strokelab writes a recording."""


@dataclass
class Recording:
    """A v1 capture recording in memory.

    Attributes
    ----------
    session : dict
        The session.json content (unknown keys kept as they were).
    rig : Rig
        Paddle, IMU and cameras parsed from ``session``.
    streams : dict of str → DataFrame
        One DataFrame per present role (``imu``, ``markers``, ``markers3d``, ``poses``,
        ``truth``, ``strokes``, ``ball``, ``ball2d``) with the v1 columns; times in s, SI units.
    frames : dict of str → DataFrame
        For each camera with raw frames, its ``frames/<camera>/times.csv`` (``index, t``).
    path : Path or None
        The folder the recording was read from (frame images are read from there lazily).
    """

    session: dict
    rig: Rig
    streams: dict = field(default_factory=dict)
    frames: dict = field(default_factory=dict)
    path: Path | None = None

    def __getattr__(self, name):
        # Convenience: rec.imu, rec.markers, ... → the stream DataFrame or None.
        if name in STREAM_COLUMNS:
            return self.__dict__.get("streams", {}).get(name)
        raise AttributeError(name)

    @property
    def optical_kind(self) -> str | None:
        """Which optical stream is present: ``markers``, ``markers3d``, ``poses`` or None."""
        for role in OPTICAL_ROLES:
            if role in self.streams:
                return role
        return None

    def frame_path(self, camera: str, index: int) -> Path:
        """Path of raw frame ``index`` of ``camera`` (8-bit grayscale PNG)."""
        if self.path is None:
            raise ValueError("recording has no folder to read frames from")
        return self.path / "frames" / camera / f"{int(index):06d}.png"

    def read_frame(self, camera: str, index: int) -> np.ndarray:
        """Raw frame ``index`` of ``camera``, shape (height, width), uint8; InputError if bad."""
        from ._reader import read_frame          # the reader imports this module
        return read_frame(self, camera, index)

    def summary(self, gap_periods: float = 3.0) -> dict:
        """Measured rates, gaps and blob counts of every stream (see :func:`summarize`)."""
        return summarize(self, gap_periods)

    @classmethod
    def load(cls, path: str | Path, skip=()) -> "Recording":
        """Read and validate a v1 recording folder; raises InputError on bad input. ``skip``: stream
        roles not to read (:func:`~mocap.io.read_recording`)."""
        from ._reader import read_recording      # the reader imports this module
        return read_recording(path, skip)

    def with_streams(self, roles) -> "Recording":
        """This recording with the streams ``roles`` that its ``session.json`` names read from ``path``
        too (those skipped when it was read, e.g. truth.csv, read only by the stage that uses them);
        roles it already holds are kept as they are. ``streams`` stays in :data:`STREAM_COLUMNS` order.
        Raises InputError on bad input, as :meth:`load`."""
        wanted = [r for r in roles if r not in self.streams]
        if not wanted or self.path is None:
            return self
        from ._reader import read_recording      # the reader imports this module
        more = read_recording(self.path, skip=roles_except(*wanted)).streams
        streams = {r: self.streams.get(r, more.get(r)) for r in STREAM_COLUMNS if r in self.streams or r in more}
        return replace(self, streams=streams)

    def save(self, path: str | Path, overwrite: bool = False,
             extra: Callable[[Path], None] | None = None) -> Path:
        """Write this recording to folder ``path`` atomically.

        Parameters
        ----------
        path : str or Path
            Target folder; must not exist unless ``overwrite``.
        overwrite : bool
            Replace an existing folder.
        extra : callable, optional
            Called with the temporary folder before the rename, to add content (e.g. frames/).
        """
        path = Path(path)
        session = dict(self.session)
        files = {role: DEFAULT_FILES[role] for role in STREAM_COLUMNS if role in self.streams}
        session["files"] = files
        with atomic_dir(path, overwrite=overwrite) as tmp:
            for role, name in files.items():
                frame = self.streams[role]
                frame.to_csv(tmp / name, index=False, float_format="%.9g", lineterminator="\n")
            if extra is not None:
                extra(tmp)
            (tmp / "session.json").write_text(json.dumps(session, indent=2) + "\n", encoding="utf-8")
        return path


def _rate_stats(t: np.ndarray, nominal_hz: float | None, gap_periods: float) -> dict:
    """Rates measured from sample times ``t`` (s, shape (N,)) against a nominal rate (Hz)."""
    out = {"samples": int(len(t)), "nominal_hz": nominal_hz, "rate_hz": None, "mean_rate_hz": None,
           "gaps": 0, "longest_gap_s": 0.0, "t_start": None, "t_end": None}
    if len(t) == 0:
        return out
    out["t_start"], out["t_end"] = float(t[0]), float(t[-1])
    if len(t) < 2:
        return out
    dt = np.diff(t)
    median = float(np.median(dt))
    out["rate_hz"] = 1.0 / median if median > 0 else None
    span = float(t[-1] - t[0])
    out["mean_rate_hz"] = (len(t) - 1) / span if span > 0 else None
    period = 1.0 / nominal_hz if nominal_hz else median
    gaps = dt > gap_periods * period
    out["gaps"] = int(gaps.sum())
    out["longest_gap_s"] = float(dt.max()) if out["gaps"] else 0.0
    return out


def _blob_stats(rec: Recording, gap_periods: float, role: str = "markers") -> dict:
    """Per camera of a pixel stream (markers.csv, ball2d.csv): frame rate and gaps, detections per frame."""
    markers = rec.streams[role]
    camera = markers["camera"]
    if not isinstance(camera.dtype, pd.CategoricalDtype):  # an in-memory recording
        camera = camera.astype("category")
    codes = camera.cat.codes.to_numpy()
    t = markers["t"].to_numpy(dtype=float)
    seen = ~np.isnan(markers["u"].to_numpy(dtype=float))
    out = {}
    for k, name in enumerate(camera.cat.categories):
        rows = codes == k
        tk = t[rows]
        new = np.concatenate([[True], np.diff(tk) > 0])
        frame_id = np.cumsum(new) - 1
        blobs = np.bincount(frame_id, weights=seen[rows]).astype(int) if len(tk) else np.zeros(0, int)
        camera = rec.rig.camera(str(name))
        stats = _rate_stats(tk[new], camera.rate_hz, gap_periods)
        hist = np.bincount(np.minimum(blobs, 4), minlength=5)
        stats.update(frames=int(len(blobs)), blobs=int(blobs.sum()),
                     blobs_per_frame=float(blobs.mean()) if len(blobs) else 0.0,
                     blob_histogram={("4+" if i == 4 else str(i)): int(c) for i, c in enumerate(hist)})
        out[str(name)] = stats
    return out


def summarize(rec: Recording, gap_periods: float = 3.0) -> dict:
    """Summary of a recording: duration, measured vs nominal rates, gaps, blobs per frame.

    Parameters
    ----------
    rec : Recording
    gap_periods : float
        An interval longer than this many nominal sample periods counts as a gap.

    Returns
    -------
    dict
        ``path``, ``t_start``, ``t_end``, ``duration_s`` (s, over all time streams);
        ``streams``: role → ``file``, ``rows`` and the rate statistics (``rate_hz`` from the
        median interval, ``mean_rate_hz``, ``nominal_hz``, ``gaps``, ``longest_gap_s``);
        ``cameras``: for markers.csv, camera → frame statistics with ``frames``,
        ``blobs_per_frame`` and ``blob_histogram`` (frames with 0, 1, 2, 3, 4+ blobs); the same
        per camera of ball2d.csv in its stream entry's ``cameras`` (detections per frame);
        ``frames``: camera → number of raw frames; ``strokes``: number of labelled strokes or
        None; ``ignored_files``: roles in ``files`` that v1 does not define; ``warnings``: list of
        one-line warnings (a marker layout ambiguous by distance alone, :func:`layout_warning`, for
        unlabelled blobs: markers.csv or frames/; an optical stream far shorter than the IMU's; a
        misspelt session.json key or an unlisted stream file, :func:`~mocap.io._hints.folder_warnings`;
        times too far from 0 for the outputs' digits, :func:`~mocap.io._hints.clock_warning`).
    """
    files = rec.session.get("files", {}) if isinstance(rec.session.get("files"), dict) else {}
    nominal = {"imu": rec.rig.imu.rate_hz if "imu" in rec.streams else None,
               "markers3d": rec.session.get("optical", {}).get("rate_hz") if isinstance(
                   rec.session.get("optical"), dict) else None}
    nominal["poses"] = nominal["markers3d"]
    out = {"path": str(rec.path) if rec.path is not None else None, "streams": {}, "cameras": {},
           "frames": {c: int(len(f)) for c, f in rec.frames.items()},
           "strokes": int(len(rec.streams["strokes"])) if "strokes" in rec.streams else None,
           "ignored_files": {r: n for r, n in files.items() if r not in STREAM_COLUMNS}}
    # only unlabelled blobs (markers.csv, frames/) are labelled by distances; markers3d.csv names its markers
    unlabelled = "markers" in rec.streams or bool(rec.frames)
    out["warnings"] = [w for w in [layout_warning(rec.rig.paddle.markers) if unlabelled else None] if w]
    starts, ends = [], []
    for role, frame in rec.streams.items():
        entry = {"file": files.get(role, DEFAULT_FILES[role]), "rows": int(len(frame))}
        if role == "strokes":
            entry["mean_duration_s"] = float((frame["t_end"] - frame["t_start"]).mean()) if len(frame) else None
        elif role in ("markers", "ball2d"):
            cams = _blob_stats(rec, gap_periods, role)
            if role == "markers":
                out["cameras"] = cams
            else:
                entry["cameras"] = cams
            for cam in cams.values():
                if cam["t_start"] is not None:
                    starts.append(cam["t_start"])
                    ends.append(cam["t_end"])
        else:
            t = frame["t"].to_numpy()
            if role == "markers3d":
                t = t[np.concatenate([[True], np.diff(t) > 0])] if len(t) else t
            entry.update(_rate_stats(t, nominal.get(role), gap_periods))
            if entry["t_start"] is not None:
                starts.append(entry["t_start"])
                ends.append(entry["t_end"])
        out["streams"][role] = entry
    out["t_start"] = min(starts) if starts else None
    out["t_end"] = max(ends) if ends else None
    out["duration_s"] = out["t_end"] - out["t_start"] if starts else 0.0
    out["warnings"] += _coverage_warnings(out)
    from ._hints import clock_warning, folder_warnings          # it imports this module
    out["warnings"] += folder_warnings(rec.session, rec.path) + [w for w in [clock_warning(out)] if w]
    return out


COVERAGE_WARN_S = 5.0
"""An optical stream that starts or ends this much (s) away from the IMU's is warned about: the fused
trajectory there is the IMU's dead reckoning (a cut-short file, a tracker stopped early)."""


def _coverage_warnings(out: dict) -> list:
    """Warnings of :func:`summarize` for an optical stream that starts or ends far from the IMU's."""
    imu = out["streams"].get("imu")
    optical = next((r for r in OPTICAL_ROLES if r in out["streams"]), None)
    if imu is None or optical is None or imu["t_start"] is None:
        return []
    spans = list(out["cameras"].values()) if optical == "markers" else [out["streams"][optical]]
    spans = [s for s in spans if s["t_start"] is not None]
    if not spans:
        return []
    o_start, o_end = min(s["t_start"] for s in spans), max(s["t_end"] for s in spans)
    name, imu_name = out["streams"][optical]["file"], imu["file"]
    warnings = []
    if o_start - imu["t_start"] > COVERAGE_WARN_S:
        warnings.append(f"{name} starts {o_start - imu['t_start']:.1f} s after {imu_name} (t = {o_start:.1f} s "
                        f"against {imu['t_start']:.1f} s): before it the trajectory rests on the IMU alone")
    if imu["t_end"] - o_end > COVERAGE_WARN_S:
        warnings.append(f"{name} ends {imu['t_end'] - o_end:.1f} s before {imu_name} (t = {o_end:.1f} s against "
                        f"{imu['t_end']:.1f} s; cut short?): after it the trajectory rests on the IMU alone")
    return warnings


def format_summary(summary: dict) -> str:
    """The summary of :func:`summarize` as a few readable lines."""
    def rate(s):
        if s.get("rate_hz") is None:
            return "rate n/a"
        text = f"{s['rate_hz']:.4g} Hz (mean {s['mean_rate_hz']:.4g} Hz"
        text += f", nominal {s['nominal_hz']:.4g} Hz)" if s.get("nominal_hz") else ", no nominal rate)"
        return text

    def gaps(s):
        if not s["gaps"]:
            return "no gaps"
        return f"{s['gaps']} gap{'s' if s['gaps'] > 1 else ''} (longest {s['longest_gap_s']:.3g} s)"

    lines = [f"recording {summary['path']}: valid (format v1)" if summary["path"] is not None
             else "recording (in memory, not validated)"]
    if summary["t_start"] is not None:
        lines.append(f"duration {summary['duration_s']:.3f} s (t = {summary['t_start']:.3f} … {summary['t_end']:.3f} s)")
    lines.append("streams:")
    for role, s in summary["streams"].items():
        head = f"  {role:<10} {s['file']:<18} {s['rows']:>9} rows"
        if role == "strokes":
            mean = s.get("mean_duration_s")
            lines.append(head + (f", mean duration {mean:.3g} s" if mean is not None else ""))
        elif role in ("markers", "ball2d"):
            cams = summary["cameras"] if role == "markers" else s["cameras"]
            lines.append(head + f", {len(cams)} cameras")
            for name, c in cams.items():
                hist = ", ".join(f"{k}: {v}" for k, v in c["blob_histogram"].items())
                lines.append(f"    {name:<8} {c['frames']:>8} frames, {rate(c)}, {gaps(c)}; "
                             f"{c['blobs_per_frame']:.2f} {'blobs' if role == 'markers' else 'balls'}/frame "
                             f"(frames with {hist})")
        else:
            lines.append(head + f", {rate(s)}, {gaps(s)}")
    for name, n in summary["frames"].items():
        lines.append(f"  frames/{name}/ {n} images")
    lines.append("truth: " + ("yes" if "truth" in summary["streams"] else "no") + "; strokes: "
                 + (f"{summary['strokes']} labelled" if summary["strokes"] is not None else "none"))
    if summary["ignored_files"]:
        lines.append("ignored (not v1 roles): " + ", ".join(f"{r}={n}" for r, n in summary["ignored_files"].items()))
    lines.extend(f"warning: {w}" for w in summary.get("warnings", []))
    return "\n".join(lines)


def load_recording(path: str | Path) -> Recording:
    """Read and validate a v1 recording folder (alias of :meth:`Recording.load`)."""
    return Recording.load(path)
