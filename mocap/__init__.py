"""mocap: the capture rig — recordings, simulation, optical tracking, inertial navigation, fusion.

Frames and conventions: SI units; world = table frame, z up; quaternions ``[w, x, y, z]``
rotating paddle → world (see :mod:`mocap.quaternion`).
"""
from .errors import InputError
from .rig import Camera, ImuSpec, Paddle, Rig, load_rig, DEFAULT_RIG, DATA_DIR
from .recording import Recording, load_recording
from .trajectory import Trajectory

__all__ = ["InputError", "Camera", "ImuSpec", "Paddle", "Rig", "load_rig", "DEFAULT_RIG", "DATA_DIR",
           "Recording", "load_recording", "Trajectory"]
