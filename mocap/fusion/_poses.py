"""The pose measurement model (loosely coupled): the optical tracker's paddle pose.

Observation: the paddle origin ``o = p − R r_s`` (``r_s`` the IMU origin in the sensor frame) and
the rotation ``R_meas = Exp(ν_θ) R R_psᵀ`` with the rotation residual in the world frame, so
``H = [[I, R [r_s]×], [0, R]]``; noise ``pose_sigma`` or the tracker's own 6×6 covariance; one
6-dof gate per frame.
"""
from __future__ import annotations

import numpy as np

from ..base import rotations as quat
from ._measurement import Linearisation, MeasurementModel
from ._model_kernels import update_pose
from ._update import chi2_gate


class PoseModel(MeasurementModel):
    """Optical paddle poses (one 6-D block per frame).

    Parameters
    ----------
    obs : OpticalObservations
        Uses ``p``, ``q``, ``pose_ok`` and, when present, ``pose_cov`` (F, 6, 6).
    geometry : PaddleInSensorFrame
    pose_sigma : ndarray (6,)
        Position and rotation noise per world axis (m, rad), used where ``pose_cov`` is missing.
    gate_prob : float

    Recorded per frame: ``nu``, ``hph`` (F, 6), ``ok`` (F,).
    """

    kind = "pose"
    block = 6
    unit = "m (position), rad (rotation, world)"
    noise_floor = (2e-5,) * 3 + (1e-5,) * 3

    @classmethod
    def build(cls, obs, geometry, cameras, params, blobs=None, frames=None):
        return cls(obs, geometry, params.pose_sigma, params.gate_prob)

    @staticmethod
    def noise_parameters(sigma):
        return {"pose_sigma": sigma}

    @staticmethod
    def noise_report(params):
        return {"pose_sigma": params.pose_sigma}

    def __init__(self, obs, geometry, pose_sigma, gate_prob):
        self.geometry = geometry
        self.position = np.asarray(obs.p, float)
        q = np.asarray(obs.q, float)
        self.seen = np.asarray(obs.pose_ok, bool) & np.isfinite(self.position).all(1) & np.isfinite(q).all(1)
        # the measured sensor → world rotation
        self.R_meas = quat.to_matrix(np.where(np.isfinite(q), q, [1.0, 0, 0, 0])) @ geometry.R_ps
        self.pose_cov = getattr(obs, "pose_cov", None)
        self.rdiag = np.asarray(pose_sigma, float) ** 2
        self.gate = chi2_gate(6, gate_prob)
        n = len(self.position)
        self.nu = np.full((n, 6), np.nan)
        self.hph = np.full((n, 6), np.nan)
        self.ok = np.zeros(n, bool)
        self.H = np.zeros((6, 6))
        self.H[0:3, 0:3] = np.eye(3)

    def linearise(self, frame, x, P):
        if not self.seen[frame]:
            return None
        g = self.geometry
        # rotation residual in the world frame: R_meas = Exp(ν) R_wp
        nu = np.concatenate([self.position[frame] - (x.p - x.R @ g.r_s), quat.log_matrix(self.R_meas[frame] @ x.R.T)])
        self.H[0:3, 3:6] = x.R @ g.r_skew
        self.H[3:6, 3:6] = x.R
        rfull = None
        if self.pose_cov is not None and np.isfinite(self.pose_cov[frame]).all():
            rfull = np.asarray(self.pose_cov[frame], float)
        return Linearisation(self.H, nu, self.rdiag, where=frame, rfull=rfull)

    def kernel(self) -> tuple:
        """The compiled update (:func:`mocap.fusion._model_kernels.update_pose`) and its arrays."""
        g = self.geometry
        cov = np.zeros((0, 6, 6)) if self.pose_cov is None else np.ascontiguousarray(self.pose_cov, float)
        return update_pose, (np.ascontiguousarray(self.position), self.R_meas, np.ascontiguousarray(self.seen), cov, self.rdiag, self.nu, self.hph, self.ok,
                             g.r_s, g.r_skew)

    def record(self, lin, result):
        self.nu[lin.where] = lin.nu
        self.hph[lin.where] = result.hph
        self.ok[lin.where] = bool(result.ok[0])
