"""A parametric stroke family whose shape depends smoothly on the hitting point (test helper).

``make_strokes`` builds a :class:`segment.strokes.StrokeSet` of backhand-like strokes: the paddle
position is the hitting point plus a sum of time-warped Gaussian bumps whose amplitudes depend
linearly and quadratically on the hitting point's offset ``z`` from the centre of the hitting area,
so both translation and shape change with the hit; the orientation is a similar sum of rotation
vectors about a fixed hitting orientation. Velocities and angular velocities are analytic.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from mocap.base import rotations as quat
from patterns.pattern import left_jacobian
from segment.strokes import EULER_SEQ, StrokeSet

CENTRE = np.array([-0.30, 0.15, 0.25])
SPREAD = 0.08
HIT_PHASE = 0.55
_C = np.array([0.12, 0.32, 0.45, 0.68, 0.88])
_SIGMA = 0.11
_A = np.array([[-0.05, -0.02, -0.02], [-0.22, 0.26, -0.14], [-0.08, 0.10, -0.05],
               [0.20, -0.28, 0.24], [0.05, -0.10, 0.10]])
_Q_HIT = quat.normalize(np.array([0.8, 0.2, -0.4, 0.35]))
_B = np.deg2rad(np.array([[0, 0, 10], [-15, 5, -35], [-5, 0, -15], [18, -10, 30], [5, -5, 15]], dtype=float))


def _warp(u):
    s = u**3 * (10 - 15 * u + 6 * u**2)
    ds = 30 * u**2 * (1 - u) ** 2
    return s, ds


def _bumps(u):
    """Bump values and u-derivatives, (N, 5) each, relative to their value at the hit phase."""
    s, ds = _warp(u)
    sh, _ = _warp(np.array([HIT_PHASE]))
    g = np.exp(-0.5 * ((s[:, None] - _C) / _SIGMA) ** 2)
    gh = np.exp(-0.5 * ((sh[:, None] - _C) / _SIGMA) ** 2)
    dg = g * (-(s[:, None] - _C) / _SIGMA**2) * ds[:, None]
    return g - gh, dg


def stroke(z: np.ndarray, t: np.ndarray, noise: np.ndarray | None = None):
    """One stroke for hit offset z (3,) (unitless, ~[-1, 1]) at stroke-relative times t (N,).

    Returns p (N,3), q (N,4), v (N,3), w (N,3), duration T, hit time.
    """
    z = np.asarray(z, dtype=float)
    T = 1.3 * (1.0 + 0.12 * z[2])
    u = np.clip(t / T, 0.0, 1.0)
    g, dg = _bumps(u)
    # shape depends on the hit: amplitudes scale with reach (z) and its square
    gain = 1.0 + 0.35 * z[0] - 0.25 * z[1] + 0.3 * z[1] ** 2
    amp = _A * gain + np.outer([0, 1, 0, 1, 0], [0.06 * z[2], 0.0, -0.05 * z[0]])
    if noise is not None:
        amp = amp + noise
    hit = CENTRE + SPREAD * z
    p = hit + g @ amp
    v = (dg @ amp) / T
    ramp = _B * (1.0 + 0.4 * z[1])
    r = g @ ramp
    rdot = (dg @ ramp) / T
    q = quat.normalize(quat.multiply(quat.exp(r), _Q_HIT))
    w = (left_jacobian(r) @ rdot[..., None])[..., 0]
    return p, q, v, w, T, HIT_PHASE * T


def make_strokes(k: int = 20, seed: int = 0, n: int = 80, noise: float = 0.002, spread: float = 1.0) -> StrokeSet:
    """k strokes of n samples; hit offsets uniform in [-spread, spread]^3; shape noise (m) per bump."""
    rng = np.random.default_rng(seed)
    zs = rng.uniform(-spread, spread, (k, 3))
    recs, qs, ts, vs, ws, hits = [], [], [], [], [], []
    for i, z in enumerate(zs):
        T = 1.3 * (1.0 + 0.12 * z[2])
        tt = np.linspace(0.0, T, n)
        p, q, v, w, T, th = stroke(z, tt, rng.normal(0, noise, _A.shape))
        t0 = 3.0 * i + 1.0
        eul = np.unwrap(Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_euler(EULER_SEQ), axis=0)
        recs.append(np.hstack([p, eul]))
        qs.append(quat.make_continuous(q))
        ts.append(t0 + tt)
        vs.append(v)
        ws.append(w)
        hits.append(t0 + th)
    return StrokeSet(np.array(recs), np.array(qs), np.array(ts), np.array(vs), np.array(ws), np.array(hits),
                     np.arange(k))
