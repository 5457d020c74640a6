"""Capture recordings, format v1 (see docs/recording-format.md).

A :class:`Recording` is the session metadata plus one pandas DataFrame per stream. Reading
validates everything (bad input raises :class:`mocap.errors.InputError` naming file, row, field);
writing is atomic (a temporary folder, then a rename). A recording is never modified in place.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from .atomic import atomic_dir
from .rig import Rig

STREAM_COLUMNS = {
    "imu": ["t", "gx", "gy", "gz", "ax", "ay", "az"],
    "markers": ["t", "camera", "u", "v"],
    "markers3d": ["t", "marker", "x", "y", "z"],
    "poses": ["t", "px", "py", "pz", "qw", "qx", "qy", "qz"],
    "truth": ["t", "px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz"],
    "strokes": ["stroke", "t_start", "t_end"],
}
"""Required columns of each stream role, in order."""

DEFAULT_FILES = {"imu": "imu.csv", "markers": "markers.csv", "markers3d": "markers3d.csv",
                 "poses": "poses.csv", "truth": "truth.csv", "strokes": "truth_strokes.csv"}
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
        ``truth``, ``strokes``) with the v1 columns; times in s, SI units.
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
        for role in ("markers", "markers3d", "poses"):
            if role in self.streams:
                return role
        return None

    def frame_path(self, camera: str, index: int) -> Path:
        """Path of raw frame ``index`` of ``camera`` (8-bit grayscale PNG)."""
        if self.path is None:
            raise ValueError("recording has no folder to read frames from")
        return self.path / "frames" / camera / f"{int(index):06d}.png"

    @classmethod
    def load(cls, path: str | Path) -> "Recording":
        """Read and validate a v1 recording folder; raises InputError on bad input."""
        from ._recording_reader import read_recording
        return read_recording(path)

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


def load_recording(path: str | Path) -> Recording:
    """Read and validate a v1 recording folder (alias of :meth:`Recording.load`)."""
    return Recording.load(path)
