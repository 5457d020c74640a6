"""Per-camera camera–IMU clock offsets: cameras that stamp their frames on clocks of their own.

The IMU time offset (:func:`~mocap.fusion._time_offset.estimate_time_offset`) compares the gyro
with the rotations of the multi-camera poses: it finds the offset of the optical clock as a whole
(the mean of the cameras' clocks, frame times being the mean of their stamps). Each camera's own
offset against the others shows in its pixels: where the paddle moves, a camera whose stamps are
``δ`` late sees every marker where the trajectory of the *other* cameras (poses refined on their
pixels alone) puts it ``δ`` earlier, ``r = −v δ`` for the pixel velocity ``v``. ``δ_c`` is that
least-squares fit over the camera's pixel observations (blocks jackknifed for its uncertainty), and
the camera–IMU offset is the common offset plus ``δ_c (C − 1) / C`` (``δ_c`` is against the mean of
the other ``C − 1`` cameras). ``spread_s`` is the largest difference between cameras whose relative
offset is identified and ``differ`` says whether it exceeds ``significance`` times its standard
deviation; then :func:`with_camera_clocks` moves each camera's stamps onto the common clock and
tracks the paddle again on it (before the IMU clock search), and the fusion updates with each
camera's pixels at its corrected time.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..base import rotations as quat
from ..optical import optical_observations, refine_pose_reprojection, undistort
from ._robust import jackknife_covariance


def _pixels(obs, rig):
    """Undistorted pixel observations (F, C, M, 2) (NaN where none) and their mask (F, C, M)."""
    F, C, M = len(obs.t), len(rig.cameras), len(rig.paddle.markers)
    xy = np.full((F, C, M, 2), np.nan)
    for c, cam in enumerate(rig.cameras):
        sel = obs.pix_camera == c
        xy[obs.pix_frame[sel], c, obs.pix_marker[sel]] = undistort(cam, obs.pix_uv[sel])
    return xy, np.isfinite(xy).all(-1)


def relative_offset(obs, rig, c: int, xy, mask, min_speed_px: float = 100.0, gate_px: float = 3.0,
                    blocks: int = 10) -> dict:
    """Camera ``c``'s clock offset (s) against the other cameras' mean, from its pixels.

    Parameters
    ----------
    obs : OpticalObservations
        From markers.csv (``camera_t``, pixel observations, poses).
    rig : Rig
    c : int
        Camera index.
    xy, mask : ndarray
        :func:`_pixels`.
    min_speed_px : float
        Observations whose predicted pixel moves slower (px/s) carry no timing and are left out.
    gate_px : float
        Residual (px) beyond which an observation is an outlier.
    blocks : int
        Jackknife blocks.

    Returns
    -------
    dict
        ``offset_s`` (camera ``c``'s stamp of an instant minus the others'), ``sigma_s``, ``n`` observations.
    """
    F, C, M = mask.shape
    cams, model = rig.cameras, rig.paddle.markers
    others = mask.copy()
    others[:, c] = False
    use = np.asarray(obs.pose_ok, bool) & (others.sum((1, 2)) >= 6)
    R0 = np.where(use[:, None, None], quat.to_matrix(np.where(use[:, None], obs.q, quat.IDENTITY)), np.nan)
    R, p, _, _ = refine_pose_reprojection(R0, np.where(use[:, None], obs.p, np.nan), model, cams, xy, others)
    ct = obs.camera_t if obs.camera_t is not None else np.repeat(np.asarray(obs.t)[:, None], C, 1)
    seen = others.any(2)
    tau = np.sum(np.where(seen, ct, 0.0), 1) / np.maximum(seen.sum(1), 1)          # (F,) the others' time
    X = model @ np.swapaxes(R, 1, 2) + p[:, None]                                  # (F,M,3)
    uv = cams[c].project(X.reshape(-1, 3)).reshape(F, M, 2)
    f = np.arange(1, F - 1)
    ok = use[f - 1] & use[f] & use[f + 1] & (ct[f + 1, c] - ct[f - 1, c] < 3.0 / rig.optical_rate_hz)
    v = (uv[f + 1] - uv[f - 1]) / (tau[f + 1] - tau[f - 1])[:, None, None]          # (n,M,2) px/s
    obs_uv = np.full((F, M, 2), np.nan)
    sel = obs.pix_camera == c
    obs_uv[obs.pix_frame[sel], obs.pix_marker[sel]] = obs.pix_uv[sel]
    r = obs_uv[f] - uv[f] - v * (ct[f, c] - tau[f])[:, None, None]                  # = −v δ + noise
    good = ok[:, None] & mask[f, c] & (np.linalg.norm(v, axis=-1) > min_speed_px) & np.isfinite(r).all(-1)
    rows = np.flatnonzero(good.any(1))
    v, r, good = v[rows], r[rows], good[rows]

    def fit(keep):
        vk, rk, gk = v[keep], r[keep], good[keep]
        d = 0.0
        for _ in range(3):
            e = np.linalg.norm(rk + vk * d, axis=-1)
            w = gk & (e < gate_px)
            d = -np.sum(np.where(w[..., None], vk * rk, 0.0)) / max(np.sum(np.where(w[..., None], vk * vk, 0.0)), 1e-12)
        return np.array([d])

    if len(rows) < 5 * blocks:
        return {"offset_s": 0.0, "sigma_s": None, "n": int(good.sum())}
    d = float(fit(np.arange(len(rows)))[0])
    sd = float(np.sqrt(jackknife_covariance(lambda keep: fit(np.flatnonzero(keep)), len(rows), blocks)[0, 0]))
    return {"offset_s": d, "sigma_s": sd, "n": int(good.sum())}


def camera_clock_offsets(obs, rig, significance: float = 3.0) -> dict:
    """Each camera's clock offset against the mean of the cameras (see the module docstring).

    Parameters
    ----------
    obs : OpticalObservations
        From markers.csv (pixel observations, ``camera_t``), three or more cameras.
    rig : Rig
    significance : float
        Cameras *differ* when the spread exceeds this many standard deviations.

    Returns
    -------
    dict
        ``cameras``: name → ``relative_s`` / ``relative_sigma_s`` (the camera's stamp of an instant
        minus the cameras' mean), ``relative_identified``, ``observations``; ``spread_s``,
        ``spread_sigma_s`` and ``differ`` over the cameras whose offset is identified.
    """
    xy, mask = _pixels(obs, rig)
    C = len(rig.cameras)
    k = (C - 1) / C
    cams = {}
    for c, cam in enumerate(rig.cameras):
        rel = relative_offset(obs, rig, c, xy, mask)
        cams[cam.name] = {"relative_s": k * rel["offset_s"],
                          "relative_sigma_s": None if rel["sigma_s"] is None else k * rel["sigma_s"],
                          "relative_identified": rel["sigma_s"] is not None, "observations": rel["n"]}
    res = {"cameras": cams, "spread_s": None, "spread_sigma_s": None, "differ": False}
    ids = [v for v in cams.values() if v["relative_identified"]]
    if len(ids) >= 2:
        o = np.array([v["relative_s"] for v in ids])
        s = np.array([v["relative_sigma_s"] for v in ids])
        i, j = int(np.argmax(o)), int(np.argmin(o))
        spread, sd = float(o[i] - o[j]), float(np.hypot(s[i], s[j]))
        res.update({"spread_s": spread, "spread_sigma_s": sd, "differ": bool(spread > significance * sd)})
    return res


def with_camera_clocks(rec, obs, clocks: dict) -> tuple:
    """The recording with every identified camera's stamps moved onto the cameras' common clock
    (``t − relative_s`` on its markers.csv rows) and its observations tracked again from it, when
    the cameras differ (:func:`camera_clock_offsets`); else ``(rec, obs)``.

    Tracking again matters: on the stamps as recorded, the clocks' differences look like staggered
    triggers, so the tracker drops the poses, labels and pixels of every moving frame (the cameras
    seem to have captured it at different instants) and the IMU clock search that follows would see
    only the slow frames. On the common clock the cameras of a frame share one instant again. The
    recording itself (files, the ``rec`` object) is not changed: a copy of the markers table is.

    Returns
    -------
    rec : Recording
        A copy with re-stamped markers.csv rows (re-sorted by time), or ``rec``.
    obs : OpticalObservations
        :func:`mocap.optical.optical_observations` of that copy (``info['camera_clocks_applied_s']``:
        the shift of each camera, s), or ``obs``.
    """
    if not clocks["differ"] or rec.markers is None or obs.camera_t is None:
        return rec, obs
    shift = {name: (v["relative_s"] if v["relative_identified"] else 0.0) for name, v in clocks["cameras"].items()}
    df = rec.markers.copy()
    df["t"] = df["t"].to_numpy(dtype=float) - df["camera"].map(lambda n: shift.get(n, 0.0)).to_numpy(dtype=float)
    df = df.sort_values("t", kind="stable").reset_index(drop=True)
    rec = replace(rec, streams=dict(rec.streams, markers=df))
    obs = optical_observations(rec)
    obs.info["camera_clocks_applied_s"] = shift
    return rec, obs


def camera_imu_offsets(clocks: dict, common: dict) -> dict:
    """Each camera's clock offset against the IMU: the optical clock's offset ``common`` (fusion.json
    ``imu_time_offset``: the applied offset, refined; or, when none was applied, the fine estimate
    ``refinement.correction_s``) plus the camera's offset against the others ``clocks``
    (:func:`camera_clock_offsets`).

    Returns
    -------
    dict
        ``clocks`` with ``common_offset_s`` / ``common_sigma_s``, ``trajectory_clock`` (``imu`` when
        the cameras differ: :func:`onto_imu_clock`; else ``cameras``) and, per camera, ``offset_s`` (that
        camera stamps an instant at IMU stamp + offset), ``offset_sigma_s`` and ``identified``.
    """
    fine = common.get("refinement") or {}
    if common.get("applied") or fine.get("sigma_s") is None:
        d0, s0 = float(common["offset_s"]), fine.get("sigma_s") or common.get("offset_sigma_s")
    else:                           # not applied: the fine estimate (from zero), not the coarse search's
        d0, s0 = float(fine["correction_s"]), fine["sigma_s"]
    out = dict(clocks, common_offset_s=d0, common_sigma_s=s0, cameras={},
               trajectory_clock="imu" if clocks["differ"] else "cameras")          # see onto_imu_clock
    for name, v in clocks["cameras"].items():
        ident = bool(common["identified"] and s0 is not None and v["relative_identified"])
        out["cameras"][name] = dict(v, offset_s=d0 + v["relative_s"], identified=ident,
                                    offset_sigma_s=float(np.hypot(s0, v["relative_sigma_s"])) if ident else None)
    return out


def onto_imu_clock(obs, t_stamp: np.ndarray, t_imu: np.ndarray):
    """Observations whose times (``t``, ``camera_t``) are moved from the cameras' common clock onto
    the IMU's, for IMU stamps ``t_stamp`` (N,) that read ``t_imu`` (N,) on the common clock (s; the
    applied IMU time offset and drift).

    Cameras on clocks of their own have no one camera clock to put the result on: their mean is a
    convention, so the trajectory stays on the IMU's clock, whose offset against each camera
    ``camera_imu_time_offsets`` reports. Returns ``obs`` when the two clocks agree.
    """
    t_stamp, t_imu = np.asarray(t_stamp, float), np.asarray(t_imu, float)
    shift = t_imu - t_stamp                                   # optical-clock reading minus IMU stamp
    if not np.any(shift):
        return obs

    def back(x):
        return x - np.interp(x, t_imu, shift)                 # the ends keep their shift

    ct = None if obs.camera_t is None else back(np.asarray(obs.camera_t, float))
    return replace(obs, t=back(np.asarray(obs.t, float)), camera_t=ct)
