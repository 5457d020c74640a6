"""Compiled per-epoch kernels of the error-state filter (numba, ``cache=True``).

The filter loop runs at the epoch rate (60–120 Hz); each step is a handful of 3×3 and 15×15
products whose cost, in numpy, is almost all call overhead (≈ 60 small-array calls per step). These
kernels do the same arithmetic in compiled loops, in place on preallocated buffers: the nominal-state
propagation and covariance prediction (:func:`propagate`), the block-gated Kalman update
(:func:`gated_update`), the error-state reset (:func:`correct`), the RTS gain (:func:`rts_gain_into`)
and the pixel model's linearisation (:func:`pixel_linearise`). They compute what the numpy code of
:mod:`mocap.fusion._propagation`, :mod:`mocap.fusion._update` and :mod:`mocap.fusion._pixels`
computes, to rounding (``tests/mocap/test_kernels.py`` compares them side by side).

``cache=True`` writes the compiled code next to this module: only the first run of a fresh install
compiles (a few seconds, reported as fusion.json ``timing_stages.compile_s``).
"""
from __future__ import annotations

import time

import numpy as np
from numba import njit

from ..base import cholesky_into

N_ERROR = 15
_COMPILE_S = [0.0]


def note_compile(seconds: float) -> None:
    """Add ``seconds`` spent compiling (or loading from numba's cache) the fusion's kernels."""
    _COMPILE_S[0] += seconds


def take_compile_seconds() -> float:
    """Seconds spent compiling kernels in this process since the last call (fusion.json ``compile``)."""
    seconds, _COMPILE_S[0] = _COMPILE_S[0], 0.0
    return seconds


def call_noting_compile(kernel, *args):
    """``kernel(*args)`` (a numba dispatcher), noting the seconds it spent compiling (or loading
    from numba's cache) when this call did."""
    before, wall = len(kernel.overloads), time.perf_counter()
    out = kernel(*args)
    if len(kernel.overloads) > before:
        note_compile(time.perf_counter() - wall)
    return out
_POSE_VEL = (0, 1, 2, 3, 4, 5, 12, 13, 14)


@njit(cache=True)
def _exp_small(phi, out):
    """``I + [φ]× + ½ [φ]×²`` into ``out`` (3, 3) (the series of :func:`mocap.base.rotations.exp_small`)."""
    x, y, z = phi[0], phi[1], phi[2]
    out[0, 0] = 1.0 + 0.5 * (-z * z - y * y)
    out[0, 1] = -z + 0.5 * (x * y)
    out[0, 2] = y + 0.5 * (x * z)
    out[1, 0] = z + 0.5 * (x * y)
    out[1, 1] = 1.0 + 0.5 * (-z * z - x * x)
    out[1, 2] = -x + 0.5 * (y * z)
    out[2, 0] = -y + 0.5 * (x * z)
    out[2, 1] = x + 0.5 * (y * z)
    out[2, 2] = 1.0 + 0.5 * (-y * y - x * x)


@njit(cache=True)
def _matmul3(A, B, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True)
def _orthonormalize(R, tmp, out):
    """One Newton step ``R (3 I − RᵀR) / 2`` (as :func:`mocap.base.rotations.orthonormalize`)."""
    for i in range(3):
        for j in range(3):
            s = R[0, i] * R[0, j] + R[1, i] * R[1, j] + R[2, i] * R[2, j]
            tmp[i, j] = (1.5 if i == j else 0.0) - 0.5 * s
    _matmul3(R, tmp, out)


@njit(cache=True)
def propagate(j, h, dR, dv, dp, J_Rg, pv, jb, dcov, q_bg, q_ba, g_dt, g_dt2, bg_lin, ba_lin,
              p, v, R, bg, ba, P, Phi, PhiP, P_prior, orthonormalize):
    """Propagate the nominal state (``p``, ``v``, ``R`` in place) and the covariance over interval ``j``.

    The arrays are the fields of :class:`mocap.fusion.Propagation` (all intervals). ``P`` (15, 15)
    is the posterior at epoch ``j``; ``Phi`` (15, 15) the transition (a workspace that holds the
    identity outside the blocks written here), ``PhiP`` receives ``Φ P`` and ``P_prior`` the prior
    ``Φ P Φᵀ + Q`` at epoch ``j + 1``. ``orthonormalize``: one Newton step on the new ``R``.
    """
    db = np.empty(6)
    for k in range(3):
        db[k] = bg[k] - bg_lin[k]
        db[3 + k] = ba[k] - ba_lin[k]
    corr = np.zeros(9)
    for r in range(9):
        s = 0.0
        for c in range(6):
            s += jb[j, r, c] * db[c]
        corr[r] = s
    E = np.empty((3, 3))
    _exp_small(corr[0:3], E)
    dRc = np.empty((3, 3))
    _matmul3(dR[j], E, dRc)
    for k in range(3):
        a_v = R[k, 0] * (dv[j, 0] + corr[3]) + R[k, 1] * (dv[j, 1] + corr[4]) + R[k, 2] * (dv[j, 2] + corr[5])
        a_p = R[k, 0] * (dp[j, 0] + corr[6]) + R[k, 1] * (dp[j, 1] + corr[7]) + R[k, 2] * (dp[j, 2] + corr[8])
        p[k] = p[k] + v[k] * h + g_dt2[j, k] + a_p
        v[k] = v[k] + g_dt[j, k] + a_v
    for r in range(3):
        for c in range(9):
            s0 = R[r, 0] * pv[j, 0, 0, c] + R[r, 1] * pv[j, 0, 1, c] + R[r, 2] * pv[j, 0, 2, c]
            s1 = R[r, 0] * pv[j, 1, 0, c] + R[r, 1] * pv[j, 1, 1, c] + R[r, 2] * pv[j, 1, 2, c]
            Phi[r, 3 + c] = s0
            Phi[12 + r, 3 + c] = s1
        for c in range(3):
            Phi[r, 12 + c] = h if r == c else 0.0
            Phi[3 + r, 3 + c] = dRc[c, r]
            Phi[3 + r, 6 + c] = J_Rg[j, r, c]
    R_old = R.copy()
    _matmul3(R_old, dRc, R)
    if orthonormalize:
        tmp = np.empty((3, 3))
        _orthonormalize(R.copy(), tmp, R)
    _predict_covariance(Phi, P, PhiP, P_prior)
    _add_delta_noise(R_old, dcov[j], P_prior)
    for k in range(3):
        P_prior[6 + k, 6 + k] += q_bg[j]
        P_prior[9 + k, 9 + k] += q_ba[j]


_PHI_COLS = np.array([[0, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14],
                      [1, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14],
                      [2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14],
                      [3, 4, 5, 6, 7, 8, -1, -1, -1, -1, -1, -1, -1],
                      [3, 4, 5, 6, 7, 8, -1, -1, -1, -1, -1, -1, -1],
                      [3, 4, 5, 6, 7, 8, -1, -1, -1, -1, -1, -1, -1],
                      [6, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1],
                      [7, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1],
                      [8, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1],
                      [9, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1],
                      [10, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1],
                      [11, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1],
                      [3, 4, 5, 6, 7, 8, 9, 10, 11, 12, -1, -1, -1],
                      [3, 4, 5, 6, 7, 8, 9, 10, 11, 13, -1, -1, -1],
                      [3, 4, 5, 6, 7, 8, 9, 10, 11, 14, -1, -1, -1]])
"""The columns ``k`` (increasing, −1 = end) where row ``j`` of the transition ``Φ`` written by
:func:`propagate` can be non-zero (the identity outside its blocks)."""


@njit(cache=True)
def _phi_times(Phi, X, out):
    """``out = Φ X`` (15 × 15) over the non-zero entries of ``Φ`` only (:data:`_PHI_COLS`), in the
    order of a full product (so with a full product's sums)."""
    cols = _PHI_COLS
    for i in range(X.shape[0]):
        for j in range(X.shape[1]):
            s = 0.0
            for m in range(cols.shape[1]):
                k = cols[i, m]
                if k < 0:
                    break
                s += Phi[i, k] * X[k, j]
            out[i, j] = s


@njit(cache=True)
def _predict_covariance(Phi, P, PhiP, P_prior):
    """``PhiP = Φ P``, ``P_prior = PhiP Φᵀ = (Φ PhiPᵀ)ᵀ`` (15 × 15)."""
    _phi_times(Phi, P, PhiP)
    _phi_times(Phi, PhiP.T, P_prior.T)


@njit(cache=True)
def _add_delta_noise(R, cov, P):
    """``P[pvθ, pvθ] += G cov Gᵀ`` with ``G = diag(R, I, R)`` (the deltas' noise rotated to the world),
    the products over ``G``'s diagonal blocks only, in a full product's order (the same sums)."""
    GC, GCG = np.empty((9, 9)), np.empty((9, 9))
    for i in range(9):
        b = i - i % 3
        for j in range(9):
            if b == 3:
                GC[i, j] = cov[i, j]
            else:
                GC[i, j] = R[i - b, 0] * cov[b, j] + R[i - b, 1] * cov[b + 1, j] + R[i - b, 2] * cov[b + 2, j]
    for i in range(9):
        for j in range(9):
            b = j - j % 3
            if b == 3:
                GCG[i, j] = GC[i, j]
            else:
                GCG[i, j] = GC[i, b] * R[j - b, 0] + GC[i, b + 1] * R[j - b, 1] + GC[i, b + 2] * R[j - b, 2]
    for i in range(9):
        for j in range(9):
            P[_POSE_VEL[i], _POSE_VEL[j]] += GCG[i, j]


@njit(cache=True)
def huber_scale(e):
    """The robust scale of residual norms ``e`` (N,) of 3-vectors: per component, ``1.4826 median / √2``
    (+1e-12), as :func:`mocap.fusion.huber_lstsq` uses it (its numpy path writes it out)."""
    return 1.4826 * np.median(e) / np.sqrt(2.0) + 1e-12


@njit(cache=True)
def huber_weight(e, k, scale):
    """The Huber weight of one residual norm ``e`` at threshold ``k`` (in scales of a 3-vector norm,
    ``k scale √3``): 1 inside, ``1 / u`` beyond."""
    u = e / (k * scale * np.sqrt(3.0))
    return 1.0 if u <= 1.0 else 1.0 / max(u, 1e-12)


@njit(cache=True)
def _cho_solve(L, n, B, k):
    """``B[:n, :k] ← A⁻¹ B`` with the Cholesky factor ``L`` of ``A``: forward and back substitution,
    a row of ``B`` at a time (the inner loops run along the rows, which vectorises; every element
    gets the same operations in the same order as column by column)."""
    _forward_solve(L, n, B, k)
    for i in range(n - 1, -1, -1):
        for m in range(i + 1, n):
            f = L[m, i]
            for c in range(k):
                B[i, c] -= f * B[m, c]
        d = L[i, i]
        for c in range(k):
            B[i, c] = B[i, c] / d


@njit(cache=True)
def _forward_solve(L, n, B, k):
    """``B[:n, :k] ← L⁻¹ B`` (forward substitution, as the first half of :func:`_cho_solve`)."""
    for i in range(n):
        for m in range(i):
            f = L[i, m]
            for c in range(k):
                B[i, c] -= f * B[m, c]
        d = L[i, i]
        for c in range(k):
            B[i, c] = B[i, c] / d


@njit(cache=True)
def rts_gain_into(P_prior, PhiP, out):
    """``out = ((P⁻)⁻¹ Φ P)ᵀ`` (the RTS gain ``P⁺ Φᵀ (P⁻)⁻¹``, float32 (15, 15)); False when
    ``P_prior`` is not numerically positive definite (the caller falls back to least squares)."""
    n = P_prior.shape[0]
    L = np.zeros((n, n))
    if not cholesky_into(P_prior, n, L):
        return False
    B = PhiP.copy()
    _cho_solve(L, n, B, n)
    for i in range(n):
        for j in range(n):
            out[i, j] = B[j, i]
    return True


@njit(cache=True)
def _block_distances(S, nu, m, block, d):
    """Mahalanobis distances ``νᵀ S⁻¹ ν`` of the ``block``-sized diagonal blocks of ``S[:m, :m]``
    into ``d``; False when a block is not positive definite."""
    nb = m // block
    if nb <= 1:
        L = np.zeros((m, m))
        if not cholesky_into(S, m, L):
            return False
        y = np.empty((m, 1))
        y[:, 0] = nu[:m]
        _cho_solve(L, m, y, 1)
        s = 0.0
        for i in range(m):
            s += nu[i] * y[i, 0]
        d[0] = s
        return True
    if block == 2:
        for b in range(nb):
            i = 2 * b
            s_uu, s_uv, s_vv = S[i, i], S[i, i + 1], S[i + 1, i + 1]
            nu_u, nu_v = nu[i], nu[i + 1]
            d[b] = (s_vv * nu_u * nu_u - 2 * s_uv * nu_u * nu_v + s_uu * nu_v * nu_v) / (s_uu * s_vv - s_uv * s_uv)
        return True
    Sb = np.empty((block, block))
    L = np.zeros((block, block))
    y = np.empty((block, 1))
    for b in range(nb):
        o = b * block
        for i in range(block):
            y[i, 0] = nu[o + i]
            for j in range(block):
                Sb[i, j] = S[o + i, o + j]
        if not cholesky_into(Sb, block, L):
            return False
        _cho_solve(L, block, y, 1)
        s = 0.0
        for i in range(block):
            s += nu[o + i] * y[i, 0]
        d[b] = s
    return True


@njit(cache=True)
def gated_update(P, H, nu, rdiag, rfull, block, gate, P_out, dx, ok, hph):
    """Kalman update of the error state with a per-block Mahalanobis gate (as
    :func:`mocap.fusion.kalman_update`).

    ``P`` (15, 15) prior; ``H`` (m, 6) Jacobian w.r.t. ``[δp, δθ]``; ``nu`` (m,); noise ``rdiag``
    (m,) or, when ``rfull`` is not empty (0, 0), ``rfull`` (m, m). ``block`` and the counters are
    typed int64 by every caller (never a literal constant: numba compiles a kernel once per literal
    value it is called with, and once for a counter's constant start while it infers the counter's
    type), so this kernel and the solves it calls are compiled once for every measurement model.
    Writes the posterior into ``P_out``, the correction
    into ``dx`` (15,), the accepted blocks into ``ok`` (m // block,) and ``diag(H P Hᵀ)`` into
    ``hph`` (m,). Returns ``(status, nis, dof)``: status 1 updated, 0 every block gated, −1 an
    innovation covariance not positive definite (the caller falls back to the numpy update).
    """
    n = P.shape[0]
    m = H.shape[0]
    PHt, S = _innovation_covariance(P, H)
    use_full = rfull.shape[0] > 0
    for a in range(m):
        hph[a] = S[a, a]
    for a in range(m):
        if use_full:
            for b in range(m):
                S[a, b] += rfull[a, b]
        else:
            S[a, a] += rdiag[a]
    nb = m // block
    d = np.empty(max(nb, 1))
    if not _block_distances(S, nu, m, block, d):
        return -1, 0.0, 0
    rows = np.empty(m, np.int64)
    mk = np.int64(0)
    for b in range(nb):
        ok[b] = d[b] <= gate
        if ok[b]:
            for i in range(block):
                rows[mk] = b * block + i
                mk += 1
    if mk == 0:
        return 0, 0.0, 0
    Ss = np.empty((mk, mk))
    X = np.empty((mk, n + 1))
    for a in range(mk):
        for b in range(mk):
            Ss[a, b] = S[rows[a], rows[b]]
        X[a, 0] = nu[rows[a]]
        for i in range(n):
            X[a, 1 + i] = PHt[i, rows[a]]
    L = np.zeros((mk, mk))
    if not cholesky_into(Ss, mk, L):
        return -1, 0.0, 0
    _forward_solve(L, mk, X, n + 1)         # X = L⁻¹ [ν, H P] (S = L Lᵀ)
    nis = 0.0
    for a in range(mk):
        nis += X[a, 0] * X[a, 0]
    _posterior(P, mk, X, P_out, dx)
    return 1, nis, mk


@njit(cache=True)
def _innovation_covariance(P, H):
    """``P Hᵀ`` (n, m) over the first six columns of ``P`` and ``H P Hᵀ`` (m, m), as full products (the
    sums in the same order), the inner loops along the rows of the result (vectorised)."""
    n, m = P.shape[0], H.shape[0]
    Ht = np.empty((6, m))
    for a in range(m):
        for k in range(6):
            Ht[k, a] = H[a, k]
    PHt, S = np.zeros((n, m)), np.zeros((m, m))
    for i in range(n):
        for k in range(6):
            f = P[i, k]
            for a in range(m):
                PHt[i, a] += f * Ht[k, a]
    for a in range(m):
        for k in range(6):
            f = H[a, k]
            for b in range(m):
                S[a, b] += f * PHt[k, b]
    return PHt, S


@njit(cache=True)
def _posterior(P, mk, X, P_out, dx):
    """``dx = P Hᵀ S⁻¹ ν = Yᵀ y`` and ``P_out = P − P Hᵀ S⁻¹ H P = P − Yᵀ Y`` (``P`` symmetrised) from
    the forward-solved ``X = L⁻¹ [ν, H P] = [y, Y]`` (``S = L Lᵀ``, the accepted rows ``mk``): the
    textbook products to rounding, half the multiply-adds of a full solve and product, and exactly
    symmetric."""
    n = P.shape[0]
    for i in range(n):
        dx[i] = 0.0
    for a in range(mk):
        f = X[a, 0]
        for i in range(n):
            dx[i] += X[a, 1 + i] * f
    acc = np.empty(n)
    for i in range(n):
        acc[i:] = 0.0
        for a in range(mk):
            f = X[a, 1 + i]
            for j in range(i, n):
                acc[j] += f * X[a, 1 + j]
        for j in range(i, n):
            v = 0.5 * (P[i, j] + P[j, i]) - acc[j]
            P_out[i, j] = v
            P_out[j, i] = v


@njit(cache=True)
def correct(p, v, R, bg, ba, dx):
    """Inject the correction ``dx`` (15,) into the nominal state, in place (the error-state reset)."""
    for k in range(3):
        p[k] += dx[k]
        v[k] += dx[12 + k]
        bg[k] += dx[6 + k]
        ba[k] += dx[9 + k]
    E = np.empty((3, 3))
    _exp_small(dx[3:6], E)
    R_old = R.copy()
    _matmul3(R_old, E, R)
    if dx[3] * dx[3] + dx[4] * dx[4] + dx[5] * dx[5] > 1e-8:
        tmp = np.empty((3, 3))
        _orthonormalize(R.copy(), tmp, R)


@njit(cache=True)
def pixel_linearise(p, R, markers_T, markers_skew, cam_R, cam_t, sel, D, normalised, converged, H, nu, valid):
    """Linearised pixel measurements of one frame (as :meth:`mocap.fusion.PixelModel.linearise`).

    ``sel`` (K,) the observations' ``marker * C + camera``; ``D`` (K, 2, 2) the distortion Jacobians
    and ``normalised`` (K, 2) the undistorted observations; ``converged`` (K,). Writes ``H``
    (2K, 6), ``nu`` (2K,) (zero rows where not ``valid``) and ``valid`` (K,).
    """
    C = cam_R.shape[0]
    x = np.empty(3)
    xc = np.empty(3)
    Jw = np.empty((2, 3))
    RS = np.empty((3, 3))
    Hn = np.empty((2, 6))
    for i in range(len(sel)):
        m, c = sel[i] // C, sel[i] % C
        for r in range(3):
            x[r] = p[r] + R[r, 0] * markers_T[0, m] + R[r, 1] * markers_T[1, m] + R[r, 2] * markers_T[2, m]
        for r in range(3):
            xc[r] = cam_R[c, r, 0] * x[0] + cam_R[c, r, 1] * x[1] + cam_R[c, r, 2] * x[2] + cam_t[c, r]
        z = xc[2]
        iz = 1.0 / (1e-9 if abs(z) < 1e-9 else z)
        n0, n1 = xc[0] * iz, xc[1] * iz
        for r in range(3):
            Jw[0, r] = iz * cam_R[c, 0, r] - n0 * iz * cam_R[c, 2, r]
            Jw[1, r] = iz * cam_R[c, 1, r] - n1 * iz * cam_R[c, 2, r]
        _matmul3(R, markers_skew[m], RS)
        for a in range(2):
            for r in range(3):
                Hn[a, r] = Jw[a, r]
                Hn[a, 3 + r] = -(Jw[a, 0] * RS[0, r] + Jw[a, 1] * RS[1, r] + Jw[a, 2] * RS[2, r])
        ok = z > 1e-3 and converged[i]
        valid[i] = ok
        r0, r1 = normalised[i, 0] - n0, normalised[i, 1] - n1
        for a in range(2):
            row = 2 * i + a
            nu[row] = (D[i, a, 0] * r0 + D[i, a, 1] * r1) if ok else 0.0
            for k in range(6):
                H[row, k] = (D[i, a, 0] * Hn[0, k] + D[i, a, 1] * Hn[1, k]) if ok else 0.0


@njit(cache=True)
def _interp_columns(x, xp, fp, out):
    n = len(xp)
    guess = 0
    for i in range(len(x)):
        xi = x[i]
        if xi <= xp[0] or n == 1:
            j = -1
        elif xi >= xp[n - 1]:
            j = n
        else:
            j = min(max(guess, 0), n - 2)     # sorted queries: a few steps from the last one
            steps = 0
            while steps < 8 and not (xp[j] <= xi < xp[j + 1]):
                j += 1 if xp[j + 1] <= xi else -1
                steps += 1
            if not (xp[j] <= xi < xp[j + 1]):
                lo, hi = 0, n - 1                 # xp[lo] ≤ xi < xp[hi]
                while hi - lo > 1:
                    mid = (lo + hi) >> 1
                    if xp[mid] <= xi:
                        lo = mid
                    else:
                        hi = mid
                j = lo
            guess = j
        for c in range(fp.shape[1]):
            if j < 0:
                out[i, c] = fp[0, c]
            elif j >= n:
                out[i, c] = fp[n - 1, c]
            elif xp[j] == xi:
                out[i, c] = fp[j, c]
            else:
                slope = (fp[j + 1, c] - fp[j, c]) / (xp[j + 1] - xp[j])
                v = slope * (xi - xp[j]) + fp[j, c]
                if v != v:
                    v = slope * (xi - xp[j + 1]) + fp[j + 1, c]
                    if v != v and fp[j, c] == fp[j + 1, c]:
                        v = fp[j, c]
                out[i, c] = v


def interp_columns(x, xp, fp) -> np.ndarray:
    """``np.interp(x, xp, fp[:, c])`` for every column ``c`` of ``fp`` (N, D) at once: (M, D), one
    binary search per query instead of one per query and column (same arithmetic as numpy's)."""
    x = np.require(np.asarray(x, float).reshape(-1), float, "CW")
    out = np.empty((len(x), fp.shape[1]))
    # C-contiguous and writable (a copy otherwise): the kernel compiles one signature
    call_noting_compile(_interp_columns, x, np.require(xp, float, "CW"), np.require(fp, float, "CW"), out)
    return out
