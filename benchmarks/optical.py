"""Optical tracking benchmark (issue 3): accuracy and speed figures.

Run: ``python benchmarks/optical.py [--strokes N] [--quick]``.

Accuracy on simulated sessions (mocap.sim, 0.25 px blob noise, dropouts, spurious blobs, LED
cone): triangulated marker RMSE, optical paddle pose RMSE (per frame and after the
optical_trajectory orientation smoothing), the Cramér–Rao bound of the per-frame pose for this rig,
pose coverage of frames whose three markers are visible, wrong labellings (default rig, many spurious
blobs, a 3-camera rig). Calibration on rendered chessboards. Blob detection speed (dynamic window vs
full frame) on rendered IR frames, and triangulation + labelling + pose speed, as CPU time of this
process on one thread (the machine is shared: figures are rough).

With ``--rigs N`` (issue 14, sessions of N strokes; 90 ≈ 5 minutes at 100 Hz): an exactly
equilateral 3-LED paddle (3 cameras at 100 Hz, IMU 1 kHz, 5 % dropouts), a 4-LED paddle with one
LED hidden half of the time, and the default rig and 3 cameras with spurious blobs, each with the
labeller of before (``OpticalTracker(link_runs=False)``) and the new one side by side in one run.
"""
from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

from mocap.base import rotations as quat  # noqa: E402
from mocap.optical import BlobTracker  # noqa: E402
from mocap.optical import calibrate_rig  # noqa: E402
from mocap.optical import Chessboard, render_calibration_set  # noqa: E402
from mocap.optical import OpticalTracker, blob_table, optical_trajectory  # noqa: E402
from mocap.io import Camera, load_rig, look_at  # noqa: E402
from mocap.sim import hide_marker, make_rig, project_markers, render_frames, simulate_session  # noqa: E402
from mocap.optical import optical_observations  # noqa: E402
from mocap.base import Trajectory  # noqa: E402


def three_camera_rig():
    """The default rig plus a third camera on the player's left, looking at the hitting area."""
    rig = load_rig()
    c = rig.cameras[0]
    R, t = look_at([-0.2, 1.6, 1.3], [-0.3, 0.15, 0.25])
    rig.cameras.append(Camera("ir2", c.K.copy(), np.array([-0.075, 0.013, 0.0002, 0.0001, 0.0]), R, t, 640, 480, 60.0))
    return rig


def visible_markers(rig, p, q):
    """Truth visibility (F, C, M): in front, in the image, inside the LED cone."""
    X = quat.rotate(q[:, None], rig.paddle.markers) + p[:, None]
    axis = quat.rotate(q[:, None], rig.paddle.led_axis)
    out = []
    for cam in rig.cameras:
        uv = cam.project(X)
        to = cam.center - X
        cos = np.sum(axis * to, -1) / np.linalg.norm(to, axis=-1)
        out.append(np.isfinite(uv[..., 0]) & cam.in_image(np.nan_to_num(uv, nan=-1e6)) & (cos > np.cos(rig.paddle.led_half_angle)))
    return np.stack(out, 1)


def triangulation_bound(cameras, X, seen, sigma=0.25):
    """Cramér–Rao bound (m, RMS over points) of triangulating points X (N,3) seen by cameras seen (N,C)."""
    H = np.zeros((len(X), 3, 3))
    for c, cam in enumerate(cameras):
        Xc = X @ cam.R.T + cam.t
        z = Xc[:, 2]
        f = 0.5 * (cam.K[0, 0] + cam.K[1, 1])
        dP = np.zeros((len(X), 2, 3))
        dP[:, 0, 0] = dP[:, 1, 1] = f / z
        dP[:, 0, 2] = -f * Xc[:, 0] / z ** 2
        dP[:, 1, 2] = -f * Xc[:, 1] / z ** 2
        J = dP @ cam.R
        H += np.where(seen[:, c, None, None], np.swapaxes(J, 1, 2) @ J, 0.0)
    ok = seen.sum(1) >= 2
    cov = sigma ** 2 * np.linalg.inv(H[ok])
    return float(np.sqrt(np.mean(np.trace(cov, axis1=1, axis2=2))))


def evaluate(rec, label, tracker=None):
    truth = Trajectory.from_frame(rec.truth)
    t, uv, _ = blob_table(rec)
    tracker = tracker or OpticalTracker()
    times = []
    for _ in range(3):
        c0 = time.process_time()
        obs = tracker.track(rec.rig, t, uv)
        times.append(time.process_time() - c0)
    tr = truth.interpolate(t)
    model = rec.rig.paddle.markers
    X = quat.rotate(tr.q[:, None], model) + tr.p[:, None]
    e = np.linalg.norm(obs.markers3d - X, axis=-1)
    ok = obs.pose_ok
    pe = np.linalg.norm(obs.p[ok] - tr.p[ok], axis=1)
    ae = np.rad2deg(quat.angle_between(obs.q[ok], tr.q[ok]))
    # rigid-body-constrained markers (from the pose)
    Xp = quat.rotate(obs.q[ok][:, None], model) + obs.p[ok][:, None]
    ce = np.linalg.norm(Xp - X[ok], axis=-1)
    vis = visible_markers(rec.rig, tr.p, tr.q)
    all3 = ((vis.sum(1) >= 2).all(1))
    traj = optical_trajectory(obs)
    tt = truth.interpolate(traj.t)
    tpe = np.linalg.norm(traj.p - tt.p, axis=1)
    tae = np.rad2deg(quat.angle_between(traj.q, tt.q))
    cov = OpticalTracker(pixel_sigma=0.25).track(rec.rig, t, uv).pose_cov[ok] if label == "default" else None
    wrong = int((e > 0.02).sum())
    puv = np.stack([cam.project(X) for cam in rec.rig.cameras], 1)       # (F,C,M,2) truth pixels
    perr = np.linalg.norm(obs.pix_uv - puv[obs.pix_frame, obs.pix_camera, obs.pix_marker], axis=1)
    wrong_pix = int((perr > 5).sum())
    print(f"\n[{label}] {len(t)} frames, {len(rec.rig.cameras)} cameras, "
          f"spurious rate {rec.session['simulation']['spurious_rate']}")
    print(f"  triangulated marker RMSE        {np.sqrt(np.nanmean(e ** 2)) * 1e3:6.2f} mm   (target <= 1.5; "
          f"rigid-body-constrained markers from the pose: {np.sqrt(np.mean(ce ** 2)) * 1e3:.2f} mm)")
    print(f"  paddle position RMSE per frame  {np.sqrt(np.mean(pe ** 2)) * 1e3:6.2f} mm   (target <= 1.5)")
    print(f"  paddle orientation RMSE/frame   {np.sqrt(np.mean(ae ** 2)):6.2f} deg  (target <= 0.7)")
    print(f"  optical_trajectory: position    {np.sqrt(np.mean(tpe ** 2)) * 1e3:6.2f} mm, orientation "
          f"{np.sqrt(np.mean(tae ** 2)):.2f} deg (7-frame cubic orientation smoothing)")
    if cov is not None:
        lab = np.isfinite(obs.markers3d).all(-1)
        crb_m = triangulation_bound(rec.rig.cameras, X[lab], vis.transpose(0, 2, 1)[lab])
        print(f"  Cramér–Rao bound, triangulated  {crb_m * 1e3:6.2f} mm (0.25 px, cameras that see each marker)")
        crb_p = np.sqrt(np.mean(np.trace(cov[:, :3, :3], axis1=1, axis2=2))) * 1e3
        crb_r = np.rad2deg(np.sqrt(np.mean(np.trace(cov[:, 3:, 3:], axis1=1, axis2=2))))
        print(f"  Cramér–Rao bound per frame      {crb_p:6.2f} mm, {crb_r:.2f} deg (0.25 px, this rig)")
    print(f"  frames with 3 markers visible in >= 2 cameras: {all3.sum()}, with a pose: "
          f"{(ok & all3).sum() / max(all3.sum(), 1) * 100:.2f} %   (target >= 99 %)")
    print(f"  wrong labellings (> 2 cm off)   {wrong} of {int(np.isfinite(e).sum())} labelled markers   (target 0)")
    print(f"  wrong pixel labels (> 5 px off) {wrong_pix} of {len(perr)} pixel observations for fusion "
          f"({np.isin(obs.pix_frame, np.flatnonzero(~ok)).sum()} of them in frames without a pose)")
    print(f"  triangulation+labelling+pose    {len(t) / min(times):8.0f} frames/s CPU   (target >= 20000)")
    return {"wrong": wrong + wrong_pix, "rate": len(t) / min(times)}


def _frame_errors(rec, obs):
    tr = Trajectory.from_frame(rec.truth).interpolate(obs.t)
    ok = obs.pose_ok
    return (np.rad2deg(quat.angle_between(obs.q[ok], tr.q[ok])),
            np.linalg.norm(obs.p[ok] - tr.p[ok], axis=1) * 1e3)


def _partial_errors(obs, ae):
    """Count and largest orientation error (deg) of the posed frames with fewer than 3 triangulated markers."""
    part = (np.isfinite(obs.markers3d).all(-1).sum(1) < 3)[obs.pose_ok]
    return f"{part.sum()} posed, max {ae[part].max() if part.any() else float('nan'):.2f} deg"


def _weak_kept(rec, obs, weak=np.deg2rad(1.0)):
    """The posed frames with fewer than 3 triangulated markers whose rotation sigma exceeds ``weak``: count,
    largest error and sigma (deg), and the mean chi2 of their orientation errors against their own covariance."""
    tr = Trajectory.from_frame(rec.truth).interpolate(obs.t)
    sd = np.sqrt(np.trace(obs.pose_cov[:, 3:, 3:], axis1=1, axis2=2))
    w = np.flatnonzero(obs.pose_ok & (np.isfinite(obs.markers3d).all(-1).sum(1) < 3) & (sd > weak))
    if not len(w):
        return "no weak pose kept"
    dq = quat.multiply(obs.q[w], quat.conjugate(tr.q[w]))
    e = quat.log(dq * np.where(dq[:, :1] < 0, -1.0, 1.0))                          # world-frame error, rad
    chi2 = np.einsum("ni,nij,nj->n", e, np.linalg.inv(obs.pose_cov[w][:, 3:, 3:]), e)
    return (f"{len(w)} weak poses kept (rotation sigma > {np.rad2deg(weak):.0f} deg, at most "
            f"{np.rad2deg(sd[w].max()):.2f}), largest error {np.rad2deg(np.linalg.norm(e, axis=1)).max():.2f} deg, "
            f"mean chi2 against their covariance {chi2.mean():.2f} (3 expected)")


def _seen_in_blobs(rec, tr):
    """(F, C, M): a blob lies within 2 px of the marker's true projection (the marker was seen, after dropouts)."""
    t, uv, _ = blob_table(rec)
    X = quat.rotate(tr.q[:, None], rec.rig.paddle.markers) + tr.p[:, None]
    puv = np.stack([c.project(X) for c in rec.rig.cameras], 1)                         # (F,C,M,2)
    d = np.linalg.norm(uv[:, :, None] - puv[:, :, :, None], axis=-1)                  # (F,C,M,B)
    return np.nan_to_num(d, nan=np.inf).min(-1) < 2.0


def _timed_track(tracker, rig, t, uv, **kw):
    best, obs = np.inf, None
    for _ in range(2):
        c0 = time.process_time()
        obs = tracker.track(rig, t, uv, **kw)
        best = min(best, time.process_time() - c0)
    return obs, len(t) / best


def rigs(n):
    print(f"\n[rigs, issue 14] sessions of {n} strokes; old = OpticalTracker(link_runs=False), the labeller before")
    rig = make_rig("equilateral", n_cameras=3, camera_rate_hz=100, imu_rate_hz=1000)
    rec = simulate_session(rig, n_strokes=n, seed=14, dropout_rate=0.05)
    obs = optical_observations(rec)
    ae, pe = _frame_errors(rec, obs)
    t, uv, _ = blob_table(rec)
    old = OpticalTracker(link_runs=False).track(rec.rig, t, uv)
    ae_old, _ = _frame_errors(rec, old)
    traj = optical_trajectory(obs)
    tt = Trajectory.from_frame(rec.truth).interpolate(traj.t)
    print(f"  equilateral, 3 cameras 100 Hz, 5 % dropouts ({len(t)} frames, {len(t) / 6000:.1f} min):")
    print(f"    new: {obs.pose_ok.sum()} frames posed, {obs.info['ambiguous_frames']} ambiguous (no pose); frames > 5 deg "
          f"{(ae > 5).sum()} (target 0) -> {'OK' if (ae > 5).sum() == 0 else 'MISSED'}; per frame RMSE "
          f"{np.sqrt(np.mean(pe ** 2)):.2f} mm, {np.sqrt(np.mean(ae ** 2)):.2f} deg (max {ae.max():.2f}); "
          f"optical_trajectory {np.sqrt(np.mean(np.sum((traj.p - tt.p) ** 2, 1))) * 1e3:.2f} mm, "
          f"{np.sqrt(np.mean(np.rad2deg(quat.angle_between(traj.q, tt.q)) ** 2)):.2f} deg (targets 1.0 mm, 0.7 deg); "
          f"{_weak_kept(rec, obs)}")
    print(f"    old: {old.pose_ok.sum()} frames posed; frames > 5 deg {(ae_old > 5).sum()}, median error {np.median(ae_old):.1f} deg")
    rig = make_rig("kite", n_cameras=3, camera_rate_hz=100, imu_rate_hz=1000)
    rec = hide_marker(simulate_session(rig, n_strokes=n, seed=16, dropout_rate=0.01),
                      2, lambda tt: (tt // 0.5) % 2 == 0)
    obs = optical_observations(rec)
    ae, _ = _frame_errors(rec, obs)
    tr = Trajectory.from_frame(rec.truth).interpolate(obs.t)
    vis = np.stack([project_markers({"p": tr.p, "q": tr.q}, rig.paddle, c)[1] for c in rig.cameras], 1)
    vis[(obs.t // 0.5) % 2 == 0, :, 2] = False
    seen3 = (vis.sum(1) >= 2).sum(1) >= 3
    blobs3 = (_seen_in_blobs(rec, tr) & vis).sum(1) >= 2
    blobs3 = blobs3.sum(1) >= 3
    print(f"  4-LED paddle, LED 2 hidden half of the time: {blobs3.sum()} frames with 3 LEDs whose blobs 2 cameras "
          f"saw, {(blobs3 & ~obs.pose_ok).sum()} of them without a pose (target 0); {seen3.sum()} frames with 3 LEDs "
          f"in view of 2 cameras before dropouts, {(seen3 & ~obs.pose_ok).sum()} of them without a pose (target 0; "
          f"frames where a dropout left 2 LEDs triangulated and the third in one camera: posed from all pixels and "
          f"the neighbours' orientation prior, kept with their covariance when that prior, or continuity from a "
          f"trusted neighbour, rules out every other labelling, else counted ambiguous: "
          f"{obs.info['ambiguous_frames']}; {_weak_kept(rec, obs)}); "
          f"{obs.pose_ok.sum()} frames posed, "
          f"frames > 5 deg {(ae > 5).sum()}, RMSE {np.sqrt(np.mean(ae ** 2)):.2f} deg, of the frames with fewer than "
          f"3 triangulated LEDs {_partial_errors(obs, ae)}")
    for label, rec in (("default rig", simulate_session(n_strokes=n, seed=0)),
                       ("3 cameras, spurious blobs 1.0/frame",
                        simulate_session(rig=three_camera_rig(), n_strokes=max(5, n // 3), seed=3, spurious_rate=1.0))):
        t, uv, _ = blob_table(rec)
        new, r_new = _timed_track(OpticalTracker(), rec.rig, t, uv)
        old, r_old = _timed_track(OpticalTracker(link_runs=False), rec.rig, t, uv)
        same = all(np.array_equal(getattr(new, k), getattr(old, k), equal_nan=True)
                   for k in ("pose_ok", "p", "q", "markers3d", "pix_uv"))
        ae, _ = _frame_errors(rec, new)
        print(f"  {label}: {len(t)} frames; new {r_new:.0f} frames/s, old {r_old:.0f} frames/s CPU "
              f"(ratio {r_new / r_old:.2f}); outputs identical to old: {same}; frames > 5 deg {(ae > 5).sum()}")


def blob_speed(n_frames=120):
    rec = simulate_session(n_strokes=2, seed=7)
    cam = rec.rig.cameras[0].name
    with tempfile.TemporaryDirectory() as d:
        t0 = float(rec.strokes["t_start"].iloc[0])
        info = render_frames(rec, d, cameras=[cam], t_range=(t0, t0 + n_frames / 60.0))
        times = info[cam]
        import cv2 as _cv2
        frames = [_cv2.imread(str(Path(d) / "frames" / cam / f"{int(i):06d}.png"), _cv2.IMREAD_GRAYSCALE)
                  for i in times["index"]]
    res = {}
    for dynamic in (True, False):
        tr = BlobTracker(dynamic=dynamic)
        best = np.inf
        for _ in range(3):
            tr.reset()
            c0 = time.process_time()
            for f in frames:
                tr.detect(f)
            best = min(best, time.process_time() - c0)
        res[dynamic] = (len(frames) / best, tr.full_frames_)
    print(f"\n[blob detection] {len(frames)} rendered 640x480 frames of camera {cam}")
    print(f"  dynamic window  {res[True][0]:8.0f} frames/s CPU ({res[True][1]} full-frame searches)   (target >= 1000)")
    print(f"  full frame      {res[False][0]:8.0f} frames/s CPU   ratio {res[True][0] / res[False][0]:.1f}x")


def calibration(n_views=8, n_single=8):
    rig = load_rig()
    board = Chessboard(9, 6, 0.05)
    origin = (0.05, 0.25, 0.0)
    with tempfile.TemporaryDirectory() as d:
        render_calibration_set(rig, board, d, n_views=n_views, n_single=n_single, table_origin=origin)
        cal, rep = calibrate_rig(d, board, board_origin=origin)
    print(f"\n[calibration] rendered chessboards 9x6 x 0.05 m: {n_views} shared + {n_single} close views per camera")
    for c0, c1 in zip(rig.cameras, cal.cameras):
        r = rep["cameras"][c1.name]
        ferr = max(abs(c1.K[0, 0] / c0.K[0, 0] - 1), abs(c1.K[1, 1] / c0.K[1, 1] - 1)) * 100
        rot = np.rad2deg(np.arccos(np.clip((np.trace(c1.R @ c0.R.T) - 1) / 2, -1, 1)))
        print(f"  {c1.name}: focal error {ferr:.3f} % (target <= 0.5), reprojection RMS {r['rms_px']:.3f} px "
              f"(target < 0.3), centre error {np.linalg.norm(c1.center - c0.center) * 1e3:.1f} mm, "
              f"rotation error {rot:.3f} deg")
    for pair, r in rep["pairs"].items():
        print(f"  stereo {pair}: RMS {r['rms_px']:.3f} px")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--strokes", type=int, default=50, help="strokes of the default session (default 50)")
    ap.add_argument("--quick", action="store_true", help="smaller sessions (10 strokes)")
    ap.add_argument("--no-images", action="store_true", help="skip blob detection and calibration")
    ap.add_argument("--rigs", type=int, default=0, metavar="N", help="also the issue-14 rigs (N strokes; 90 ≈ 5 min)")
    ap.add_argument("--rigs-only", action="store_true", help="only the rigs section")
    a = ap.parse_args()
    n = 10 if a.quick else a.strokes
    print("optical benchmark (CPU time, one thread; shared machine: speed figures are rough)")
    if a.rigs_only:
        rigs(a.rigs or 90)
        return
    evaluate(simulate_session(n_strokes=n, seed=0), "default")
    evaluate(simulate_session(n_strokes=max(5, n // 3), seed=1, spurious_rate=1.0), "spurious blobs, 1.0 per camera frame")
    evaluate(simulate_session(rig=three_camera_rig(), n_strokes=max(5, n // 3), seed=2), "3 cameras")
    evaluate(simulate_session(rig=three_camera_rig(), n_strokes=max(5, n // 3), seed=3, spurious_rate=1.0),
             "3 cameras, spurious blobs 1.0 per camera frame")
    evaluate(simulate_session(n_strokes=max(5, n // 3), seed=4, level="vigorous"), "vigorous strokes")
    if a.rigs:
        rigs(a.rigs)
    if not a.no_images:
        blob_speed()
        calibration()


if __name__ == "__main__":
    main()
