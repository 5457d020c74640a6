"""mocap: the capture rig — recordings, simulation, optical tracking, inertial navigation, fusion.

Frames and conventions: SI units; world = table frame, z up; quaternions ``[w, x, y, z]``
rotating paddle → world (see :mod:`mocap.quaternion`). The submodules hold the implementation;
the names a notebook user needs are re-exported here.
"""
from .errors import InputError
from .rig import Camera, ImuSpec, Paddle, Rig, load_rig, look_at, DEFAULT_RIG, DATA_DIR
from .recording import Recording, load_recording, summarize
from .trajectory import Trajectory
from .simulate import simulate_session, render_frames
from .blobs import BlobDetector, BlobTracker, detect_blobs, detect_recording
from .triangulation import triangulate, undistort
from .pose import align_frames, kabsch, umeyama
from .optical import OpticalObservations, optical_observations, optical_trajectory
from .calibration import calibrate_rig
from .c3d import import_c3d, read_c3d
from .strapdown import integrate
from .fusion import FusionResult, fuse
from .evaluation import trajectory_errors

__all__ = [
    "InputError", "Camera", "ImuSpec", "Paddle", "Rig", "load_rig", "look_at", "DEFAULT_RIG", "DATA_DIR",
    "Recording", "load_recording", "summarize", "Trajectory", "simulate_session", "render_frames",
    "BlobDetector", "BlobTracker", "detect_blobs", "detect_recording", "triangulate", "undistort",
    "align_frames", "kabsch", "umeyama", "OpticalObservations", "optical_observations", "optical_trajectory",
    "calibrate_rig", "import_c3d", "read_c3d", "integrate", "FusionResult", "fuse", "trajectory_errors",
]
