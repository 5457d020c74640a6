"""Rotations: vectorised unit-quaternion algebra and SO(3) matrices, the project's only such module.

Convention (stated once for all of strokelab): quaternions are ``[w, x, y, z]`` arrays of unit
norm that rotate body-frame vectors into the world frame, ``v_world = q ⊗ v_body ⊗ q*``.
Every function broadcasts over leading axes: a ``(..., 4)`` array is a stack of quaternions and
a ``(..., 3)`` array a stack of vectors. Conversions to and from other representations go
through :mod:`scipy.spatial.transform` where speed does not matter (:func:`to_scipy`,
:func:`from_scipy`).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions with ``w >= 0`` (the canonical hemisphere). Shape ``(..., 4)``."""
    q = np.asarray(q, dtype=float)
    if q.shape == (4,):                     # one quaternion: the same sum of squares (in order) and
        w, x, y, z = q.tolist()             # quotients of its floats
        n = math.sqrt(w * w + x * x + y * y + z * z)
        if n != 0.0:                        # (zero: numpy's nan quotients, below)
            w, x, y, z = w / n, x / n, y / n, z / n
            return np.array([-w, -x, -y, -z] if w < 0 else [w, x, y, z])
    # np.linalg.norm(q, axis=-1, keepdims=True)'s arithmetic (sqrt of add.reduce of the squares)
    # without its dispatch: the same numbers
    q = q / np.sqrt(np.add.reduce(q * q, axis=-1, keepdims=True))
    return np.where(q[..., :1] < 0, -q, q)


def multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p ⊗ q`` (apply ``q`` first, then ``p``). Shapes ``(..., 4)``."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    one = p.shape == q.shape == (4,)        # one pair: the same products of their floats
    pw, px, py, pz = p.tolist() if one else (p[..., 0], p[..., 1], p[..., 2], p[..., 3])
    qw, qx, qy, qz = q.tolist() if one else (q[..., 0], q[..., 1], q[..., 2], q[..., 3])
    if one:
        return np.array([pw * qw - px * qx - py * qy - pz * qz, pw * qx + px * qw + py * qz - pz * qy,
                         pw * qy - px * qz + py * qw + pz * qx, pw * qz + px * qy - py * qx + pz * qw])
    # written into one array (np.stack of the components is several times slower on small arrays)
    out = np.empty(p.shape if p.shape == q.shape else np.broadcast_shapes(p.shape, q.shape))
    out[..., 0] = pw * qw - px * qx - py * qy - pz * qz
    out[..., 1] = pw * qx + px * qw + py * qz - pz * qy
    out[..., 2] = pw * qy - px * qz + py * qw + pz * qx
    out[..., 3] = pw * qz + px * qy - py * qx + pz * qw
    return out


def conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion). Shape ``(..., 4)``."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (body frame, ``(..., 3)``) by ``q`` into the world frame."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    # one quaternion (4,): its components as floats (the same products as with 0-d arrays, without
    # their per-operation overhead)
    w, x, y, z = q.tolist() if q.shape == (4,) else (q[..., 0], q[..., 1], q[..., 2], q[..., 3])
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    # t = 2 u × v;  v' = v + w t + u × t  (written out: np.cross is slow on small arrays; written
    # into one array, as in multiply)
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    out = np.empty(v.shape if q.shape == (4,) else np.broadcast_shapes(q.shape[:-1], v.shape[:-1]) + (3,))
    out[..., 0] = vx + w * tx + (y * tz - z * ty)
    out[..., 1] = vy + w * ty + (z * tx - x * tz)
    out[..., 2] = vz + w * tz + (x * ty - y * tx)
    return out


def rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate world-frame vectors ``v`` into the body frame of ``q`` (``q* ⊗ v ⊗ q``)."""
    return rotate(conjugate(q), v)


def exp(rotvec: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation vector (axis × angle, rad). ``(..., 3)`` → ``(..., 4)``.

    Uses the Taylor series below 1e-4 rad so that tiny increments stay exact to float precision.
    """
    rotvec = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    half = 0.5 * angle
    small = angle < 1e-4
    safe = np.where(small, 1.0, angle)
    sinc = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / safe)
    return np.concatenate([np.cos(half), rotvec * sinc], axis=-1)


def log(q: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of unit quaternions, angle in ``[0, π]``. ``(..., 4)`` → ``(..., 3)``."""
    q = normalize(q)
    w = np.clip(q[..., :1], -1.0, 1.0)
    u = q[..., 1:]
    s = np.linalg.norm(u, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, w)
    small = s < 1e-8
    scale = np.where(small, 2.0 / np.where(w == 0, 1.0, w), angle / np.where(small, 1.0, s))
    return u * scale


def angle_between(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotation angle (rad, in ``[0, π]``) of ``p* ⊗ q``. Shapes ``(..., 4)`` → ``(...)``."""
    d = np.abs(np.sum(normalize(p) * normalize(q), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` (body → world) of quaternions ``(..., 4)``."""
    q = np.asarray(q, dtype=float)
    if q.shape == (4,):                     # one quaternion: the same products of its floats
        w, x, y, z = q.tolist()
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0], m[..., 0, 1], m[..., 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    m[..., 1, 0], m[..., 1, 1], m[..., 1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    m[..., 2, 0], m[..., 2, 1], m[..., 2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return m


def from_matrix(m: np.ndarray) -> np.ndarray:
    """Quaternions ``(..., 4)`` (``w >= 0``) of rotation matrices ``(..., 3, 3)``.

    As scipy's ``Rotation.from_matrix`` (a non-positive determinant is a ValueError; a matrix not
    orthogonal to 1e-12 is replaced by its nearest rotation, ``U Vᵀ`` of its SVD), in compiled code.
    """
    from ._rotation_kernels import markley_quaternions, matrix_checks
    m = np.asarray(m, dtype=float)
    flat = np.ascontiguousarray(m.reshape(-1, 3, 3))
    det, orthogonal = np.empty(len(flat)), np.empty(len(flat), bool)
    matrix_checks(flat, det, orthogonal)
    if np.any(det <= 0):
        i = int(np.flatnonzero(det <= 0)[0])
        raise ValueError(f"Non-positive determinant (left-handed or null coordinate frame) in rotation matrix {i}: "
                         f"{flat[i]}.")
    if not orthogonal.all():
        U, _, Vt = np.linalg.svd(flat[~orthogonal], full_matrices=False)
        flat = flat.copy()
        flat[~orthogonal] = U @ Vt
    q = np.empty((len(flat), 4))
    markley_quaternions(flat, q)
    return q.reshape(m.shape[:-2] + (4,))


def slerp(t: np.ndarray, q: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Quaternions ``(M, 4)`` (``w >= 0``) interpolated by slerp from ``q`` ``(N, 4)`` at the increasing
    times ``t`` ``(N,)`` to ``tq`` ``(M,)`` within ``[t[0], t[-1]]``, as ``scipy.spatial.transform.Slerp``
    (shortest rotation between neighbours), in compiled code."""
    from ._rotation_kernels import slerp_into
    t = np.ascontiguousarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    q = np.ascontiguousarray(q / np.linalg.norm(q, axis=1, keepdims=True))
    tq = np.ascontiguousarray(np.asarray(tq, dtype=float).reshape(-1))
    if len(t) < 2 or not np.all(np.diff(t) > 0):
        raise ValueError("slerp needs at least two strictly increasing times")
    if len(tq) and (tq.min() < t[0] or tq.max() > t[-1]):
        raise ValueError("slerp: interpolation times outside the key times")
    out = np.empty((len(tq), 4))
    slerp_into(np.require(t, float, "CW"), np.require(q, float, "CW"), np.require(tq, float, "CW"), out)
    return out


def to_scipy(q: np.ndarray) -> Rotation:
    """A scipy ``Rotation`` from ``[w, x, y, z]`` quaternions."""
    q = np.asarray(q, dtype=float)
    return Rotation.from_quat(q[..., [1, 2, 3, 0]])


def from_scipy(rotation: Rotation) -> np.ndarray:
    """``[w, x, y, z]`` quaternions (``w >= 0``) from a scipy ``Rotation``."""
    xyzw = rotation.as_quat()
    return normalize(xyzw[..., [3, 0, 1, 2]])


def make_continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 so consecutive quaternions lie in the same hemisphere. ``(N, 4)``."""
    q = np.array(q, dtype=float)
    if len(q) < 2:
        return q
    flips = np.sum(q[1:] * q[:-1], axis=-1) < 0
    if not flips.any():
        return q                            # (the signs times one: the same numbers)
    sign = np.concatenate([[1.0], np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)])
    return q * sign[:, None]


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric cross-product matrices ``[v×]`` ``(..., 3, 3)`` of vectors ``(..., 3)``."""
    v = np.asarray(v, dtype=float)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    out = np.zeros(v.shape + (3,))
    out[..., 0, 1], out[..., 0, 2] = -z, y
    out[..., 1, 0], out[..., 1, 2] = z, -x
    out[..., 2, 0], out[..., 2, 1] = -y, x
    return out


# ---------------------------------------------------------------- rotation matrices (SO(3))
def log_matrix(M: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of one rotation matrix ``M`` (3, 3): the SO(3) logarithm.

    Closed form from the trace and the antisymmetric part; near π it falls back to the quaternion
    route (:func:`log` of :func:`from_matrix`), which stays accurate there.
    """
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    w = 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])
    s = math.sqrt(float(w @ w))
    a = math.atan2(s, max(min(c, 1.0), -1.0))
    if s < 1e-9:
        return w
    if a > 3.0:  # near π: fall back to the robust conversion
        return log(from_matrix(M))
    return w * (a / s)


def exp_small(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a small rotation vector ``phi`` (3,), second-order series
    ``I + [φ]× + ½ [φ]×²`` (not orthonormal to third order: callers re-orthonormalise)."""
    K = skew(phi)
    return np.eye(3) + K + 0.5 * (K @ K)


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """One Newton step of ``R ← R (3 I − RᵀR) / 2`` towards the nearest rotation (3, 3)."""
    return R @ (1.5 * np.eye(3) - 0.5 * (R.T @ R))


def exp_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of rotation vectors ``(..., 3)`` (rad): Rodrigues' formula via :func:`exp`."""
    return to_matrix(exp(rotvec))


def rx(a) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` about x by angles ``a (...)`` (rad)."""
    c, s = np.cos(a), np.sin(a)
    o, i = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([i, o, o], -1), np.stack([o, c, -s], -1), np.stack([o, s, c], -1)], -2)


def ry(a) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` about y by angles ``a (...)`` (rad)."""
    c, s = np.cos(a), np.sin(a)
    o, i = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, o, s], -1), np.stack([o, i, o], -1), np.stack([-s, o, c], -1)], -2)


def rz(a) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` about z by angles ``a (...)`` (rad)."""
    c, s = np.cos(a), np.sin(a)
    o, i = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, -s, o], -1), np.stack([s, c, o], -1), np.stack([o, o, i], -1)], -2)


def rpy_matrix(rpy) -> np.ndarray:
    """Fixed-axis roll-pitch-yaw (URDF ``rpy``, rad) → rotation matrix ``Rz(y) Ry(p) Rx(r)``, shape (3, 3)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimal rotation quaternion (4,) taking the direction of vector ``a`` (3,) onto that of ``b``."""
    # np.linalg.norm's and np.cross's arithmetic, without their overhead (one pair per call)
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    a, b = a / np.sqrt(a.dot(a)), b / np.sqrt(b.dot(b))
    axis = cross(a, b)
    s = np.sqrt(axis.dot(axis))
    angle = np.arctan2(s, np.dot(a, b))
    return exp(axis / s * angle) if s > 1e-12 else np.array([1.0, 0.0, 0.0, 0.0])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of ``(..., 3)`` arrays, broadcast (``np.cross`` is ~10× slower on small arrays)."""
    out = np.empty(a.shape if a.shape == b.shape else np.broadcast_shapes(a.shape, b.shape))
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    out[..., 0] = ay * bz - az * by
    out[..., 1] = az * bx - ax * bz
    out[..., 2] = ax * by - ay * bx
    return out
