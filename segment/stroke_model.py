"""The stroke model file and the one hook that applies it to detected bouts (issue 20).

A stroke model holds two :class:`segment.stroke_types.StrokeClassifier`: ``decision`` (stroke /
non-stroke, on whole-bout features) and ``types`` (the stroke type of a stroke), the feature names
each reads (:mod:`segment.bouts`), the kind of recording it was trained on, and the sessions it was
trained on. It is a JSON file (``format: strokelab-stroke-model``, ``version: 1``; see
docs/output-formats.md); loading it executes nothing.

Which recordings a model fits
-----------------------------
``signals`` (``"imu"``: features from an IMU stream alone; ``"pose"``: from a paddle trajectory)
and ``placement`` (where the IMU sits). A recording says where its IMU is worn in ``session.json``
``imu.placement`` (free text); :func:`recording_placement` reads ``"wrist"`` when that text
contains the word *wrist* (the Apple Watch sessions: "wrist (Apple Watch on the playing arm), not
the paddle"), else ``"paddle"`` (the v1 default: the IMU on the paddle's back).

:func:`judge_bouts` is the hook segmentation calls: detected bouts in, kept strokes (with
``stroke_type``, ``stroke_type_p``) and rejected bouts (with ``p_stroke`` and ``reason``) out, the
rhythm repair of :func:`segment.rhythm.refine_bouts` in between, and, when the model has a
``type_switch``, the stroke types smoothed along the recording's strokes
(:func:`segment.type_context.smooth_types`).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from mocap.base import write_text
from mocap.base import InputError
from mocap.io import DATA_DIR

from .bouts import BoutSignals, bout_features
from .gait import walking
from .rhythm import refine_bouts
from .stroke_types import StrokeClassifier
from .strokes import SEGMENT_COLUMNS
from .type_context import smooth_types

FORMAT = "strokelab-stroke-model"
VERSION = 1
NON_STROKE = "rest"
"""The label of bouts that are no stroke (``play.stroke_type`` of a rest session)."""
TYPE_COLUMNS = ["stroke_type", "stroke_type_p"]
"""Columns the stroke model adds to segments.csv (smoothed along the strokes when the model has a
``type_switch``)."""
RAW_TYPE_COLUMNS = ["stroke_type_raw", "stroke_type_raw_p"]
"""Columns added beside them when the types are smoothed: the classifier's call of each stroke alone."""
REJECTED_COLUMNS = ["t_start", "t_end", "duration", "peak_speed", "hit_time", "p_stroke", "reason"]
"""Columns of rejected.csv (s, s, s, activity unit, s, probability, text)."""
DEFAULT_MODEL = DATA_DIR / "models" / "wrist_strokes.json"
"""The shipped model (wrist IMU, trained on ../shared/data/applewatch-sessions)."""


def recording_placement(session: dict) -> str:
    """``"wrist"`` if ``session.json`` ``imu.placement`` mentions the wrist, else ``"paddle"``."""
    text = str((session.get("imu") or {}).get("placement", "")).lower()
    return "wrist" if "wrist" in text else "paddle"


@dataclass
class StrokeModel:
    """Stroke / non-stroke decision and stroke-type classifier, with what they were trained on.

    Attributes
    ----------
    signals : str
        ``"imu"`` or ``"pose"`` (:class:`segment.bouts.BoutSignals` kind).
    placement : str
        ``"wrist"`` or ``"paddle"``.
    decision, types : StrokeClassifier or None
        Fitted classifiers (``decision`` classes ``rest`` / ``stroke``).
    decision_features, type_features : list of str
        Feature columns (:data:`segment.bouts.ALL_FEATURES` names) each classifier reads.
    training_sessions : list of dict
        ``{"name", "label", "bouts"}`` per training recording.
    threshold : float
        Bouts with ``p_stroke`` below it are rejected.
    reject_walking : bool
        Reject the bouts of IMU recordings that :func:`segment.gait.walking` calls walking (the
        physics check for wrist IMUs; JSON key ``reject_walking``, absent = false).
    type_switch : float or None
        Smooth the stroke types along the recording's strokes with this switch probability
        (:func:`segment.type_context.smooth_types`; JSON key ``type_switch``, absent or null = no
        smoothing).
    """

    signals: str
    placement: str
    decision: StrokeClassifier | None
    types: StrokeClassifier | None
    decision_features: list
    type_features: list
    training_sessions: list = field(default_factory=list)
    threshold: float = 0.5
    command: str = ""
    reject_walking: bool = False
    type_switch: float | None = None

    def fits(self, signals: str, placement: str) -> bool:
        """Whether the model was trained on recordings of this kind."""
        return self.signals == signals and self.placement == placement

    def p_stroke(self, features: pd.DataFrame) -> np.ndarray:
        """Probability (k,) that each bout is a stroke (1 without a decision classifier)."""
        if self.decision is None or len(features) == 0:
            return np.ones(len(features))
        p = self.decision.predict_proba(features[self.decision_features].to_numpy(dtype=float))
        return p[:, list(self.decision.classes_).index("stroke")]

    def classify(self, features: pd.DataFrame):
        """Stroke type (k,) and its probability (k,) of each stroke, by the classifier alone."""
        if self.types is None or len(features) == 0:
            return np.zeros(0, dtype=object), np.zeros(0)
        return self._best(self._type_probabilities(features))

    def _type_probabilities(self, features: pd.DataFrame) -> np.ndarray:
        """The type classifier's probabilities (k, types) of each stroke (k ≥ 0 rows)."""
        if len(features) == 0:
            return np.zeros((0, len(self.types.classes_)))
        return self.types.predict_proba(features[self.type_features].to_numpy(dtype=float))

    def _best(self, p: np.ndarray):
        best = np.argmax(p, axis=1)
        return self.types.classes_[best], p[np.arange(len(p)), best]

    def type_columns(self, features: pd.DataFrame) -> dict:
        """The type columns of segments.csv for strokes in time order (``features`` one row each).

        :data:`TYPE_COLUMNS`, smoothed along the strokes when ``type_switch`` is set, and then also
        :data:`RAW_TYPE_COLUMNS` (the classifier's call of each stroke alone); {} without a type
        classifier.
        """
        if self.types is None:
            return {}
        p = self._type_probabilities(features)
        raw = self._best(p)
        if self.type_switch is None:
            return dict(zip(TYPE_COLUMNS, raw))
        return {**dict(zip(TYPE_COLUMNS, self._best(smooth_types(p, self.type_switch)))),
                **dict(zip(RAW_TYPE_COLUMNS, raw))}

    def to_dict(self) -> dict:
        return {"format": FORMAT, "version": VERSION, "signals": self.signals, "placement": self.placement,
                "threshold": self.threshold, "command": self.command, "reject_walking": self.reject_walking,
                "type_switch": self.type_switch,
                "training_sessions": self.training_sessions,
                "decision": None if self.decision is None else {"features": list(self.decision_features),
                                                                 **self.decision.to_dict()},
                "types": None if self.types is None else {"features": list(self.type_features),
                                                           **self.types.to_dict()}}

    def save(self, path) -> Path:
        """Write the model as JSON, atomically."""
        return write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def from_dict(cls, data: dict, source=None) -> "StrokeModel":
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise InputError(f"not a stroke model (format must be '{FORMAT}')", file=source, field="format")
        if data.get("version") != VERSION:
            raise InputError(f"unsupported version {data.get('version')!r}", file=source, field="version")
        parts = {}
        for name in ("decision", "types"):
            part = data.get(name)
            if part is None:
                parts[name] = (None, [])
                continue
            features = part.get("features")
            if not isinstance(features, list) or not all(isinstance(f, str) for f in features):
                raise InputError("feature names must be a list of strings", file=source, field=f"{name}.features")
            model = StrokeClassifier.from_dict(part, source)
            if model.n_features_in_ != len(features):
                raise InputError(f"{len(features)} feature names for {model.n_features_in_} features", file=source,
                                 field=f"{name}.features")
            parts[name] = (model, features)
        if data.get("signals") not in ("imu", "pose"):
            raise InputError("signals must be 'imu' or 'pose'", file=source, field="signals")
        switch = data.get("type_switch")
        number = isinstance(switch, (int, float)) and not isinstance(switch, bool)
        if switch is not None and not (number and 0 < switch < 1):
            raise InputError(f"type_switch must be a number in (0, 1) or null, got {switch!r}", file=source,
                             field="type_switch")
        return cls(data["signals"], str(data.get("placement", "paddle")), parts["decision"][0], parts["types"][0],
                   parts["decision"][1], parts["types"][1], list(data.get("training_sessions", [])),
                   float(data.get("threshold", 0.5)), str(data.get("command", "")),
                   bool(data.get("reject_walking", False)), None if switch is None else float(switch))

    @classmethod
    def load(cls, path) -> "StrokeModel":
        """Read a model file; InputError on a missing file, bad JSON or malformed fields."""
        path = Path(path)
        if not path.is_file():
            raise InputError("file not found", file=path)
        try:
            data = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"not valid JSON ({exc})", file=path) from None
        return cls.from_dict(data, path)


def choose_model(spec: str | None, signals: str, placement: str) -> StrokeModel | None:
    """The stroke model for a recording of this kind.

    Parameters
    ----------
    spec : str or None
        A model file, ``"none"`` (no model), or None: :data:`DEFAULT_MODEL` for wrist-IMU
        recordings (``signals == "imu"`` and ``placement == "wrist"``), no model otherwise.
    signals, placement : str
        The recording's kind (:func:`recording_placement`).

    Raises
    ------
    InputError
        If the named model file is unreadable or was trained on another kind of recording.
    """
    if spec is not None and str(spec).lower() == "none":
        return None
    if spec is None:
        if signals == "imu" and placement == "wrist" and DEFAULT_MODEL.is_file():
            return StrokeModel.load(DEFAULT_MODEL)
        return None
    model = StrokeModel.load(spec)
    if not model.fits(signals, placement):
        raise InputError(f"the stroke model is for {model.placement} {model.signals} recordings, not "
                         f"{placement} {signals}", file=spec)
    return model


def judge_bouts(signals: BoutSignals, bouts: pd.DataFrame, model: StrokeModel | None = None,
                rhythm: bool = True):
    """Detected bouts → kept strokes and rejected bouts (the segmentation hook).

    0. with ``model.reject_walking`` and an IMU recording, the gait check
       (:func:`segment.gait.walking`): walking bouts are rejected (reason ``walking``);
    1. the stroke / non-stroke decision on every other bout (``model.decision``; all kept without one);
    2. the rhythm repair of the kept strokes (:func:`segment.rhythm.refine_bouts`: merge, split,
       recover), the gait check and the decision again on the bouts it made;
    3. the stroke type of every kept stroke (``model.types``), smoothed along the strokes when the
       model has a ``type_switch`` (:meth:`StrokeModel.type_columns`).

    Parameters
    ----------
    signals : BoutSignals
        The recording's signals (the activity signal the bouts were found in).
    bouts : DataFrame
        The detector's segments (:data:`segment.strokes.SEGMENT_COLUMNS`).
    model : StrokeModel, optional
    rhythm : bool
        Apply the rhythm repair.

    Returns
    -------
    kept : DataFrame
        :data:`SEGMENT_COLUMNS` (``stroke`` renumbered from 0), plus :data:`TYPE_COLUMNS` when the
        model has a type classifier (and :data:`RAW_TYPE_COLUMNS` when it smooths them); ``attrs["repaired"]``: counts of merged / split / recovered.
    rejected : DataFrame
        :data:`REJECTED_COLUMNS`.
    """
    gait = model is not None and model.reject_walking and signals.kind == "imu"
    context = bouts["hit_time"].to_numpy(float)
    rejected = []
    if gait and len(bouts):
        walk, score = walking(signals.t, signals.vectors[:, :3], signals.vectors[:, 3:], context)
        rejected.append(_rejected(bouts[walk], np.full(int(walk.sum()), np.nan), score[walk]))
        bouts = bouts[~walk]
    p = model.p_stroke(bout_features(signals, bouts)) if model is not None else np.ones(len(bouts))
    threshold = model.threshold if model is not None else 0.0
    keep = p >= threshold
    rejected.append(_rejected(bouts[~keep], p[~keep]))
    kept = bouts[keep].drop(columns=["stroke"], errors="ignore").reset_index(drop=True)
    if rhythm:
        kept = refine_bouts(signals.t, signals.activity, kept)
        new = kept["origin"].to_numpy() != "detector"
        if model is not None and new.any():
            pn = model.p_stroke(bout_features(signals, kept[new]))
            walk = np.zeros(int(new.sum()), dtype=bool)
            score = np.full(len(walk), np.nan)
            if gait:
                walk, score = walking(signals.t, signals.vectors[:, :3], signals.vectors[:, 3:],
                                      kept.loc[new, "hit_time"].to_numpy(float), context)
            bad = (pn < threshold) | walk
            drop = np.flatnonzero(new)[bad]
            rejected.append(_rejected(kept.iloc[drop], np.where(walk, np.nan, pn)[bad],
                                      np.where(walk, score, np.nan)[bad]))
            kept = kept.drop(index=kept.index[drop]).reset_index(drop=True)
    origin = kept["origin"] if "origin" in kept.columns else pd.Series([], dtype=str)
    kept = kept.reindex(columns=SEGMENT_COLUMNS)
    kept["stroke"] = np.arange(len(kept), dtype=int)
    kept.attrs["repaired"] = {k: int(v) for k, v in origin.value_counts().items() if k != "detector"}
    if model is not None and model.types is not None:
        for col, values in model.type_columns(bout_features(signals, kept)).items():
            kept[col] = values
    rejected = pd.concat([r for r in rejected if len(r)] or [pd.DataFrame(columns=REJECTED_COLUMNS)],
                         ignore_index=True).sort_values("t_start").reset_index(drop=True)
    return kept, rejected


def _rejected(rows: pd.DataFrame, p: np.ndarray, gait=None) -> pd.DataFrame:
    """Rejected-bout rows (:data:`REJECTED_COLUMNS`) with the decision's probability and reason.

    ``gait`` (k,), optional: gait scores; rows with a finite one were rejected as walking
    (``p_stroke`` NaN: the decision did not see them).
    """
    out = rows.reindex(columns=REJECTED_COLUMNS[:5]).reset_index(drop=True)
    out["p_stroke"] = p
    g = np.full(len(out), np.nan) if gait is None else np.asarray(gait, dtype=float)
    out["reason"] = [f"walking (gait score {s:.2f})" if np.isfinite(s) else f"not a stroke (p_stroke {x:.2f})"
                     for x, s in zip(p, g)]
    return out


def type_accuracy(true: np.ndarray, pred: np.ndarray, labels) -> tuple:
    """Accuracy over all strokes and the confusion matrix (rows true, columns predicted, ``labels`` order)."""
    index = {c: i for i, c in enumerate(labels)}
    m = np.zeros((len(labels), len(labels)), dtype=int)
    ti = np.array([index[c] for c in true], dtype=int)
    pi = np.array([index.get(c, -1) for c in pred], dtype=int)
    ok = pi >= 0
    np.add.at(m, (ti[ok], pi[ok]), 1)
    return (float(np.mean(np.asarray(true) == np.asarray(pred))) if len(true) else math.nan), m
