"""mocap.base: the shared base every stage may import.

Owns the conventions the whole project shares: rotations (:mod:`mocap.base.rotations`, the one
small vectorised quaternion / SO(3) module; quaternions ``[w, x, y, z]`` rotating body → world),
the camera model (pinhole + Brown–Conrady distortion, its inverse), the :class:`Trajectory` that crosses stage boundaries, the one bad-input error type
(:class:`InputError`), the one atomic writer, and :func:`trajectory_errors`. It imports no other
mocap sub-package.
"""
from . import rotations
from ._atomic import atomic_dir, atomic_path, write_bytes, write_csv, write_text
from ._errors import InputError
from ._trajectory import COLUMNS as TRAJECTORY_COLUMNS, Trajectory
from ._evaluation import trajectory_errors
from ._camera import distort, distort_jacobian, polish_undistorted, project_pixels, to_pixels, undistort_pixels
from ._splines import QuinticSpline, smoothstep, smoothstep_derivatives
from ._linalg import solve_spd, solve_spd_batch

__all__ = ["rotations", "atomic_dir", "atomic_path", "write_bytes", "write_csv", "write_text", "InputError",
           "TRAJECTORY_COLUMNS", "Trajectory", "trajectory_errors", "solve_spd", "solve_spd_batch",
           "QuinticSpline", "smoothstep", "smoothstep_derivatives", "distort", "distort_jacobian", "polish_undistorted", "project_pixels", "to_pixels", "undistort_pixels"]
