"""Poses of weakly observed frames from all their pixels and the orientation their neighbours predict.

A partial frame whose pixels fix its rotation poorly (two markers triangulated and a third seen by
one camera, on a symmetric layout: the rotation about the axis through the two markers rests on one
ray) is posed by minimising, over the 6-DOF pose, the reprojection error of all its labelled pixel
observations in every camera plus a Gaussian prior on its orientation: the slerp between (or the
extrapolation from) the nearest well-posed frames, with covariance

``Σ_prior = (1 − s)² Σ_a + s² Σ_b + (½ α |Δt_a Δt_b|)² I``

(``Σ_a``, ``Σ_b`` the neighbours' rotation covariances, ``Δt_a``, ``Δt_b`` the times to them, ``α``
the session's angular acceleration scale from :func:`acceleration_scale`). The frame's labels were
decided by its predicted pose (the tracker's partial step: prediction gate, LED cone, nearest-blob
ratio); the pose is kept only when its pixels agree with it (RMS and largest residual), the prior
agrees with the pixels (χ² of the orientation against the prediction) and the prior rules out every
other labelling of the frame's markers (:mod:`~mocap.optical._relabellings`): the labels are then
certain, and a weak rotation is stated by the pose's covariance, not by leaving the frame out. The
prior comes from the posed frames that their own neighbours do not rule out
(:func:`~mocap.optical._consistency.inconsistent_poses`): a wrong pose must not lend a neighbour
its error.
"""
from __future__ import annotations

import numpy as np

from ..base import rotations as quat
from ._consistency import _neighbours, _slerp
from ._pose import refine_pose_reprojection
from ._relabellings import alternative_chi2, alternative_orientations
from ._runs import MAX_ANGULAR_ACCELERATION, MAX_ANGULAR_VELOCITY, ORIENTATION_NOISE

PRIOR_CHI2 = 16.27
"""Largest χ² (3 dof, 99.9 %) of a prior-constrained orientation against its prediction."""


def acceleration_scale(t: np.ndarray, q: np.ndarray, ok: np.ndarray, sd: np.ndarray, k: float = 3.0) -> float:
    """Angular acceleration scale (rad/s²) of a session, from its posed frames.

    Each posed frame between two posed neighbours leaves their slerp by ``½ α Δt_a Δt_b`` plus
    noise. The mean square of that deviation, less the mean square noise (``sd``, RMS rotation angle
    per frame, rad; but at least two standard errors of that mean: less is not measured), gives the
    RMS of ``½ α Δt_a Δt_b``; ``k`` times the RMS ``α`` is returned
    (accelerations are heavy-tailed: strokes against rests), capped at
    :data:`~mocap.optical._runs.MAX_ANGULAR_ACCELERATION` (that cap where fewer than 20 triples exist).
    """
    i = np.flatnonzero(ok[1:-1] & ok[:-2] & ok[2:] & np.isfinite(sd[1:-1]) & np.isfinite(sd[:-2])
                       & np.isfinite(sd[2:])) + 1
    if len(i) < 20:
        return MAX_ANGULAR_ACCELERATION
    a, b = i - 1, i + 1
    s = (t[i] - t[a]) / (t[b] - t[a])
    dev = quat.angle_between(q[i], _slerp(q[a], q[b], s))
    noise2 = sd[i] ** 2 + (1 - s) ** 2 * sd[a] ** 2 + s ** 2 * sd[b] ** 2
    excess = dev ** 2 - noise2
    resolvable = 2.0 * np.std(excess) / np.sqrt(len(i))       # less than two standard errors is not measured
    motion = np.sqrt(max(np.mean(excess), resolvable, 1e-24))
    return float(min(k * 2.0 * motion / np.mean((t[i] - t[a]) * (t[b] - t[i])), MAX_ANGULAR_ACCELERATION))


def orientation_prior(t: np.ndarray, q: np.ndarray, ok: np.ndarray, rot_cov: np.ndarray, frames: np.ndarray,
                      acceleration: float, max_gap: int) -> tuple:
    """Predicted orientation and its covariance for ``frames`` from the posed frames ``ok``.

    Parameters
    ----------
    t : ndarray, shape (F,)
        Frame times (s).
    q : ndarray, shape (F, 4)
        Orientations paddle → world (used where ``ok``).
    ok : ndarray of bool, shape (F,)
        Frames to predict from.
    rot_cov : ndarray, shape (F, 3, 3)
        Rotation covariance of each pose (rad², world-frame rotation vector).
    frames : ndarray of bool, shape (F,)
        Frames to predict.
    acceleration : float
        Angular acceleration scale (rad/s²).
    max_gap : int
        Largest distance (frames) of a neighbour.

    Returns
    -------
    q_pred : ndarray, shape (F, 4)
        NaN where a frame has no prediction (no posed neighbour on both sides, nor two on one side).
    P : ndarray, shape (F, 3, 3)
        Prior covariance (rad²).
    """
    F = len(t)
    qp = np.full((F, 4), np.nan)
    P = np.full((F, 3, 3), np.nan)
    p1, n1, p2, n2 = _neighbours(ok, max_gap)
    f = np.arange(F)
    both = frames & (p1 >= 0) & (n1 >= 0)
    back = frames & ~both & (p1 >= 0) & (p2 >= 0)
    fwd = frames & ~both & ~back & (n1 >= 0) & (n2 >= 0)
    for mask, a, b in ((both, p1, n1), (back, p1, p2), (fwd, n1, n2)):
        i = f[mask]
        if not len(i):
            continue
        a_, b_ = a[mask], b[mask]
        s = (t[i] - t[a_]) / (t[b_] - t[a_])              # in (0, 1) between, < 0 beyond a_
        motion = 0.5 * acceleration * np.abs((t[i] - t[a_]) * (t[i] - t[b_]))
        qp[i] = _slerp(q[a_], q[b_], s)
        P[i] = ((1 - s) ** 2)[:, None, None] * rot_cov[a_] + (s ** 2)[:, None, None] * rot_cov[b_] \
            + (motion ** 2)[:, None, None] * np.eye(3)
    return qp, P


def _second_differences(t: np.ndarray) -> np.ndarray:
    """Second divided differences (K−2, K) over nodes at times ``t`` (K,), scaled to rad per
    rad/s² of mean angular acceleration: row ``k`` is ``(δ_{k+2} − δ_{k+1})/h₂ − (δ_{k+1} − δ_k)/h₁``
    divided by ``(h₁ + h₂)/2``."""
    h = np.diff(t)
    K = len(t)
    D = np.zeros((K - 2, K))
    k = np.arange(K - 2)
    half = 0.5 * (h[:-1] + h[1:])
    D[k, k] = 1.0 / h[:-1] / half
    D[k, k + 1] = -(1.0 / h[:-1] + 1.0 / h[1:]) / half
    D[k, k + 2] = 1.0 / h[1:] / half
    return D


def run_priors(t, q, ok, rot_cov, frames, acceleration, max_gap) -> tuple:
    """Leave-one-out orientation priors for runs of consecutive ``frames`` between two posed frames.

    Over the frames ``a..b`` (``a``, ``b`` the nearest frames of ``ok`` before and after a run,
    within ``max_gap``) the orientation is ``exp(δ_k) · slerp(q_a, q_b, s_k)``: the ends measure
    ``δ = 0`` with their covariances, every frame of the run its own pixel pose ``q`` with
    ``rot_cov``, and the second differences of ``δ`` (angular acceleration) have standard
    deviation ``acceleration``. The prior of a run frame is that linear-Gaussian smoother's estimate
    from everything but the frame's own pose (so its pixels are not counted twice): consecutive weak
    frames share their information. Returns ``(q_pred (F,4), P (F,3,3))``, NaN outside such runs.
    """
    F = len(t)
    qp = np.full((F, 4), np.nan)
    P = np.full((F, 3, 3), np.nan)
    p1, n1, _, _ = _neighbours(ok, max_gap)
    idx = np.flatnonzero(frames & (p1 >= 0) & (n1 >= 0))
    if not len(idx):
        return qp, P
    for a in np.unique(p1[idx]):                      # one small system per run (runs are rare)
        b = n1[a + 1]
        if b < 0 or b - a > max_gap + 1:
            continue
        nodes = np.arange(a, b + 1)
        K = len(nodes)
        ref = _slerp(np.repeat(q[a][None], K, 0), np.repeat(q[b][None], K, 0), (t[nodes] - t[a]) / (t[b] - t[a]))
        D = np.kron(_second_differences(t[nodes]), np.eye(3)) / acceleration
        N = D.T @ D
        rhs = np.zeros(3 * K)
        meas = [k for k in range(1, K - 1) if frames[nodes[k]] and np.isfinite(q[nodes[k]]).all()]
        info = {0: np.linalg.inv(rot_cov[a] + 1e-12 * np.eye(3)), K - 1: np.linalg.inv(rot_cov[b] + 1e-12 * np.eye(3))}
        dhat = {0: np.zeros(3), K - 1: np.zeros(3)}
        for k in meas:
            info[k] = np.linalg.inv(rot_cov[nodes[k]] + 1e-12 * np.eye(3))
            dhat[k] = quat.log(quat.multiply(q[nodes[k]], quat.conjugate(ref[k])))
        for k, L in info.items():
            N[3 * k:3 * k + 3, 3 * k:3 * k + 3] += L
            rhs[3 * k:3 * k + 3] += L @ dhat[k]
        for k in meas:
            blk = slice(3 * k, 3 * k + 3)
            Nk, rk = N.copy(), rhs.copy()
            Nk[blk, blk] -= info[k]
            rk[blk] -= info[k] @ dhat[k]
            inv = np.linalg.inv(Nk)
            P[nodes[k]] = inv[blk, blk]
            qp[nodes[k]] = quat.multiply(quat.exp(inv[blk] @ rk), ref[k])
    return qp, P


def pose_with_prior(t, frames, ok, p, q, cov, model, cams, xy, obs_blob, sigma, max_gap, iterations=5) -> tuple:
    """Re-pose ``frames`` from their pixel observations and the orientation prior of the frames ``ok``.

    Parameters
    ----------
    t : ndarray, shape (F,)
    frames, ok : ndarray of bool, shape (F,)
        Frames to pose; well-posed frames to predict from.
    p, q : ndarray, shapes (F, 3), (F, 4)
        Current poses (start position of ``frames``; orientations of ``ok``).
    cov : ndarray, shape (F, 6, 6)
        Pose covariances ``[δp, δθ]`` (m², rad²).
    model : ndarray, shape (M, 3)
    cams : list of Camera
    xy : ndarray, shape (F, C, B, 2)
        Undistorted normalised blob coordinates.
    obs_blob : ndarray of int, shape (F, C, M)
        Blob of each labelled pixel observation (-1: none).
    sigma : float
        Pixel noise (px).
    max_gap : int
    iterations : int

    Returns
    -------
    idx : ndarray of int, shape (n,)
        Frames that had a prior.
    R, tt, H, rms : ndarray
        Refined rotations (n,3,3), positions (n,3), information (n,6,6, prior included, px⁻²) and
        pixel RMS (n,) of those frames.
    chi2 : ndarray, shape (n,)
        χ² of each refined orientation against its prediction.
    q_prior, P : ndarray, shapes (n, 4), (n, 3, 3)
        The prediction and its covariance (rad²).
    """
    sd = np.sqrt(np.trace(cov[:, 3:, 3:], axis1=1, axis2=2))
    acc = acceleration_scale(t, q, ok, sd)
    rot_cov = np.where(np.isfinite(cov[:, 3:, 3:]), cov[:, 3:, 3:], 0.0)
    qp, P = orientation_prior(t, q, ok, rot_cov, frames, acc, max_gap)
    qr, Pr = run_priors(t, q, ok, rot_cov, frames, acc, max_gap)
    run = np.isfinite(qr).all(1)
    qp[run], P[run] = qr[run], Pr[run]
    idx = np.flatnonzero(frames & np.isfinite(qp).all(1))
    if not len(idx):
        e = np.zeros(0)
        return idx, e.reshape(0, 3, 3), e.reshape(0, 3), e.reshape(0, 6, 6), e, e, e.reshape(0, 4), e.reshape(0, 3, 3)
    R0 = quat.to_matrix(qp[idx])
    info = sigma ** 2 * np.linalg.inv(P[idx] + 1e-12 * np.eye(3))
    F, C, M = obs_blob[idx].shape
    b = np.where(obs_blob[idx] >= 0, obs_blob[idx], 0)
    pts = xy[idx[:, None, None], np.arange(C)[None, :, None], b]
    R, tt, H, rms = refine_pose_reprojection(R0, p[idx], model, cams, pts, obs_blob[idx] >= 0,
                                             iterations=iterations, prior=(R0, info))
    d = quat.log(quat.from_matrix(R @ np.swapaxes(R0, 1, 2)))
    chi2 = np.einsum("ni,nij,nj->n", d, np.linalg.inv(P[idx] + 1e-12 * np.eye(3)), d)
    return idx, R, tt, H, rms, chi2, qp[idx], P[idx]


def carry_labels(t, idx, fits, decided, q, q_alt, ok, q_ok, max_steps) -> np.ndarray:
    """Labels carried frame to frame through runs of re-posed frames: frame ``idx[j]`` is decided when
    a neighbouring frame (one before or after) is trusted — in ``ok`` or already decided — its chosen
    orientation lies within the physical bound of that neighbour's and every other labelling's does not
    (bound ``ORIENTATION_NOISE + MAX_ANGULAR_VELOCITY |Δt|``, as the labeller's run links).

    Parameters
    ----------
    t : ndarray, shape (F,)
    idx : ndarray of int, shape (n,)
        Re-posed frames.
    fits, decided : ndarray of bool, shape (n,)
        Poses that pass the pixel and prior checks; those whose labelling the prior already decides.
    q, q_alt : ndarray, shapes (n, 4), (n, K, 4)
        Chosen orientations and the other labellings' (NaN-padded).
    ok : ndarray of bool, shape (F,)
        Trusted posed frames; ``q_ok`` (F, 4) their orientations.
    max_steps : int
        Frames the labels are carried at most.

    Returns
    -------
    ndarray of bool, shape (n,)
        ``decided`` grown by continuity.
    """
    F = len(t)
    trusted, qf = ok.copy(), np.where(ok[:, None], q_ok, np.nan)
    decided = decided & fits
    trusted[idx[decided]], qf[idx[decided]] = True, q[decided]
    for _ in range(max_steps):
        add = np.zeros(len(idx), dtype=bool)
        for side in (-1, 1):
            nb = np.clip(idx + side, 0, F - 1)
            bound = ORIENTATION_NOISE + MAX_ANGULAR_VELOCITY * np.abs(t[idx] - t[nb])
            other = np.nan_to_num(quat.angle_between(q_alt, qf[nb][:, None]), nan=np.inf).min(1, initial=np.inf)
            add |= (nb == idx + side) & trusted[nb] & (quat.angle_between(q, qf[nb]) <= bound) & (other > bound)
        add &= fits & ~decided
        if not add.any():
            break
        decided |= add
        trusted[idx[add]], qf[idx[add]] = True, q[add]
    return decided


def repose_weak(t, frames, ok, st, cov, model, cams, xy, sigma, gates, residuals) -> np.ndarray:
    """Pose ``frames`` with the orientation prior of the frames ``ok`` (:func:`pose_with_prior`) and
    keep the poses whose labelling is certain; updates the tracker state ``st`` and ``cov`` in place.

    ``gates`` carries ``max_rms`` (px), ``outlier_px`` (px), ``distance_gate`` (m) and ``max_gap``
    (frames), as :class:`~mocap.optical.OpticalTracker` does; ``residuals(R (F,3,3), t (F,3),
    idx (n,))`` gives the raw-pixel residuals (n,C,M) of the labelled observations. A pose is kept
    when its pixel RMS and largest residual are within the gates, its orientation agrees with the
    prediction (χ² < :data:`PRIOR_CHI2`) and its labelling is certain: the prediction rules out
    every other labelling of its markers that distances allow
    (:func:`~mocap.optical._relabellings.alternative_chi2` ≥ :data:`PRIOR_CHI2`), or the labels carry
    from a neighbouring trusted frame (:func:`carry_labels`). However weak its rotation, such a pose
    is kept, with its posterior covariance (pixels and prior) in ``cov``. Returns the mask (F,) of
    the frames posed.
    """
    F = len(t)
    idx, R, tp, H, rms, chi2, q_prior, P = pose_with_prior(t, frames, ok, st["p"], st["q"], cov, model, cams, xy,
                                                           st["obs"], sigma, gates.max_gap)
    out = np.zeros(F, dtype=bool)
    if not len(idx):
        return out
    full_rp, full_tp = np.full((F, 3, 3), np.nan), np.full((F, 3), np.nan)
    full_rp[idx], full_tp[idx] = R, tp
    res = residuals(full_rp, full_tp, idx).max((1, 2))
    cv = sigma ** 2 * np.linalg.inv(H + 1e-12 * np.eye(6))
    qr = quat.from_matrix(R)
    q_alt = alternative_orientations(qr, (st["obs"][idx] >= 0).any(1), model, gates.distance_gate)
    fits = (rms < gates.max_rms) & (res < gates.outlier_px) & (chi2 < PRIOR_CHI2)
    good = carry_labels(t, idx, fits, alternative_chi2(q_alt, q_prior, P) >= PRIOR_CHI2, qr, q_alt, ok, st["q"],
                        gates.max_gap)
    g = idx[good]
    st["p"][g], st["q"][g], st["H"][g], st["rms"][g] = tp[good], qr[good], H[good], rms[good]
    cov[g] = cv[good]
    out[g] = True
    return out
