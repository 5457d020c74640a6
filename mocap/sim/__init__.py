"""mocap.sim: the session simulator.

Owns the synthetic strokes (paddle motion), the ideal and corrupted IMU, the cameras' blobs and
raw frames, and the writing of a simulated recording (:func:`simulate`, :func:`simulate_session`,
:func:`render_frames`). May import every other mocap sub-package, nothing outside mocap.
"""
from ._motion import LEVELS, STYLES, Motion, PaddleMotion, generate_motion
from ._players import PLAYERS, Player, mirror_motion, mirror_quaternion, player
from ._imu import ImuErrors, add_errors, ideal_imu
from ._optics import DROPOUT_RUN, burst_mask, camera_blobs, frame_times, project_markers
from ._placement import IN_VIEW_MIN, aim_point, facing_rig, frames_in_view, hit_frame
from ._rigs import LAYOUTS, camera_arc, hide_marker, led_axes, make_rig, offset_camera_clocks, stagger_offset
from ._session import (DEFAULT_DROPOUT_RATE, DEFAULT_PIXEL_NOISE, DEFAULT_SPURIOUS_RATE, render_frames, simulate,
                       simulate_session)

__all__ = ["LEVELS", "STYLES", "Motion", "PaddleMotion", "generate_motion", "ImuErrors", "add_errors",
           "ideal_imu", "DROPOUT_RUN", "burst_mask", "camera_blobs", "frame_times", "project_markers",
           "DEFAULT_DROPOUT_RATE", "DEFAULT_PIXEL_NOISE", "DEFAULT_SPURIOUS_RATE", "render_frames", "simulate",
           "simulate_session", "LAYOUTS", "camera_arc", "hide_marker", "led_axes", "make_rig", "offset_camera_clocks",
           "stagger_offset",
           "PLAYERS", "Player", "mirror_motion", "mirror_quaternion", "player",
           "IN_VIEW_MIN", "aim_point", "facing_rig", "frames_in_view", "hit_frame"]
