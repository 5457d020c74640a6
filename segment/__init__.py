"""segment: the Gaussian stopping detector and stroke segmentation (imports mocap only).

Implementation in the submodules; the public names are re-exported here.
"""
from .strokes import EULER_SEQ, SEGMENT_COLUMNS, StrokeSet
from .features import imu_features, lagged_features, speed_features, trajectory_from_poses
from .detector import DegenerateFitWarning, StoppingDetector
from .segmentation import (apply_hysteresis, extract_strokes, inside_segments, score_segments, segment, segment_features,
                           segment_imu, segment_recording, segment_trajectory)
from .resample import resample_strokes
from .baselines import ShoeDetector, ThresholdDetector, shoe_statistic

__all__ = ["EULER_SEQ", "SEGMENT_COLUMNS", "StrokeSet", "imu_features", "lagged_features", "speed_features",
           "trajectory_from_poses", "DegenerateFitWarning", "StoppingDetector", "apply_hysteresis",
           "extract_strokes", "inside_segments", "score_segments", "segment", "segment_features", "segment_imu",
           "segment_recording", "segment_trajectory", "resample_strokes", "ShoeDetector", "ThresholdDetector",
           "shoe_statistic"]
