"""Defaults the app layer supplies to the stages: the stroke patterns used when none are given."""
from __future__ import annotations

from mocap.io import DATA_DIR, load_recording
from patterns.patternset import PatternSet, learn
from segment.segmentation import segment_recording


def default_patterns() -> PatternSet:
    """Stroke patterns learned from the committed sample recording (``data/sample``: 8 simulated
    backhand strokes, truth stream; load → segment → learn) — used when no patterns.json is given."""
    strokes = segment_recording(load_recording(DATA_DIR / "sample"), "truth").strokes
    return learn(strokes)
