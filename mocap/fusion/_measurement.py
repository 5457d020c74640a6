"""What every measurement model of the filter shares, and the choice of model by kind.

A measurement model owns one kind of optical observation: its set-up (arrays prepared once per
run), its linearisation at an epoch (innovation ``ν = z − h(x̂)`` and Jacobian ``H`` w.r.t.
``[δp, δθ]``, the first six error-state columns), its noise and gate, and the record of its
innovations. Kinds: ``pixels`` (:mod:`mocap.fusion._pixels`), ``markers3d``
(:mod:`mocap.fusion._markers`), ``pose`` (:mod:`mocap.fusion._poses`). To add one, subclass
:class:`MeasurementModel` and register it in :data:`mocap.fusion.MODELS`.

A point fixed on the paddle at ``s`` (sensor frame, relative to the IMU origin) is at
``x = p + R s`` in the world, so ``∂x/∂δp = I`` and ``∂x/∂δθ = −R [s]×``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..base import rotations as quat


@dataclass
class PaddleInSensorFrame:
    """The paddle's markers and mount seen from the IMU (sensor frame), for the measurement models.

    Attributes
    ----------
    R_ps : ndarray (3, 3)
        Sensor → paddle rotation.
    r_p : ndarray (3,)
        IMU origin, paddle frame (m).
    r_s : ndarray (3,)
        IMU origin, sensor frame (m); ``r_skew`` its cross-product matrix.
    markers : ndarray (M, 3)
        Markers relative to the IMU origin, sensor frame (m); ``markers_T`` (3, M) its transpose,
        ``markers_skew`` (M, 3, 3) their cross-product matrices.
    """

    R_ps: np.ndarray
    r_p: np.ndarray
    r_s: np.ndarray
    r_skew: np.ndarray
    markers: np.ndarray
    markers_T: np.ndarray
    markers_skew: np.ndarray

    @classmethod
    def of(cls, paddle) -> "PaddleInSensorFrame":
        m_p = paddle.markers
        R_ps = quat.to_matrix(np.asarray(paddle.imu_quaternion, float))
        r_p = np.asarray(paddle.imu_position, float)
        r_s = R_ps.T @ r_p
        s_m = (m_p - r_p) @ R_ps if len(m_p) else np.zeros((0, 3))
        return cls(R_ps, r_p, r_s, quat.skew(r_s), s_m, s_m.T.copy(),
                   quat.skew(s_m) if len(m_p) else np.zeros((0, 3, 3)))

    def markers_world(self, p, R) -> np.ndarray:
        """Marker positions (M, 3), world frame (m), for the IMU point ``p`` and rotation ``R``."""
        return p + (R @ self.markers_T).T


@dataclass
class Linearisation:
    """One epoch's linearised measurement: ``ν ≈ H [δp, δθ] + noise``.

    Attributes
    ----------
    H : ndarray (m, 6)
        Jacobian w.r.t. ``[δp, δθ]``.
    nu : ndarray (m,)
        Innovation.
    rdiag : ndarray (m,)
        Noise variances; ``rfull`` (m, m) the full covariance when known (pose).
    where : object
        The model's own index of the observations (for :meth:`MeasurementModel.record`).
    valid : ndarray of bool or None
        Observations that can be used at all (e.g. in front of the camera); None = all.
    associated : int
        Observations the model labelled itself (pixels from raw blobs); not recorded.
    """

    H: np.ndarray
    nu: np.ndarray
    rdiag: np.ndarray
    where: object = None
    rfull: np.ndarray | None = None
    valid: np.ndarray | None = None
    associated: int = 0


class MeasurementModel:
    """Base class of the filter's measurement models (see the module docstring).

    Attributes
    ----------
    kind : str
        ``pixels``, ``markers3d`` or ``pose``.
    block : int
        Size of one independently gated observation.
    gate : float
        Chi-square threshold on each block's Mahalanobis distance.
    nu, hph : ndarray (..., block)
        Recorded innovations and diagonals of ``H P Hᵀ`` per observation (NaN: none).
    ok : ndarray of bool
        Observations accepted by the gate.
    """

    kind = ""
    block = 0
    unit = ""
    """Unit of the innovations (fusion.json ``innovations.unit``)."""
    noise_floor = ()
    """Smallest standard deviation per innovation component the noise estimation may return."""
    uses_raw_blobs = False
    """The model can label raw blobs itself (the filter is then given the recording's blob table)."""

    @classmethod
    def build(cls, obs, geometry, cameras, params, blobs=None, frames=None) -> "MeasurementModel":
        """The model for observations ``obs`` with the noise and gate of ``params`` (an ErrorStateKF);
        ``frames`` ``(f0, f1)``: only those optical frames will be linearised (None: all)."""
        raise NotImplementedError

    @staticmethod
    def observation_times(obs) -> np.ndarray:
        """Time (s) of each recorded observation, in the order of :attr:`nu`."""
        return np.asarray(obs.t)

    @staticmethod
    def noise_parameters(sigma) -> dict:
        """Filter parameters for estimated standard deviations ``sigma`` per innovation component."""
        raise NotImplementedError

    @staticmethod
    def noise_report(params) -> dict:
        """The model's noise setting in ``params`` for fusion.json ``noise``."""
        raise NotImplementedError

    def linearise(self, frame: int, x, P) -> Linearisation | None:
        """The linearised measurement of optical ``frame`` at nominal state ``x`` with prior ``P``
        (None: nothing to update with)."""
        raise NotImplementedError

    def kernel(self) -> tuple | None:
        """``(update, arrays)`` for the compiled epoch loop (:mod:`mocap.fusion._model_kernels`), or
        None: the filter then runs its Python loop."""
        return None

    def record(self, lin: Linearisation, result) -> None:
        """Keep the innovations of ``lin`` and the gate's verdict (an :class:`UpdateResult`)."""
        raise NotImplementedError

    def innovations(self) -> dict:
        """``kind``, ``nu``, ``hph``, ``ok`` (see :attr:`mocap.fusion.ForwardPass.innov`)."""
        return {"kind": self.kind, "nu": self.nu, "hph": self.hph, "ok": self.ok}

