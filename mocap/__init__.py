"""mocap: the capture rig — recordings, simulation, optical tracking, inertial navigation, fusion.

Frames and conventions: SI units; world = table frame, z up; quaternions ``[w, x, y, z]``
rotating paddle → world (see :mod:`mocap.base.rotations`). Sub-packages, in import order:

- :mod:`mocap.base` — the shared base every stage may import: rotations, Trajectory, InputError,
  atomic writes;
- :mod:`mocap.io` — recordings, rig files, C3D;
- :mod:`mocap.inertial` — strapdown integration, preintegration;
- :mod:`mocap.optical` — blobs, triangulation, labelling, pose, camera calibration;
- :mod:`mocap.fusion` — the error-state filter, smoother and :func:`fuse`;
- :mod:`mocap.sim` — the session simulator.

The names a notebook user needs are re-exported here, imported on first use.
"""
from .base import exports, lazy_exports

__getattr__, __dir__ = lazy_exports(__name__, exports({
    ".base": "InputError Trajectory trajectory_errors",
    ".io": "Camera ImuSpec Paddle Rig load_rig look_at DEFAULT_RIG DATA_DIR Recording load_recording summarize "
           "import_c3d read_c3d",
    ".sim": "simulate simulate_session render_frames",
    ".optical": "BlobDetector BlobTracker detect_blobs detect_recording triangulate undistort align_frames kabsch "
                "umeyama OpticalObservations optical_observations optical_trajectory calibrate_rig",
    ".inertial": "integrate",
    ".fusion": "FusionResult fuse",
}))

__all__ = [
    "InputError", "Camera", "ImuSpec", "Paddle", "Rig", "load_rig", "look_at", "DEFAULT_RIG", "DATA_DIR",
    "Recording", "load_recording", "summarize", "Trajectory", "simulate", "simulate_session", "render_frames",
    "BlobDetector", "BlobTracker", "detect_blobs", "detect_recording", "triangulate", "undistort",
    "align_frames", "kabsch", "umeyama", "OpticalObservations", "optical_observations", "optical_trajectory",
    "calibrate_rig", "import_c3d", "read_c3d", "integrate", "FusionResult", "fuse", "trajectory_errors",
]
