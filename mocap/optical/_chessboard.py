"""Chessboard targets for camera calibration, and their rendering through a rig's cameras.

Used to test camera calibration end to end: :func:`render_view` draws a planar chessboard (anti-aliased by
supersampling) as the distorted camera sees it; :func:`render_calibration_set` writes a complete
image folder in the layout :func:`mocap.optical.calibrate_rig` reads.

Board frame (OpenCV convention): origin at the first inner corner, x along the ``cols`` direction,
y along the ``rows`` direction, z = x × y (into the board when its printed face is seen by the
camera); corner ``k`` is at ``((k % cols) · square, (k // cols) · square, 0)``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from ..base import atomic_path
from ..base import InputError


@dataclass(frozen=True)
class Chessboard:
    """A chessboard with ``cols × rows`` inner corners and square side ``square`` (m).

    ``margin`` white border (in squares) is drawn around the pattern (findChessboardCorners needs it).
    """

    cols: int
    rows: int
    square: float
    margin: float = 1.0

    def object_points(self) -> np.ndarray:
        """Inner corners in the board frame, shape (cols·rows, 3), float32, OpenCV order."""
        j, i = np.mgrid[0:self.rows, 0:self.cols]
        return np.stack([i.ravel() * self.square, j.ravel() * self.square, np.zeros(i.size)], 1).astype(np.float32)

    @classmethod
    def parse(cls, text: str) -> "Chessboard":
        """``chessboard:COLSxROWS:SQUARE_M`` (inner corners, square side in metres)."""
        parts = str(text).split(":")
        try:
            if len(parts) != 3 or parts[0] != "chessboard":
                raise ValueError
            cols, rows = (int(x) for x in parts[1].lower().split("x"))
            square = float(parts[2])
        except ValueError:
            raise InputError(f"pattern must be chessboard:COLSxROWS:SQUARE_M (e.g. chessboard:9x6:0.025), got {text!r}",
                             field="--pattern") from None
        if cols < 3 or rows < 3 or cols == rows or not (0 < square < 1):
            raise InputError("chessboard needs ≥ 3 inner corners each way, cols ≠ rows (so its orientation is "
                             "defined) and a square side in (0, 1) m", field="--pattern")
        return cls(cols, rows, square)


_GRID_CACHE: dict = {}


def _undistorted_grid(camera, supersample: int) -> np.ndarray:
    """Normalized undistorted coordinates of every sub-pixel sample of the camera image, (H·s, W·s, 2)."""
    key = (camera.name, camera.width, camera.height, supersample, camera.K.tobytes(), camera.dist.tobytes())
    if key not in _GRID_CACHE:
        s = supersample
        off = (np.arange(s) + 0.5) / s - 0.5
        u = (np.arange(camera.width)[:, None] + off[None]).ravel()
        v = (np.arange(camera.height)[:, None] + off[None]).ravel()
        uu, vv = np.meshgrid(u, v)
        xy = camera.undistort(np.stack([uu, vv], -1))
        if len(_GRID_CACHE) >= 4:
            _GRID_CACHE.clear()
        _GRID_CACHE[key] = xy
    return _GRID_CACHE[key]


def render_view(camera, board: Chessboard, R: np.ndarray, t: np.ndarray, supersample: int = 3,
                noise: float = 1.0, background: float = 70.0, rng: np.random.Generator | None = None) -> np.ndarray:
    """Render the board as seen by ``camera``.

    Parameters
    ----------
    camera : Camera
    board : Chessboard
    R : ndarray, shape (3, 3)
        Board → world rotation.
    t : ndarray, shape (3,)
        Board origin in the world frame (m).
    supersample : int
        Samples per pixel per axis (anti-aliasing).
    noise : float
        Gaussian read noise (grey levels).
    background : float
        Grey level off the board.

    Returns
    -------
    ndarray, shape (height, width), uint8
    """
    rng = rng or np.random.default_rng(0)
    s = supersample
    img = np.full((camera.height, camera.width), float(background))
    # only the image region the board (with margin) can cover is ray-traced
    m = board.margin + 1.0
    outline = np.array([[-m, -m, 0], [board.cols + m - 1, -m, 0], [board.cols + m - 1, board.rows + m - 1, 0],
                        [-m, board.rows + m - 1, 0]]) * board.square
    edge = np.linspace(0, 1, 9)[:, None, None]
    ring = (outline[None] * (1 - edge) + np.roll(outline, -1, 0)[None] * edge).reshape(-1, 3)
    uv = camera.project(ring @ np.asarray(R).T + t)
    if not np.isfinite(uv).all():
        u0, v0, u1, v1 = 0, 0, camera.width, camera.height
    else:
        u0, v0 = np.maximum(np.floor(uv.min(0)).astype(int) - 3, 0)
        u1, v1 = np.minimum(np.ceil(uv.max(0)).astype(int) + 4, [camera.width, camera.height])
    if u1 > u0 and v1 > v0:
        xy = _undistorted_grid(camera, s)[v0 * s:v1 * s, u0 * s:u1 * s]
        # board → camera
        Rb = camera.R @ R
        tb = camera.R @ t + camera.t
        n = Rb[:, 2]                                 # board normal in the camera frame
        rays = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], -1)
        denom = rays @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = (tb @ n) / denom
        P = rays * lam[..., None] - tb              # camera-frame offset from the board origin
        local = P @ Rb                               # board coordinates
        bx, by = local[..., 0] / board.square, local[..., 1] / board.square
        inside = (lam > 0) & (bx > -1 - board.margin) & (bx < board.cols + board.margin) & \
            (by > -1 - board.margin) & (by < board.rows + board.margin)
        pattern = (bx > -1) & (bx < board.cols) & (by > -1) & (by < board.rows)
        black = (np.floor(bx) + np.floor(by)) % 2 == 0
        value = np.where(inside, np.where(pattern & black, 25.0, 230.0), background)
        img[v0:v1, u0:u1] = value.reshape(v1 - v0, s, u1 - u0, s).mean(axis=(1, 3))
    img = img + rng.normal(0, noise, img.shape) if noise > 0 else img
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def board_on_table(board: Chessboard, origin=(0.0, 0.0, 0.0)):
    """Board → world pose of a board lying face up on the table (the calibration convention).

    Board x along table x, board y along table −y, board z down (so the printed face looks up);
    the first inner corner at ``origin`` (m, table frame).
    """
    R = np.diag([1.0, -1.0, -1.0])
    return R, np.asarray(origin, dtype=float)


def _sees_board(camera, R: np.ndarray, corners: np.ndarray, margin: float, max_view_angle: float) -> bool:
    """Whether ``camera`` sees all board ``corners`` (N, 3) (world, m), ``margin`` px inside its image,
    with the printed face (board −z of rotation ``R``) at most ``max_view_angle`` (deg) from face on."""
    uv = camera.project(corners)
    view = camera.center - corners.mean(0)
    return bool(np.all(np.isfinite(uv)) and camera.in_image(uv, margin=margin).all()
                and (R[:, 2] @ view) < -np.cos(np.deg2rad(max_view_angle)) * np.linalg.norm(view))


def _draw_poses(n: int, max_tries: int, propose, accept) -> list:
    """Up to ``n`` board poses ``(R, t)`` from ``propose()`` that ``accept(R, t)``, in ``max_tries`` draws."""
    poses = []
    for _ in range(max_tries):
        if len(poses) >= n:
            break
        R, t = propose()
        if accept(R, t):
            poses.append((R, t))
    return poses


def random_views(cameras, board: Chessboard, n: int, center, rng: np.random.Generator, spread: float = 0.15,
                 tilt_deg: float = 50.0, max_view_angle: float = 55.0, max_tries: int = 2000) -> list:
    """Board poses (board → world) near ``center`` that every camera sees completely, at most
    ``max_view_angle`` (deg) from face on.

    Returns a list of ``(R, t)``.
    """

    center = np.asarray(center, dtype=float)
    mean_dir = np.mean([c.center - center for c in cameras], axis=0)
    mean_dir /= np.linalg.norm(mean_dir)
    obj = board.object_points().astype(float)
    mid = obj.mean(0)
    # board z must point away from the cameras (printed face towards them)
    z = -mean_dir
    x0 = np.cross([0.0, 0.0, 1.0], z)
    x0 = x0 / np.linalg.norm(x0) if np.linalg.norm(x0) > 1e-6 else np.array([1.0, 0, 0])
    base = np.column_stack([x0, np.cross(z, x0), z])

    def propose():
        R = Rotation.from_rotvec(rng.normal(0, np.deg2rad(tilt_deg) / 2, 3)).as_matrix() @ base
        return R, center + rng.normal(0, spread, 3) - R @ mid

    def accept(R, t):
        corners = obj @ R.T + t
        return all(_sees_board(c, R, corners, 15, max_view_angle) for c in cameras)

    return _draw_poses(n, max_tries, propose, accept)


def close_views(camera, board: Chessboard, n: int, rng: np.random.Generator, distance=(0.45, 0.8),
                tilt_deg: float = 40.0, max_tries: int = 4000) -> list:
    """Board poses (board → world) close to one camera, filling much of its image at varied
    positions, depths and tilts (for intrinsics). Returns a list of ``(R, t)``."""

    obj = board.object_points().astype(float)
    mid = obj.mean(0)

    def propose():
        u = rng.uniform(0.25, 0.75) * camera.width
        v = rng.uniform(0.25, 0.75) * camera.height
        ray = np.linalg.solve(camera.K, [u, v, 1.0])
        ray /= np.linalg.norm(ray)
        pc = ray * rng.uniform(*distance)                      # board centre, camera frame
        tilt = Rotation.from_rotvec(np.r_[rng.normal(0, np.deg2rad(tilt_deg) / 2, 2), rng.uniform(-0.4, 0.4)])
        Rbc = tilt.as_matrix()                                 # board z ≈ camera z (away from the camera)
        R = camera.R.T @ Rbc
        return R, camera.R.T @ (pc - Rbc @ mid - camera.t)

    return _draw_poses(n, max_tries, propose, lambda R, t: _sees_board(camera, R, obj @ R.T + t, 12, 55.0))


def render_calibration_set(rig, board: Chessboard, folder, n_views: int = 8, n_single: int = 8, seed: int = 0,
                           center=None, table_origin=(0.0, 0.0, 0.0), noise: float = 1.0) -> dict:
    """Write a calibration image folder for all cameras of ``rig`` (layout of :func:`mocap.optical.calibrate_rig`).

    ``folder/<camera>/view_NNN.png`` are simultaneous views of the board in random poses near
    ``center`` (same name = same instant in every camera); ``folder/<camera>/<camera>_NNN.png`` are
    views close to that camera only (intrinsics); ``folder/<camera>/table.png`` shows the board lying
    on the table at ``table_origin`` (see :func:`board_on_table`).

    Returns
    -------
    dict
        ``{"views": [(R, t), ...], "single": {camera: [(R, t), ...]}, "table": (R, t)}`` (board → world),
        the ground truth.
    """
    rng = np.random.default_rng(seed)
    folder = Path(folder)
    center = np.array([-0.3, 0.15, 0.35]) if center is None else np.asarray(center, dtype=float)
    views = random_views(rig.cameras, board, n_views, center, rng)
    table = board_on_table(board, table_origin)
    single = {}
    for cam in rig.cameras:
        d = folder / cam.name
        d.mkdir(parents=True, exist_ok=True)
        for k, (R, t) in enumerate(views):
            _write_png(d / f"view_{k:03d}.png", render_view(cam, board, R, t, noise=noise, rng=rng))
        single[cam.name] = close_views(cam, board, n_single, rng)
        for k, (R, t) in enumerate(single[cam.name]):
            _write_png(d / f"{cam.name}_{k:03d}.png", render_view(cam, board, R, t, noise=noise, rng=rng))
        _write_png(d / "table.png", render_view(cam, board, *table, noise=noise, rng=rng))
    return {"views": views, "single": single, "table": table}


def _write_png(path: Path, image: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        ok, buf = cv2.imencode(".png", image)
        tmp.write_bytes(buf.tobytes())
