"""Training a stroke model from labelled recordings, and segmenting a recording with one (issue 20).

Labels
------
A recording is labelled either as a whole, by ``session.json`` ``play.stroke_type`` (one stroke
type per session; ``rest``: every bout is a non-stroke), or stroke by stroke, by a ``stroke_type``
column in truth_strokes.csv (a bout takes the type of the true stroke it overlaps most; a bout
overlapping none is a non-stroke). The per-stroke labels win when both are present.

Both classifiers see the bouts the segmentation sees: the detector's bouts after the rhythm repair.
"""
from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from mocap.base import InputError
from mocap.base import Trajectory

from .bouts import CONTEXT_FEATURES, GAIT_FEATURES, SHAPE_FEATURES, STAT_FEATURES, BoutSignals, bout_features
from .features import trajectory_from_poses
from .resample import resample_strokes
from .rhythm import refine_bouts
from .segmentation import MIN_REST, MIN_STROKE, no_stream_error, segment_recording, segment_trajectory
from .stroke_model import NON_STROKE, StrokeModel, judge_bouts, recording_placement
from .stroke_types import StrokeClassifier

DECISION_FEATURES = SHAPE_FEATURES + STAT_FEATURES + CONTEXT_FEATURES + GAIT_FEATURES
"""Features of the stroke / non-stroke decision (whole-bout shape, peak and integral, per-axis stats,
the ±0.8 s context and the wrist's attitude)."""
TYPE_FEATURES = SHAPE_FEATURES + STAT_FEATURES
"""Features of the stroke-type classifier."""
DECISION_C, TYPE_C = 1.0, 1.0
"""Inverse regularisation of the two classifiers.

The decision's feature set and strength were chosen among a few (shape only, + per-axis stats,
+ context, C 0.01–1) by leave-one-session-out on ../shared/data/applewatch-sessions, so the
benchmark's figures on those sessions are slightly optimistic. The type classifier's strength and
:data:`TYPE_CLIP` were chosen by leave-one-block-out nested inside leave-one-block-out among C
0.1, 1 and clip none, 2, 3 (benchmarks/real_play_types.py: every outer fold chose a clip, 5 of 6
clip 2, 4 of 6 C 1 with clip 2, the setting fixed here)."""
TYPE_CLIP = 2.0
"""The type classifier clips its standardised features to ±TYPE_CLIP (see StrokeClassifier ``clip``)."""
TYPE_SWITCH = 0.3
"""Switch probability of the smoothing of the stroke types along a recording's strokes
(:func:`segment.type_context.smooth_types`): the probability that a stroke's type differs from the
previous stroke's. A stated hyperparameter, chosen by the procedure of benchmarks/real_play_context.py
applied to all 26 labelled stroke sessions: among 0.8 (no smoothing), 0.5, 0.3, 0.2, 0.1, 0.05, 0.02,
0.01, the best mean per-stroke accuracy on synthetic mixed-type sequences (runs of consecutive
strokes of sessions of different types, mean run lengths 3, 10 and 30 strokes) built from
leave-one-block-out probabilities; never on the real sessions, which hold one type each. The same
procedure nested in every outer fold picked 0.8–0.1 (most often 0.3, 0.5 or none); see
data/models/README.md for the figures."""


def default_source(rec) -> str:
    """``poses`` if the recording has a pose stream, ``truth`` if only truth, else ``imu``."""
    return "poses" if rec.poses is not None else "truth" if rec.truth is not None else "imu"


def recording_bouts(rec, source: str, min_rest: float = MIN_REST, min_stroke: float = MIN_STROKE):
    """The detector's bouts of a recording and the signals they were found in.

    Returns
    -------
    signals : BoutSignals
    bouts : DataFrame
        :data:`segment.strokes.SEGMENT_COLUMNS`.
    traj : Trajectory or None
        The paddle trajectory (None for ``imu``).
    """
    if source == "imu":
        segments = segment_recording(rec, "imu", n=None, min_rest=min_rest, min_stroke=min_stroke).segments
        return BoutSignals.from_imu(rec.imu, rec.rig.gravity), segments, None
    frame = getattr(rec, source)
    if frame is None:
        raise no_stream_error(rec, source)
    traj = Trajectory.from_frame(frame, source=rec.path) if source == "truth" else trajectory_from_poses(frame)
    segments = segment_trajectory(traj, n=None, min_rest=min_rest, min_stroke=min_stroke).segments
    return BoutSignals.from_trajectory(traj), segments, traj


def session_label(rec) -> str | None:
    """``play.stroke_type`` of session.json, or None."""
    return (rec.session.get("play") or {}).get("stroke_type")


def bout_labels(rec, bouts: pd.DataFrame) -> np.ndarray:
    """Label (k,) of every bout: per stroke from truth_strokes.csv ``stroke_type``, else the session's.

    Raises InputError when the recording carries neither label.
    """
    truth = rec.strokes
    if truth is not None and "stroke_type" in truth.columns:
        s0, s1 = bouts["t_start"].to_numpy(float), bouts["t_end"].to_numpy(float)
        g0, g1 = truth["t_start"].to_numpy(float), truth["t_end"].to_numpy(float)
        overlap = np.clip(np.minimum(s1[:, None], g1[None, :]) - np.maximum(s0[:, None], g0[None, :]), 0, None)
        best = np.argmax(overlap, axis=1) if len(g0) else np.zeros(len(s0), int)
        types = truth["stroke_type"].astype(str).to_numpy()
        has = overlap.max(axis=1) > 0 if len(g0) else np.zeros(len(s0), bool)
        return np.where(has, types[best] if len(g0) else NON_STROKE, NON_STROKE)
    label = session_label(rec)
    if label is None:
        raise InputError("no stroke labels: neither session.json play.stroke_type nor a stroke_type column in "
                         "truth_strokes.csv", file=getattr(rec, "path", None), field="play.stroke_type")
    return np.full(len(bouts), str(label), dtype=object)


def labelled_features(rec, source: str):
    """Features (DataFrame) and labels (k,) of a labelled recording's bouts after the rhythm repair."""
    signals, bouts, _ = recording_bouts(rec, source)
    bouts = refine_bouts(signals.t, signals.activity, bouts)
    return bout_features(signals, bouts), bout_labels(rec, bouts), signals.kind


def fit_stroke_model(features: pd.DataFrame, labels: np.ndarray, signals: str, placement: str,
                     sessions: list | None = None, C: float | None = None, command: str = "",
                     type_switch: float | None = TYPE_SWITCH) -> StrokeModel:
    """Fit both classifiers to the bouts of labelled sessions.

    Parameters
    ----------
    features : DataFrame
        :func:`segment.bouts.bout_features` rows of all training bouts.
    labels : ndarray of str, shape (k,)
        A stroke type, or :data:`NON_STROKE`.
    signals, placement : str
        What the recordings were (:class:`StrokeModel`).
    sessions : list of dict, optional
        ``{"name", "label", "bouts"}`` per training session, recorded in the model.
    C : float, optional
        Inverse regularisation of both classifiers (default :data:`DECISION_C`, :data:`TYPE_C`).
    type_switch : float or None
        The model's smoothing of the types along the strokes (default :data:`TYPE_SWITCH`; None: off).
    """
    labels = np.asarray(labels, dtype=object)
    is_stroke = labels != NON_STROKE
    decision = None
    if is_stroke.any() and (~is_stroke).any():
        decision = StrokeClassifier(C=C or DECISION_C).fit(features[DECISION_FEATURES].to_numpy(float),
                                             np.where(is_stroke, "stroke", NON_STROKE))
    types = None
    if len(set(labels[is_stroke])) >= 2:
        types = StrokeClassifier(C=C or TYPE_C, clip=TYPE_CLIP).fit(
            features.loc[is_stroke, TYPE_FEATURES].to_numpy(float), labels[is_stroke].astype(str))
    if decision is None and types is None:
        raise InputError("the training recordings hold one label only: need rest and stroke sessions, "
                         "or at least two stroke types")
    return StrokeModel(signals, placement, decision, types, list(DECISION_FEATURES), list(TYPE_FEATURES),
                       sessions or [], command=command, reject_walking=signals == "imu" and placement == "wrist",
                       type_switch=type_switch if types is not None else None)


def train_stroke_model(recordings, source: str | None = None, C: float | None = None,
                       command: str = "") -> StrokeModel:
    """Train a stroke model from labelled recordings (:func:`bout_labels`).

    Parameters
    ----------
    recordings : list of mocap.io.Recording
        All of one kind (same signals and placement).
    source : {"imu", "poses", "truth"}, optional
        Stream the bouts come from (default :func:`default_source` of the first recording).
    """
    if not recordings:
        raise InputError("no training recordings")
    source = source or default_source(recordings[0])
    placements = {recording_placement(r.session) for r in recordings}
    if len(placements) > 1:
        raise InputError(f"the training recordings mix IMU placements ({', '.join(sorted(placements))})")
    frames, labels, sessions, kind = [], [], [], None
    for rec in recordings:
        name = rec.path.name if rec.path is not None else f"recording {len(sessions)}"
        with warnings.catch_warnings(record=True) as caught:         # said again with the recording's name
            warnings.simplefilter("always")
            F, y, kind = labelled_features(rec, source)
        for message, category in dict.fromkeys((str(w.message), w.category) for w in caught):
            warnings.warn(f"{name}: {message}", category, stacklevel=2)
        frames.append(F)
        labels.append(y)
        sessions.append({"name": name, "label": session_label(rec) or "per-stroke", "bouts": int(len(y))})
    return fit_stroke_model(pd.concat(frames, ignore_index=True), np.concatenate(labels), kind,
                            placements.pop(), sessions, C, command)


def segment_trajectory_with_model(traj, model: StrokeModel | None, n: int = 100, min_rest: float = MIN_REST,
                                  min_stroke: float = MIN_STROKE, rhythm: bool = True):
    """:func:`segment_with_model` for a paddle trajectory (OUT/trajectory.csv)."""
    bouts = segment_trajectory(traj, n=None, min_rest=min_rest, min_stroke=min_stroke).segments
    kept, rejected = judge_bouts(BoutSignals.from_trajectory(traj), bouts, model, rhythm=rhythm)
    return kept, rejected, resample_strokes(traj, kept, n=n)


def segment_with_model(rec, source: str, model: StrokeModel | None, n: int = 100, min_rest: float = MIN_REST,
                       min_stroke: float = MIN_STROKE, rhythm: bool = True):
    """Segment a recording: detector bouts → :func:`judge_bouts` → resampled kept strokes.

    Returns
    -------
    kept, rejected : DataFrame
        See :func:`segment.stroke_model.judge_bouts`.
    strokes : StrokeSet or None
        The kept strokes resampled to ``n`` points (None for ``imu``).
    """
    signals, bouts, traj = recording_bouts(rec, source, min_rest, min_stroke)
    if model is not None and not model.fits(signals.kind, recording_placement(rec.session)):
        raise InputError(f"the stroke model is for {model.placement} {model.signals} recordings, this is a "
                         f"{recording_placement(rec.session)} {signals.kind} recording", file=rec.path)
    kept, rejected = judge_bouts(signals, bouts, model, rhythm=rhythm)
    return kept, rejected, (resample_strokes(traj, kept, n=n) if traj is not None else None)
