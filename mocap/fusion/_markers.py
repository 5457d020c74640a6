"""The 3-D marker measurement model: each labelled triangulated marker, world frame.

Observation: ``z = p + R s_m`` for marker ``m`` (sensor-frame offset ``s_m`` from the IMU), so
``H = [I, −R [s_m]×]``; noise ``marker_sigma`` per world axis; each marker gated on its own (3 dof).
"""
from __future__ import annotations

import numpy as np

from ._measurement import Linearisation, MeasurementModel
from ._model_kernels import update_markers
from ._update import chi2_gate


class MarkerModel(MeasurementModel):
    """Labelled triangulated markers (3-D blocks).

    Parameters
    ----------
    obs : OpticalObservations
        Uses ``markers3d`` (F, M, 3), world frame (m), NaN = missing.
    geometry : PaddleInSensorFrame
    marker_sigma : float or ndarray (3,)
        Noise per world axis (m).
    gate_prob : float

    Recorded per frame and marker: ``nu``, ``hph`` (F, M, 3), ``ok`` (F, M).
    """

    kind = "markers3d"
    block = 3
    unit = "m (x, y, z world)"
    noise_floor = (2e-5,) * 3

    @classmethod
    def build(cls, obs, geometry, cameras, params, blobs=None, frames=None):
        return cls(obs, geometry, params.marker_sigma, params.gate_prob)

    @staticmethod
    def noise_parameters(sigma):
        return {"marker_sigma": sigma}

    @staticmethod
    def noise_report(params):
        return {"marker_sigma_m": params.marker_sigma}

    def __init__(self, obs, geometry, marker_sigma, gate_prob):
        self.geometry = geometry
        self.markers3d = np.asarray(obs.markers3d, float)
        n_markers = len(geometry.markers)
        sigma = np.broadcast_to(np.asarray(marker_sigma, float), (3,))
        self.rdiag = np.tile(sigma**2, n_markers)
        self.gate = chi2_gate(3, gate_prob)
        self.nu = np.full(self.markers3d.shape, np.nan)
        self.hph = np.full(self.markers3d.shape, np.nan)
        self.ok = np.zeros(self.markers3d.shape[:2], bool)
        self.H = np.zeros((n_markers, 3, 6))
        self.H[:, :, 0:3] = np.eye(3)

    def linearise(self, frame, x, P):
        seen = np.isfinite(self.markers3d[frame]).all(1)
        if not seen.any():
            return None
        idx = np.nonzero(seen)[0]
        self.H[:, :, 3:6] = -(x.R @ self.geometry.markers_skew)
        nu = self.markers3d[frame][idx] - self.geometry.markers_world(x.p, x.R)[idx]
        return Linearisation(self.H[idx].reshape(-1, 6), nu.reshape(-1), self.rdiag[: 3 * len(idx)],
                             where=(frame, idx))

    def kernel(self) -> tuple:
        """The compiled update (:func:`mocap.fusion._model_kernels.update_markers`) and its arrays."""
        g = self.geometry
        return update_markers, (np.ascontiguousarray(self.markers3d), self.rdiag, self.nu, self.hph, self.ok, g.markers_T, g.markers_skew)

    def record(self, lin, result):
        frame, idx = lin.where
        self.nu[frame, idx] = lin.nu.reshape(-1, 3)
        self.hph[frame, idx] = result.hph.reshape(-1, 3)
        self.ok[frame, idx] = result.ok
