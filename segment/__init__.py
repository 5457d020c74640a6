"""segment: the Gaussian stopping detector and stroke segmentation (imports mocap only).

Implementation in the submodules; the public names are re-exported here. The entry point is
:func:`segment_features` (with the helpers :func:`segment_trajectory`, :func:`segment_imu` and
:func:`segment_recording`), which returns a :class:`Segmentation`.
"""
from .strokes import EULER_SEQ, SEGMENT_COLUMNS, StrokeSet
from .features import imu_features, lagged_features, speed_features, trajectory_from_poses
from .detector import DegenerateFitWarning, StoppingDetector
from .segmentation import (Segmentation, apply_hysteresis, inside_segments, score_segments, segment_features,
                           segment_imu, segment_recording, segment_trajectory)
from .resample import resample_strokes
from .baselines import ShoeDetector, ThresholdDetector, shoe_statistic

__all__ = ["EULER_SEQ", "SEGMENT_COLUMNS", "StrokeSet", "imu_features", "lagged_features", "speed_features",
           "trajectory_from_poses", "DegenerateFitWarning", "StoppingDetector", "Segmentation", "apply_hysteresis",
           "inside_segments", "score_segments", "segment_features", "segment_imu", "segment_recording",
           "segment_trajectory", "resample_strokes", "ShoeDetector", "ThresholdDetector", "shoe_statistic"]
