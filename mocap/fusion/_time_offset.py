"""Time-offset estimation: the offset and linear drift between the IMU clock and the optical clock.

An IMU stamps each sample with some latency (internal filtering, transport, a wireless link), and
its clock may run slightly fast or slow, so its samples belong to other instants than their time
stamps on the common clock. The offset ``d(t) = d₀ + k (t − t_m)`` (true time = stamp + d) is
found by comparing, for consecutive optical poses, the rotation angle between them with the angle
of the gyro rate integrated over the same interval shifted by ``d``. The angle does not depend on
the IMU mount, so a wrong mount rotation does not disturb the estimate.

Coarse to fine: a 5 ms grid over ±``max_offset`` (0.5 s), then a 0.25 ms grid around the best
coarse offset (its points near a 1 ms grid's best), refined by a parabola. Then offset and drift
together by robust Gauss-Newton on the pair mismatches; their uncertainty is a delete-one-block
jackknife over blocks of pairs, of the last Gauss-Newton step by rank updates (no refit per block;
on simulated sessions the sigmas are within 1-8 % of the refits', a jackknife over 10 blocks is
itself uncertain by about 25 %).
"""
from __future__ import annotations

import numpy as np

from ..base import row_norms
from ..base import rotations as quat
from ._kernels import interp_columns
from ._robust import effective_blocks, huber_lstsq, jackknife_p_value, weighted_jackknife_covariance
from ._thinning import thin_frames


def _pairs(t_imu, obs, margin, min_angle, max_gap, min_interval=0.015):
    """Consecutive optical poses (a, b) inside the IMU span that rotate at least ``min_angle``;
    from fast optical streams every ``stride``-th pose, so pairs are at least ``min_interval`` s apart."""
    ok = np.flatnonzero(np.asarray(obs.pose_ok, bool) & np.isfinite(obs.q).all(1)
                        & (obs.t >= t_imu[0] + margin) & (obs.t <= t_imu[-1] - margin))
    if len(ok) < 3:
        return ok[:0], ok[:0], np.zeros(0)
    ok, max_gap, _ = thin_frames(obs.t, ok, min_interval, max_gap)
    a, b = ok[:-1], ok[1:]
    keep = (obs.t[b] - obs.t[a]) <= max_gap
    a, b = a[keep], b[keep]
    ang = quat.angle_between(obs.q[a], obs.q[b])
    sel = ang >= min_angle
    return a[sel], b[sel], ang[sel]


def _norms(v) -> np.ndarray:
    """Norms (P, K) of the rotation vectors ``v`` (P, K, 3): ``np.linalg.norm(v, axis=2)``, bit for bit."""
    return row_norms(v.reshape(-1, 3)).reshape(v.shape[:2])


class _AngleCost:
    """RMS mismatch between the optical rotation angles of frame pairs and the shifted gyro's."""

    def __init__(self, t_imu, gyro, ta, tb, ang):
        self.t = np.require(t_imu, float, "CW")        # the kernel's layout once, not a copy per call
        # cumulative gyro integral (trapezoid), sensor frame (N, 3)
        self.G = np.vstack([np.zeros(3), np.cumsum(0.5 * (gyro[1:] + gyro[:-1]) * np.diff(t_imu)[:, None], axis=0)])
        self.ta, self.tb, self.ang = ta, tb, ang

    def __call__(self, d, sel=slice(None)) -> float:
        """RMS mismatch (rad) for the offset ``d`` (s; a scalar or one per selected pair), the
        pairs beyond 5 median absolute mismatches left out."""
        r = self.residuals(d, sel)
        r = r[np.abs(r) < 5 * np.median(np.abs(r)) + 1e-9]
        return float(np.sqrt(np.mean(r * r)))

    def vectors(self, d, sel=slice(None)) -> np.ndarray:
        """Gyro rotation vectors (P, K, 3) rad (sensor frame, the cumulative integral's difference) of
        the selected pairs (P) for the offsets ``d`` (s) broadcast to (P, K).

        One interpolation of every pair's start and end time, in time order (a pair's offsets, then
        the next pair's), so the kernel's search moves a few samples per query (4× faster than a
        session-long sweep per offset; same values)."""
        ta, tb = self.ta[sel], self.tb[sel]
        d = np.asarray(d, float)
        d = np.broadcast_to(d.reshape(-1, 1) if d.ndim < 2 else d, (len(ta), max(d.shape[-1], 1) if d.ndim == 2 else 1))
        x = np.stack([ta[:, None] - d, tb[:, None] - d], axis=1)             # (P, 2, K)
        g = interp_columns(x.ravel(), self.t, self.G).reshape(x.shape + (3,))
        return g[:, 1] - g[:, 0]

    def many(self, ds, sel=slice(None), chunk=1 << 18) -> np.ndarray:
        """:meth:`__call__` for each offset of ``ds`` (G,) at once (G,), a chunk of offsets at a time."""
        ang = self.ang[sel]
        out = np.empty(len(ds))
        step = max(1, chunk // max(len(ang), 1))
        for i in range(0, len(ds), step):
            d = np.asarray(ds[i:i + step], float)
            r = np.ascontiguousarray(_norms(self.vectors(d[None, :], sel)).T) - ang   # (G, P)
            a = np.abs(r)
            keep = a < 5 * np.median(a, axis=1)[:, None] + 1e-9
            out[i:i + step] = np.sqrt(np.sum(np.where(keep, r * r, 0.0), axis=1) / np.sum(keep, axis=1))
        return out

    def residuals(self, d, sel=slice(None)) -> np.ndarray:
        """Gyro angle minus optical angle (rad) of each selected pair for the offset ``d`` (s; a
        scalar or one per pair); ``d`` (P, K): (P, K), one column per offset."""
        r = _norms(self.vectors(d, sel)) - self.ang[sel][:, None]
        return r if np.ndim(d) > 1 else r[:, 0]

    def search(self, lo, hi, step, sel=slice(None)) -> tuple:
        """Best offset on a grid over [lo, hi] (parabola-refined) and whether it lies inside."""
        return grid_search(self, lo, hi, step, sel)


def grid_search(cost, lo, hi, step, sel=slice(None)) -> tuple:
    """Offset (s) minimising ``cost(d, sel)`` on a grid of ``step`` over [lo, hi], refined by a
    parabola, and whether the grid minimum lies inside the grid (``cost.many(grid, sel)``, when the
    cost has it, evaluates the whole grid at once)."""
    grid = np.arange(lo, hi + step / 2, step)
    c = cost.many(grid, sel) if hasattr(cost, "many") else np.array([cost(d, sel) for d in grid])
    i = int(np.argmin(c))
    d = grid[i]
    if 0 < i < len(grid) - 1:
        den = c[i - 1] - 2 * c[i] + c[i + 1]
        if den > 0:
            d = d + 0.5 * step * (c[i - 1] - c[i + 1]) / den
    return float(d), 0 < i < len(grid) - 1


def _fine_search(cost, lo, hi, step, mid=1e-3) -> tuple:
    """:func:`grid_search` of ``cost`` over [lo, hi] at ``step``, evaluated coarse to fine: a
    ``mid`` grid first, then the ``step`` grid's points within 1.5 ``mid`` of its best (the whole
    ``step`` grid if its best lies at that window's edge): the same grid points about the minimum
    of a cost with one minimum in [lo, hi], a third of the evaluations."""
    d, inside = grid_search(cost, lo, hi, mid)
    if not inside:
        return d, False
    k = np.arange(np.ceil((d - 1.5 * mid - lo) / step), np.floor((d + 1.5 * mid - lo) / step) + 1)
    k = k[(k >= 0) & (lo + k * step <= hi + step / 2)]
    d, inside = grid_search(cost, lo + k[0] * step, lo + k[-1] * step, step)
    return (d, inside) if inside else grid_search(cost, lo, hi, step)


def _drift(cost, t_mid, d0, blocks, iterations=4, h=1e-4):
    """Offset ``d₀`` at ``t_mid`` and slope ``k`` of ``d(t) = d₀ + k (t − t_mid)``: robust Gauss-Newton
    on the pair mismatches from the constant offset ``d0``, with a delete-one-block jackknife
    covariance over ``blocks`` contiguous blocks of pairs (of the last Gauss-Newton step, by rank
    updates: :func:`mocap.fusion._robust.weighted_jackknife_covariance`)."""
    tau = cost.ta - t_mid
    x = np.array([d0, 0.0])
    for _ in range(iterations):
        d = x[0] + x[1] * tau
        r, up, down = cost.residuals(np.column_stack([d, d + h, d - h])).T      # one interpolation
        J = (up - down) / (2 * h)
        A = (J[:, None] * np.column_stack([np.ones(len(d)), tau]))[:, None, :]
        dx, _, w = huber_lstsq(A, -r[:, None], iterations=4)
        x = x + dx
    cov = weighted_jackknife_covariance(A, -r[:, None], w, blocks)
    return {"offset_s": float(x[0]), "slope": float(x[1]), "offset_sigma_s": float(np.sqrt(cov[0, 0])),
            "slope_sigma": float(np.sqrt(cov[1, 1]))}


def estimate_time_offset(t_imu, gyro, obs, max_offset=0.5, min_angle=0.05, max_gap=0.1, blocks=10,
                         min_pairs=20, coarse_pairs=1000) -> dict:
    """Estimate the IMU time offset (and its linear drift) from gyro and optical orientations.

    Parameters
    ----------
    t_imu : ndarray (N,)
        IMU stamps (s). gyro (N, 3) rad/s, sensor frame.
    obs : OpticalObservations-like
        Uses ``t``, ``q``, ``pose_ok``.
    max_offset : float
        Search range ±``max_offset`` (s).
    min_angle : float
        Only frame pairs rotating at least this much (rad) carry timing information.
    max_gap : float
        Longest frame pair interval used (s).
    blocks : int
        Contiguous blocks of pairs of the drift fit's jackknife (at least 10 pairs per block).
    min_pairs : int
        Fewer pairs: not identifiable.
    coarse_pairs : int
        The coarse grid uses every k-th pair, at most about this many.

    Returns
    -------
    dict
        ``offset_s`` (true time = stamp + offset at ``t_ref_s``; 0 when not identifiable),
        ``identified``, ``pairs`` used, ``rms_rad`` residual at the optimum and ``rms_rad_at_zero``;
        with enough pairs ``offset_sigma_s``, ``drift_ppm`` (offset slope ×1e6: the IMU clock
        runs that many ppm slow), ``drift_sigma_ppm`` (jackknife), ``offset_at_ref_s`` (the
        offset at ``t_ref_s`` of the drift fit) and ``rms_rad_with_drift``.
    """
    t_imu = np.asarray(t_imu, float)
    a, b, ang = _pairs(t_imu, obs, max_offset + 0.05, min_angle, max_gap)
    out = {"offset_s": 0.0, "identified": False, "pairs": int(len(a)), "search_s": float(max_offset)}
    if len(a) < min_pairs:
        return out
    cost = _AngleCost(t_imu, np.asarray(gyro, float), obs.t[a], obs.t[b], ang)
    coarse = 5e-3
    reach = max_offset + 4 * coarse            # an offset at ±max_offset is inside the grid
    # the coarse grid on at most ``coarse_pairs`` evenly spread pairs (it only picks the 5 ms cell;
    # the fine grid around it uses every pair)
    d, inside = cost.search(-reach, reach, coarse, slice(None, None, max(1, len(a) // coarse_pairs)))
    if inside:
        d, inside = _fine_search(cost, d - 2 * coarse, d + 2 * coarse, 0.25e-3)
    out.update({"rms_rad": cost(d), "rms_rad_at_zero": cost(0.0)})
    if not inside or abs(d) > max_offset + coarse:
        return out          # at the edge of the search: not identifiable
    out.update({"offset_s": float(d), "identified": True})
    t_mid = float(0.5 * (cost.ta[0] + cost.ta[-1]))
    if len(a) >= 10 * blocks:
        fit = _drift(cost, t_mid, d, blocks)
        out.update({"t_ref_s": t_mid, "offset_sigma_s": fit["offset_sigma_s"], "drift_ppm": 1e6 * fit["slope"],
                    "drift_sigma_ppm": 1e6 * fit["slope_sigma"], "offset_at_ref_s": fit["offset_s"]})
        out["rms_rad_with_drift"] = cost(fit["offset_s"] + fit["slope"] * (cost.ta - t_mid))
    return out


def corrected_times(t_imu, est) -> np.ndarray:
    """IMU stamps on the optical clock for an estimate of :func:`estimate_time_offset`:
    ``t + offset`` or, with ``drift_applied``, ``t + offset_at_ref + drift (t − t_ref)``."""
    t_imu = np.asarray(t_imu, float)
    if est.get("drift_applied"):
        return t_imu + est["offset_at_ref_s"] + 1e-6 * est["drift_ppm"] * (t_imu - est["t_ref_s"])
    return t_imu + est["offset_s"]


def refine_time_offset(t_imu, gyro, obs, mount_q, drift=False, max_gap=0.1, iterations=3, h=1e-4, block_s=3.0,
                       blocks=(10, 40)) -> dict:
    """Fine constant correction of the IMU times with the mount known: robust Gauss-Newton on the
    full rotation vectors of all consecutive frame pairs (not only their angles), with a gyro bias.

    Parameters
    ----------
    t_imu : ndarray (N,)
        IMU times already on the optical clock (s). gyro (N, 3) rad/s, sensor frame.
    obs : OpticalObservations-like
        Uses ``t``, ``q`` (paddle → world), ``pose_ok``.
    mount_q : ndarray (4,)
        Sensor → paddle rotation.
    drift : bool
        Also fit a linear drift correction ``k`` (true time = t_imu + δ + k (t_imu − t_ref)).
    block_s, blocks : float, (int, int)
        The delete-one-block jackknife's contiguous blocks of pairs: one per ``block_s`` s of the
        pairs' span (about a stroke or more), at least ``blocks[0]`` and at most ``blocks[1]`` (a
        22 s session: 10 blocks, a 63 s one: 21; with 10 the latter's drift rests on about 6
        effective blocks, most of its information in the end blocks).

    Returns
    -------
    dict
        ``correction_s`` δ, ``drift_correction_ppm`` k·1e6, ``t_ref_s``, ``sigma_s``, ``pairs``, ``blocks``
        (``drift``: also ``drift_sigma_ppm``; jackknife standard deviations; ``drift_blocks_effective``
        the blocks' effective number for the drift, :func:`mocap.fusion._robust.effective_blocks`, and
        ``drift_p_value`` the drift's F(1, that − 1) p-value against its jackknife variance).
    """
    t_imu = np.asarray(t_imu, float)
    ok = np.flatnonzero(np.asarray(obs.pose_ok, bool) & np.isfinite(obs.q).all(1)
                        & (obs.t >= t_imu[0] + 0.05) & (obs.t <= t_imu[-1] - 0.05))
    out = {"correction_s": 0.0, "sigma_s": None, "pairs": 0}
    if len(ok) < 30:
        return out
    a, b = ok[:-1], ok[1:]
    keep = (obs.t[b] - obs.t[a]) <= max_gap
    a, b = a[keep], b[keep]
    th = quat.log(quat.multiply(quat.conjugate(obs.q[a]), obs.q[b])) @ quat.to_matrix(np.asarray(mount_q, float))
    cost = _AngleCost(t_imu, np.asarray(gyro, float), obs.t[a], obs.t[b], np.zeros(len(a)))
    dt = (obs.t[b] - obs.t[a])

    t_ref = float(np.mean(cost.ta))
    tau = (cost.ta - t_ref) if drift else np.zeros(len(dt))
    x = np.zeros(5)                                   # [δ, k, bias (3)]
    for _ in range(iterations):
        d = x[0] + x[1] * tau
        v = cost.vectors(np.column_stack([d, d + h, d - h]))             # (P, 3 offsets, 3)
        r = th - (v[:, 0] - dt[:, None] * x[2:])
        J = (v[:, 1] - v[:, 2]) / (2 * h)                                 # ∂(model)/∂δ (P, 3)
        A = np.concatenate([J[:, :, None], (J * tau[:, None])[:, :, None],
                            np.broadcast_to(-dt[:, None, None] * np.eye(3), (len(dt), 3, 3))], axis=2)
        if not drift:
            A = A[:, :, [0, 2, 3, 4]]
        dx, res, w = huber_lstsq(A, r, iterations=4)
        x = x + (dx if drift else np.insert(dx, 1, 0.0))
    n = 2 if drift else 1
    blocks = int(np.clip((cost.ta[-1] - cost.ta[0]) // block_s, *blocks))
    cov = weighted_jackknife_covariance(A, r, w, blocks)[:n, :n]        # of the last step, by rank updates
    out.update({"correction_s": float(x[0]), "drift_correction_ppm": 1e6 * float(x[1]), "t_ref_s": t_ref,
                "sigma_s": float(np.sqrt(cov[0, 0])), "pairs": int(len(dt)), "blocks": blocks})
    if drift:
        # the drift's information sits where the fast strokes are, most of it in the blocks at the session's
        # ends (its lever arm): the jackknife variance has the degrees of freedom of those few blocks
        n_eff = effective_blocks(A, w, blocks, 1)
        out.update(drift_sigma_ppm=1e6 * float(np.sqrt(cov[1, 1])), drift_blocks_effective=n_eff,
                   drift_p_value=jackknife_p_value(x[1] ** 2 / cov[1, 1], 1, n_eff))
    return out
