"""Noise the recording does not state, estimated from the data.

The IMU white noise comes from the initial rest (:func:`imu_noise`); the optical measurement
noise from covariance matching on the innovations of filter passes over the session's busiest
windows (:func:`estimate_measurement_noise`; Mehra 1972, "Approaches to adaptive filtering").
Everything the filter's process model leaves unexplained (IMU scale and alignment errors,
timing) is attributed to the measurement, which keeps the filter consistent on real data.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ._filter import MODELS, SharedPreintegration
from ._initialisation import initial_state, rest_mask


def imu_noise(rec, t, gyro, accel, rest=None) -> dict:
    """IMU noise parameters: session.json values, else estimated from the rests (``rest`` (N,) bool:
    the samples' :func:`mocap.fusion.rest_mask`, computed here when not given), else defaults."""
    spec = rec.rig.imu
    given = rec.session.get("imu", {}) or {}
    out = {"gyro_noise": spec.gyro_noise_density, "accel_noise": spec.accel_noise_density,
           "gyro_walk": spec.gyro_bias_walk, "accel_walk": spec.accel_bias_walk,
           "gyro_bias_sigma": spec.gyro_bias_sigma, "accel_bias_sigma": spec.accel_bias_sigma,
           "source": {}}
    g_norm = float(np.linalg.norm(rec.rig.gravity))
    rest = rest_mask(t, gyro, accel, g_norm) if rest is None else rest
    rate = (len(t) - 1) / (t[-1] - t[0])
    for key, data, name in (("gyro_noise", gyro, "gyro_noise_density"), ("accel_noise", accel, "accel_noise_density")):
        if name in given:
            out["source"][key] = "session"
        elif rest.sum() >= max(50, int(0.3 * rate)):
            x = data[rest]
            # first differences remove the slowly varying part (bias, tilt sway): var(Δx) = 2 σ²
            sd = float(np.median(np.std(np.diff(x, axis=0), axis=0))) / np.sqrt(2.0)
            out[key] = max(sd / np.sqrt(rate), 1e-6)
            out["source"][key] = "rest"
        else:
            out["source"][key] = "default"
    return out



def matched_variances(nu, hph, floor, cap=25.0) -> np.ndarray:
    """Measurement variance ``r`` per column of ``nu``, ``hph`` ``(N, C)`` with
    ``mean(min(ν² / (hph + r), cap)) = 1`` over the column's finite rows: ``(C,)``, NaN where a
    column has fewer than 10; at least ``floor²`` (``floor`` a scalar or one per column). ``(N, M,
    C)`` inputs (one row per marker, markers3d) pool the ``M`` rows of each epoch.

    Normalising each innovation by its own predicted variance makes the estimate insensitive to how
    the filter's uncertainty varies over the windows; the cap trims outliers (spurious matches).
    The root in ``log r`` is bracketed as a bisection would bracket it and found by the Illinois
    method (:func:`_matched_variance`): equal to a 60-step bisection to 1e-12 relative in ``r`` in
    about a quarter of its evaluations.
    """
    C = nu.shape[-1]
    nu, hph = nu.reshape(-1, C), hph.reshape(-1, C)
    floor = np.broadcast_to(np.asarray(floor, float), (C,))
    r = np.full(C, np.nan)
    for c in range(C):
        ok = np.isfinite(nu[:, c]) & np.isfinite(hph[:, c])       # the finite entries only (most are NaN)
        if np.count_nonzero(ok) >= 10:
            r[c] = _matched_variance(nu[ok, c] ** 2, np.maximum(hph[ok, c], 0.0), float(floor[c]) ** 2, cap)
    return r


def _matched_variance(nu2, hph, f2, cap, rtol=1e-14, max_steps=200) -> float:
    """The ``r ≥ f2`` of one column (:func:`matched_variances`; ``nu2``, ``hph`` (K,) finite):
    ``f2`` when the mean at ``f2`` is at most 1, else the root of ``g(s) = mean(min(ν² / (hph +
    eˢ), cap)) − 1`` (decreasing in ``s``) in ``[log f2, log max(max ν², 4 f2)]`` by the Illinois
    method (regula falsi halving the weight of an end kept twice; a bisection step when the bracket
    does not halve in two steps) until the bracket is ``rtol`` wide (relative)."""
    buf = np.empty_like(nu2)

    def g(s):                   # the mean's sum divided by K, as np.mean computes it, in one buffer
        np.add(hph, np.exp(s), out=buf)
        np.divide(nu2, buf, out=buf)
        np.minimum(buf, cap, out=buf)
        return float(buf.sum() / len(buf)) - 1.0
    lo, hi = float(np.log(f2)), float(np.log(max(float(np.max(nu2)), 4.0 * f2)))
    g_lo = g(lo)
    if g_lo <= 0:
        return f2
    g_hi = g(hi)
    if g_hi > 0:                    # no sign change (a bisection ends at the top)
        return float(np.exp(hi))
    kept, width = 0, hi - lo
    for step in range(max_steps):
        if hi - lo <= rtol * max(1.0, abs(lo), abs(hi)):
            break
        x = (lo * g_hi - hi * g_lo) / (g_hi - g_lo)
        if step % 2 == 0:           # every second step: the bracket must have halved
            if hi - lo > 0.5 * width:
                x = 0.5 * (lo + hi)
            width = hi - lo
        if not lo < x < hi:
            x = 0.5 * (lo + hi)
        gx = g(x)
        if gx == 0:
            return float(np.exp(x))
        if gx > 0:
            lo, g_lo = x, gx
            g_hi, kept = (0.5 * g_hi if kept == 1 else g_hi), 1
        else:
            hi, g_hi = x, gx
            g_lo, kept = (0.5 * g_lo if kept == -1 else g_lo), -1
    return float(np.exp(0.5 * (lo + hi)))


def matched_noise(records, floor) -> np.ndarray | None:
    """Covariance matching of the measurement noise, per component (standard deviations).

    ``records`` is a list of ``(nu, hph, settled)``, one per estimation window. Each window gives
    its own estimate; a window whose filter lost track (more than 10 % of its normalised
    innovations beyond the trimming cap) is dropped, and the median over the rest is returned.
    Everything the filter's process model leaves unexplained (IMU scale and alignment errors,
    timing) is attributed to the measurement, which keeps the filter consistent on real data.
    """
    per_window = []
    for nu_w, hph_w, settled in records:
        nu = nu_w[settled].reshape(-1, nu_w.shape[-1])
        hph = hph_w[settled].reshape(-1, hph_w.shape[-1])
        est = matched_variances(nu, hph, floor)
        if np.isnan(est).any():
            continue
        with np.errstate(invalid="ignore", over="ignore"):
            z2 = nu**2 / (hph + est)
        if np.mean(~(z2 <= 25.0)) > 0.1:
            continue
        per_window.append(est)
    if not per_window:
        return None
    return np.sqrt(np.median(np.array(per_window), axis=0))



def busiest_windows(t, gyro, accel, obs, t_start, length, count) -> list:
    """The ``count`` most active windows ``(t0, t1)`` of ``length`` s (most IMU motion: largest
    spread of gyro and accelerometer norms), each starting at an optical pose.

    Innovations are largest while the paddle moves (IMU scale, alignment and timing errors show
    there), so estimating on the busiest windows keeps the filter consistent throughout.
    """
    ok = np.asarray(obs.pose_ok, bool) & np.isfinite(obs.p).all(1) & (obs.t >= t_start) & (obs.t <= t[-1])
    tp = obs.t[ok]
    if len(tp) == 0:
        return []
    edges = np.arange(tp[0], max(t[-1] - 0.5 * length, tp[0]) + 1e-9, length)
    # the norms only rank the windows: by einsum, 2.5× faster than np.linalg.norm (equal to 1e-15)
    gn, an = (np.sqrt(np.einsum("ij,ij->i", x, x)) for x in (gyro, accel))
    scores = []
    lo, hi = np.searchsorted(t, edges, side="left"), np.searchsorted(t, edges + length, side="left")
    for i0, i1 in zip(lo, hi):          # the samples e <= t < e + length (t increasing)
        scores.append(np.std(gn[i0:i1]) + np.std(an[i0:i1]) / 9.81 if i1 - i0 > 10 else -1.0)
    order = np.argsort(scores)[::-1][:count]
    wins = []
    for e in sorted(edges[order]):
        i = np.searchsorted(tp, e)
        if i < len(tp) and tp[i] < e + length:
            wins.append((float(tp[i]), float(min(tp[i] + length, t[-1]))))
    return wins


def estimate_measurement_noise(ekf, t, gyro, accel, obs, kind, rig, init, noise, length, count=3, iterations=2,
                               settle=2.0) -> tuple:
    """Estimate the optical measurement noise by covariance matching on the session's busiest windows.

    Each window is filtered from its own start (the first window from the session's initial state,
    the others from the optical pose there) with a copy of ``ekf`` that gates (nearly) nothing;
    the first ``settle`` s of each are not used.

    Returns
    -------
    ekf : ErrorStateKF
        ``ekf`` with the estimated noise of the ``kind`` model (unchanged when not estimated).
    info : dict
        fusion.json's ``noise_calibration``.
    """
    windows = busiest_windows(t, gyro, accel, obs, init.t, length, count)
    if not windows:
        return ekf, {"estimated": False}
    model = MODELS[kind]
    probe = replace(ekf, gate_prob=1.0 - 1e-9)    # keep (nearly) everything: outliers are trimmed instead
    frame_t = model.observation_times(obs)
    settings, est, starts, shares = {}, None, {}, {}
    for _ in range(iterations):
        records = []
        for w0, w1 in windows:
            sel = (t >= w0 - 0.5) & (t <= w1)
            if sel.sum() < 10:
                continue
            if abs(w0 - init.t) < 1e-9:
                start = init
            elif w0 in starts:                     # the window's start state does not depend on the noise
                start = starts[w0]
            else:
                start = starts[w0] = initial_state(t[sel], gyro[sel], accel[sel], obs, rig.paddle, rig.gravity,
                                                   noise["gyro_bias_sigma"], noise["accel_bias_sigma"])[0]
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):   # a window may lose track
                # innovations only (no RTS gains); the next iteration uses this one's preintegration
                fwd = probe.run(t[sel], gyro[sel], accel[sel], obs, kind, rig.paddle, rig.cameras, rig.gravity,
                                start, gains_until=0.0, share=shares.setdefault(w0, SharedPreintegration()))
            settled = (frame_t >= start.t + settle) & (frame_t <= w1)
            records.append((fwd.innov["nu"], fwd.innov["hph"], settled))
        if not records:
            break
        est = matched_noise(records, list(model.noise_floor))
        if est is None:
            break
        settings = model.noise_parameters(est)
        probe = replace(probe, **settings)
    info = {"estimated": est is not None, "windows": [list(w) for w in windows], "settle_s": settle}
    return replace(ekf, **settings), info
