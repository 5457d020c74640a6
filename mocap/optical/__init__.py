"""mocap.optical: optical tracking of the paddle's IR markers.

Owns blob detection and tracking in raw frames, undistortion and triangulation, marker labelling,
rigid-body pose estimation, the frame-by-frame optical tracker (:class:`OpticalObservations`,
:func:`optical_observations`, :func:`optical_trajectory`) and camera calibration from chessboard
views (:func:`calibrate_rig`) and the session bundle adjustment of camera extrinsics
(:func:`refine_extrinsics`). Imports :mod:`mocap.base` and :mod:`mocap.io`.
"""
from ._blobs import (BlobDetector, Blobs, BlobTracker, adaptive_threshold, check_image, detect_blobs,
                     detect_recording)
from ._triangulation import (Candidates, correspond, epipolar_distance, refine_points, reprojection_error,
                             triangulate, triangulate_dlt, undistort)
from ._pose import (align_frames, kabsch, pose_from_markers, project_normalized, refine_pose_reprojection,
                    umeyama)
from ._labelling import Labels, MarkerLabeller, label_by_prediction, pad_by_frame, triad_rotation
from ._observations import OpticalObservations, blob_table, group_camera_rows, group_times
from ._tracking import OpticalTracker, optical_observations
from ._consistency import inconsistent_poses
from ._pose_prior import acceleration_scale, carry_labels, orientation_prior, run_priors
from ._relabellings import alternative_chi2, alternative_orientations, relabelling_rotations
from ._stagger import stagger_motion
from ._optical_trajectory import optical_trajectory
from ._chessboard import Chessboard, board_on_table, close_views, random_views, render_calibration_set, render_view
from ._camera_calibration import calibrate_rig, find_corners, save_rig, scan_folder
from ._bundle import associated_observations, refine_extrinsics, with_extrinsics

__all__ = ["BlobDetector", "Blobs", "BlobTracker", "adaptive_threshold", "check_image", "detect_blobs",
           "detect_recording", "Candidates", "correspond", "epipolar_distance", "refine_points",
           "reprojection_error", "triangulate", "triangulate_dlt", "undistort", "align_frames", "kabsch",
           "pose_from_markers", "project_normalized", "refine_pose_reprojection", "umeyama",
           "Labels", "MarkerLabeller", "label_by_prediction", "pad_by_frame", "triad_rotation",
           "OpticalObservations", "OpticalTracker", "inconsistent_poses", "acceleration_scale", "orientation_prior",
           "run_priors", "carry_labels", "alternative_chi2", "alternative_orientations", "relabelling_rotations", "stagger_motion", "blob_table", "group_camera_rows", "group_times",
           "optical_observations",
           "optical_trajectory", "Chessboard", "board_on_table", "close_views", "random_views",
           "render_calibration_set", "render_view", "calibrate_rig", "find_corners", "save_rig", "scan_folder",
           "associated_observations", "refine_extrinsics", "with_extrinsics"]
