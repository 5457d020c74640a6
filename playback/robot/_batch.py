"""Compiled per-sample queries of a whole joint trajectory in one call (numba, ``cache=True``):
the arm–body distance of every posture (:func:`body_distances`), for the dynamics' per-tick output.

Frames and units as in :mod:`playback.robot._arm` (table frame, m, rad).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ._distance import body_witnesses
from ._kernels import chain_kinematics


@njit(cache=True)
def body_distances(Q, H, axes_local, tip, arm_link, arm_frame, arm_start, arm_vertices, arm_radius, arm_center,
                   arm_bound, links, body_start, body_vertices, body_radius, body_center, body_bound, reach, wk,
                   wlocal, wN, wbody, wd, wP, world, scratch, iscratch, arm_axis_start, arm_faces, arm_axes,
                   body_axis_start, body_faces, body_axes, M, origins, axes, p, R, J, out):
    """Minimum arm–body distance (m) of each posture ``Q`` (N, 7) into ``out`` (N,).

    Per row the same calls as :meth:`~playback.robot.Arm.body_distance` (the compiled chain, then
    :func:`~playback.robot._distance.body_witnesses` within ``reach``): ``reach`` where no body point
    is nearer, NaN where a penetration has no unique answer (the caller asks pybullet for those rows).
    The arguments between ``tip`` and ``reach`` are the arm's shape arrays, after ``reach`` its
    witness outputs, scratch and axis arrays (:attr:`~playback.robot.Arm.shape_arrays`), then the
    chain's work arrays (``M (7, 4, 4)``, ``origins``, ``axes (7, 3)``,
    ``p (3,)``, ``R (3, 3)``, ``J (6, 7)``).
    """
    for i in range(Q.shape[0]):
        chain_kinematics(Q[i], H, axes_local, tip, M, origins, axes, p, R, J)
        C = body_witnesses(M, arm_link, arm_frame, arm_start, arm_vertices, arm_radius, arm_center, arm_bound,
                           links, body_start, body_vertices, body_radius, body_center, body_bound, reach, wk,
                           wlocal, wN, wbody, wd, wP, world, scratch, iscratch, arm_axis_start, arm_faces,
                           arm_axes, body_axis_start, body_faces, body_axes)
        if C < 0:
            out[i] = np.nan
        elif C == 0:
            out[i] = reach
        else:
            d = wd[0]
            for c in range(1, C):
                if wd[c] < d:
                    d = wd[c]
            out[i] = d
