"""Equal-length stroke records: the object that leaves segment and enters patterns.

Euler convention for the records of Eq. 11 (stated once): extrinsic rotations about the world
axes x, y, z in that order, ``R = Rz(ψ) · Ry(θ) · Rx(φ)`` (scipy ``"xyz"``, lower case), angles in
rad, unwrapped along each stroke so they are continuous.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mocap.atomic import atomic_path
from mocap.errors import InputError

EULER_SEQ = "xyz"
"""scipy Euler sequence of the records (extrinsic x, then y, then z)."""

SEGMENT_COLUMNS = ["stroke", "t_start", "t_end", "duration", "peak_speed", "hit_time"]
"""Columns of segments.csv (times in s, speed in m/s)."""


@dataclass
class StrokeSet:
    """k strokes, each resampled to n points by normalised time.

    Attributes
    ----------
    records : ndarray, shape (k, n, 6)
        ``[px, py, pz, φ, θ, ψ]``: paddle position (m, world frame) and Euler angles (rad,
        :data:`EULER_SEQ`, unwrapped) — the rows of Eq. 11.
    quaternions : ndarray, shape (k, n, 4)
        The same orientations as ``[w, x, y, z]`` (paddle → world), sign-continuous.
    times : ndarray, shape (k, n)
        Absolute sample times (s) on the recording's clock.
    velocities : ndarray, shape (k, n, 3)
        Paddle-origin velocity (m/s, world frame).
    angular_velocities : ndarray, shape (k, n, 3)
        Angular velocity (rad/s, world frame).
    hit_times : ndarray, shape (k,)
        Time of peak speed of each stroke (s).
    segment_ids : ndarray of int, shape (k,)
        The ``stroke`` id in segments.csv each record comes from.
    """

    records: np.ndarray
    quaternions: np.ndarray
    times: np.ndarray
    velocities: np.ndarray
    angular_velocities: np.ndarray
    hit_times: np.ndarray
    segment_ids: np.ndarray

    def __post_init__(self):
        self.records = np.asarray(self.records, dtype=float)
        if self.records.ndim != 3 or self.records.shape[2] != 6:
            raise ValueError(f"records must have shape (k, n, 6), got {self.records.shape}")
        k, n, _ = self.records.shape
        shapes = {"quaternions": (k, n, 4), "times": (k, n), "velocities": (k, n, 3),
                  "angular_velocities": (k, n, 3), "hit_times": (k,), "segment_ids": (k,)}
        for name, shape in shapes.items():
            value = np.asarray(getattr(self, name), dtype=int if name == "segment_ids" else float)
            if value.shape != shape:
                raise ValueError(f"StrokeSet.{name} must have shape {shape}, got {value.shape}")
            setattr(self, name, value)

    def __len__(self) -> int:
        return self.records.shape[0]

    @property
    def n_points(self) -> int:
        return self.records.shape[1]

    def select(self, index) -> "StrokeSet":
        """The strokes at ``index`` (boolean mask (k,) or integer indices), as a new StrokeSet."""
        return StrokeSet(self.records[index], self.quaternions[index], self.times[index], self.velocities[index],
                         self.angular_velocities[index], self.hit_times[index], self.segment_ids[index])

    @property
    def durations(self) -> np.ndarray:
        """Duration of each stroke (s), shape (k,)."""
        return self.times[:, -1] - self.times[:, 0]

    def save(self, path: str | Path) -> Path:
        """Write ``strokes.npz`` atomically."""
        path = Path(path)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, version=1, euler_seq=EULER_SEQ, records=self.records,
                                    quaternions=self.quaternions, times=self.times,
                                    velocities=self.velocities, angular_velocities=self.angular_velocities,
                                    hit_times=self.hit_times, segment_ids=self.segment_ids)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "StrokeSet":
        """Read ``strokes.npz``; raises InputError on a missing or malformed file."""
        path = Path(path)
        if not path.is_file():
            raise InputError("file not found", file=path)
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except Exception as exc:  # noqa: BLE001 - any unreadable archive is bad input
            raise InputError(f"not a readable .npz archive ({exc})", file=path) from None
        names = ["records", "quaternions", "times", "velocities", "angular_velocities", "hit_times", "segment_ids"]
        for name in names:
            if name not in data:
                raise InputError("missing array", file=path, field=name)
            if data[name].dtype.kind not in "fiu":
                raise InputError("not numeric", file=path, field=name)
            if not np.isfinite(data[name]).all():
                raise InputError("contains NaN or inf", file=path, field=name)
        try:
            return cls(**{name: data[name] for name in names})
        except ValueError as exc:
            raise InputError(str(exc), file=path) from None
