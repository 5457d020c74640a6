"""mocap.fusion: IMU + optical fusion.

Owns the error-state Kalman filter and its measurement models, the RTS smoother, the filter's
initialisation, the estimators run before it (time-offset, lever-arm/mount and gyro-scale
estimation), the IMU-rate output and :func:`fuse`. Imports :mod:`mocap.base`, :mod:`mocap.io`,
:mod:`mocap.inertial` and :mod:`mocap.optical`.
"""
from ._state import IBA, IBG, IP, IT, IV, N_ERROR, ForwardPass, InitialState, NominalState
from ._update import UpdateResult, chi2_gate, kalman_update
from ._measurement import Linearisation, MeasurementModel, PaddleInSensorFrame
from ._pixels import PixelModel, StackedCameras
from ._markers import MarkerModel
from ._poses import PoseModel
from ._propagation import Propagation
from ._filter import KINDS, MODELS, ErrorStateKF, SharedPreintegration, measurement_model
from ._gain_store import GainStore
from ._smoother import rts_corrections, rts_gain, smooth
from ._initialisation import initial_state, rest_mask, tilt_from_accel
from ._robust import (effective_blocks, held_out_refits, huber_lstsq, jackknife_covariance, jackknife_p_value,
                      wald_chi2, weighted_jackknife_covariance)
from ._gyro_scale import estimate_gyro_scale, frame_pair_chains
from ._mount import MountData, estimate_mount, untested_warnings
from ._mount_rotation import estimate_mount_rotation
from ._mount_slip import axis_slip, hidden_turns, symmetry_turn
from ._mount_check import check_stated_mount
from ._mount_correction import untested_mount_warning
from ._noise import imu_noise, matched_variances
from ._accel_offset import accel_timing, estimate_accel_offset
from ._time_offset import corrected_times, estimate_time_offset, refine_time_offset
from ._output import imu_rate_states, imu_rate_trajectory, paddle_trajectory
from ._warnings import warn
from ._camera_check import camera_residuals, no_pose_cause, repair_cameras, with_refitted_cameras
from ._camera_offsets import camera_clock_offsets, camera_imu_offsets, with_camera_clocks
from ._divergence import FusionDiverged, check_divergence, likely_cause, windowed_nis
from ._fuse import MODES, FusionResult, fuse

__all__ = ["IBA", "IBG", "IP", "IT", "IV", "N_ERROR", "ForwardPass", "InitialState", "NominalState", "UpdateResult",
           "chi2_gate", "kalman_update", "Linearisation", "MeasurementModel", "PaddleInSensorFrame", "PixelModel",
           "StackedCameras", "MarkerModel", "PoseModel", "Propagation", "KINDS", "MODELS", "ErrorStateKF", "measurement_model", "rts_corrections", "rts_gain", "smooth",
           "initial_state", "rest_mask", "tilt_from_accel", "huber_lstsq", "jackknife_covariance", "wald_chi2", "weighted_jackknife_covariance", "estimate_gyro_scale", "MountData",
           "estimate_mount",
           "estimate_time_offset", "estimate_accel_offset", "accel_timing", "imu_rate_states", "imu_rate_trajectory", "paddle_trajectory", "MODES", "FusionResult", "fuse",
           "warn", "camera_clock_offsets", "camera_imu_offsets", "with_camera_clocks", "camera_residuals", "no_pose_cause", "repair_cameras", "with_refitted_cameras", "estimate_mount_rotation", "corrected_times", "refine_time_offset", "FusionDiverged", "check_divergence", "likely_cause", "windowed_nis"]
from ._kernels import interp_columns  # noqa: E402
__all__ += ["interp_columns", "GainStore", "axis_slip", "check_stated_mount", "symmetry_turn", "hidden_turns",
            "SharedPreintegration", "imu_noise", "jackknife_p_value", "effective_blocks",
            "untested_mount_warning", "untested_warnings", "matched_variances", "held_out_refits", "frame_pair_chains"]
from ._innovation_timing import coarse_line, coarse_scan, innovation_timing  # noqa: E402
from ._epoch_loop import compiled_loop_signatures  # noqa: E402
__all__ += ["innovation_timing", "coarse_scan", "coarse_line", "compiled_loop_signatures"]
