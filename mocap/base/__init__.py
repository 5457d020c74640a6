"""mocap.base: the shared base every stage may import.

Owns the conventions the whole project shares: rotations (:mod:`mocap.base.rotations`, the one
small vectorised quaternion / SO(3) module; quaternions ``[w, x, y, z]`` rotating body → world),
the camera model (pinhole + Brown–Conrady distortion, its inverse), the :class:`Trajectory` that crosses stage boundaries, the one bad-input error type
(:class:`InputError`), the one atomic writer, and :func:`trajectory_errors`. It imports no other
mocap sub-package.
"""
from ._errors import InputError
from ._lazy import exports, lazy_exports

_WHERE = exports({
    "._atomic": "atomic_dir atomic_path write_bytes write_csv write_text",
    "._csv_writer": "OUTPUT_DIGITS write_numeric_csv",
    "._trajectory": "TRAJECTORY_COLUMNS=COLUMNS Trajectory",
    "._evaluation": "trajectory_errors",
    "._heap": "large_arrays_mapped release_freed_memory",
    "._camera": "distort distort_jacobian polish_undistorted project_pixels to_pixels undistort_pixels",
    "._splines": "QuinticSpline quintic_coefficients quintic_horner smoothstep smoothstep_derivatives",
    "._linalg": "even_indices row_norms solve_spd solve_spd_batch",
    "._linalg_kernels": "cholesky_into matmul_into matmul_t_into",
    "._rotation_kernels": "exp_times_into geodesic_blend_into multiply_into step_rotvecs_into",
})
_WHERE["rotations"] = (".rotations", None)
__getattr__, __dir__ = lazy_exports(__name__, _WHERE)
__all__ = ["exports", "lazy_exports", "rotations", "atomic_dir", "atomic_path", "write_bytes", "write_csv", "write_text", "OUTPUT_DIGITS", "write_numeric_csv", "InputError",
           "TRAJECTORY_COLUMNS", "Trajectory", "trajectory_errors", "even_indices", "row_norms", "solve_spd", "solve_spd_batch", "cholesky_into", "matmul_into", "matmul_t_into",
           "exp_times_into", "geodesic_blend_into", "multiply_into", "step_rotvecs_into",
           "QuinticSpline", "quintic_coefficients", "quintic_horner", "smoothstep", "smoothstep_derivatives", "large_arrays_mapped", "release_freed_memory", "distort", "distort_jacobian", "polish_undistorted", "project_pixels", "to_pixels", "undistort_pixels"]
