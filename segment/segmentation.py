"""Segmentation: class sequence → breaking points → piece records (segments.csv).

Entry point: :func:`segment_features` (times and feature vectors → :class:`Segmentation`); the
thin helpers :func:`segment_trajectory`, :func:`segment_imu` and :func:`segment_recording` build
the features of a trajectory, an IMU stream or a recording's stream, call it, and return the same
:class:`Segmentation` (with the strokes resampled where there are poses).

The stopping detector labels every sample static (0) or dynamic (1). Duration rules
(hysteresis in time) turn that label sequence into strokes:

0. a dynamic run shorter than :data:`MIN_BLIP` (noise flicker, a brief sway) is dropped first,
   so that it is not bridged into a stroke next to it;
1. a static run *inside* motion shorter than ``min_rest`` (s) is bridged — a slow turnaround
   (backswing → forward swing) never splits a stroke;
2. a dynamic run shorter than ``min_stroke`` (s) is dropped — sway never makes a stroke;
3. a run whose peak activity (feature column 0) stays below :data:`MIN_PEAK_FRACTION` of the
   dynamic class mean is dropped — a slow sway drift of a few cm/s is no stroke however long.

Each remaining dynamic run is one stroke; its first and last samples are the breaking points.
Durations are measured between sample-cell edges (midpoints between samples), so a run of one
sample at rate f lasts 1/f.

No run continues across a time gap longer than :data:`MAX_GAP` (a long blackout with no samples):
the state there is unknown. Strokes that touch the first or last sample or such a gap are
incomplete (they began or ended where nothing was measured); they are dropped unless
``keep_partial`` (the number dropped is in ``segments.attrs["dropped_partial"]`` and logged).

Defaults (one configuration for every source and file): ``min_rest`` 0.25 s (the simulated rests
between strokes last ≥ 0.5 s; a turnaround inside a stroke is shorter), ``min_stroke`` 0.2 s
(a wrist-worn IMU's forward swing lasts ~0.25 s), :data:`MIN_BLIP` 0.12 s.

Bad input: too few samples, NaN features, non-increasing times raise
:class:`mocap.base.InputError`; a fit that finds no stroke logs a warning (and the detector
warns with :class:`segment.detector.DegenerateFitWarning` when the data look like one class).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pandas as pd

from mocap.base import InputError
from mocap.base import Trajectory

from .detector import StoppingDetector
from .features import imu_features, speed_features, trajectory_from_poses
from .resample import resample_strokes
from .strokes import SEGMENT_COLUMNS, StrokeSet

log = logging.getLogger(__name__)

MIN_REST = 0.25
"""Default minimum rest (s): shorter static runs inside motion are bridged."""
MIN_STROKE = 0.2
"""Default minimum stroke (s): shorter dynamic runs are dropped."""
MIN_BLIP = 0.12
"""Dynamic runs shorter than this (s) are dropped before bridging: noise flicker and brief sway
(the simulator's resting hand makes dynamic pieces of 0.1–0.2 s now and then) never join a stroke."""
MIN_PEAK_FRACTION = 0.1
"""A stroke's peak activity (speed, gyro norm) reaches at least this fraction of the dynamic class
mean; weaker dynamic runs are sway (a resting hand drifting at a few cm/s), not strokes."""
MAX_GAP = 1.0
"""Default longest time gap (s) between samples that runs may cross."""
N_POINTS = 100
"""Default points per resampled stroke (strokes.npz)."""


def runs(mask: np.ndarray, breaks: np.ndarray | None = None):
    """Runs of True in a boolean sequence.

    Parameters
    ----------
    mask : ndarray of bool, shape (N,)
    breaks : ndarray of bool, shape (N - 1,), optional
        True where a run must end between samples ``i`` and ``i + 1`` (a gap in time).

    Returns
    -------
    starts, stops : ndarray of int, shape (k,)
        Run ``j`` covers samples ``starts[j]:stops[j]`` (stop exclusive).
    """
    m = np.asarray(mask, dtype=bool)
    n = len(m)
    if n == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    cut = np.ones(n + 1, dtype=bool)             # cut[i]: a run may not continue from i-1 to i
    if n > 1:
        cut[1:-1] = ~(m[1:] & m[:-1])
        if breaks is not None:
            cut[1:-1] |= np.asarray(breaks, dtype=bool)
    starts = np.flatnonzero(m & cut[:-1])
    stops = np.flatnonzero(m & cut[1:]) + 1
    return starts, stops


def _median_step(t: np.ndarray) -> float:
    """Median sampling step (s) of t (N,), from at most ~20 000 evenly spread steps."""
    stride = max(1, (len(t) - 1) // 20000)
    return float(np.median(np.diff(t[::stride]) / stride)) if stride > 1 else float(np.median(np.diff(t)))


def time_gaps(t: np.ndarray, max_gap: float | None = None) -> np.ndarray:
    """Where consecutive samples are further apart than ``max_gap`` (s), shape (N - 1,).

    Default ``max_gap``: :data:`MAX_GAP` (or 5 median steps if that is longer) — e.g. a long
    optical blackout with no samples. Runs never continue across such a gap (the state there is
    unknown) and strokes touching one are incomplete. Shorter gaps (a marker hidden for a few
    frames in mid-stroke) are crossed: samples on both sides decide.
    """
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return np.zeros(0, dtype=bool)
    if max_gap is None:
        max_gap = max(5.0 * _median_step(t), MAX_GAP)
    return np.diff(t) > max_gap


def _run_durations(t: np.ndarray, a: np.ndarray, b: np.ndarray, gaps: np.ndarray) -> np.ndarray:
    """Durations (s) of runs ``a[j]:b[j]`` between their cells' outer edges.

    A cell reaches half-way to the neighbouring sample, or half a median step at the ends of the
    record and at gaps.
    """
    n = len(t)
    if n < 2:
        return np.ones(len(a))
    half = 0.5 * _median_step(t)
    open_left = (a == 0) | gaps[np.maximum(a - 1, 0)]
    open_right = (b == n) | gaps[np.minimum(b - 1, n - 2)]
    left = np.where(open_left, t[a] - half, 0.5 * (t[np.maximum(a - 1, 0)] + t[a]))
    right = np.where(open_right, t[b - 1] + half, 0.5 * (t[b - 1] + t[np.minimum(b, n - 1)]))
    return right - left


def _fill(n: int, starts: np.ndarray, stops: np.ndarray) -> np.ndarray:
    """Boolean (n,) that is True on the union of ``starts[j]:stops[j]``."""
    delta = np.zeros(n + 1, dtype=np.int32)
    np.add.at(delta, starts, 1)
    np.add.at(delta, stops, -1)
    return np.cumsum(delta[:-1], dtype=np.int32) > 0


def apply_hysteresis(labels: np.ndarray, t: np.ndarray, min_rest: float = MIN_REST,
                     min_stroke: float = MIN_STROKE, max_gap: float | None = None,
                     gaps: np.ndarray | None = None) -> np.ndarray:
    """Apply the minimum-rest and minimum-stroke rules to a label sequence.

    Parameters
    ----------
    labels : ndarray of int or bool, shape (N,)
        Per-sample class (1 dynamic).
    t : ndarray, shape (N,)
        Sample times (s), increasing.
    min_rest, min_stroke : float
        Durations (s), see the module docstring.
    max_gap : float, optional
        Time gaps (:func:`time_gaps`) that no run crosses.
    gaps : ndarray of bool, shape (N - 1,), optional
        Precomputed :func:`time_gaps` (overrides ``max_gap``).

    Returns
    -------
    ndarray of bool, shape (N,)
        True where the sample belongs to a stroke.
    """
    dyn = np.asarray(labels).astype(bool)
    t = np.asarray(t, dtype=float)
    n = len(dyn)
    if n < 2:                     # a single sample has no duration: it cannot be a stroke
        return np.zeros(n, dtype=bool)
    if gaps is None:
        gaps = time_gaps(t, max_gap)
    a, b = runs(dyn, gaps)
    blip = _run_durations(t, a, b, gaps) < MIN_BLIP
    if blip.any():
        dyn = dyn & ~_fill(n, a[blip], b[blip])
    a, b = runs(~dyn, gaps)
    # a rest is interior when dynamic samples of the same block bound it on both sides
    lo, hi = np.maximum(a - 1, 0), np.minimum(b, n - 1)
    interior = (a > 0) & (b < n) & dyn[lo] & dyn[hi] & ~gaps[np.minimum(lo, n - 2)] & ~gaps[np.minimum(b - 1, n - 2)]
    short = interior & (_run_durations(t, a, b, gaps) < min_rest)
    if short.any():
        dyn = dyn | _fill(n, a[short], b[short])
    a, b = runs(dyn, gaps)
    keep = _run_durations(t, a, b, gaps) >= min_stroke
    return _fill(n, a[keep], b[keep])


def drop_weak(mask: np.ndarray, activity: np.ndarray, level: float, gaps: np.ndarray | None = None):
    """Remove strokes whose peak activity never reaches ``level``.

    Parameters
    ----------
    mask : ndarray of bool, shape (N,)
        Stroke membership (:func:`apply_hysteresis`).
    activity : ndarray, shape (N,)
        Activity signal (feature column 0: speed m/s, or gyro norm rad/s).
    level : float
        Minimum peak (same unit); :func:`segment_features` uses :data:`MIN_PEAK_FRACTION` of the
        dynamic class mean.
    gaps : ndarray of bool, shape (N - 1,), optional
        :func:`time_gaps`.

    Returns
    -------
    mask : ndarray of bool, shape (N,)
    dropped : int
        Number of strokes removed.
    """
    a, b = runs(mask, gaps)
    if not len(a):
        return mask, 0
    bounds = np.column_stack([a, b]).reshape(-1)
    peak = np.maximum.reduceat(np.append(activity, 0.0), bounds)[::2]
    weak = peak < level
    if weak.any():
        log.info("dropped %d weak dynamic run(s) (peak activity below %.3g)", int(weak.sum()), level)
        mask = mask & ~_fill(len(mask), a[weak], b[weak])
    return mask, int(weak.sum())


def segments_from_mask(t: np.ndarray, mask: np.ndarray, signal: np.ndarray,
                       keep_partial: bool = False, max_gap: float | None = None,
                       gaps: np.ndarray | None = None) -> pd.DataFrame:
    """The segments table of a stroke mask.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times (s).
    mask : ndarray of bool, shape (N,)
        True inside strokes (:func:`apply_hysteresis`).
    signal : ndarray, shape (N,)
        Activity signal whose per-stroke maximum is ``peak_speed`` and whose time of maximum is
        ``hit_time`` (speed in m/s; for IMU-only segmentation the gyro norm, rad/s).
    keep_partial : bool
        Keep strokes touching the first or last sample or a time gap.
    max_gap : float, optional
        See :func:`time_gaps`.
    gaps : ndarray of bool, shape (N - 1,), optional
        Precomputed :func:`time_gaps` (overrides ``max_gap``).

    Returns
    -------
    DataFrame
        Columns :data:`segment.strokes.SEGMENT_COLUMNS`; ``stroke`` numbered from 0.
    """
    t = np.asarray(t, dtype=float)
    signal = np.asarray(signal, dtype=float)
    if gaps is None:
        gaps = time_gaps(t, max_gap)
    a, b = runs(mask, gaps)
    at_gap = np.concatenate([[True], gaps, [True]])            # a gap (or an end) before sample i
    partial = at_gap[a] | at_gap[b]
    dropped = int(partial.sum()) if not keep_partial else 0
    if not keep_partial:
        a, b = a[~partial], b[~partial]
    if dropped:
        log.info("dropped %d incomplete stroke(s) touching the ends of the recording or a time gap", dropped)
    if len(a):
        bounds = np.column_stack([a, b]).reshape(-1)
        peak = np.maximum.reduceat(np.append(signal, 0.0), bounds)[::2]   # max over [a_j, b_j)
        # time of each run's (first) maximum
        seg = np.repeat(np.arange(len(a)), b - a)
        idx = concatenated_ranges(a, b)
        at_peak = np.flatnonzero(signal[idx] == peak[seg])
        _, first = np.unique(seg[at_peak], return_index=True)
        hit = t[idx[at_peak[first]]]
    else:
        peak = hit = np.zeros(0)
    frame = pd.DataFrame({
        "stroke": np.arange(len(a), dtype=int),
        "t_start": t[a],
        "t_end": t[b - 1],
        "duration": t[b - 1] - t[a],
        "peak_speed": peak,
        "hit_time": hit,
    }, columns=SEGMENT_COLUMNS)
    frame.attrs["dropped_partial"] = dropped
    return frame


def concatenated_ranges(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Concatenation of ``arange(a[j], b[j])`` for all j, vectorised."""
    lengths = b - a
    offsets = np.repeat(a - np.concatenate([[0], np.cumsum(lengths)[:-1]]), lengths)
    return np.arange(lengths.sum()) + offsets


@dataclass
class Segmentation:
    """The result of segmenting one stream (every entry point of this module returns one).

    Attributes
    ----------
    segments : DataFrame
        One row per stroke, columns :data:`segment.strokes.SEGMENT_COLUMNS` (segments.csv);
        ``attrs["dropped_partial"]`` and ``attrs["dropped_weak"]`` count the strokes the rules dropped.
    detector : StoppingDetector
        The fitted (or the given) detector.
    t : ndarray, shape (N,)
        Sample times (s).
    features : ndarray, shape (N, d)
        The detector's features (:mod:`segment.features`); column 0 is the activity signal.
    dynamic : ndarray of bool, shape (N,)
        The detector's class per sample (True: dynamic), before the duration rules.
    mask : ndarray of bool, shape (N,)
        Stroke membership per sample, after the duration rules.
    strokes : StrokeSet or None
        The strokes resampled to ``n`` points (:func:`segment.resample.resample_strokes`); None
        when not asked for or when there is no pose to resample (IMU-only segmentation).
    """

    segments: pd.DataFrame
    detector: StoppingDetector
    t: np.ndarray
    features: np.ndarray
    dynamic: np.ndarray
    mask: np.ndarray
    strokes: StrokeSet | None = None

    def __len__(self) -> int:
        return len(self.segments)


def segment_features(t: np.ndarray, X: np.ndarray, signal: np.ndarray | None = None, *,
                     detector: StoppingDetector | None = None, min_rest: float = MIN_REST,
                     min_stroke: float = MIN_STROKE, keep_partial: bool = False,
                     max_gap: float | None = None) -> Segmentation:
    """Classify feature vectors and cut the sequence into strokes: the segmentation entry point.

    Every other entry point (:func:`segment_trajectory`, :func:`segment_imu`,
    :func:`segment_recording`) builds the features of its stream and calls this one.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times (s), strictly increasing.
    X : ndarray, shape (N, d)
        Features (:mod:`segment.features`); column 0 is the activity signal.
    signal : ndarray, shape (N,), optional
        Signal for ``peak_speed`` / ``hit_time``; default ``X[:, 0]``.
    detector : StoppingDetector, optional
        A fitted detector to use as is (any two labels: its class of higher mean activity is the
        dynamic one); by default a new one is fitted (unsupervised) to ``X``.
    min_rest, min_stroke : float
        Hysteresis durations (s).
    keep_partial : bool
        Keep strokes touching the ends or a time gap.
    max_gap : float, optional
        Time gaps no stroke crosses (:func:`time_gaps`).

    Returns
    -------
    Segmentation
        Without ``strokes`` (there is no pose here to resample).
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    X = np.asarray(X, dtype=float)
    if len(t) != len(X):
        raise InputError(f"{len(t)} times for {len(X)} feature rows")
    if len(t) > 1 and (np.diff(t) <= 0).any():
        raise InputError("times must strictly increase", row=int(np.argmax(np.diff(t) <= 0)) + 2, field="t")
    if detector is None:
        detector = StoppingDetector().fit(X)
    active = int(np.argmax(detector.means_[:, 0]))      # the dynamic class: the more active one
    dynamic = detector.predict(X) == detector.classes_[active]
    gaps = time_gaps(t, max_gap)
    mask = apply_hysteresis(dynamic, t, min_rest, min_stroke, gaps=gaps)
    mask, weak = drop_weak(mask, X[:, 0], MIN_PEAK_FRACTION * float(detector.means_[active, 0]), gaps)
    signal = X[:, 0] if signal is None else np.asarray(signal, dtype=float)
    segments = segments_from_mask(t, mask, signal, keep_partial=keep_partial, gaps=gaps)
    segments.attrs["dropped_weak"] = weak
    if len(segments) == 0:
        log.warning("no stroke found (%d samples, %.1f %% classified dynamic before hysteresis)",
                    len(t), 100.0 * dynamic.mean())
    return Segmentation(segments, detector, t, X, dynamic, mask)


def segment_trajectory(traj: Trajectory, *, n: int | None = N_POINTS, detector: StoppingDetector | None = None,
                       angular: bool = True, min_rest: float = MIN_REST, min_stroke: float = MIN_STROKE,
                       keep_partial: bool = False) -> Segmentation:
    """Segment a paddle trajectory into strokes and resample each to ``n`` points.

    Parameters
    ----------
    traj : Trajectory
        Paddle trajectory (world frame).
    n : int or None
        Points per resampled stroke; None: do not resample (``strokes`` is None).
    detector : StoppingDetector, optional
        Fitted detector; default: fit one to this trajectory (unsupervised, adaptive).
    angular : bool
        Use the angular speed as a fourth feature.
    min_rest, min_stroke : float
        Hysteresis durations (s).

    Returns
    -------
    Segmentation
        ``peak_speed`` in m/s, ``hit_time`` (s) at the peak speed.
    """
    found = segment_features(traj.t, speed_features(traj, angular=angular), detector=detector,
                             min_rest=min_rest, min_stroke=min_stroke, keep_partial=keep_partial)
    if n is not None:
        found.strokes = resample_strokes(traj, found.segments, n=n)
    return found


def segment_imu(imu_frame: pd.DataFrame, gravity, *, min_rest: float = MIN_REST,
                min_stroke: float = MIN_STROKE) -> Segmentation:
    """Segment an IMU stream alone (:func:`segment.features.imu_features`).

    Parameters
    ----------
    imu_frame : DataFrame
        The v1 ``imu`` stream (``t`` s, gyro rad/s, specific force m/s², sensor frame).
    gravity : array_like, shape (3,) or float
        Gravity (m/s², world frame) or its magnitude.

    Returns
    -------
    Segmentation
        ``peak_speed`` is the peak gyro norm (rad/s) and ``hit_time`` its time; no ``strokes``.
    """
    if "t" not in imu_frame.columns:
        raise InputError("missing column", field="t")
    return segment_features(imu_frame["t"].to_numpy(dtype=float), imu_features(imu_frame, gravity),
                            min_rest=min_rest, min_stroke=min_stroke)


SOURCES = ("truth", "poses", "imu")
"""Streams of a recording :func:`segment_recording` can segment."""


def segment_recording(rec, source: str = "truth", *, n: int | None = N_POINTS, min_rest: float = MIN_REST,
                      min_stroke: float = MIN_STROKE) -> Segmentation:
    """Segment a recording using one of its own streams.

    Parameters
    ----------
    rec : mocap.io.Recording
    source : {"truth", "poses", "imu"}
        ``truth``: truth.csv as is; ``poses``: poses.csv with velocities by smoothed
        differentiation (:func:`segment.features.trajectory_from_poses`); ``imu``: the IMU-only
        feature set (:func:`segment.features.imu_features`; ``peak_speed`` is then the peak gyro
        norm in rad/s).
    n : int or None
        Points per resampled stroke (no strokes for ``imu``: there is no pose to resample).

    Returns
    -------
    Segmentation
    """
    if source not in SOURCES:
        raise InputError(f"unknown source '{source}' (choose from {', '.join(SOURCES)})")
    frame = getattr(rec, source)
    path = getattr(rec, "path", None)
    if frame is None:
        raise no_stream_error(rec, source)
    if source == "imu":
        return segment_imu(frame, rec.rig.gravity, min_rest=min_rest, min_stroke=min_stroke)
    traj = Trajectory.from_frame(frame, source=path) if source == "truth" else trajectory_from_poses(frame)
    return segment_trajectory(traj, n=n, min_rest=min_rest, min_stroke=min_stroke)


def no_stream_error(rec, source: str) -> InputError:
    """The InputError for a recording without the stream ``source``, naming the ones it has."""
    files = rec.session.get("files") if isinstance(getattr(rec, "session", None), dict) else None
    have = [s for s in SOURCES if isinstance(files, dict) and s in files]
    hint = f" (it has {', '.join(have)}: segment one of those)" if have else ""
    return InputError(f"the recording has no {source} stream{hint}", file=getattr(rec, "path", None))


def inside_segments(t: np.ndarray, segments: pd.DataFrame) -> np.ndarray:
    """Boolean mask (N,): which times ``t`` (s) fall inside a segment ``[t_start, t_end]``.

    ``segments`` needs ``t_start`` and ``t_end`` (s), sorted and non-overlapping (segments.csv,
    truth_strokes.csv). This is the per-sample static (False) / dynamic (True) labelling used to
    score a segmentation against labelled movement phases.
    """
    t = np.asarray(t, dtype=float)
    a = segments["t_start"].to_numpy(dtype=float)
    b = segments["t_end"].to_numpy(dtype=float)
    idx = np.searchsorted(a, t, side="right") - 1
    out = np.zeros(len(t), dtype=bool)
    ok = idx >= 0
    out[ok] = t[ok] <= b[idx[ok]]
    return out


def score_segments(segments: pd.DataFrame, truth: pd.DataFrame, tolerance: float = 0.06) -> dict:
    """Score detected segments against true strokes (one-to-one matching by overlap).

    Parameters
    ----------
    segments, truth : DataFrame
        Columns ``t_start, t_end`` (s).
    tolerance : float
        Boundary tolerance (s) for ``boundaries_within_tol``.

    Returns
    -------
    dict
        ``n_true``, ``n_detected``, ``matched`` (a true stroke overlapped by exactly one segment
        that overlaps no other true stroke), ``missed``, ``split`` (true strokes overlapped by ≥ 2
        segments), ``merged`` (segments overlapping ≥ 2 true strokes), ``invented`` (segments
        overlapping none), ``precision``, ``recall``, ``f1``, ``start_error_mean_ms`` /
        ``end_error_mean_ms`` (signed mean, detected − true), ``boundary_error_mean_ms`` and
        ``boundary_error_max_ms`` (absolute, over both boundaries of matched strokes),
        ``boundaries_within_tol`` (fraction of matched boundaries within ``tolerance``).
    """
    det_start = segments["t_start"].to_numpy(dtype=float)
    det_end = segments["t_end"].to_numpy(dtype=float)
    true_start = truth["t_start"].to_numpy(dtype=float)
    true_end = truth["t_end"].to_numpy(dtype=float)
    overlap = (det_start[:, None] < true_end[None, :]) & (det_end[:, None] > true_start[None, :])  # (k_det, k_true)
    per_true = overlap.sum(axis=0)
    per_det = overlap.sum(axis=1)
    one_one = overlap & (per_det[:, None] == 1) & (per_true[None, :] == 1)
    det_i, true_i = np.nonzero(one_one)
    n_det, n_true, matched = len(det_start), len(true_start), len(det_i)
    precision = matched / n_det if n_det else 0.0
    recall = matched / n_true if n_true else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    start_err = det_start[det_i] - true_start[true_i]
    end_err = det_end[det_i] - true_end[true_i]
    both = np.abs(np.concatenate([start_err, end_err]))
    nan = float("nan")
    return {
        "n_true": n_true, "n_detected": n_det, "matched": matched,
        "missed": int((per_true == 0).sum()), "split": int((per_true >= 2).sum()),
        "merged": int((per_det >= 2).sum()), "invented": int((per_det == 0).sum()),
        "precision": precision, "recall": recall, "f1": f1,
        "start_error_mean_ms": 1e3 * float(start_err.mean()) if matched else nan,
        "end_error_mean_ms": 1e3 * float(end_err.mean()) if matched else nan,
        "boundary_error_mean_ms": 1e3 * float(both.mean()) if matched else nan,
        "boundary_error_max_ms": 1e3 * float(both.max()) if matched else nan,
        "boundaries_within_tol": float((both <= tolerance).mean()) if matched else nan,
    }
