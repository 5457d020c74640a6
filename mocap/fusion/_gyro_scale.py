"""Gyro-scale estimation: the gyro's scale-factor / misalignment matrix from the optical rotations.

On frame pairs the optical rotation between two frames is compared with the gyro's, fitted as
``θ_opt ≈ (I + M) θ_gyro + h δb_g``; the caller corrects the gyro to ``(I + M) ω`` when ``M`` is
identified (significant by a block jackknife, lowering the mismatch, plausible in size).
"""
from __future__ import annotations

import numpy as np

from ._robust import jackknife_covariance, wald_chi2


def estimate_gyro_scale(th_opt, th_gyro, h, min_angle=0.05, blocks=10, significance=45.0,
                     min_improvement=0.02, max_error=0.05) -> dict:
    """Gyro scale-factor / misalignment matrix from frame pairs: ``θ_opt ≈ (I + M) θ_gyro + h δb_g``.

    Parameters
    ----------
    th_opt, th_gyro : ndarray (P, 3)
        Rotation vector between two optical frames seen by the optical tracker and by the
        (bias-corrected) gyro, sensor frame (rad). h (P,) their intervals (s).
    min_angle : float
        Only pairs rotating at least this much (rad) are used.
    significance : float
        Threshold on ``mᵀ Σ⁻¹ m`` over the 9 entries of ``M`` (χ² with 9 dof; 45 ≈ p < 1e-6),
        ``Σ`` the delete-one-block jackknife covariance.
    min_improvement : float
        The fit must lower the RMS rotation mismatch by at least this fraction.
    max_error : float
        Entries of ``M`` beyond this are implausible for a calibrated gyro: not applied.

    Returns
    -------
    dict
        ``matrix`` M (3, 3), ``scale_error`` its diagonal, ``misalignment_rms_rad`` RMS of the
        off-diagonal, ``sigma`` (3, 3) jackknife standard deviations, ``chi2``, ``rms_rad`` /
        ``rms_rad_fitted`` the RMS mismatch per pair before / after, ``identified``.
    """
    sel = np.linalg.norm(th_gyro, axis=1) >= min_angle
    out = {"pairs": int(sel.sum()), "identified": False}
    if sel.sum() < max(30, 10 * blocks):
        return out
    X = np.column_stack([th_gyro[sel], h[sel]])                   # (P, 4): M rows and δb_g
    Y = th_opt[sel] - th_gyro[sel]

    def fit(keep):
        return np.linalg.lstsq(X[keep], Y[keep], rcond=None)[0]     # (4, 3)

    W = fit(np.ones(len(X), bool))
    M = W[:3].T
    rms0 = float(np.sqrt(np.mean(np.sum((Y - np.outer(h[sel], W[3])) ** 2, axis=1))))
    rms1 = float(np.sqrt(np.mean(np.sum((Y - X @ W) ** 2, axis=1))))
    cov = jackknife_covariance(lambda keep: fit(keep)[:3].T.ravel(), len(X), blocks)
    chi2 = wald_chi2(M.ravel(), cov)
    off = M[~np.eye(3, dtype=bool)]
    out.update({"matrix": M, "scale_error": np.diag(M), "misalignment_rms_rad": float(np.sqrt(np.mean(off**2))),
                "sigma": np.sqrt(np.diag(cov)).reshape(3, 3), "chi2": chi2, "rms_rad": rms0, "rms_rad_fitted": rms1,
                "identified": bool(chi2 >= significance and rms1 <= (1.0 - min_improvement) * rms0
                                   and np.abs(M).max() <= max_error)})
    return out
