"""mocap.fusion: IMU + optical fusion.

Owns the error-state Kalman filter and its measurement models, the RTS smoother, the filter's
initialisation, the estimators run before it (time-offset, lever-arm/mount and gyro-scale
estimation), the IMU-rate output and :func:`fuse`. Imports :mod:`mocap.base`, :mod:`mocap.io`,
:mod:`mocap.inertial` and :mod:`mocap.optical`.
"""
from ._measurements import CameraSet, StackedCameras, chi2_gate, distort
from ._filter import IBA, IBG, IP, IT, IV, KINDS, ErrorStateKF, ForwardPass, InitialState, kalman_update
from ._smoother import rts_corrections, rts_gain, smooth
from ._initialisation import initial_state, rest_mask, tilt_from_accel
from ._mount import calibrate_mount, gyro_scale_check
from ._time_offset import estimate_time_offset
from ._output import imu_rate_states, paddle_trajectory
from ._fuse import MODES, FusionResult, fuse

__all__ = ["CameraSet", "StackedCameras", "chi2_gate", "distort", "IBA", "IBG", "IP", "IT", "IV", "KINDS",
           "ErrorStateKF", "ForwardPass", "InitialState", "kalman_update", "rts_corrections", "rts_gain", "smooth",
           "initial_state", "rest_mask", "tilt_from_accel", "calibrate_mount", "gyro_scale_check",
           "estimate_time_offset", "imu_rate_states", "paddle_trajectory", "MODES", "FusionResult", "fuse"]
