"""Ball perception: stereo observations with noise, dropouts and latency; state filters.

Table frame as in :mod:`playback.ball`. Two ball cameras (pinhole, no distortion: the ball
detector is assumed to return undistorted centroids) behind the player look at the player's half
of the table. A ball centre is projected into both images, Gaussian pixel noise is added to the
detected centroids, a detection may drop out, and the two rays are triangulated (linear DLT), so
the 3-D noise is anisotropic (larger along the viewing direction) as on a real stereo rig. Each
frame's result becomes available to the controller ``latency`` (+ jitter) seconds after exposure.

Filters: :class:`EMAFilter` (of *SpikePingpong: High-Frequency Spike Vision-based Robot Learning
for Precise Striking in Table Tennis Game*, 2025: ballistic prediction mixed with each observation
by per-axis constants) and :class:`KalmanFilter` (extended Kalman filter with gravity and quadratic drag,
white-acceleration process noise for the unmodelled spin). Both restart their velocity estimate at
a table bounce, by the one bounce rule of :func:`bounce_index` that the predictors use too.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from mocap.io import Camera, look_at
from mocap.optical import triangulate_dlt

from ._flight import DEFAULT_BALL, NET_X, BallParams, Flight
from ._trajfit import CHI3_MEDIAN


def ball_camera(name: str, eye, target=(0.6, 0.0, 0.2), focal_px: float = 900.0,
                width: int = 640, height: int = 480, rate_hz: float = 150.0) -> Camera:
    """A ball camera at ``eye`` (m, table frame) looking at ``target``; no lens distortion."""
    R, t = look_at(np.asarray(eye, float), np.asarray(target, float))
    K = np.array([[focal_px, 0, width / 2 - 0.5], [0, focal_px, height / 2 - 0.5], [0, 0, 1.0]])
    return Camera(name, K, np.zeros(5), R, t, width, height, rate_hz)


def default_stereo(rate_hz: float = 150.0) -> tuple:
    """The default stereo pair: two cameras 2.6 m apart, 1.8 m high, 1.2 m behind the end line."""
    return (ball_camera("ball_left", (-1.2, 1.3, 1.8), rate_hz=rate_hz),
            ball_camera("ball_right", (-1.2, -1.3, 1.8), rate_hz=rate_hz))


def triangulate(cameras, uv: np.ndarray) -> np.ndarray:
    """Linear (DLT) triangulation of undistorted pixels seen by several cameras.

    Parameters
    ----------
    cameras : sequence of Camera, length C
    uv : ndarray, shape (C, ..., 2)
        Pixels (px) in each camera; NaN rows give NaN points.

    Returns
    -------
    ndarray, shape (..., 3)
        Points, table frame (m).
    """
    uv = np.asarray(uv, dtype=float)
    shape = uv.shape[1:-1]
    xy = np.stack([cam.undistort(pix.reshape(-1, 2)) for cam, pix in zip(cameras, uv)], axis=1)   # (n, C, 2)
    seen = np.isfinite(xy).all(-1)
    p = triangulate_dlt(cameras, xy, seen, unit_rows=True)
    p[~seen.all(1)] = np.nan
    return p.reshape(shape + (3,))


@dataclass
class Observations:
    """Stereo ball observations of N balls on a common frame clock.

    Attributes
    ----------
    t : ndarray, shape (F,)
        Exposure times (s).
    p : ndarray, shape (N, F, 3)
        Triangulated ball centres, table frame (m); NaN where the ball was not detected in both
        cameras or not visible.
    available : ndarray, shape (N, F)
        Time (s) each result reaches the controller (exposure + latency + jitter).
    truth : ndarray, shape (N, F, 3)
        True ball centre at the exposure times (m), for evaluation only.
    """

    t: np.ndarray
    p: np.ndarray
    available: np.ndarray
    truth: np.ndarray

    def valid(self) -> np.ndarray:
        """Mask (N, F) of detected frames."""
        return np.isfinite(self.p).all(axis=-1)

    def for_ball(self, ball: int, t_now: float = np.inf):
        """Detected frames of one ball available by ``t_now``: ``(t (K,), p (K, 3))``."""
        m = self.valid()[ball] & (self.available[ball] <= t_now)
        return self.t[m], self.p[ball, m]


@dataclass
class StereoTracker:
    """Simulated stereo ball tracker.

    Parameters
    ----------
    rate_hz : float
        Frame rate (60-150 Hz).
    pixel_noise : float
        Standard deviation of each detected centroid coordinate (px).
    latency, latency_jitter : float
        Mean latency from exposure to availability (s) and the standard deviation of its jitter.
    dropout : float
        Probability a camera misses the ball in a frame.
    cameras : tuple of Camera, optional
        Defaults to :func:`default_stereo` at ``rate_hz``.
    """

    rate_hz: float = 150.0
    pixel_noise: float = 0.5
    latency: float = 0.010
    latency_jitter: float = 0.002
    dropout: float = 0.02
    cameras: tuple = field(default=None)

    def __post_init__(self):
        if self.cameras is None:
            self.cameras = default_stereo(self.rate_hz)

    def observe(self, flight: Flight, t_end: np.ndarray | float | None = None, seed=None) -> Observations:
        """Observe the balls of ``flight`` (e.g. up to their hit times ``t_end``, shape (N,)).

        The frame clock starts at a random phase within the first frame period.
        """
        rng = np.random.default_rng(seed)
        period = 1.0 / self.rate_hz
        t = flight.t[0] + rng.uniform(0, period) + period * np.arange(int((flight.t[-1] - flight.t[0]) / period))
        truth, _ = flight.state_at(t)                                       # (N, F, 3)
        uv = np.stack([cam.project(truth) for cam in self.cameras])        # (C, N, F, 2)
        for c, cam in enumerate(self.cameras):
            uv[c][~cam.in_image(uv[c])] = np.nan
        uv = uv + rng.normal(scale=self.pixel_noise, size=uv.shape)
        uv[rng.random(uv.shape[:-1]) < self.dropout] = np.nan
        p = triangulate(self.cameras, uv)
        if t_end is not None:
            p[t[None, :] > np.asarray(t_end, dtype=float).reshape(-1, 1)] = np.nan
        avail = t[None, :] + self.latency + np.abs(rng.normal(0, self.latency_jitter, p.shape[:2]))
        return Observations(t, p, avail, truth)


BOUNCE_Z_MAX = 0.08
"""Ball-centre height (m, table frame) below which an observation can be the last before a table bounce."""


def _last_before_bounce(before, z, after, z_max: float):
    """The bounce rule's test of an observed height ``z``: below ``z_max``, lower than the
    observation ``before`` it and than the one ``after`` it (floats or arrays, elementwise)."""
    return (z < z_max) & (z < before) & (after > z)


def bounce_index(z, z_max: float = BOUNCE_Z_MAX, confirm: int = 2, x=None) -> int | None:
    """The bounce rule: index of the first observation after the first table bounce, or None.

    The bounce is declared after observation ``k`` of the observed ball-centre heights ``z`` when
    ``z[k] < z_max``, ``z[k]`` is lower than the observation before it (if there is one) and the
    next ``confirm`` observations rise: ``z[k] < z[k+1] < ... < z[k+confirm]``; the result is
    ``k + 1``. Every bounce test of the ball filters and predictors is this rule:
    :func:`detect_bounce` on a whole sequence, :func:`bounce_at_end` as the observations arrive.

    Parameters
    ----------
    z : array_like, shape (K,)
        Observed ball-centre heights (m), table frame, in time order.
    z_max : float
        Height (m) below which the lowest observation must lie.
    confirm : int
        Rising observations that confirm the bounce (≥ 1).
    x : array_like, shape (K,), optional
        Observed x (m): only a low observation on the receiver's half (``x < NET_X``) counts, so a
        serve's bounce on the server's own half is not taken for the bounce.
    """
    z = np.asarray(z, dtype=float)
    m = len(z) - confirm                    # candidates k < m have their `confirm` successors
    if m < 1:
        return None
    before = np.concatenate([[np.inf], z[:m - 1]])
    candidate = _last_before_bounce(before, z[:m], z[1:m + 1], z_max)
    if x is not None:
        candidate &= np.asarray(x, dtype=float)[:m] < NET_X
    for j in range(2, confirm + 1):
        candidate &= z[j:m + j] > z[j - 1:m + j - 1]
    k = np.flatnonzero(candidate)
    return int(k[0] + 1) if len(k) else None


def bounce_at_end(z, z_max: float = BOUNCE_Z_MAX, x_low: float | None = None) -> bool:
    """Whether the newest of the heights ``z`` (K,) rises from a bounce just before it: the rule of
    :func:`bounce_index` with one confirming observation, tested at the one before the newest
    (False with fewer than two observations; False when that one's x, ``x_low`` (m), is given and
    not on the receiver's half). Scalar arithmetic: the filters call it per sample."""
    if len(z) < 2 or (x_low is not None and x_low >= NET_X):
        return False
    return bool(_last_before_bounce(z[-3] if len(z) >= 3 else np.inf, z[-2], z[-1], z_max))


def detect_bounce(t: np.ndarray, p: np.ndarray, z_max: float = BOUNCE_Z_MAX) -> int | None:
    """Index of the first observation after the first table bounce, or None (:func:`bounce_index`
    with two rising observations confirming).

    Parameters
    ----------
    t : ndarray, shape (K,)
    p : ndarray, shape (K, 3)
        Observed ball centres, table frame (m).
    """
    return bounce_index(p[:, 2], z_max, x=p[:, 0])


def _ballistic_line(hist, t: float, g: np.ndarray):
    """Position (3,) and velocity (3,) at ``t`` of the least-squares ballistic line (gravity ``g`` (3,) known)
    through the frames ``hist`` (list of ``(t_i, z_i (3,))``)."""
    ts = np.array([h[0] for h in hist])
    ps = np.array([h[1] for h in hist])
    coef = np.polyfit(ts - t, ps - 0.5 * g * (ts - t)[:, None] ** 2, 1)
    return coef[1], coef[0]


class EMAFilter:
    """The exponential-moving-average state filter of SpikePingpong (2025).

    ``x_t = (1 - alpha) f(x_{t-1}) + alpha z_t`` for the position (``z_t`` the observation) and the
    velocity (``z_t`` the finite difference of the last two observations), ``f`` the ballistic step
    with gravity only; per-axis mixing constants ``alpha = (0.15, 0.15, 0.25)``. The filter is
    initialised from the first 3 observations (a 3-frame history), restarts after a gap longer than
    ``reset_gap`` and, as the "special handling" of the paper, when a bounce is detected.

    Parameters
    ----------
    alpha : (float, float, float)
    reset_gap : float
        Gap (s) after which the history is discarded.
    gravity : ndarray, shape (3,)
    gate : float, optional
        Outlier gate (m): an observation farther than this from the ballistic prediction is ignored,
        except below ``BOUNCE_Z_MAX`` where the bounce must get through (None: no gate, the paper's filter).
    robust_gate : float, optional
        Robust gate: an observation whose innovation (distance from the ballistic prediction, m) exceeds
        this many robust standard deviations of the last :data:`GATE_MEMORY` folded-in innovations (their
        median / 1.538, at least ``gate_floor``; from 5 of them on) is ignored the same way; never twice in
        a row after a miss, so a filter that has lost the ball takes it back (None: off).
    gate_floor : float
        Smallest robust standard deviation (m) of the robust gate.
    velocity_frames : int
        Frames of the velocity observation: 2 is the paper's finite difference of the last two; more, once 5
        frames have come since the (re)start, the slope at the newest frame of a least-squares quadratic through
        the last ``velocity_frames``: unbiased by a drag (constant over them; a line's slope lags it by ``(n - 1)
        / 2`` frames) and with less noise than two frames' from 5 frames on (6 frames: 0.85 of one frame's noise
        over the frame interval, against 1.41 for the difference).

    An ignored observation is not folded in and leaves the history as it is: ``update`` returns the
    ballistic prediction (the filter neither restarts nor stops answering).
    """

    GATE_MEMORY = 20

    def __init__(self, alpha=(0.15, 0.15, 0.25), reset_gap: float = 1.0, gravity=DEFAULT_BALL.gravity,
                 gate: float | None = None, robust_gate: float | None = None, gate_floor: float = 0.001,
                 velocity_frames: int = 2):
        self.velocity_frames = velocity_frames
        self.alpha = alpha
        self.reset_gap = reset_gap
        self.gravity = gravity
        self.gate = gate
        self.robust_gate = robust_gate
        self.gate_floor = gate_floor
        self.reset()

    def reset(self):
        self.history_ = []
        self.innovations_ = []
        self.missed_ = 0
        self.p_ = None
        self.v_ = None
        self.t_ = None

    def _gated(self, z, p_pred) -> bool:
        """Whether observation ``z`` (3,) is ignored against the ballistic prediction ``p_pred`` (3,)."""
        if z[2] <= BOUNCE_Z_MAX:
            return False
        d = float(np.linalg.norm(z - p_pred))
        if self.gate is not None and d > self.gate:
            return True
        if self.robust_gate is None:
            return False
        recent = self.innovations_
        if len(recent) >= 5 and self.missed_ == 0:
            if d > self.robust_gate * max(float(np.median(recent)) / CHI3_MEDIAN, self.gate_floor):
                self.missed_ = 1
                return True
        self.missed_ = 0
        recent.append(d)
        del recent[:-self.GATE_MEMORY]
        return False

    def update(self, t: float, z: np.ndarray):
        """Fold in observation ``z`` (3,) taken at ``t``; returns the state ``(p (3,), v (3,))`` or None."""
        a = np.asarray(self.alpha, dtype=float)
        g = np.asarray(self.gravity, dtype=float)
        if self.t_ is not None and t - self.t_ > self.reset_gap:
            self.reset()
        if (self.gate is not None or self.robust_gate is not None) and self.p_ is not None:
            dt = t - self.t_
            p_pred = self.p_ + self.v_ * dt + 0.5 * g * dt * dt
            if self._gated(z, p_pred):
                return p_pred, self.v_ + g * dt                  # an outlier: not folded in
        hist = self.history_
        if len(hist) >= 2 and bounce_at_end([hist[-2][1][2], hist[-1][1][2], z[2]], x_low=hist[-1][1][0]):
            hist.clear()                                    # bounce: restart from post-bounce frames
            self.innovations_ = []
            self.p_ = None
        hist.append((t, np.asarray(z, dtype=float)))
        del hist[:-max(3, self.velocity_frames)]
        if self.p_ is None:
            if len(hist) < 3:
                return None
            self.p_, self.v_ = _ballistic_line(hist, t, g)
            self.t_ = t
            return self.p_.copy(), self.v_.copy()
        dt = t - self.t_
        p_pred = self.p_ + self.v_ * dt + 0.5 * g * dt * dt
        v_pred = self.v_ + g * dt
        if self.velocity_frames > 2 and len(hist) >= 5:
            ts = np.array([h[0] for h in hist[-self.velocity_frames:]]) - t
            ps = np.array([h[1] for h in hist[-self.velocity_frames:]])
            V = np.vander(ts, 3)
            v_obs = np.linalg.solve(V.T @ V, V.T @ ps)[1]  # the slope at the newest frame of a quadratic
        else:
            (t0, z0) = hist[-2]
            v_obs = (z - z0) / (t - t0) + 0.5 * g * (t - t0)     # finite difference, gravity-corrected
        self.p_ = (1 - a) * p_pred + a * z
        self.v_ = (1 - a) * v_pred + a * v_obs
        self.t_ = t
        return self.p_.copy(), self.v_.copy()

    def run(self, t: np.ndarray, p: np.ndarray):
        """Filter a whole sequence: ``(t (K,), p (K, 3))`` → ``(p_hat (K, 3), v_hat (K, 3))`` (NaN until initialised)."""
        self.reset()
        ph = np.full((len(t), 3), np.nan)
        vh = np.full((len(t), 3), np.nan)
        for i in range(len(t)):
            s = self.update(t[i], p[i])
            if s is not None:
                ph[i], vh[i] = s
        return ph, vh


class _BallEKF(ExtendedKalmanFilter):
    """filterpy's extended Kalman filter with the ball's flight (gravity and quadratic drag, one
    midpoint step of ``dt``) as its state transition; the state ``x`` (6, 1) is ``[p; v]`` (table
    frame, m and m/s)."""

    def __init__(self, params: BallParams):
        super().__init__(dim_x=6, dim_z=3)
        self.params = params
        self.dt = 0.0

    def predict_x(self, u=0):
        prm, dt = self.params, self.dt
        p, v = self.x[:3, 0], self.x[3:, 0]
        a = prm.gravity - prm.k_drag * np.linalg.norm(v) * v
        v_mid = v + 0.5 * dt * a
        a_mid = prm.gravity - prm.k_drag * np.linalg.norm(v_mid) * v_mid
        self.x = np.concatenate([p + dt * v_mid, v + dt * a_mid])[:, None]


_MEASURE_POSITION = np.hstack([np.eye(3), np.zeros((3, 3))])
"""Measurement matrix H (3, 6): the tracker observes the ball centre."""


def _position_jacobian(x):
    """H of the measurement model (its Jacobian: the model is linear)."""
    return _MEASURE_POSITION


def _position(x):
    """The measurement model h(x) = H x: the ball centre (3, 1) of the state (6, 1)."""
    return _MEASURE_POSITION @ x


class KalmanFilter:
    """Extended Kalman filter of the ball state ``[p, v]`` with gravity and quadratic drag
    (filterpy's :class:`~filterpy.kalman.ExtendedKalmanFilter`).

    Spin (Magnus force) is not in the model; white process acceleration of spectral density
    ``accel_noise^2`` absorbs it. Prediction: one midpoint step of the flight; its Jacobian F from
    the drag at the prior velocity. The velocity is re-initialised at a bounce (:func:`bounce_at_end`):
    vz flipped with the table's restitution, the velocity covariance reset.

    Parameters
    ----------
    position_noise : float
        Measurement standard deviation (m) per axis.
    accel_noise : float
        Process acceleration standard deviation (m/s^2 per sqrt(s)).
    params : BallParams

    Attributes
    ----------
    x_ : ndarray, shape (6,)
        State ``[p, v]`` after the last update (table frame, m, m/s); None before the first.
    P_ : ndarray, shape (6, 6)
        Its covariance.
    """

    def __init__(self, position_noise: float = 0.003, accel_noise: float = 3.0, params: BallParams = DEFAULT_BALL):
        self.position_noise = position_noise
        self.accel_noise = accel_noise
        self.params = params
        self.reset()

    def reset(self):
        self._ekf = None
        self.t_ = None
        self._last = []

    @property
    def x_(self):
        return None if self._ekf is None else self._ekf.x[:, 0]

    @property
    def P_(self):
        return None if self._ekf is None else self._ekf.P

    def _init(self, t, z):
        ekf = _BallEKF(self.params)
        ekf.x = np.concatenate([z, np.zeros(3)])[:, None]
        ekf.P = np.diag([self.position_noise ** 2] * 3 + [25.0] * 3)
        ekf.R = self.position_noise ** 2 * np.eye(3)
        self._ekf, self.t_ = ekf, t

    def _restart_velocity(self):
        """At a bounce: flip vz with the table's restitution, forget the velocity's covariance."""
        ekf = self._ekf
        ekf.x[5, 0] = -self.params.table_restitution * ekf.x[5, 0]
        ekf.P[3:, :] = 0.0
        ekf.P[:, 3:] = 0.0
        ekf.P[:3, :3] += np.diag([1e-4, 1e-4, 1e-4])
        ekf.P[3:, 3:] = np.diag([0.5, 0.5, 1.0]) ** 2

    def _transition(self, dt: float):
        """F (Jacobian of the midpoint step at the prior velocity) and Q (white acceleration) of a step ``dt``."""
        v = self._ekf.x[3:, 0]
        speed = np.linalg.norm(v)
        dadv = -self.params.k_drag * (speed * np.eye(3) + (np.outer(v, v) / speed if speed > 0 else 0.0))
        F = np.eye(6)
        F[:3, 3:] = dt * np.eye(3)
        F[3:, 3:] += dt * dadv
        Q = np.block([[dt ** 3 / 3 * np.eye(3), dt ** 2 / 2 * np.eye(3)],
                      [dt ** 2 / 2 * np.eye(3), dt * np.eye(3)]]) * self.accel_noise ** 2
        return F, Q

    def update(self, t: float, z: np.ndarray):
        """Fold in observation ``z`` (3,) at ``t``; returns ``(p (3,), v (3,))``."""
        z = np.asarray(z, dtype=float)
        last = self._last
        if len(last) >= 2 and bounce_at_end([last[-2][2], last[-1][2], z[2]], x_low=last[-1][0]):
            self._restart_velocity()
        last.append(z)
        del last[:-2]
        if self._ekf is None:
            self._init(t, z)
        else:
            ekf = self._ekf
            ekf.dt = t - self.t_
            ekf.F, ekf.Q = self._transition(ekf.dt)
            ekf.predict()
            ekf.update(z[:, None], _position_jacobian, _position)
            self.t_ = t
        x = self._ekf.x[:, 0]
        return x[:3].copy(), x[3:].copy()

    def run(self, t: np.ndarray, p: np.ndarray):
        """Filter a whole sequence: ``(t (K,), p (K, 3))`` → ``(p_hat (K, 3), v_hat (K, 3))``."""
        self.reset()
        out = [self.update(t[i], p[i]) for i in range(len(t))]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])
