"""The paddle trajectory: the object that leaves mocap and enters segment.

All vectors are in the world (table) frame: position of the paddle origin (m), orientation as
``[w, x, y, z]`` quaternions rotating paddle → world, velocity of the paddle origin (m/s) and
angular velocity (rad/s).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from . import rotations as quat
from ._csv_writer import write_numeric_csv
from ._errors import InputError

COLUMNS = ["t", "px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz"]
"""The v1 output (and truth.csv) columns, in order."""


@dataclass
class Trajectory:
    """A sampled paddle state.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sample times (s), strictly increasing.
    p : ndarray, shape (N, 3)
        Paddle-origin position, world frame (m).
    q : ndarray, shape (N, 4)
        Orientation ``[w, x, y, z]``, paddle → world, unit norm.
    v : ndarray, shape (N, 3)
        Paddle-origin velocity, world frame (m/s).
    w : ndarray, shape (N, 3)
        Angular velocity, world frame (rad/s).
    """

    t: np.ndarray
    p: np.ndarray
    q: np.ndarray
    v: np.ndarray
    w: np.ndarray

    def __post_init__(self):
        self.t = np.asarray(self.t, dtype=float).reshape(-1)
        n = len(self.t)
        for name, width in (("p", 3), ("q", 4), ("v", 3), ("w", 3)):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != (n, width):
                raise ValueError(f"Trajectory.{name} must have shape ({n}, {width}), got {value.shape}")
            setattr(self, name, value)

    def __len__(self) -> int:
        return len(self.t)

    @property
    def speed(self) -> np.ndarray:
        """Paddle-origin speed |v| (m/s), shape (N,)."""
        return np.linalg.norm(self.v, axis=1)

    @property
    def duration(self) -> float:
        """Time span (s)."""
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    def slice(self, start: int, stop: int) -> "Trajectory":
        """Samples ``start:stop`` as a new Trajectory."""
        return Trajectory(self.t[start:stop], self.p[start:stop], self.q[start:stop],
                          self.v[start:stop], self.w[start:stop])

    def between(self, t0: float, t1: float) -> "Trajectory":
        """Samples with ``t0 <= t <= t1``."""
        i0, i1 = np.searchsorted(self.t, [t0, t1], side="left")
        i1 = np.searchsorted(self.t, t1, side="right")
        return self.slice(int(i0), int(i1))

    def interpolate(self, t: np.ndarray, block: int = 1 << 16) -> "Trajectory":
        """Resample at times ``t`` (s): linear for vectors, slerp for orientation.

        Times outside the span are clamped to the end samples. Computed ``block`` query times at a
        time from the samples around them only, into the output arrays (same values as all at once;
        a long trajectory is not copied for the interpolation).
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        return Trajectory(t, *self._resampled(t, ("p", "q", "v", "w"), block))

    def poses_at(self, t: np.ndarray, block: int = 1 << 16) -> tuple:
        """Positions (K, 3) m and quaternions (K, 4) (world frame) at times ``t`` (K,) s:
        :meth:`interpolate`'s values without the velocities."""
        return self._resampled(np.asarray(t, dtype=float).reshape(-1), ("p", "q"), block)

    def _resampled(self, t, fields, block) -> list:
        """The ``fields`` (names among p, q, v, w) at the times ``t`` (K,) as :meth:`interpolate`
        computes them, one (K, k) array each."""
        tc = np.clip(t, self.t[0], self.t[-1])
        out = [np.empty((len(t), getattr(self, f).shape[1])) for f in fields]
        for i in range(0, len(t), block):
            part = tc[i:i + block]
            # the samples around these times, the intervals chosen as Slerp chooses them (a time at a
            # sample ends the interval before it)
            lo = max(int(np.searchsorted(self.t, part.min())) - 1, 0)
            hi = min(max(int(np.searchsorted(self.t, part.max())) + 1, lo + 2), len(self.t))
            src = self.slice(max(min(lo, hi - 2), 0), hi)
            for o, f in zip(out, fields):
                if f != "q":
                    a = getattr(src, f)
                    o[i:i + block] = np.stack([np.interp(part, src.t, a[:, k]) for k in range(a.shape[1])], axis=1)
                elif len(src) == 1:
                    o[i:i + block] = np.repeat(src.q, len(part), axis=0)
                else:
                    o[i:i + block] = quat.slerp(src.t, src.q, part)   # scipy's Slerp, compiled
        return out

    @classmethod
    def from_poses(cls, t: np.ndarray, p: np.ndarray, q: np.ndarray) -> "Trajectory":
        """Trajectory from sampled poses: times ``t`` (N,), positions ``p`` (N, 3) and quaternions
        ``q`` (N, 4) (made continuous); velocity by ``np.gradient``, angular velocity (world frame)
        by forward differences of the rotation, the last repeated."""
        q = quat.make_continuous(q)
        v = np.gradient(p, t, axis=0)
        dq = quat.log(quat.multiply(q[1:], quat.conjugate(q[:-1]))) / np.diff(t)[:, None]
        w = np.vstack([dq, dq[-1:]])
        return cls(t, p, q, v, w)

    def to_frame(self) -> pd.DataFrame:
        """The v1 columns ``t,px,py,pz,qw,qx,qy,qz,vx,vy,vz,wx,wy,wz`` as a DataFrame."""
        data = np.column_stack([self.t, self.p, self.q, self.v, self.w])
        return pd.DataFrame(data, columns=COLUMNS)

    @classmethod
    def from_frame(cls, frame: pd.DataFrame, source: str | Path | None = None) -> "Trajectory":
        """Build from a DataFrame with the v1 columns; raises InputError naming ``source``."""
        missing = [c for c in COLUMNS if c not in frame.columns]
        if missing:
            raise InputError("missing column", file=source, field=missing[0])
        values = frame[COLUMNS].to_numpy(dtype=float)
        bad = ~np.isfinite(values)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise InputError("not a finite number", file=source, row=int(row) + 1, field=COLUMNS[col])
        t = values[:, 0]
        if len(t) > 1:
            step = np.diff(t)
            if (step <= 0).any():
                row = int(np.argmax(step <= 0)) + 2
                raise InputError("times must strictly increase", file=source, row=row, field="t")
        q = values[:, 4:8]
        norm = np.linalg.norm(q, axis=1)
        if len(norm) and (np.abs(norm - 1.0) > 1e-3).any():
            row = int(np.argmax(np.abs(norm - 1.0) > 1e-3)) + 1
            raise InputError("quaternion is not of unit norm", file=source, row=row, field="qw")
        return cls(t, values[:, 1:4], q / norm[:, None], values[:, 8:11], values[:, 11:14])

    def to_csv(self, path: str | Path) -> Path:
        """Write the v1 CSV atomically, block by block (:func:`mocap.base.write_numeric_csv`; no copy
        of the whole trajectory; ``%.9g`` values)."""
        return write_numeric_csv(path, COLUMNS, [self.t, self.p, self.q, self.v, self.w])

    @classmethod
    def read_csv(cls, path: str | Path) -> "Trajectory":
        """Read a v1 trajectory / truth CSV; raises InputError on bad content."""
        path = Path(path)
        if not path.is_file():
            raise InputError("file not found", file=path)
        try:
            frame = pd.read_csv(path)
        except (ValueError, pd.errors.ParserError) as exc:
            raise InputError(f"not a readable CSV ({exc})", file=path) from None
        for c in COLUMNS:
            if c in frame.columns and not pd.api.types.is_numeric_dtype(frame[c]):
                bad = pd.to_numeric(frame[c], errors="coerce").isna() & frame[c].notna()
                row = int(np.argmax(bad.to_numpy())) + 1
                raise InputError("not a number", file=path, row=row, field=c)
        return cls.from_frame(frame, source=path)
