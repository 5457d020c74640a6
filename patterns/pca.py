"""Hit-aligned stroke matrix and StrokePCA (the k × 6n matrix of Eq. 11, scikit-learn PCA).

Alignment: stroke ``i`` (start ``t0_i``, hit ``th_i``, end ``t1_i``) is resampled on a common
*phase grid* of ``n`` points whose index ``h`` is the hit for every stroke: ``h`` points spaced
uniformly in ``[t0_i, th_i]`` and ``n - 1 - h`` in ``[th_i, t1_i]``, ``h = round(mean hit fraction ·
(n - 1))``. Positions are interpolated with a cubic Hermite spline through the recorded positions
and velocities, orientations with a cubic spline of rotation vectors.

The six features per point are ``[px, py, pz, rx, ry, rz]``: the paddle-origin position (m, world
frame) and the rotation vector (rad, world frame) of the orientation relative to the set's
reference ``q_ref`` (the mean hitting orientation), ``q = exp(r) ⊗ q_ref``. The paper's records use
Euler angles; rotation vectors carry the same information without the Euler singularity at
θ = ±90° and without angle wrapping. For the PCA the rotation columns are multiplied by
``angle_scale`` (m/rad, default 0.1: a 1° error of the paddle weighs like 1.7 mm of position),
so both parts weigh comparably; every array this module returns is in unscaled units.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline
from scipy.spatial.transform import Slerp
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.decomposition import PCA
from sklearn.utils.validation import check_is_fitted

from mocap.base import rotations as quat
from mocap.base import InputError
from segment.strokes import StrokeSet

from .pattern import from_rotvec, left_jacobian, to_rotvec

ANGLE_SCALE = 0.1
"""Default weight of rotation-vector features in the PCA (m per rad)."""


@dataclass
class AlignedStrokes:
    """Strokes on the common hit-aligned phase grid.

    Attributes
    ----------
    features : ndarray, shape (k, n, 6)
        ``[p (m), r (rad)]`` per point, world frame, ``r`` relative to ``q_ref``.
    rates, accelerations : ndarray, shape (k, n, 6)
        First and second time derivatives of the features (m/s, rad/s; m/s², rad/s²), from cubic
        splines of the recorded velocities and of the rotation-vector rates ``J_l(r)⁻¹ ω``.
    times : ndarray, shape (k, n)
        Absolute sample times (s) of each stroke's grid points.
    hit_index : int
        Grid index of the hit (the same for all strokes).
    q_ref : ndarray, shape (4,)
        Reference orientation (mean hitting orientation), ``[w, x, y, z]``.
    pre_durations, post_durations : ndarray, shape (k,)
        Time from start to hit and from hit to end (s).
    """

    features: np.ndarray
    rates: np.ndarray
    accelerations: np.ndarray
    times: np.ndarray
    hit_index: int
    q_ref: np.ndarray
    pre_durations: np.ndarray
    post_durations: np.ndarray

    @property
    def positions(self) -> np.ndarray:
        """(k, n, 3) positions (m, world frame)."""
        return self.features[..., :3]

    @property
    def quaternions(self) -> np.ndarray:
        """(k, n, 4) orientations ``[w, x, y, z]``."""
        return from_rotvec(self.features[..., 3:], self.q_ref)

    @property
    def hit_positions(self) -> np.ndarray:
        """(k, 3) hitting positions (m, world frame)."""
        return self.features[:, self.hit_index, :3]


def check_strokes(strokes: StrokeSet, min_strokes: int = 2, source=None) -> None:
    """Raise InputError on a StrokeSet that cannot be learned from (NaN, too few, bad hit times)."""
    if not isinstance(strokes, StrokeSet):
        raise InputError(f"expected a StrokeSet, got {type(strokes).__name__} (strokes of unequal length "
                         "must be resampled to a common n first)", file=source)
    k, n = len(strokes), strokes.n_points
    if k < min_strokes:
        raise InputError(f"need at least {min_strokes} strokes, got {k}", file=source)
    if n < 4:
        raise InputError(f"need at least 4 points per stroke, got {n}", file=source)
    for name in ("records", "quaternions", "times", "velocities", "angular_velocities", "hit_times"):
        bad = ~np.isfinite(getattr(strokes, name))
        if bad.any():
            row = int(np.argwhere(bad)[0][0])
            raise InputError(f"NaN or inf in stroke {row} (segment id {strokes.segment_ids[row]})",
                             file=source, row=row + 1, field=name)
    dt = np.diff(strokes.times, axis=1)
    if (dt <= 0).any():
        row = int(np.argwhere(dt <= 0)[0][0])
        raise InputError(f"times of stroke {row} do not strictly increase", file=source, row=row + 1, field="times")
    inside = (strokes.hit_times > strokes.times[:, 0]) & (strokes.hit_times < strokes.times[:, -1])
    if not inside.all():
        row = int(np.flatnonzero(~inside)[0])
        raise InputError(f"hit time of stroke {row} is not inside the stroke", file=source, row=row + 1,
                         field="hit_times")


def mean_orientation(q: np.ndarray) -> np.ndarray:
    """Chordal mean of orientations (N, 4) → (4,) (scipy ``Rotation.mean``)."""
    return quat.from_scipy(quat.to_scipy(q).mean())


def align_strokes(strokes: StrokeSet, n_points: int | None = None, q_ref: np.ndarray | None = None,
                  hit_index: int | None = None) -> AlignedStrokes:
    """Resample strokes on the common hit-aligned phase grid (see module docstring).

    Parameters
    ----------
    strokes : StrokeSet
        k strokes of n samples.
    n_points : int, optional
        Grid size; default the StrokeSet's n.
    q_ref : ndarray, shape (4,), optional
        Reference orientation; default the mean hitting orientation.
    hit_index : int, optional
        Grid index of the hit; default from the mean hit fraction (pass it to align new strokes
        on the grid of a learned model).
    """
    check_strokes(strokes, min_strokes=1)
    k, n_in = len(strokes), strokes.n_points
    n = n_in if n_points is None else int(n_points)
    t = strokes.times
    t0, t1, th = t[:, 0], t[:, -1], strokes.hit_times
    if hit_index is None:
        frac = float(np.mean((th - t0) / (t1 - t0)))
        hit_index = int(np.clip(round(frac * (n - 1)), 1, n - 2))
    h = int(hit_index)
    u_pre = np.linspace(0.0, 1.0, h + 1)
    u_post = np.linspace(0.0, 1.0, n - h)[1:]
    grid = np.concatenate([t0[:, None] + (th - t0)[:, None] * u_pre[None, :],
                           th[:, None] + (t1 - th)[:, None] * u_post[None, :]], axis=1)
    q_all = np.stack([quat.make_continuous(q) for q in strokes.quaternions])
    if q_ref is None:
        hit_q = np.stack([_interp_quaternion(t[i], q_all[i], th[i]) for i in range(k)])
        q_ref = mean_orientation(hit_q)
    q_ref = quat.normalize(np.asarray(q_ref, dtype=float))
    feats, rates, accs = np.empty((k, n, 6)), np.empty((k, n, 6)), np.empty((k, n, 6))
    for i in range(k):  # k splines with different knots: one per stroke
        r = to_rotvec(q_all[i], q_ref)
        rdot = np.linalg.solve(left_jacobian(r), strokes.angular_velocities[i][..., None])[..., 0]
        y = np.concatenate([strokes.records[i, :, :3], r], axis=1)
        dy = np.concatenate([strokes.velocities[i], rdot], axis=1)
        feats[i] = CubicHermiteSpline(t[i], y, dy)(grid[i])
        ds = CubicSpline(t[i], dy)
        rates[i], accs[i] = ds(grid[i]), ds(grid[i], 1)
    return AlignedStrokes(feats, rates, accs, grid, h, q_ref, th - t0, t1 - th)


def _interp_quaternion(t: np.ndarray, q: np.ndarray, at: float) -> np.ndarray:
    """Orientation (4,) at time ``at`` (s) by slerp of orientations q (N, 4) at times t (N,)."""
    return quat.from_scipy(Slerp(t, quat.to_scipy(q))([at]))[0]


class StrokePCA(TransformerMixin, BaseEstimator):
    """PCA of the hit-aligned k × 6n stroke matrix (scikit-learn ``PCA``).

    A scikit-learn transformer: :meth:`fit` learns the modes, :meth:`transform` gives scores,
    :meth:`inverse_transform` the aligned features of scores; ``get_params`` / ``clone`` work.

    Parameters
    ----------
    n_components : int or float
        Number of modes, or (0 < x < 1) the fraction of variance to keep.
    angle_scale : float
        Weight of rotation-vector features (m/rad) in the PCA metric.

    Attributes
    ----------
    mean_ : ndarray, shape (n, 6)
        Mean stroke ``[p (m), r (rad)]``.
    components_ : ndarray, shape (m, n, 6)
        Modes in feature units (unit norm in the scaled metric).
    explained_variance_ : ndarray, shape (m,)
        Variance of the scores (m², scaled metric).
    explained_variance_ratio_ : ndarray, shape (m,)
        Fraction of the total variance per mode.
    scores_ : ndarray, shape (k, m)
        Scores of the training strokes (m, scaled metric).
    n_components_ : int
    aligned_ : AlignedStrokes
        The training strokes on the phase grid (only when fitted on a StrokeSet or AlignedStrokes).
    """

    def __init__(self, n_components: int | float = 0.999, angle_scale: float = ANGLE_SCALE):
        self.n_components = n_components
        self.angle_scale = angle_scale

    def _weights(self, n: int) -> np.ndarray:
        return np.tile([1.0, 1.0, 1.0, self.angle_scale, self.angle_scale, self.angle_scale], n)

    def _check_n_components(self, k: int) -> None:
        m = self.n_components
        if isinstance(m, (int, np.integer)) and not isinstance(m, bool):
            if m < 1 or m >= k:
                raise InputError(f"{k} strokes cannot give {m} modes: need more strokes than modes "
                                 f"(at least {m + 1}), or fewer modes")
        elif not (0.0 < float(m) < 1.0):
            raise InputError(f"n_components must be an int >= 1 or a fraction in (0, 1), got {m}")
        if k < 2:
            raise InputError(f"need at least 2 strokes for a PCA, got {k}")

    def fit(self, X, y=None) -> "StrokePCA":
        """Fit on aligned features ``X`` (k, n, 6) or an AlignedStrokes / StrokeSet (aligned first)."""
        if isinstance(X, StrokeSet):
            X = align_strokes(X)
        if isinstance(X, AlignedStrokes):
            self.aligned_ = X
            X = X.features
        X = np.asarray(X, dtype=float)
        if X.ndim != 3 or X.shape[2] != 6:
            raise InputError(f"stroke matrix must have shape (k, n, 6), got {X.shape}")
        if not np.isfinite(X).all():
            row = int(np.argwhere(~np.isfinite(X))[0][0])
            raise InputError(f"NaN or inf in stroke {row}", row=row + 1)
        k, n, _ = X.shape
        self._check_n_components(k)
        w = self._weights(n)
        pca = PCA(n_components=self.n_components, svd_solver="full").fit(X.reshape(k, -1) * w)
        keep = min(pca.n_components_, k - 1)
        self.n_components_ = int(keep)
        self.mean_ = (pca.mean_ / w).reshape(n, 6)
        self.components_ = (pca.components_[:keep] / w).reshape(keep, n, 6)
        self.explained_variance_ = pca.explained_variance_[:keep].copy()
        self.explained_variance_ratio_ = pca.explained_variance_ratio_[:keep].copy()
        self.scores_ = self.transform(X)
        return self

    def fit_transform(self, X, y=None) -> np.ndarray:
        """:meth:`fit`, then the training scores ``scores_`` (k, m) (X may be a StrokeSet)."""
        return self.fit(X).scores_

    def transform(self, X) -> np.ndarray:
        """Scores (..., m) of aligned features (..., n, 6)."""
        check_is_fitted(self)
        X = np.asarray(X, dtype=float)
        n = self.mean_.shape[0]
        w2 = self._weights(n) ** 2
        d = (X - self.mean_).reshape(X.shape[:-2] + (-1,))
        return (d * w2) @ self.components_.reshape(self.n_components_, -1).T

    def inverse_transform(self, X) -> np.ndarray:
        """Aligned features (..., n, 6) of scores X (..., m): ``mean + scores · modes``."""
        check_is_fitted(self)
        s = np.asarray(X, dtype=float)
        if s.shape[-1] != self.n_components_:
            raise ValueError(f"scores must have {self.n_components_} columns, got {s.shape[-1]}")
        flat = s @ self.components_.reshape(self.n_components_, -1)
        return self.mean_ + flat.reshape(s.shape[:-1] + self.mean_.shape)

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        return {"n_components": self.n_components_, "angle_scale": float(self.angle_scale),
                "mean": self.mean_.tolist(), "components": self.components_.tolist(),
                "explained_variance": self.explained_variance_.tolist(),
                "explained_variance_ratio": self.explained_variance_ratio_.tolist(),
                "scores": self.scores_.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "StrokePCA":
        self = cls(n_components=int(d["n_components"]), angle_scale=float(d["angle_scale"]))
        self.n_components_ = int(d["n_components"])
        self.mean_ = np.asarray(d["mean"], dtype=float)
        self.components_ = np.asarray(d["components"], dtype=float).reshape((self.n_components_,) + self.mean_.shape)
        self.explained_variance_ = np.asarray(d["explained_variance"], dtype=float)
        self.explained_variance_ratio_ = np.asarray(d["explained_variance_ratio"], dtype=float)
        self.scores_ = np.asarray(d["scores"], dtype=float).reshape(-1, self.n_components_)
        return self
