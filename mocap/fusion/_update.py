"""The Kalman measurement update of the error state, with a per-block Mahalanobis gate.

The update is the textbook one of ``filterpy.kalman.KalmanFilter.update`` (``K = P Hᵀ S⁻¹``,
``x += K ν``, ``P -= K S Kᵀ``) on a measurement that touches only ``[δp, δθ]``, the first six
error-state columns; ``tests/mocap/test_eskf.py`` checks it against filterpy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import chdtri

from ..base import solve_spd
from ._kernels import gated_update


def chi2_gate(dof: int, prob: float) -> float:
    """Chi-square quantile used as a Mahalanobis gate."""
    return float(chdtri(dof, 1.0 - prob))


@dataclass
class UpdateResult:
    """Outcome of one gated update.

    Attributes
    ----------
    dx : ndarray (15,) or None
        Error-state correction (None if every block was gated).
    nis : float
        ``νᵀ S⁻¹ ν`` of the accepted blocks.
    dof : int
        Their dimension.
    ok : ndarray (m // block,) bool
        Accepted blocks.
    hph : ndarray (m,)
        Diagonal of ``H P Hᵀ`` (the predicted part of the innovation variance).
    P : ndarray (15, 15) or None
        Posterior covariance (None if every block was gated).
    """

    dx: np.ndarray | None
    nis: float
    dof: int
    ok: np.ndarray
    hph: np.ndarray
    P: np.ndarray | None

    @property
    def accepted(self) -> bool:
        """At least one block passed the gate."""
        return self.dx is not None


def _block_distances(S, nu, block):
    """Mahalanobis distances ``νᵀ S⁻¹ ν`` (nb,) of the ``block``-sized diagonal blocks of ``S``."""
    nb = len(nu) // block
    if nb <= 1:
        return np.array([nu @ solve_spd(S, nu)])
    ar = np.arange(nb)
    Sb = S.reshape(nb, block, nb, block)[ar, :, ar, :]
    nub = nu.reshape(nb, block)
    if block == 2:
        s_uu, s_uv, s_vv = Sb[:, 0, 0], Sb[:, 0, 1], Sb[:, 1, 1]
        nu_u, nu_v = nub[:, 0], nub[:, 1]
        return (s_vv * nu_u * nu_u - 2 * s_uv * nu_u * nu_v + s_uu * nu_v * nu_v) / (s_uu * s_vv - s_uv * s_uv)
    return np.einsum("ki,ki->k", nub, np.linalg.solve(Sb, nub[:, :, None])[:, :, 0])


def kalman_update(P, H6, nu, rdiag, block, gate, rfull=None) -> UpdateResult:
    """Kalman measurement update of the error state with a per-block Mahalanobis gate.

    Parameters
    ----------
    P : ndarray (15, 15)
        Prior covariance.
    H6 : ndarray (m, 6)
        Measurement Jacobian w.r.t. ``[δp, δθ]``.
    nu : ndarray (m,)
        Innovation ``z - h(x)``.
    rdiag : ndarray (m,)
        Measurement noise variances (used unless ``rfull``).
    block : int
        Size of an independently gated observation (2 pixel, 3 marker, 6 pose); ``m % block == 0``.
    gate : float
        Chi-square threshold on each block's ``νᵀ S⁻¹ ν``.
    rfull : ndarray (m, m), optional
        Full measurement covariance.

    Returns
    -------
    UpdateResult
    """
    PHt = P[:, 0:6] @ H6.T                      # (15, m)
    HPHt = H6 @ PHt[0:6]
    S = HPHt + (np.diag(rdiag) if rfull is None else rfull)
    ok = _block_distances(S, nu, block) <= gate
    hph = HPHt.diagonal()
    if not ok.any():
        return UpdateResult(None, 0.0, 0, ok, hph, None)
    if not ok.all():
        rows = np.repeat(ok, block)
        S = S[rows][:, rows]
        PHt = PHt[:, rows]
        nu = nu[rows]
    X = solve_spd(S, np.column_stack([nu, PHt.T]))
    dx = PHt @ X[:, 0]
    P = P - PHt @ X[:, 1:]
    return UpdateResult(dx, float(nu @ X[:, 0]), len(nu), ok, hph, 0.5 * (P + P.T))


_NO_FULL = np.zeros((0, 0))


def kalman_update_compiled(P, H6, nu, rdiag, block, gate, rfull=None) -> UpdateResult:
    """:func:`kalman_update` by the compiled kernel (:func:`mocap.fusion._kernels.gated_update`);
    falls back to :func:`kalman_update` when an innovation covariance is not positive definite."""
    m = len(nu)
    P_out, dx = np.empty_like(P), np.empty(len(P))
    ok, hph = np.zeros(max(m // block, 1), bool), np.empty(m)
    status, nis, dof = gated_update(P, H6, nu, rdiag, _NO_FULL if rfull is None else rfull, block, gate, P_out, dx,
                                    ok, hph)
    if status < 0:
        return kalman_update(P, H6, nu, rdiag, block, gate, rfull)
    if status == 0:
        return UpdateResult(None, 0.0, 0, ok, hph, None)
    return UpdateResult(dx, nis, dof, ok, hph, P_out)
