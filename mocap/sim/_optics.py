"""Camera / IR blob model of the simulator (private to :mod:`mocap.sim`).

Blobs: each LED marker is projected with the camera's distortion model (:meth:`Camera.project`);
it is seen only when it is in front of the camera, inside the image, and the camera lies inside
the LED's emission cone (a marker seen edge-on or from behind vanishes). Two markers closer than
:data:`MERGE_PX` merge into one blob at their mean. Visible blobs then get Gaussian pixel noise and
random dropouts (runs of a few frames); spurious reflections are added (mostly at a few fixed
bright spots of the scene per camera, sometimes anywhere); blackout intervals remove everything.
Blob order within a frame is random (blobs are unlabelled).
"""
from __future__ import annotations

import cv2
import numpy as np
import pandas as pd

from ..base import rotations as quat
from ..io import Camera, Paddle

MERGE_PX = 2.5
"""Two markers projecting closer than this (px) are seen as one blob."""

N_REFLECTION_SPOTS = 2
"""Fixed spurious-reflection spots per camera."""

DROPOUT_RUN = 3.0
"""Mean length (frames) of a dropout: a marker is lost for a few consecutive frames at a time."""


def burst_mask(rng: np.random.Generator, n: int, rate: float, mean_run: float = DROPOUT_RUN) -> np.ndarray:
    """Boolean mask (n,) of an on/off renewal process: True ("lost") a fraction ``rate`` of the
    time, in runs of geometric length with mean ``mean_run`` (≥ 1) samples."""
    if rate <= 0 or n == 0:
        return np.zeros(n, dtype=bool)
    if rate >= 1:
        return np.ones(n, dtype=bool)
    mean_off = mean_run * (1 - rate) / rate          # mean length of the runs in between
    n_runs = int(2 * n / (mean_run + mean_off)) + 16
    lost = rng.geometric(1.0 / mean_run, n_runs)
    kept = rng.geometric(min(1.0, 1.0 / mean_off), n_runs)
    first_kept = rng.random() >= rate
    lengths = np.column_stack([kept, lost]).ravel() if first_kept else np.column_stack([lost, kept]).ravel()
    while lengths.sum() < n:                          # rare: extend the run list
        lengths = np.concatenate([lengths, lengths])
    state = np.arange(len(lengths)) % 2 == (1 if first_kept else 0)
    return np.repeat(state, lengths)[:n]


def frame_times(camera: Camera, duration: float, offset: float = 0.0) -> np.ndarray:
    """Capture times ``k / rate + offset`` (s) of a camera over ``[0, duration]``, shape (F,)."""
    n = int(np.floor((duration - offset) * camera.rate_hz + 1e-9)) + 1
    return offset + np.arange(n) / camera.rate_hz


def marker_world(state: dict, paddle: Paddle) -> tuple:
    """Marker positions and LED axes in the world frame, each shape (F, M, 3)."""
    q = state["q"][:, None, :]
    pos = state["p"][:, None, :] + quat.rotate(q, paddle.markers[None])
    axis = quat.rotate(q, paddle.led_axis[None])
    return pos, axis


def project_markers(state: dict, paddle: Paddle, camera: Camera) -> tuple:
    """Ideal marker pixels and visibility for one camera.

    Returns
    -------
    uv : ndarray, shape (F, M, 2)
        Distorted pixels (NaN behind the camera).
    visible : ndarray of bool, shape (F, M)
        In front, inside the image and inside the LED emission cone.
    """
    pos, axis = marker_world(state, paddle)
    uv = camera.project(pos)
    to_cam = camera.center - pos
    cos = np.sum(axis * to_cam, axis=-1) / np.linalg.norm(to_cam, axis=-1)
    visible = np.isfinite(uv[..., 0]) & camera.in_image(np.nan_to_num(uv, nan=-1e6)) & \
        (cos > np.cos(paddle.led_half_angle))
    return uv, visible


def _merge(uv: np.ndarray, visible: np.ndarray) -> tuple:
    """Merge markers closer than MERGE_PX (mean position); returns copies."""
    uv, visible = uv.copy(), visible.copy()
    m = uv.shape[1]
    for i in range(m):
        for j in range(i + 1, m):
            close = visible[:, i] & visible[:, j] & \
                (np.linalg.norm(uv[:, i] - uv[:, j], axis=-1) < MERGE_PX)
            uv[close, i] = 0.5 * (uv[close, i] + uv[close, j])
            visible[close, j] = False
    return uv, visible


def in_intervals(t: np.ndarray, intervals) -> np.ndarray:
    """Boolean mask of times inside any ``[t0, t1)`` interval, shape like ``t``."""
    mask = np.zeros(np.shape(t), dtype=bool)
    for t0, t1 in intervals:
        mask |= (t >= t0) & (t < t1)
    return mask


def camera_blobs(rng: np.random.Generator, camera: Camera, times: np.ndarray, uv: np.ndarray,
                 visible: np.ndarray, pixel_noise: float, dropout_rate: float, spurious_rate: float,
                 blackouts=()) -> tuple:
    """Blob rows of one camera.

    Parameters
    ----------
    times : ndarray, shape (F,)
    uv, visible : ndarray, shapes (F, M, 2) and (F, M)
        From :func:`project_markers`.
    pixel_noise : float
        Standard deviation (px) per coordinate.
    dropout_rate : float
        Fraction of the frames in which a visible marker is missed; dropouts come in runs of
        :data:`DROPOUT_RUN` frames on average, independently per marker.
    spurious_rate : float
        Mean number of spurious reflections per frame.
    blackouts : sequence of (t0, t1)
        Total optical blackouts (s).

    Returns
    -------
    frame : ndarray of int, shape (B,)
        Frame index of each blob.
    uv : ndarray, shape (B, 2)
        Blob pixels.
    """
    F, M = visible.shape
    uv, vis = _merge(uv, visible)
    if dropout_rate > 0:
        vis &= ~np.column_stack([burst_mask(rng, F, dropout_rate) for _ in range(M)]).reshape(F, M)
    uv = uv + rng.normal(0, pixel_noise, uv.shape) if pixel_noise > 0 else uv
    vis &= camera.in_image(np.nan_to_num(uv, nan=-1e6))
    f_idx, m_idx = np.nonzero(vis)
    frames, pix = [f_idx], [uv[f_idx, m_idx]]
    if spurious_rate > 0:
        spots = rng.uniform([0, 0], [camera.width - 1, camera.height - 1], (N_REFLECTION_SPOTS, 2))
        count = rng.poisson(spurious_rate, F)
        sf = np.repeat(np.arange(F), count)
        at_spot = rng.random(len(sf)) < 0.7
        spot = spots[rng.integers(0, N_REFLECTION_SPOTS, len(sf))] + rng.normal(0, 0.3, (len(sf), 2))
        anywhere = rng.uniform([0, 0], [camera.width - 1, camera.height - 1], (len(sf), 2))
        frames.append(sf)
        pix.append(np.where(at_spot[:, None], spot, anywhere))
    frame = np.concatenate(frames)
    pix = np.concatenate(pix)
    keep = ~in_intervals(times[frame], blackouts)
    return frame[keep], pix[keep]


def markers_frame(rng: np.random.Generator, cameras: list, times: list, blobs: list) -> pd.DataFrame:
    """Assemble markers.csv rows (``t, camera, u, v``) for all cameras.

    Rows are ordered by time, then camera (rig order), then a random order within the frame; a
    frame without blobs gets one row with empty ``u, v``.

    Parameters
    ----------
    cameras : list of Camera
    times : list of ndarray (F_c,)
        Frame times per camera.
    blobs : list of (frame (B_c,), uv (B_c, 2))
        :func:`camera_blobs` output per camera.
    """
    t_all, cam_all, uv_all = [], [], []
    for c, (tc, (frame, uv)) in enumerate(zip(times, blobs)):
        empty = np.setdiff1d(np.arange(len(tc)), frame)
        t_all += [tc[frame], tc[empty]]
        cam_all += [np.full(len(frame) + len(empty), c)]
        uv_all += [uv, np.full((len(empty), 2), np.nan)]
    t = np.concatenate(t_all)
    cam = np.concatenate(cam_all)
    uv = np.concatenate(uv_all)
    order = np.lexsort((rng.random(len(t)), cam, t))
    names = np.array([c.name for c in cameras], dtype=object)
    return pd.DataFrame({"t": t[order], "camera": names[cam[order]], "u": uv[order, 0], "v": uv[order, 1]})


# ---------------------------------------------------------------------------------------------
# 8-bit IR frame rendering

_PATCH = 5
"""Half-size (px) of the patch rendered around each blob sample."""
EDGE_GAIN = 0.35
"""Relative LED brightness seen at the edge of its emission cone (1 on its axis)."""
SPURIOUS_GAIN = 0.7
"""Relative brightness of a spurious reflection."""


def blob_streaks(camera: Camera, paddle: Paddle, frame_t: np.ndarray, frame_uv: list, trajectory,
                 exposure: float, n_sub: int) -> tuple:
    """Sub-exposure pixel paths and brightness of the blobs of each frame.

    A blob within 3 px of a projected truth marker moves with that marker over the exposure
    (centred on the frame time, offset so its mid-exposure position is the blob position) and
    its brightness follows the LED's emission profile (full on the LED axis, falling to
    :data:`EDGE_GAIN` at the edge of the cone); other blobs (spurious reflections) stay still
    at gain :data:`SPURIOUS_GAIN`.

    Parameters
    ----------
    frame_t : ndarray, shape (F,)
    frame_uv : list of ndarray (B_f, 2)
        Blobs of each frame (px).
    trajectory : Trajectory or None
        Truth (None: all blobs static, full brightness).
    exposure : float
        Exposure time (s).
    n_sub : int
        Samples over the exposure.

    Returns
    -------
    paths : list of ndarray (B_f, n_sub, 2)
    gains : list of ndarray (B_f,)
        Relative brightness in (0, 1].
    """
    static = [np.repeat(uv[:, None, :], n_sub, axis=1) for uv in frame_uv]
    if trajectory is None or len(paddle.markers) == 0 or len(frame_t) == 0:
        return static, [np.ones(len(uv)) for uv in frame_uv]
    offsets = (np.arange(n_sub) - (n_sub - 1) / 2) * (exposure / max(n_sub - 1, 1))
    ts = (frame_t[:, None] + offsets[None]).ravel()
    i0, i1 = np.searchsorted(trajectory.t, [ts.min(), ts.max()])
    traj = trajectory.slice(max(int(i0) - 1, 0), int(i1) + 1).interpolate(ts)
    pos, axis = marker_world({"p": traj.p, "q": traj.q}, paddle)
    uv_sub = camera.project(pos).reshape(len(frame_t), n_sub, -1, 2)      # (F, S, M, 2)
    mid_i = (n_sub - 1) // 2
    mid = uv_sub[:, mid_i]                                                 # (F, M, 2)
    pos_mid = pos.reshape(len(frame_t), n_sub, -1, 3)[:, mid_i]
    axis_mid = axis.reshape(len(frame_t), n_sub, -1, 3)[:, mid_i]
    to_cam = camera.center - pos_mid
    cos = np.sum(axis_mid * to_cam, -1) / np.linalg.norm(to_cam, axis=-1)   # (F, M)
    edge = np.cos(paddle.led_half_angle)
    led_gain = EDGE_GAIN + (1 - EDGE_GAIN) * np.sqrt(np.clip((cos - edge) / (1 - edge), 0, 1))
    paths, gains = [], []
    for f, uv in enumerate(frame_uv):
        if len(uv) == 0:
            paths.append(static[f])
            gains.append(np.ones(0))
            continue
        d = np.linalg.norm(uv[:, None, :] - mid[f][None], axis=-1)         # (B, M)
        d = np.where(np.isfinite(d), d, np.inf)
        m = np.argmin(d, axis=1)
        moving = d[np.arange(len(uv)), m] < 3.0
        path = uv_sub[f][:, m].transpose(1, 0, 2) - mid[f][m][:, None] + uv[:, None]
        paths.append(np.where(moving[:, None, None], path, static[f]))
        gains.append(np.where(moving, led_gain[f][m], SPURIOUS_GAIN))
    return paths, gains


def ambient_image(rng: np.random.Generator, camera: Camera, level: float = 8.0,
                  glow: float = 10.0) -> np.ndarray:
    """Static dark background of one camera (grey levels, float32, shape (H, W)).

    ``level`` plus a broad glow (stray IR from a window or a lamp, up to ``glow`` levels, a
    Gaussian of 80–200 px at a random place) and a slight vignetting (−20 % in the corners).
    """
    H, W = camera.height, camera.width
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    cu, cv = rng.uniform(0, W), rng.uniform(0, H)
    width = rng.uniform(80, 200)
    img = level + glow * np.exp(-((u - cu) ** 2 + (v - cv) ** 2) / (2 * width ** 2))
    r2 = ((u - W / 2) ** 2 + (v - H / 2) ** 2) / ((W / 2) ** 2 + (H / 2) ** 2)
    return (img * (1 - 0.2 * r2)).astype(np.float32)


def render_chunk(rng: np.random.Generator, camera: Camera, streaks: list, gains: list,
                 ambient: np.ndarray | float = 8.0, peak: float = 235.0, sigma: float = 1.3,
                 read_noise: float = 1.5, distractor_rate: float = 0.01) -> np.ndarray:
    """Render frames (uint8, shape (F, H, W)) from blob sub-exposure paths.

    Each blob is a Gaussian spot (``sigma`` px, peak ``peak · gain`` grey levels when static)
    smeared along its path (``streaks``, ``gains`` from :func:`blob_streaks`); the background is
    ``ambient`` (:func:`ambient_image`) plus Gaussian read noise; with probability
    ``distractor_rate`` per frame a large bright disc (a lamp or a shiny object, radius 6–14 px,
    not a marker) is added. Values saturate at 255.
    """
    F, H, W = len(streaks), camera.height, camera.width
    img = rng.standard_normal((F, H, W), dtype=np.float32)
    img *= read_noise
    img += ambient
    counts = np.array([len(s) for s in streaks])
    if counts.sum():
        pts = np.concatenate([s for s in streaks if len(s)])                 # (B, S, 2)
        n_sub = pts.shape[1]
        gain = np.repeat(np.concatenate([g for g in gains if len(g)]), n_sub)
        fidx = np.repeat(np.arange(F), counts)[:, None].repeat(n_sub, 1).ravel()
        pts = pts.reshape(-1, 2)
        ok = np.isfinite(pts).all(axis=1)
        fidx, pts, gain = fidx[ok], pts[ok], gain[ok]
        off = np.arange(-_PATCH, _PATCH + 1)
        base = np.round(pts).astype(int)
        du, dv = np.meshgrid(off, off)
        pu = base[:, 0, None] + du.ravel()[None]                              # (P, (2R+1)²)
        pv = base[:, 1, None] + dv.ravel()[None]
        w = np.exp(-((pu - pts[:, :1]) ** 2 + (pv - pts[:, 1:]) ** 2) / (2 * sigma ** 2))
        w *= peak / n_sub * gain[:, None]
        inside = (pu >= 0) & (pu < W) & (pv >= 0) & (pv < H)
        flat = (fidx[:, None] * (H * W) + pv * W + pu)[inside]
        np.add.at(img.reshape(-1), flat, w[inside].astype(np.float32))
    np.rint(img, out=img)
    frames = np.clip(img, 0, 255, out=img).astype(np.uint8)
    for f in np.nonzero(rng.random(F) < distractor_rate)[0]:
        centre = (int(rng.integers(0, W)), int(rng.integers(0, H)))
        cv2.circle(frames[f], centre, int(rng.integers(6, 15)), int(rng.integers(170, 256)), -1, cv2.LINE_AA)
    return frames
