"""The filter's state: error-state layout, nominal state, the start state and the forward pass.

Nominal state: IMU-point position ``p`` and velocity ``v`` (world, m, m/s), orientation ``R``
(sensor → world), gyro bias ``b_g`` (rad/s) and accelerometer bias ``b_a`` (m/s²), both sensor
frame. Error state (15): ``[δp, δθ, δb_g, δb_a, δv]`` with ``R_true = R Exp(δθ)`` (a sensor-frame,
right perturbation; Solà 2017, "Quaternion kinematics for the error-state Kalman filter").
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..inertial import Grid

IP, IT, IBG, IBA, IV = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
"""Error-state layout: ``[δp, δθ, δb_g, δb_a, δv]`` (δp and δθ first: every measurement touches only
those six columns, so ``P[:, :6]`` is a view; δθ, δb_g, δb_a are contiguous for Φ)."""

N_ERROR = 15
"""Size of the error state."""


@dataclass
class InitialState:
    """Nominal state and covariance at the first epoch (IMU point, world frame)."""

    t: float
    p: np.ndarray
    v: np.ndarray
    R: np.ndarray
    bg: np.ndarray
    ba: np.ndarray
    P: np.ndarray


@dataclass
class NominalState:
    """The filter's current nominal state (IMU point; world frame except the sensor-frame biases)."""

    p: np.ndarray
    v: np.ndarray
    R: np.ndarray
    bg: np.ndarray
    ba: np.ndarray

    @classmethod
    def start(cls, init: InitialState) -> "NominalState":
        """A copy of the start state's nominal part, as float arrays."""
        return cls(init.p.astype(float).copy(), init.v.astype(float).copy(), init.R.astype(float).copy(),
                   init.bg.astype(float).copy(), init.ba.astype(float).copy())


@dataclass
class ForwardPass:
    """What the forward filter leaves for the smoother and the output stage.

    Attributes (E = number of epochs)
    ----------
    grid : Grid
        IMU samples with the epoch times inserted.
    t : ndarray (E,)
        Epoch times (s).
    p, v : ndarray (E, 3)
        Posterior nominal IMU-point position / velocity, world (m, m/s).
    R : ndarray (E, 3, 3)
        Posterior nominal sensor → world rotation.
    bg, ba : ndarray (E, 3)
        Posterior nominal biases, sensor frame.
    dx : ndarray (E, 15)
        Error-state correction applied at each epoch (zero without an update).
    gain : ndarray (E-1, 15, 15) float32, or GainStore
        RTS gain ``C_k = P⁺_k Φ_kᵀ (P⁻_{k+1})⁻¹`` (a long pass's: in a temporary file, see
        ``ErrorStateKF.spill_gains_mb``).
    P_diag : ndarray (E, 15) float32
        Posterior variances.
    P_pose : ndarray (E, 6, 6) float32
        Posterior covariance of ``[δp, δθ]``; (0, 6, 6) unless ``ErrorStateKF.pose_covariance``.
    nis, dof : ndarray (E,)
        Normalised innovation squared of each epoch's update and its degrees of freedom (0: none).
    n_obs, n_gated : ndarray (E,) int
        Observation blocks offered and rejected by the gate at each epoch.
    innov : dict
        Per-kind innovation records for statistics / noise estimation: ``kind``, and per
        observation ``nu`` (innovation), ``hph`` (diagonal of ``H P Hᵀ``) and ``ok`` (accepted);
        see :meth:`mocap.fusion.MeasurementModel.innovations`. Empty without a measurement model.
    recoveries : int
        Times the filter reopened its covariance after consecutive fully rejected frames.
    associated : int
        Pixel observations the filter labelled itself from raw blobs.
    """

    grid: Grid
    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    R: np.ndarray
    bg: np.ndarray
    ba: np.ndarray
    dx: np.ndarray
    gain: np.ndarray
    P_diag: np.ndarray
    P_pose: np.ndarray
    nis: np.ndarray
    dof: np.ndarray
    n_obs: np.ndarray
    n_gated: np.ndarray
    innov: dict = field(default_factory=dict)
    recoveries: int = 0
    associated: int = 0
