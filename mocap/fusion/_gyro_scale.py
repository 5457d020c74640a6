"""Gyro-scale estimation: the gyro's scale-factor / misalignment matrix from the optical rotations.

Over chains of consecutive frame pairs (``span`` s long) the optical rotation between a chain's end
frames is compared with the gyro's, fitted as ``θ_opt ≈ (I + M) θ_gyro + h δb_g`` (robust least
squares, :func:`mocap.fusion.huber_lstsq`); the caller corrects the gyro to ``(I + M) ω`` when ``M``
is identified, and refines the correction from the filter's innovations
(:mod:`mocap.fusion._gyro_scale_refinement`: the chains' ``M`` carries the optical orientations'
rate-dependent errors, 0.4 % on a 12-stroke session). The test is the lever arm's (:func:`mocap.fusion.estimate_mount`): a delete-one-block
jackknife over enough contiguous blocks for the 6 entries of the symmetric ``M`` (Hotelling's T²,
:func:`mocap.fusion.jackknife_p_value`), and the fits with and without ``M`` predicting each block
left out (the held-out gain). ``M`` is symmetric (scale factors and axis non-orthogonality): a
rotation of the gyro's axes is the mount rotation's, which turns the accelerometer with them; it is
fitted as a nuisance (with all 9 entries tested, a 0.2° mount error was taken as a gyro
misalignment: faults.py --short seed 0, 2.8x nominal).
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..base import multiply_into, rotations as quat
from ._kernels import call_noting_compile
from ._robust import held_out_test, huber_lstsq


def frame_pair_chains(th_opt, th_gyro, h, index, length) -> tuple:
    """Chains of ``length`` consecutive frame pairs (a pair's ``index`` one more than the one before),
    one starting at every pair: the design (C, 3, 12) over ``[M row-major, δb_g]``, the data (C, 3)
    ``log(R_gyroᵀ R_opt)`` (rad, sensor frame at the chain's end) and the gyro's rotation (C, 3) rad.

    The gyro's rotation over the chain is the product of its pairs' ``exp(θ_c)``; a correction ``δ_c =
    M θ_c + h_c δb_g`` of pair ``c``, applied at its midpoint (``exp(θ_c/2) exp(δ_c) exp(θ_c/2)``:
    the first-order commutator terms cancel), turns the chain's end by ``(exp(θ_c/2) B_c)ᵀ δ_c``,
    ``B_c`` the pairs after ``c``. The optical noise of a chain is that of its two end frames while its
    rotation grows with its length, so a chain pins ``M`` far better than one pair.
    """
    P = len(h)
    starts = np.flatnonzero(index[length - 1:] - index[:P - length + 1] == length - 1)
    n = len(starts)
    A = np.zeros((n, 3, 12))
    after = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))          # quaternion of the pairs after c
    opt = after.copy()
    # every pair's exp once (the chains share pairs), the products in compiled code
    call_noting_compile(_chain_products, quat.exp(0.5 * th_gyro), quat.exp(th_gyro), quat.exp(th_opt),
                        np.require(th_gyro, float, "CW"), np.require(h, float, "CW"), starts.astype(np.int64),
                        int(length), A, after, opt)
    return A, quat.log(quat.multiply(quat.conjugate(after), opt)), quat.log(after)


@njit(cache=True)
def _chain_products(half, gyro_q, opt_q, th_gyro, h, starts, length, A, after, opt):
    """:func:`frame_pair_chains`'s loop over the pairs of every chain, last pair first: the design ``A`` (C, 3,
    12), the gyro's rotation ``after`` and the optical one ``opt`` (C, 4) accumulated in place from the
    pairs' quaternions ``exp(θ_gyro / 2)``, ``exp(θ_gyro)``, ``exp(θ_opt)`` (P, 4) (the numpy
    products of :mod:`mocap.base.rotations` written out: the same sums in the same order)."""
    q, Ra = np.empty(4), np.empty((3, 3))
    for c in range(length - 1, -1, -1):
        for s in range(len(starts)):
            k = starts[s] + c
            multiply_into(half[k], after[s], q)
            w, x, y, z = q[0], q[1], q[2], q[3]          # Ra = to_matrix(q)ᵀ
            Ra[0, 0], Ra[1, 0], Ra[2, 0] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
            Ra[0, 1], Ra[1, 1], Ra[2, 1] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
            Ra[0, 2], Ra[1, 2], Ra[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
            for i in range(3):
                for j in range(3):
                    for m in range(3):
                        A[s, i, 3 * j + m] += Ra[i, j] * th_gyro[k, m]
                    A[s, i, 9 + j] += Ra[i, j] * h[k]
            multiply_into(gyro_q[k], after[s], after[s])
            multiply_into(opt_q[k], opt[s], opt[s])


_SYMMETRIC = np.zeros((9, 6))
"""``vec(M) = _SYMMETRIC m`` (row-major) for the symmetric ``M`` of ``m = [M₀₀, M₁₁, M₂₂, M₀₁, M₀₂, M₁₂]``."""
for _k, (_i, _j) in enumerate([(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]):
    _SYMMETRIC[3 * _i + _j, _k] = _SYMMETRIC[3 * _j + _i, _k] = 1.0


def symmetric(m) -> np.ndarray:
    """The symmetric matrix (3, 3) of its 6 entries ``m = [M₀₀, M₁₁, M₂₂, M₀₁, M₀₂, M₁₂]``."""
    return (_SYMMETRIC @ np.asarray(m, float)).reshape(3, 3)


_ROTATION = np.zeros((9, 3))
"""``vec(M) = _ROTATION φ`` for the antisymmetric ``M = [φ]×``: a rotation ``φ`` of the gyro's axes."""
for _k, (_i, _j) in enumerate([(2, 1), (0, 2), (1, 0)]):
    _ROTATION[3 * _i + _j, _k], _ROTATION[3 * _j + _i, _k] = 1.0, -1.0


def estimate_gyro_scale(th_opt, th_gyro, h, index=None, span=0.6, min_angle=0.05, blocks=40, block_rows=8,
                        alpha=1e-3, max_error=0.05) -> dict:
    """Gyro scale-factor / misalignment matrix from frame pairs: ``θ_opt ≈ (I + M) θ_gyro + h δb_g``.

    Parameters
    ----------
    th_opt, th_gyro : ndarray (P, 3)
        Rotation vector between two optical frames seen by the optical tracker and by the
        (bias-corrected) gyro, sensor frame (rad). h (P,) their intervals (s).
    index : ndarray (P,) of int, optional
        Each pair's interval number: pairs whose numbers differ by one are consecutive (default:
        all are).
    span : float
        Length of the chains of consecutive pairs compared (s; :func:`frame_pair_chains`). Single pairs
        (33 ms) rotate 0.05-0.3 rad against 0.01 rad of optical noise: on a fault-free 6-stroke
        session their ``M`` came out 10-15 mrad with p 4e-7, a timing-like mismatch, while 0.6 s
        chains give p 0.3-0.7 there. Longer chains break more often at optical dropouts.
    min_angle : float
        Only chains rotating at least this much (rad) are used.
    blocks, block_rows : int
        At most ``blocks`` contiguous blocks of chains (in time order) for the jackknife and the
        held-out fits, at least ``block_rows`` chains each; fewer than 12 blocks (twice the
        parameters): not tested. The jackknife covariance has ``blocks − 1`` degrees of
        freedom: the rule before tested 9 entries against 10 blocks, barely of full rank and a
        meaningless test (Hotelling's F(9, 1); its χ² ≥ 45 was never reached by real faults).
    alpha : float
        ``M`` must differ from zero beyond its uncertainty at this p-value of ``mᵀ Σ⁻¹ m``
        (``Σ`` the jackknife covariance; F(6, blocks − 6)), ``m`` the 6 entries of ``M``.
    max_error : float
        Entries of ``M`` beyond this are implausible for a calibrated gyro: not applied.

    The correction must also improve the fit where it was not fitted: the robust (Huber) loss of
    each left-out block's residuals, summed over the blocks, must be lower with ``M`` than without by
    more than its own standard error (``held_out_gain`` > ``held_out_gain_sigma``).

    Measured on the captured inputs of simulated sessions (8 players on their own and the forehand
    rig, seeds 0-2, 6 strokes: 57; 8 players, seeds 0-1, 12 strokes: 16): fault-free, none identified
    (lowest p 1.2e-3); with the gyro reading ``(I + E) ω``, found on 6 / 12 strokes: 4-5 mrad
    symmetric misalignment 31/56 and 10/16, 0.5 % on every axis 26/56 and 10/16, +2/-1.5/+1 % 14/56
    and 8/16, 1 % on x alone 0/56 and 3/16 (a short session pins ``M`` to a few mrad at best).
    Without the rotation columns a 0.2° mount error left by the estimate before the filter was
    taken as a gyro scale error (faults.py --short, default seed 0: 2.3x nominal; with them 1.17x).

    Returns
    -------
    dict
        ``matrix`` M (3, 3), ``scale_error`` its diagonal, ``misalignment_rms_rad`` RMS of the
        off-diagonal, ``sigma`` (3, 3) their jackknife standard deviations, ``chi2`` and its ``p_value``,
        ``held_out_gain`` / ``held_out_gain_sigma`` (rad²), ``rms_rad`` / ``rms_rad_fitted`` the
        robust RMS mismatch per chain without / with ``M``, ``pairs``, ``chains`` (rotating ones),
        ``chain_length`` (pairs), ``blocks``, ``identified``.
    """
    th_opt, th_gyro, h = np.asarray(th_opt, float), np.asarray(th_gyro, float), np.asarray(h, float)
    index = np.arange(len(h)) if index is None else np.asarray(index)
    length = max(1, int(round(span / float(np.median(h))))) if len(h) else 1
    A, y, th = frame_pair_chains(th_opt, th_gyro, h, index, length) if len(h) >= length else (np.zeros((0, 3, 12)),) * 3
    sel = np.linalg.norm(th, axis=1) >= min_angle
    blocks = min(int(blocks), int(sel.sum()) // block_rows)
    out = {"pairs": len(h), "chains": int(sel.sum()), "chain_length": length, "identified": False}
    if blocks < 12:                     # twice the parameters: F(6, blocks - 6) has some power
        return out
    # tested: the symmetric M; nuisance: a rotation of the axes (the mount rotation left by its estimate
    # before the filter, to a few tenths of a degree) and the gyro bias
    A, y = np.concatenate([A[sel][:, :, :9] @ _SYMMETRIC, A[sel][:, :, :9] @ _ROTATION, A[sel][:, :, 9:]], axis=2), y[sel]
    x, res, _ = huber_lstsq(A, y)
    _, res0, _ = huber_lstsq(A[:, :, 6:], y)
    e = np.linalg.norm(res, axis=1)
    test = held_out_test(A, y, x, e, 6, blocks)
    cov, chi2, p_value = test["cov"], test["chi2"], test["p_value"]
    gain, gain_sigma = test["held_out_gain"], test["held_out_gain_sigma"]
    M = symmetric(x[:6])
    off = M[~np.eye(3, dtype=bool)]
    out.update({"matrix": M, "scale_error": np.diag(M), "misalignment_rms_rad": float(np.sqrt(np.mean(off**2))),
                "sigma": (_SYMMETRIC @ np.sqrt(np.diag(cov))).reshape(3, 3), "chi2": chi2, "p_value": p_value,
                "held_out_gain": gain, "held_out_gain_sigma": gain_sigma, "blocks": int(blocks),
                "rms_rad": float(np.sqrt(np.median(np.sum(res0**2, axis=1)))),
                "rms_rad_fitted": float(np.sqrt(np.median(e**2))),
                "identified": bool(p_value < alpha and gain > gain_sigma and np.abs(M).max() <= max_error)})
    return out
