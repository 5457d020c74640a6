"""mocap.inertial: inertial navigation of the paddle IMU.

Owns strapdown integration (:func:`integrate`, :func:`integrate_backward`, the sensor → paddle
mount transform), IMU preintegration between epochs (:func:`build_grid`, :func:`preintegrate`,
after Forster et al. 2017) and the bridging of clipped (saturated) readings. Imports
:mod:`mocap.base`.
"""
from ._strapdown import (chain, integrate, integrate_backward, integrate_interval_values, interpolate_cubic,
                         rotation_increments, sensor_to_paddle)
from ._preintegration import Deltas, Grid, build_grid, deltas_in_chunks, partial_deltas, preintegrate
from ._clipping import reconstruct_clipped

__all__ = ["chain", "integrate", "integrate_backward", "integrate_interval_values", "interpolate_cubic",
           "rotation_increments", "sensor_to_paddle", "Deltas", "Grid", "build_grid", "deltas_in_chunks", "partial_deltas", "preintegrate",
           "reconstruct_clipped"]
