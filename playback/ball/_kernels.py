"""Compiled (numba, ``cache=True``) free-flight RK4 loops of the trajectory fits and the predictors.

The flight model of :mod:`playback.ball._flight` (``dv/dt = g - k_d |v| v + k_m (w x v)``, spin
constant between contacts), integrated by classical RK4 at a fixed step exactly as
:func:`playback.ball.rk4_step` does it (the same numbers), one ball at a time in scalar float64
arithmetic: at the sizes of a fit (a few to a few dozen balls, tens of steps) the numpy version
spends its time in array-call overhead, not arithmetic. :func:`to_plane` adds the table bounce
(located inside its step as :func:`playback.ball.fly` does, the impulse of
:func:`playback.ball.impact` for the table) and the plane crossing (:func:`playback.ball.crossing_fraction`,
:func:`playback.ball.hermite`); ``tests/playback/test_ball_kernels.py`` checks these scalar
twins against the numpy functions. Compiled on first use and cached next to this file. Table
frame; m, m/s, rad/s, s.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit



@njit(cache=True, inline="always")
def _acc(vx, vy, vz, wx, wy, wz, kd, km, gx, gy, gz):
    # the arithmetic of FlightField.__call__ in its order: v @ M + g - k_d |v| v
    s = kd * math.sqrt(vx * vx + vy * vy + vz * vz)
    return ((vx * 0.0 + vy * (-km * wz) + vz * (km * wy)) + gx - s * vx,
            (vx * (km * wz) + vy * 0.0 + vz * (-km * wx)) + gy - s * vy,
            (vx * (-km * wy) + vy * (km * wx) + vz * 0.0) + gz - s * vz)


@njit(cache=True)
def _rk4(p, v, w, kd, km, g, h, out_p, out_v):
    """One RK4 step of size ``h`` of one ball: state ``p, v (3,)`` → ``out_p, out_v (3,)``."""
    wx, wy, wz = w[0], w[1], w[2]
    gx, gy, gz = g[0], g[1], g[2]
    a1 = _acc(v[0], v[1], v[2], wx, wy, wz, kd, km, gx, gy, gz)
    half = 0.5 * h
    v2 = (v[0] + half * a1[0], v[1] + half * a1[1], v[2] + half * a1[2])
    a2 = _acc(v2[0], v2[1], v2[2], wx, wy, wz, kd, km, gx, gy, gz)
    v3 = (v[0] + half * a2[0], v[1] + half * a2[1], v[2] + half * a2[2])
    a3 = _acc(v3[0], v3[1], v3[2], wx, wy, wz, kd, km, gx, gy, gz)
    v4 = (v[0] + h * a3[0], v[1] + h * a3[1], v[2] + h * a3[2])
    a4 = _acc(v4[0], v4[1], v4[2], wx, wy, wz, kd, km, gx, gy, gz)
    sixth = h / 6
    for j in range(3):
        out_p[j] = p[j] + sixth * (v[j] + 2 * (v2[j] + v3[j]) + v4[j])
        out_v[j] = v[j] + sixth * (a1[j] + 2 * (a2[j] + a3[j]) + a4[j])


rk4_one = _rk4
"""One RK4 step of one ball (:func:`_rk4`), for the compiled flights of other modules."""


@njit(cache=True)
def free_grid(p, v, w, kd, km, g, h, steps, stop_z, P, V):
    """Free flights of N balls on a grid of ``steps`` steps of ``h`` (s, may be < 0).

    Parameters
    ----------
    p, v, w : ndarray, shape (N, 3)
        Start state (m, m/s, rad/s).
    kd : ndarray, shape (N,)
        Drag constants (1/m).
    km : float
        Magnus constant.
    g : ndarray, shape (3,)
        Gravity (m/s^2).
    stop_z : float
        Stop once every ball is below this height and descending (NaN: never).
    P, V : ndarray, shape (N, steps + 1, 3)
        Output grid (row 0 is the start).

    Returns
    -------
    int
        Number of grid points written (``steps + 1`` unless stopped early).
    """
    n = p.shape[0]
    for i in range(n):
        for j in range(3):
            P[i, 0, j] = p[i, j]
            V[i, 0, j] = v[i, j]
    check = not math.isnan(stop_z)
    for k in range(steps):
        done = check
        for i in range(n):
            _rk4(P[i, k], V[i, k], w[i], kd[i], km, g, h, P[i, k + 1], V[i, k + 1])
            if done and not (P[i, k + 1, 2] < stop_z and V[i, k + 1, 2] < 0):
                done = False
        if done:
            return k + 2
    return steps + 1


@njit(cache=True)
def crossing_fraction1(f0, df0, f1, df1, h):
    """:func:`playback.ball.crossing_fraction` of one step (scalars; 6 Newton steps at most)."""
    hv0, hv1 = h * df0, h * df1
    b = hv0
    c = 3.0 * (f1 - f0) - 2.0 * hv0 - hv1
    d = 2.0 * (f0 - f1) + hv0 + hv1
    b2, d3 = 2.0 * c, 3.0 * d
    tiny = 1e-12 * abs(h)
    s = min(max(f0 / (f0 - f1 if f0 - f1 != 0 else 1.0), 0.0), 1.0)
    for _ in range(6):
        f = f0 + s * (b + s * (c + s * d))
        dfds = b + s * (b2 + s * d3)
        s_new = min(max(s - f / (dfds if abs(dfds) > tiny else 1e-12), 0.0), 1.0)
        if s_new == s:
            break
        s = s_new
    return s


@njit(cache=True)
def _hermite_at(p0, v0, p1, v1, h, s, out_p, out_v):
    """:func:`playback.ball.hermite` of one step at fraction ``s`` into ``out_p, out_v (3,)``."""
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    d00, d10, d01, d11 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s
    for j in range(3):
        out_p[j] = h00 * p0[j] + h10 * h * v0[j] + h01 * p1[j] + h11 * h * v1[j]
        out_v[j] = (d00 * p0[j] + d01 * p1[j]) / h + d10 * v0[j] + d11 * v1[j]


hermite_one = _hermite_at
"""The cubic Hermite of one step (:func:`_hermite_at`), for the scalar steps of other modules."""


@njit(cache=True)
def table_impact(v, w, e, mu, m, r, kappa, v_out, w_out):
    """:func:`playback.ball.impact` on the table (normal +z, at rest) of one ball: ``v, w (3,)`` →
    ``v_out, w_out (3,)``."""
    vn = v[2]
    jn = -(1 + e) * m * vn if vn < 0 else 0.0
    sx, sy = v[0] - r * w[1], v[1] + r * w[0]              # slip of the contact point, tangential
    speed = math.sqrt(sx * sx + sy * sy)
    jt = min(mu * jn, m * speed / (1 + 1 / kappa))
    jx, jy = (-jt * sx / speed, -jt * sy / speed) if speed > 1e-12 else (0.0, 0.0)
    v_out[0], v_out[1], v_out[2] = v[0] + jx / m, v[1] + jy / m, v[2] + jn / m
    k = kappa * m * r
    w_out[0], w_out[1], w_out[2] = w[0] + jy / k, w[1] - jx / k, w[2]


@njit(cache=True)
def to_plane(p, v, w, kd, e, mu, t0, km, g, h, duration, r, m, kappa, x_plane, bounce_x_max, need_bounce, table,
             max_bounces, floor_z, half_length, half_width, cross, bounce):
    """Fly N balls through their table bounces to their first crossing of ``x = x_plane`` towards -x.

    Each ball takes RK4 steps of ``h`` from ``t0[i]`` for at most ``duration`` s. A step whose end is
    below the centre height ``r`` while descending, its start at or above it, holds a bounce when the
    ball is over the table there (``|x - half_length| <= half_length``, ``|y| <= half_width``): the
    step is cut at the crossing (:func:`crossing_fraction1`), the impulse applied
    (:func:`table_impact` with ``e[i]``, ``mu[i]``) and the flight restarts there. With
    ``need_bounce`` a crossing counts only after the first bounce at ``x <= bounce_x_max``; a ball
    not yet past that bounce that is 5 cm past the plane moving towards -x, one below ``floor_z +
    r`` or past ``max_bounces`` bounces ends without a crossing.

    Outputs: ``cross (N, 10)``: ``t, p (3), v (3), w (3)`` at the crossing; ``bounce (N, 16)``: ``t,
    p, v_in, w_in, v_out, w_out`` of the first bounce at ``x <= bounce_x_max``; NaN where none.
    """
    a, b, c, d = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    pe, ve, vo, wo, ww = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for i in range(p.shape[0]):
        cross[i, :] = np.nan
        bounce[i, :] = np.nan
        for j in range(3):
            a[j], b[j], ww[j] = p[i, j], v[i, j], w[i, j]
        t, t_end = t0[i], t0[i] + duration
        armed, seen = not need_bounce, False
        n_bounce = 0
        while t < t_end - 1e-9 * h:
            _rk4(a, b, ww, kd[i], km, g, h, c, d)
            if table and a[2] - r >= 0 and c[2] - r < 0 and d[2] < 0:
                s = crossing_fraction1(a[2] - r, b[2], c[2] - r, d[2], h)
                _rk4(a, b, ww, kd[i], km, g, s * h, pe, ve)
                if abs(pe[0] - half_length) <= half_length and abs(pe[1]) <= half_width:
                    table_impact(ve, ww, e[i], mu[i], m, r, kappa, vo, wo)
                    pe[2] = r
                    t += s * h
                    if not seen and pe[0] <= bounce_x_max:
                        armed, seen = True, True
                        bounce[i, 0] = t
                        bounce[i, 1:4], bounce[i, 4:7], bounce[i, 7:10] = pe, ve, ww
                        bounce[i, 10:13], bounce[i, 13:16] = vo, wo
                    for j in range(3):
                        a[j], b[j], ww[j] = pe[j], vo[j], wo[j]
                    n_bounce += 1
                    if n_bounce > max_bounces:
                        break
                    continue
            if armed and a[0] >= x_plane and c[0] < x_plane:
                s = crossing_fraction1(a[0] - x_plane, b[0], c[0] - x_plane, d[0], h)
                _hermite_at(a, b, c, d, h, s, pe, ve)
                cross[i, 0] = t + s * h
                cross[i, 1:4], cross[i, 4:7], cross[i, 7:10] = pe, ve, ww
                break
            if (not armed and c[0] < x_plane - 0.05 and d[0] < 0) or c[2] - r <= floor_z:
                break
            for j in range(3):
                a[j], b[j] = c[j], d[j]
            t += h


@njit(cache=True)
def sample_free(theta, kd, t_obs, t0, km, g, h, steps, pos):
    """Free-flight positions ``pos (M, K, 3)`` at ``t_obs (K,)`` of M states ``theta (M, >= 9)`` ``[p, v,
    w]`` at ``t0`` with drag constants ``kd (M,)``: RK4 steps of ``h`` and the cubic Hermite of the step
    holding each time (step ``floor((t - t0) / h)``, clipped to the grid)."""
    P, V, scratch = np.empty((steps + 1, 3)), np.empty((steps + 1, 3)), np.empty(3)
    for i in range(theta.shape[0]):
        for j in range(3):
            P[0, j], V[0, j] = theta[i, j], theta[i, 3 + j]
        w = theta[i, 6:9]
        for k in range(steps):
            _rk4(P[k], V[k], w, kd[i], km, g, h, P[k + 1], V[k + 1])
        for q in range(t_obs.shape[0]):
            s = (t_obs[q] - t0) / h
            k = min(max(int(math.floor(s)), 0), steps - 1)
            _hermite_at(P[k], V[k], P[k + 1], V[k + 1], h, s - k, pos[i, q], scratch)


@njit(cache=True)
def _quad_inverse3(M, e):
    """``e^T M^-1 e`` for a 3x3 ``M`` (adjugate over determinant; NaN when singular)."""
    c00 = M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]
    c01 = M[1, 2] * M[2, 0] - M[1, 0] * M[2, 2]
    c02 = M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0]
    det = M[0, 0] * c00 + M[0, 1] * c01 + M[0, 2] * c02
    if det == 0.0:
        return np.nan
    adj = np.empty((3, 3))
    adj[0, 0], adj[1, 0], adj[2, 0] = c00, c01, c02
    adj[0, 1] = M[0, 2] * M[2, 1] - M[0, 1] * M[2, 2]
    adj[1, 1] = M[0, 0] * M[2, 2] - M[0, 2] * M[2, 0]
    adj[2, 1] = M[0, 1] * M[2, 0] - M[0, 0] * M[2, 1]
    adj[0, 2] = M[0, 1] * M[1, 2] - M[0, 2] * M[1, 1]
    adj[1, 2] = M[0, 2] * M[1, 0] - M[0, 0] * M[1, 2]
    adj[2, 2] = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    q = 0.0
    for a in range(3):
        for b in range(3):
            q += e[a] * adj[a, b] * e[b]
    return q / det


@njit(cache=True)
def _studentized(res, cols, keep, H_inv, out):
    """Residual norms ``out (K,)`` of ``res (K, 3)`` studentized by each observation's leverage: ``sqrt(e^T
    (I -+ J_q H_inv J_q^T)^-1 e)`` with ``J_q = cols[q] (3, n)`` and ``H_inv (n, n)`` the inverse normal
    matrix of the last fit (prior rows included), ``-`` for an observation in it (``keep``), ``+`` for
    one left out. An observation with high leverage pulls the fit towards itself and hides its own
    residual (the newest sample of a short segment: a 20 mm outlier left ~2 mm off); studentized, its
    residual has the noise's scale whatever its leverage, so in and out of the fit alike. The amplification
    is capped at 10 (leverage 0.99)."""
    M, e3 = np.empty((3, 3)), np.empty(3)
    for q in range(res.shape[0]):
        JH = cols[q] @ H_inv
        sign = -1.0 if keep[q] else 1.0
        for a in range(3):
            e3[a] = res[q, a]
            for b in range(3):
                M[a, b] = (1.0 if a == b else 0.0) + sign * (JH[a] @ cols[q, b])
        e2 = e3[0] * e3[0] + e3[1] * e3[1] + e3[2] * e3[2]
        s2 = _quad_inverse3(M, e3)
        if not (s2 == s2) or s2 < 0.0:
            s2 = e2 * 100.0 if keep[q] else e2
        out[q] = math.sqrt(min(max(s2, 0.01 * e2), 100.0 * e2))


@njit(cache=True)
def _normal_equations(theta, scale, kd, t_obs, t0, km, g, h, steps, p_obs, keep, robust, reject, floor, chi3_median,
                      JtJ, Jtr, H_inv):
    """The observations' part of one Gauss-Newton step at ``theta (n,)`` (see :func:`gauss_newton`):
    writes ``JtJ (n, n)``, ``Jtr (n,)`` and ``keep (K,)``; returns the inliers' ``r^T r``. With ``H_inv
    (n, n)`` (the previous step's inverse normal matrix; ``H_inv[0, 0]`` NaN: none) the residuals are
    judged studentized (:func:`_studentized`)."""
    n = theta.shape[0]
    K = t_obs.shape[0]
    th = np.empty((n + 1, n))
    for c in range(n + 1):
        th[c] = theta
        if c:
            th[c, c - 1] += scale[c - 1]
    if n > 9:
        for c in range(n + 1):
            kd[c] = th[c, 9]
    pos = np.empty((n + 1, K, 3))
    sample_free(th, kd, t_obs, t0, km, g, h, steps, pos)
    res = pos[0] - p_obs
    cols = np.empty((K, 3, n))
    for q in range(K):
        for j in range(3):
            for c in range(n):
                cols[q, j, c] = (pos[c + 1, q, j] - pos[0, q, j]) / scale[c]
    if robust:
        r = np.sqrt(res[:, 0] ** 2 + res[:, 1] ** 2 + res[:, 2] ** 2)
        if H_inv[0, 0] == H_inv[0, 0]:
            _studentized(res, cols, keep, H_inv, r)
        cut = reject * max(np.median(r[keep]) / chi3_median, floor)
        for q in range(K):
            keep[q] = r[q] <= cut
    JtJ[:, :] = 0.0
    Jtr[:] = 0.0
    rtr = 0.0
    for q in range(K):
        if not keep[q]:
            continue
        for j in range(3):
            col = cols[q, j]
            for c in range(n):
                Jtr[c] += col[c] * res[q, j]
                for c2 in range(n):
                    JtJ[c, c2] += col[c] * col[c2]
            rtr += res[q, j] * res[q, j]
    return rtr


@njit(cache=True)
def gauss_newton(theta, scale, kd, t_obs, t0, km, g, h, steps, p_obs, robust, reject, floor, chi3_median,
                 prior_jac, prior_mean, first, iterations, keep, cov):
    """Robust Gauss-Newton fit of a free-flight state to observations (:func:`playback.ball._trajfit.fit_segment`).

    Unknowns ``theta (n,)`` (in: the start; out: the fit): ``[p, v, w]`` at ``t0`` and, when ``n ==
    10``, the drag constant (``kd (n + 1,)`` scratch; else every entry the model's). The model is
    sampled at ``t_obs (K,)`` by :func:`sample_free` on ``steps`` RK4 steps of ``h``; the Jacobian by
    finite differences of ``scale (n,)``. Each iteration's inliers ``keep (K,)`` are the observations
    within ``reject`` robust sd's (the previous inliers' median residual norm / ``chi3_median``, at least
    ``floor``; ``keep`` unchanged when not ``robust``), from the second iteration on each residual
    studentized by its leverage in the previous step (:func:`_studentized`) — except the first's when ``keep`` comes in with
    some False: then as given (e.g. a robust polynomial's, :func:`playback.ball._trajfit.robust_start`);
    all True, the first iteration judges by the start's residuals. The prior rows ``prior_jac (m,
    n)`` (``prior_jac theta[first:first + len(prior_mean)] ~ prior_jac prior_mean``) join the normal
    equations, solved equilibrated; the loop ends early once the position and velocity steps are
    below 1e-6. Writes ``cov (n, n)`` (``sigma^2 (A^T A)^+``) and returns ``sigma``, the inliers' per-axis
    residual sd linearised after the last step (at least ``floor``; degrees of freedom ``3 K_in - n +
    tr((A^T A)^+ P^T P)``, the prior's share of the parameters not counted).
    """
    n = theta.shape[0]
    JtJ, Jtr = np.empty((n, n)), np.empty(n)
    PtP = prior_jac.T @ prior_jac
    m = prior_mean.shape[0]
    P_mean = np.ascontiguousarray(prior_jac[:, first:first + m])
    AtA = np.empty((n, n))
    step = np.zeros(n)
    rtr = 0.0
    given = not keep.all()
    H_prev = np.full((n, n), np.nan)
    for it in range(iterations):
        rtr = _normal_equations(theta, scale, kd, t_obs, t0, km, g, h, steps, p_obs, keep, robust and (it > 0 or not given),
                                reject, floor, chi3_median, JtJ, Jtr, H_prev)
        bp = P_mean @ (theta[first:first + m] - prior_mean)
        AtA[:, :] = JtJ + PtP
        Atb = Jtr + prior_jac.T @ bp
        d = 1.0 / np.sqrt(np.maximum(np.diag(AtA).copy(), 1e-300))
        Ae = np.linalg.inv(AtA * np.outer(d, d))
        step = d * (Ae @ (Atb * d))
        if robust:
            H_prev[:, :] = Ae * np.outer(d, d)
        theta -= step
        if np.abs(step[:6]).max() < 1e-6:
            break
    rss = rtr - 2 * (step @ Jtr) + step @ (JtJ @ step)
    # the residuals' degrees of freedom: the observations less the parameters the data fit, n less what the
    # prior holds (tr H^-1 P); with n in their place, a short segment held by a prior (the post-bounce fit's
    # few samples) had its noise overestimated
    H_inv = np.linalg.pinv(AtA)
    dof = max(3.0 * keep.sum() - (n - np.trace(H_inv @ PtP)), 1.0)
    sigma = max(math.sqrt(max(rss, 0.0) / dof), floor)
    cov[:, :] = sigma ** 2 * H_inv
    return sigma


@njit(cache=True)
def poly_start(t, p, out):
    """Position and velocity ``out (6,)`` at ``t[0]`` of the least-squares polynomial in ``s = t - t[0]``
    through ``p (K, 3)``: quadratic from 4 points on, else a line (``numpy.polyfit``'s fit; the
    normal equations in ``s`` scaled by its span)."""
    K = t.shape[0]
    deg = 2 if K >= 4 else 1
    span = max(t[K - 1] - t[0], 1e-12)
    A = np.zeros((deg + 1, deg + 1))
    B = np.zeros((deg + 1, 3))
    basis = np.empty(deg + 1)
    for q in range(K):
        u = (t[q] - t[0]) / span
        basis[0] = 1.0
        for k in range(1, deg + 1):
            basis[k] = basis[k - 1] * u
        for a in range(deg + 1):
            for j in range(3):
                B[a, j] += basis[a] * p[q, j]
            for b in range(deg + 1):
                A[a, b] += basis[a] * basis[b]
    c = np.linalg.solve(A, B)
    for j in range(3):
        out[j] = c[0, j]
        out[3 + j] = c[1, j] / span
