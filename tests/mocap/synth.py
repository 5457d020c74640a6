"""Closed-form paddle motion with exact IMU readings, for the fusion tests.

The paddle moves on sums of sinusoids: position ``p(t) = c + Σ A sin(Ω t + φ)`` per axis and
orientation ``R(t) = Rz(α) Ry(β) Rx(γ) R0`` with sinusoidal angles, so velocity, angular velocity,
angular acceleration and acceleration are all analytic. The IMU readings (gyro, specific force in
the sensor frame, at the lever arm) follow exactly; optical observations (poses, labelled 3-D
markers, labelled pixels) are the true geometry plus optional Gaussian noise. This is test
scaffolding for the filter maths, independent of the project's simulator.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mocap.base import rotations as quat
from mocap.sim import PaddleMotion


@dataclass
class SinusoidMotion(PaddleMotion):
    """Sinusoidal paddle motion (a :class:`mocap.sim.PaddleMotion`: truth and IMU readings from its state).

    Attributes
    ----------
    centre : ndarray (3,)
        Mean position, world (m).
    amp, freq, phase : ndarray (K, 3)
        Position sinusoids per axis: amplitude (m), angular frequency (rad/s), phase (rad).
    ang_amp, ang_freq, ang_phase : ndarray (K, 3)
        Sinusoids of the angles (α, β, γ) about z, y, x (rad, rad/s, rad).
    r0 : ndarray (3, 3)
        Constant orientation multiplied on the right.
    """

    centre: np.ndarray = field(default_factory=lambda: np.array([-0.3, 0.15, 0.25]))
    amp: np.ndarray = field(default_factory=lambda: np.array([[0.25, 0.15, 0.10], [0.05, 0.04, 0.03]]))
    freq: np.ndarray = field(default_factory=lambda: np.array([[4.0, 5.0, 6.5], [17.0, 13.0, 11.0]]))
    phase: np.ndarray = field(default_factory=lambda: np.array([[0.3, 1.1, 2.0], [0.7, 0.2, 1.5]]))
    ang_amp: np.ndarray = field(default_factory=lambda: np.array([[0.8, 0.5, 0.6], [0.1, 0.15, 0.1]]))
    ang_freq: np.ndarray = field(default_factory=lambda: np.array([[3.5, 4.5, 6.0], [15.0, 12.0, 19.0]]))
    ang_phase: np.ndarray = field(default_factory=lambda: np.array([[0.0, 0.5, 1.0], [0.4, 0.9, 0.1]]))
    r0: np.ndarray = field(default_factory=lambda: quat.rx(np.array(-0.9)) @ quat.rz(np.array(0.4)))

    def _sin(self, t, a, f, ph, order):
        arg = t[:, None, None] * f[None] + ph[None]
        fn = [np.sin, np.cos, lambda x: -np.sin(x)][order]
        return np.sum(a[None] * f[None] ** order * fn(arg), axis=1)  # (N, 3)

    def state(self, t: np.ndarray) -> dict:
        """Exact kinematics at ``t`` (N,): the keys of :meth:`mocap.sim.PaddleMotion.state`, and ``R`` (N, 3, 3)."""
        t = np.asarray(t, dtype=float)
        p = self.centre + self._sin(t, self.amp, self.freq, self.phase, 0)
        v = self._sin(t, self.amp, self.freq, self.phase, 1)
        a = self._sin(t, self.amp, self.freq, self.phase, 2)
        ang = self._sin(t, self.ang_amp, self.ang_freq, self.ang_phase, 0)
        d1 = self._sin(t, self.ang_amp, self.ang_freq, self.ang_phase, 1)
        d2 = self._sin(t, self.ang_amp, self.ang_freq, self.ang_phase, 2)
        rz, ry, rx = quat.rz(ang[:, 0]), quat.ry(ang[:, 1]), quat.rx(ang[:, 2])
        ez = np.array([0.0, 0.0, 1.0])
        ey = rz @ np.array([0.0, 1.0, 0.0])
        ex = (rz @ ry) @ np.array([1.0, 0.0, 0.0])
        w = d1[:, :1] * ez + d1[:, 1:2] * ey + d1[:, 2:3] * ex
        w_z = d1[:, :1] * ez
        w_zy = w_z + d1[:, 1:2] * ey
        dw = (d2[:, :1] * ez + d2[:, 1:2] * ey + d1[:, 1:2] * np.cross(w_z, ey)
              + d2[:, 2:3] * ex + d1[:, 2:3] * np.cross(w_zy, ex))
        R = rz @ ry @ rx @ self.r0
        body = lambda x: np.einsum("nji,nj->ni", R, x)         # world → paddle frame
        return {"p": p, "v": v, "a": a, "R": R, "q": quat.make_continuous(quat.from_matrix(R)), "w": w, "alpha": dw,
                "w_body": body(w), "alpha_body": body(dw)}


class RestThenMove(SinusoidMotion):
    """:class:`SinusoidMotion` multiplied by a smooth envelope: at rest for ``rest`` s, then moving."""

    def __init__(self, rest: float = 1.0, ramp: float = 0.5, **kw):
        super().__init__(**kw)
        self.rest, self.ramp = rest, ramp

    def _env(self, t):
        # C^2 smoothstep-like envelope (septic), 0 before rest, 1 after rest + ramp.
        x = np.clip((t - self.rest) / self.ramp, 0.0, 1.0)
        e = x**4 * (35 - 84 * x + 70 * x**2 - 20 * x**3)
        de = (140 * x**3 - 420 * x**4 + 420 * x**5 - 140 * x**6) / self.ramp
        d2e = (420 * x**2 - 1680 * x**3 + 2100 * x**4 - 840 * x**5) / self.ramp**2
        return e, de, d2e

    def _sin(self, t, a, f, ph, order):
        # envelope e(t) times the sinusoids s(t) measured from their value at rest start
        s0 = super()._sin(t, a, f, ph, 0)
        e, de, d2e = (x[:, None] for x in self._env(t))
        if order == 0:
            return e * s0
        s1 = super()._sin(t, a, f, ph, 1)
        if order == 1:
            return de * s0 + e * s1
        s2 = super()._sin(t, a, f, ph, 2)
        return d2e * s0 + 2 * de * s1 + e * s2


@dataclass
class SyntheticObservations:
    """The fields of ``mocap.optical.OpticalObservations`` that the filter reads."""

    t: np.ndarray
    p: np.ndarray
    q: np.ndarray
    pose_ok: np.ndarray
    markers3d: np.ndarray
    pix_frame: np.ndarray
    pix_camera: np.ndarray
    pix_marker: np.ndarray
    pix_uv: np.ndarray
    pose_cov: np.ndarray | None = None


def observe(motion: SinusoidMotion, t: np.ndarray, rig, pixel_sigma=0.0, pos_sigma=0.0, rot_sigma=0.0,
            marker_sigma=0.0, seed=0) -> SyntheticObservations:
    """Optical observations of ``motion`` at frame times ``t`` (F,) with Gaussian noise.

    Pixels are the projections of each marker into each of ``rig.cameras`` (noise ``pixel_sigma`` px),
    markers3d the world marker positions (noise ``marker_sigma`` m), poses the true pose (position
    noise ``pos_sigma`` m, rotation noise ``rot_sigma`` rad about a random axis, world frame).
    """
    rng = np.random.default_rng(seed)
    s = motion.state(t)
    F = len(t)
    m_p = rig.paddle.markers
    M = len(m_p)
    mw = s["p"][:, None] + np.einsum("fij,mj->fmi", s["R"], m_p)        # (F, M, 3)
    frames, cams, marks, uvs = [], [], [], []
    for ci, cam in enumerate(rig.cameras):
        uv = cam.project(mw)                                               # (F, M, 2)
        ok = np.isfinite(uv).all(-1) & cam.in_image(uv)
        f_idx, m_idx = np.nonzero(ok)
        frames.append(f_idx)
        cams.append(np.full(len(f_idx), ci))
        marks.append(m_idx)
        uvs.append(uv[f_idx, m_idx] + pixel_sigma * rng.standard_normal((len(f_idx), 2)))
    order = np.argsort(np.concatenate(frames), kind="stable")
    q = quat.from_matrix(s["R"])
    q = quat.multiply(quat.exp(rot_sigma * rng.standard_normal((F, 3))), q)
    return SyntheticObservations(
        t=np.asarray(t, float),
        p=s["p"] + pos_sigma * rng.standard_normal((F, 3)),
        q=quat.make_continuous(q),
        pose_ok=np.ones(F, bool),
        markers3d=mw + marker_sigma * rng.standard_normal((F, M, 3)),
        pix_frame=np.concatenate(frames)[order],
        pix_camera=np.concatenate(cams)[order],
        pix_marker=np.concatenate(marks)[order],
        pix_uv=np.concatenate(uvs)[order],
    )
