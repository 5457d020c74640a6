"""Axis slips of a typed IMU mount: the refined mount resolved to the session's value with a slip.

A mount quaternion typed by hand goes wrong most often by an axis slip: the sensor's axes taken
for others (``x`` for ``y``, a sign), i.e. the true sensor → paddle rotation is the typed one
composed with one of the 24 proper rotations that map coordinate axes onto signed axes (the
cube's rotation group), in the paddle frame (``S R_typed``) or in the sensor frame
(``R_typed S``). The rotation refined from the innovations (:func:`mocap.fusion._mount_refinement.refine_mount`)
is left with a statistical error of a few hundredths of a degree on a short session, and the fused
orientation inherits most of it. When the refined rotation is consistent, within its own
covariance, with the typed mount and exactly one slip, that slip is used: the same test as the
integer-ambiguity fixing of carrier-phase positioning (the candidates are ≥ 90° apart, so at
most one can pass), with the data deciding whether a slip explains them — any other rotation is
kept as refined. The identity is a candidate too: a rotation estimate before the filter that,
refined (with the lever arm, when that was corrected as well: the two are coupled), is consistent
with session.json's own mount is withdrawn.
"""
from __future__ import annotations

import itertools

import numpy as np

from ..base import rotations as quat
from ..optical import relabelling_rotations


def _cube_rotations() -> np.ndarray:
    """The 24 signed permutation matrices with determinant +1, (24, 3, 3)."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            M = np.zeros((3, 3))
            M[np.arange(3), perm] = signs
            if np.linalg.det(M) > 0:
                out.append(M)
    return np.array(out)


CUBE = _cube_rotations()
"""The 24 proper rotations of the cube group (3, 3) each."""


def axis_slip(R_refined, cov, R_typed, threshold=11.34) -> dict | None:
    """The typed mount with an axis slip, when it is consistent with the refined mount.

    Parameters
    ----------
    R_refined : ndarray (3, 3)
        Refined sensor → paddle rotation.
    cov : ndarray (3, 3)
        Covariance of its error ``δθ`` (``R_true = R_refined exp(δθ)``, sensor frame, rad²).
    R_typed : ndarray (3, 3)
        The session.json sensor → paddle rotation.
    threshold : float
        χ² (3 dof) bound of the consistency test (11.34: 1 % false rejection).

    Returns
    -------
    dict or None
        None when no candidate passes; else ``R`` (3, 3) the resolved mount, ``identity`` (it is
        ``R_typed`` itself: session.json's mount fits), ``frame`` (``"paddle"``: ``S R_typed``,
        ``"sensor"``: ``R_typed S``), ``slip_rotvec_deg`` (3,) the slip ``S`` as a rotation vector
        (deg) and ``chi2`` of the test, ``difference_rad`` (3,) the resolved mount relative to the
        refined one (sensor frame).
    """
    try:
        info = np.linalg.inv(np.asarray(cov, float))
    except np.linalg.LinAlgError:
        return None
    R_typed = np.asarray(R_typed, float)
    cands = np.concatenate([CUBE @ R_typed, R_typed @ CUBE])          # (48, 3, 3)
    d = quat.log(quat.from_matrix(np.asarray(R_refined, float).T @ cands))
    chi2 = np.einsum("ni,ij,nj->n", d, info, d)
    k = int(np.argmin(chi2))
    S = CUBE[k % 24]
    if chi2[k] >= threshold:
        return None
    identity = bool(np.allclose(S, np.eye(3)))
    return {"R": cands[k], "identity": identity, "frame": "none" if identity else "paddle" if k < 24 else "sensor",
            "slip_rotvec_deg": np.rad2deg(quat.log(quat.from_matrix(S))), "chi2": float(chi2[k]),
            "difference_rad": d[k]}


def _layout_turns(m):
    """The layout's symmetry turns ``S`` (K, 3, 3) and offsets ``c`` (K, 3): ``S m + c`` maps it onto itself."""
    S = relabelling_rotations(m, np.ones(len(m), bool), 1e-3)
    return S, m.mean(0) - np.einsum("kij,j->ki", S, m.mean(0))


def hidden_turns(markers, p, tol=3e-3) -> list:
    """The marker layout's symmetry turns that leave the IMU position (nearly) in place: a mount
    rotation typed off by one of them turns the tracked paddle frame with it (see
    :func:`symmetry_turn`) and, the lever arm not showing it either, cannot be found.

    Parameters
    ----------
    markers : ndarray (M, 3)
        Marker positions, paddle frame (m).
    p : ndarray (3,)
        The IMU position, paddle frame (m).
    tol : float
        :func:`symmetry_turn`'s tolerance: turns moving ``p`` less than ``2 tol`` (m) are hidden.

    Returns
    -------
    list of ndarray (3,)
        Their rotation vectors (deg, paddle frame); empty for an asymmetric layout.
    """
    m = np.asarray(markers, float)
    if len(m) < 3:
        return []
    S, c = _layout_turns(m)
    moved = np.linalg.norm(np.einsum("kij,j->ki", S, np.asarray(p, float)) + c - p, axis=1)
    return [np.rad2deg(quat.log(quat.from_matrix(S[k]))) for k in np.flatnonzero(moved < 2 * tol)]


def symmetry_turn(markers, p_typed, p_used, tol=3e-3) -> dict | None:
    """A lever-arm correction that is the marker layout's symmetry acting on the typed IMU position.

    With a layout symmetric under a turn ``S`` (a square: 90° about the face normal) the optical
    stage tells its labellings apart by the IMU's "up" seen through the typed mount
    (:mod:`mocap.optical._gravity`); a mount typed ``S`` off (``R_typed = S R_true``, paddle
    frame) then turns the tracked paddle frame by ``S`` (``R_tracked = R Sᵀ``), every datum but the
    lever arm stays consistent, and the lever arm shows it: the IMU's position in the turned frame
    is the typed one turned, ``S p + c`` (``S m + c`` mapping the layout onto itself; the turns are
    a group, so ``Sᵀ`` is among them too).

    Parameters
    ----------
    markers : ndarray (M, 3)
        Marker positions, paddle frame (m).
    p_typed, p_used : ndarray (3,)
        session.json's IMU position and the corrected one, paddle frame (m).
    tol : float
        Largest distance (m) between ``p_used`` and the turned position.

    Returns
    -------
    dict or None
        ``S`` (3, 3) the turn (paddle frame; the mount in the right frame is ``Sᵀ R_used``, the
        IMU position there the typed one), ``angle_deg`` of the turn, ``rotvec_deg`` (3,) paddle
        frame, ``distance_m``; None when no symmetry of the layout (other than the identity)
        explains the correction.
    """
    m = np.asarray(markers, float)
    if len(m) < 3:
        return None
    S, c = _layout_turns(m)
    if not len(S):
        return None
    p, q = np.asarray(p_typed, float), np.asarray(p_used, float)
    dist = np.linalg.norm(np.einsum("kij,j->ki", S, p) + c - q, axis=1)
    k = int(np.argmin(dist))
    rot = quat.log(quat.from_matrix(S[k]))
    if dist[k] > tol or np.linalg.norm(rot) < 1e-6 or np.linalg.norm(q - p) < 2 * tol:
        return None
    return {"S": S[k], "angle_deg": float(np.rad2deg(np.linalg.norm(rot))), "rotvec_deg": np.rad2deg(rot),
            "distance_m": float(dist[k])}
