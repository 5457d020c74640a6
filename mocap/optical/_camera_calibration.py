"""Camera calibration from chessboard images: intrinsics, extrinsics between cameras, world frame.

Image folder layout (what ``strokelab calibrate --images DIR`` reads)::

    DIR/<camera>/<view>.png    chessboard views; one sub-folder per camera (its name = camera name);
                               files with the same name in two camera folders were taken at the
                               same instant (used for the extrinsics between the cameras)
    DIR/<camera>/table.png     the same board lying face up on the table, seen by every camera:
                               it defines the world (table) frame

Steps: corners by ``cv2.findChessboardCornersSB`` (classic ``findChessboardCorners`` +
``cornerSubPix`` as fall-back; a 2× upscaled retry for small boards); intrinsics per camera with
``cv2.calibrateCamera`` (model ``[k1, k2, p1, p2, k3]``, ``k3`` fixed at 0 unless asked); each other
camera relative to the first with ``cv2.stereoCalibrate`` (intrinsics fixed); the first camera's pose
in the table frame with ``cv2.solvePnP`` on ``table.png``.

Table convention (see :func:`mocap.optical.board_on_table`): the board lies face up with its x
axis (the ``COLS`` direction) along the table's x axis (towards the opponent) and its first inner
corner at ``board_origin`` (table frame, m). A chessboard's corner order has a 180° ambiguity; it is
resolved by requiring the cameras to be on the player's side of the board (camera centre at smaller
table x than the board), as in Lai & Tsay's rig ("Stroke motion learning for a humanoid robotic
ping-pong player using a novel motion capture system").
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from ..base import write_text
from ._chessboard import Chessboard, board_on_table
from ..base import InputError
from ..io import DEFAULT_RIG, Camera, Rig, load_rig

TABLE_VIEW = "table.png"
MIN_VIEWS = 3
_SUBPIX = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4)


def find_corners(image: np.ndarray, board: Chessboard) -> np.ndarray | None:
    """Inner corners of ``board`` in an 8-bit grayscale image, shape (cols·rows, 2) px, or None."""
    size = (board.cols, board.rows)
    for scale in (1, 2):
        im = image if scale == 1 else cv2.resize(image, None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC)
        shift = 0.0 if scale == 1 else 0.25           # pixel-centre convention of the 2× resize
        ok, c = cv2.findChessboardCornersSB(im, size, flags=cv2.CALIB_CB_ACCURACY)
        if not ok:
            ok, c = cv2.findChessboardCorners(im, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE)
            if ok:
                c = cv2.cornerSubPix(im, c, (5, 5), (-1, -1), _SUBPIX)
        if ok:
            return c.reshape(-1, 2).astype(np.float64) / scale - shift
    return None


def _read_gray(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputError("not a readable image", file=path)
    return img


def scan_folder(images: str | Path, board: Chessboard, progress=None) -> dict:
    """Detect corners in every image of the calibration folder.

    Returns
    -------
    dict camera → {"size": (w, h), "views": {name: corners (N,2)}, "table": corners or None,
    "failed": [names]}
    """
    images = Path(images)
    if not images.is_dir():
        raise InputError("calibration image folder not found", file=images)
    cams = sorted(p for p in images.iterdir() if p.is_dir() and not p.name.startswith("."))
    if len(cams) < 1:
        raise InputError("no camera sub-folders (expected DIR/<camera>/*.png)", file=images)
    files = {c.name: sorted(c.glob("*.png")) for c in cams}
    total = sum(len(v) for v in files.values())
    done = 0
    out = {}
    for cam in cams:
        entry = {"size": None, "views": {}, "table": None, "failed": []}
        for f in files[cam.name]:
            img = _read_gray(f)
            size = (img.shape[1], img.shape[0])
            if entry["size"] is None:
                entry["size"] = size
            elif entry["size"] != size:
                raise InputError(f"image size {size[0]}x{size[1]} differs from the camera's other images "
                                 f"({entry['size'][0]}x{entry['size'][1]})", file=f)
            c = find_corners(img, board)
            if f.name == TABLE_VIEW:
                entry["table"] = c
            elif c is None:
                entry["failed"].append(f.name)
            else:
                entry["views"][f.name] = c
            done += 1
            if progress is not None:
                progress(done, total)
        out[cam.name] = entry
    return out


def _calibrate_intrinsics(obj, entry, flags, max_view_rms=1.0, factor=4.0):
    """cv2.calibrateCamera, then drop views whose RMS exceeds ``max(max_view_rms, factor × median)``
    (a misdetected board) and calibrate again. Returns ``(K, dist, rms, rejected names)``."""
    names = list(entry["views"])
    rejected = []
    for _ in range(3):
        use = [n for n in names if n not in rejected]
        pts = [entry["views"][n].astype(np.float32) for n in use]
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera([obj] * len(pts), pts, entry["size"], None, None, flags=flags)
        per = np.array([np.sqrt(np.mean(np.sum((cv2.projectPoints(obj, r, t, K, dist)[0].reshape(-1, 2) - p) ** 2, 1)))
                        for p, r, t in zip(pts, rvecs, tvecs)])
        limit = max(max_view_rms, factor * float(np.median(per)))
        bad = [n for n, e in zip(use, per) if e > limit]
        if not bad or len(use) - len(bad) < MIN_VIEWS:
            break
        rejected += bad
    return K, dist, rms, rejected


def _check_views(name, entry, folder):
    n = len(entry["views"])
    if n < MIN_VIEWS:
        raise InputError(f"camera {name!r}: only {n} usable chessboard view(s), need at least {MIN_VIEWS}",
                         file=Path(folder) / name)
    if entry["table"] is None:
        raise InputError(f"camera {name!r}: no usable {TABLE_VIEW} (the board lying on the table defines the world frame)",
                         file=Path(folder) / name / TABLE_VIEW)


def _table_extrinsics(obj, corners, K, dist, board, origin):
    """World → camera (R, t) from the table view, resolving the 180° corner-order ambiguity."""
    Rwb, twb = board_on_table(board, origin)
    best = None
    for c in (corners, corners[::-1].copy()):
        ok, rvec, tvec = cv2.solvePnP(obj, c, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            continue
        Rbc = cv2.Rodrigues(rvec)[0]
        R = Rbc @ Rwb.T
        t = tvec.ravel() - R @ twb
        centre = -R.T @ t
        if best is None or centre[0] < best[2][0]:
            best = (R, t, centre, c)
    if best is None:
        raise InputError("solvePnP failed on the table view")
    return best[0], best[1], best[3]


def calibrate_rig(images: str | Path, board: Chessboard, base_rig: Rig | None = None,
                  board_origin=(0.0, 0.0, 0.0), fix_k3: bool = True, progress=None):
    """Calibrate all cameras of an image folder (layout in the module docstring).

    Parameters
    ----------
    images : str or Path
        The folder.
    board : Chessboard
    base_rig : Rig, optional
        Paddle, IMU, gravity and camera rates are taken from it (default: the default rig); its
        cameras are replaced by the calibrated ones.
    board_origin : sequence of 3 float
        Table-frame position of the first inner corner of the board on the table (m).
    fix_k3 : bool
        Keep ``k3 = 0`` (advisable with few views).
    progress : callable, optional
        ``progress(done, total)`` over the images.

    Returns
    -------
    rig : Rig
        With the calibrated cameras (first camera folder first, folders in name order).
    report : dict
        Per camera: views used, intrinsic RMS (px); per pair: stereo RMS (px); table-view RMS.

    Raises
    ------
    InputError
        Missing folder, unreadable images, mixed sizes, too few usable views, no table view.
    """
    base = base_rig or load_rig(DEFAULT_RIG)
    scans = scan_folder(images, board, progress)
    names = list(scans)
    for name in names:
        _check_views(name, scans[name], images)
    obj = board.object_points()
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    intr, report = {}, {"board": {"cols": board.cols, "rows": board.rows, "square_m": board.square},
                        "cameras": {}, "pairs": {}}
    for name in names:
        e = scans[name]
        K, dist, rms, rejected = _calibrate_intrinsics(obj, e, flags)
        for v in rejected:
            e["views"].pop(v)
        if len(e["views"]) < MIN_VIEWS:
            raise InputError(f"camera {name!r}: only {len(e['views'])} consistent chessboard view(s) after rejecting "
                             f"{len(rejected)} outlier(s), need at least {MIN_VIEWS}", file=Path(images) / name)
        pts = list(e["views"].values())
        dist = np.asarray(dist, dtype=float).ravel()[:5]
        intr[name] = (K, np.concatenate([dist, np.zeros(5 - len(dist))]))
        report["cameras"][name] = {"views": len(pts), "failed_views": e["failed"], "rejected_views": rejected,
                                   "rms_px": float(rms),
                                   "fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]),
                                   "cy": float(K[1, 2]), "dist": intr[name][1].tolist()}
    ref = names[0]
    K0, d0 = intr[ref]
    R0, t0, table0 = _table_extrinsics(obj, scans[ref]["table"], K0, d0, board, board_origin)
    extr = {ref: (R0, t0)}
    for name in names[1:]:
        K1, d1 = intr[name]
        common = sorted(set(scans[ref]["views"]) & set(scans[name]["views"]))
        if len(common) < MIN_VIEWS:
            raise InputError(f"cameras {ref!r} and {name!r} share only {len(common)} usable simultaneous view(s) "
                             f"(same file name), need at least {MIN_VIEWS}", file=images)
        Rt, tt, _ = _table_extrinsics(obj, scans[name]["table"], K1, d1, board, board_origin)
        a_list, b_list = [], []
        for v in common:
            a = scans[ref]["views"][v]
            b = _consistent_order(obj, a, scans[name]["views"][v], (K0, d0, R0, t0), (K1, d1, Rt, tt))
            a_list.append(a.astype(np.float32))
            b_list.append(b.astype(np.float32))
        rms, *_, R, T, _, _ = cv2.stereoCalibrate([obj] * len(common), a_list, b_list, K0, d0, K1, d1,
                                                  scans[ref]["size"], flags=cv2.CALIB_FIX_INTRINSIC)
        R1 = R @ R0
        t1 = R @ t0 + T.ravel()
        extr[name] = (R1, t1)
        report["pairs"][f"{ref}-{name}"] = {"views": len(common), "rms_px": float(rms),
                                            "baseline_m": float(np.linalg.norm(T))}
    cams = []
    base_names = {c.name: c for c in base.cameras}
    for name in names:
        K, dist = intr[name]
        R, t = extr[name]
        U, _, Vt = np.linalg.svd(R)
        R = U @ Vt
        w, h = scans[name]["size"]
        rate = base_names[name].rate_hz if name in base_names else base.optical_rate_hz
        cams.append(Camera(name, K, dist, R, t, w, h, rate))
    # table-view reprojection check with the final rig
    Rwb, twb = board_on_table(board, board_origin)
    world = obj.astype(float) @ Rwb.T + twb
    for cam in cams:
        c = scans[cam.name]["table"]
        uv = cam.project(world)
        e = min(np.sqrt(np.mean(np.sum((c - uv) ** 2, 1))), np.sqrt(np.mean(np.sum((c[::-1] - uv) ** 2, 1))))
        report["cameras"][cam.name]["table_rms_px"] = float(e)
    rig = Rig(base.paddle, base.imu, cams, base.optical_rate_hz, base.gravity)
    return rig, report


def _consistent_order(obj, a, b, cal_a, cal_b):
    """Reverse ``b``'s corner order if it disagrees with ``a`` (compared in the table frame)."""
    def first_corner_world(c, cal):
        K, d, R, t = cal
        ok, rvec, tvec = cv2.solvePnP(obj, c, K, d)
        Rbc = cv2.Rodrigues(rvec)[0]
        pc = (Rbc @ obj.astype(float).T + tvec).T            # board corners, camera frame
        return (pc - t) @ R                                   # → world
    wa = first_corner_world(a, cal_a)
    wb = first_corner_world(b, cal_b)
    wr = first_corner_world(b[::-1].copy(), cal_b)
    return b if np.linalg.norm(wa - wb, axis=1).mean() <= np.linalg.norm(wa - wr, axis=1).mean() else b[::-1].copy()


def save_rig(rig: Rig, report: dict, path: str | Path) -> Path:
    """Write the calibrated rig JSON (rig part of session.json + a ``calibration`` report) atomically."""
    d = rig.to_session()
    d.pop("format", None)
    d.pop("version", None)
    d["description"] = "strokelab calibrate: cameras calibrated from chessboard images"
    d["calibration"] = report
    return write_text(path, json.dumps(d, indent=2) + "\n")
