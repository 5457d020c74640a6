"""patterns: curvature compaction, PCA, knots, stroke patterns, retargeting, export.

Imports mocap and segment only. Implementation in the submodules; the public names are
re-exported here.
"""
from .compaction import compact_curve, compact_strokes
from .pca import StrokePCA, align_strokes
from .knots import pca_knots, select_knots, uniform_knots, knot_error
from .pattern import StrokePattern
from .generalize import ExtrapolationWarning, LWRMap, ScorePredictor, condition_on_hit
from .patternset import PatternSet, learn
from .export import export, select_pattern, servo_trajectory

__all__ = ["compact_curve", "compact_strokes", "StrokePCA", "align_strokes", "pca_knots", "select_knots",
           "uniform_knots", "knot_error", "StrokePattern", "ExtrapolationWarning", "LWRMap", "ScorePredictor",
           "condition_on_hit", "PatternSet", "learn", "export", "select_pattern", "servo_trajectory"]
