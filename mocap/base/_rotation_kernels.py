"""Compiled rotation conversions (numba, ``cache=True``) for :mod:`mocap.base.rotations`.

:func:`matrix_checks` and :func:`markley_quaternions` do what ``scipy.spatial.transform.Rotation.from_matrix``
does for a stack of matrices (the determinant and orthogonality checks, then F. L. Markley's
"Unit quaternion from rotation matrix", 2008), in one compiled pass instead of some twenty numpy
passes over the stack; same results to rounding (``tests/mocap/test_rotations.py``).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def matrix_checks(m, det, orthogonal):
    """Per matrix of ``m`` (N, 3, 3): the determinant into ``det`` (N,) and whether ``m mᵀ`` is
    the identity within scipy's tolerance (``isclose``, atol 1e-12, rtol 1e-5) into ``orthogonal``."""
    for i in range(m.shape[0]):
        a = m[i]
        det[i] = (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
                  - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
                  + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))
        ok = True
        for r in range(3):
            for c in range(3):
                g = a[r, 0] * a[c, 0] + a[r, 1] * a[c, 1] + a[r, 2] * a[c, 2]
                e = 1.0 if r == c else 0.0
                if not abs(g - e) <= 1e-12 + 1e-5 * e:
                    ok = False
        orthogonal[i] = ok


@njit(cache=True)
def markley_quaternions(m, out):
    """``[w, x, y, z]`` unit quaternions (``w ≥ 0``) of the orthogonal matrices ``m`` (N, 3, 3) into
    ``out`` (N, 4): the largest of the trace and the diagonal picks the formula (the first on ties)."""
    q = np.empty(4)
    for i in range(m.shape[0]):
        a = m[i]
        tr = a[0, 0] + a[1, 1] + a[2, 2]
        choice, best = 0, a[0, 0]
        for k, val in ((1, a[1, 1]), (2, a[2, 2]), (3, tr)):
            if val > best:
                choice, best = k, val
        if choice == 0:       # q is [x, y, z, w] here, as scipy's
            q[0], q[1], q[2], q[3] = 1 - tr + 2 * a[0, 0], a[1, 0] + a[0, 1], a[2, 0] + a[0, 2], a[2, 1] - a[1, 2]
        elif choice == 1:
            q[0], q[1], q[2], q[3] = a[1, 0] + a[0, 1], 1 - tr + 2 * a[1, 1], a[2, 1] + a[1, 2], a[0, 2] - a[2, 0]
        elif choice == 2:
            q[0], q[1], q[2], q[3] = a[2, 0] + a[0, 2], a[2, 1] + a[1, 2], 1 - tr + 2 * a[2, 2], a[1, 0] - a[0, 1]
        else:
            q[0], q[1], q[2], q[3] = a[2, 1] - a[1, 2], a[0, 2] - a[2, 0], a[1, 0] - a[0, 1], 1 + tr
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        sign = -1.0 if q[3] < 0 else 1.0
        out[i, 0] = sign * q[3] / n
        out[i, 1] = sign * q[0] / n
        out[i, 2] = sign * q[1] / n
        out[i, 3] = sign * q[2] / n
