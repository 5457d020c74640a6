"""Stills and video of a replay from pybullet's TinyRenderer (software, headless).

The scene is the arm's URDF at its calibration pose plus a visual-only table (2.74 × 1.525 m,
surface at z = 0 of the table frame, net at x = 1.37 m) and the floor (z = −0.76 m).
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from mocap.base import write_bytes

from ._arm import Arm

TABLE_LENGTH, TABLE_WIDTH, TABLE_HEIGHT = 2.74, 1.525, 0.76
DEFAULT_CAMERA = {"eye": (1.0, -0.7, 0.8), "target": (-0.5, 0.05, 0.3)}
"""Camera (table frame, m) over the table, in front of the robot and to its right."""


def _add_scene(arm: Arm) -> None:
    pb, c = arm.pybullet, arm.client
    top = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[TABLE_LENGTH / 2, TABLE_WIDTH / 2, 0.015],
                               rgbaColor=[0.05, 0.25, 0.55, 1], physicsClientId=c)
    pb.createMultiBody(0, -1, top, [TABLE_LENGTH / 2, 0, -0.015], physicsClientId=c)
    line = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[TABLE_LENGTH / 2, 0.01, 0.001],
                                rgbaColor=[1, 1, 1, 1], physicsClientId=c)
    pb.createMultiBody(0, -1, line, [TABLE_LENGTH / 2, 0, 0.001], physicsClientId=c)
    net = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[0.005, TABLE_WIDTH / 2 + 0.15, 0.0763],
                               rgbaColor=[0.9, 0.9, 0.9, 1], physicsClientId=c)
    pb.createMultiBody(0, -1, net, [1.37, 0, 0.0763], physicsClientId=c)
    for x in (0.1, TABLE_LENGTH - 0.1):
        for y in (-TABLE_WIDTH / 2 + 0.1, TABLE_WIDTH / 2 - 0.1):
            leg = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[0.025, 0.025, TABLE_HEIGHT / 2],
                                       rgbaColor=[0.2, 0.2, 0.2, 1], physicsClientId=c)
            pb.createMultiBody(0, -1, leg, [x, y, -TABLE_HEIGHT / 2], physicsClientId=c)
    floor = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[3, 2, 0.005], rgbaColor=[0.55, 0.5, 0.45, 1],
                                 physicsClientId=c)
    pb.createMultiBody(0, -1, floor, [0.5, 0, -TABLE_HEIGHT - 0.005], physicsClientId=c)


class Renderer:
    """TinyRenderer camera on a scene with the arm and the table.

    Parameters
    ----------
    arm : Arm, optional
        Model and calibration to copy (a private clone is rendered).
    width, height : int
        Image size (px).
    camera : dict, optional
        ``eye`` and ``target`` (3,) in the table frame (m); z is up.
    """

    def __init__(self, arm: Arm | None = None, width: int = 480, height: int = 360, camera: dict | None = None):
        self.arm = arm.clone() if arm is not None else Arm()
        self.width, self.height = width, height
        cam = {**DEFAULT_CAMERA, **(camera or {})}
        pb = self.arm.pybullet
        self._view = pb.computeViewMatrix(list(cam["eye"]), list(cam["target"]), [0, 0, 1],
                                          physicsClientId=self.arm.client)
        self._proj = pb.computeProjectionMatrixFOV(45.0, width / height, 0.05, 10.0, physicsClientId=self.arm.client)
        _add_scene(self.arm)

    def render(self, q) -> np.ndarray:
        """Image (H, W, 3) uint8 of the arm at joint angles ``q`` (7,) rad."""
        pb = self.arm.pybullet
        self.arm.set_joints(q)
        _, _, rgba, _, _ = pb.getCameraImage(self.width, self.height, self._view, self._proj,
                                             renderer=pb.ER_TINY_RENDERER, physicsClientId=self.arm.client)
        return np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)[:, :, :3].copy()

    def close(self) -> None:
        self.arm.close()


def still_indices(replay, n: int = 4) -> np.ndarray:
    """``n`` sample indices evenly spread over the replay (first and last included)."""
    return np.unique(np.linspace(0, len(replay.t) - 1, n).round().astype(int))


def render_stills(replay, n: int = 4, arm: Arm | None = None, width: int = 480, height: int = 360,
                  camera: dict | None = None) -> list[np.ndarray]:
    """Stills of a replay (the paper's Fig. 10): ``n`` images (H, W, 3) uint8 at :func:`still_indices`.

    ``arm`` defaults to an Arm built from ``replay.info`` (URDF and calibration).
    """
    arm = arm if arm is not None else _arm_of(replay)
    r = Renderer(arm, width, height, camera)
    try:
        return [r.render(replay.q[i]) for i in still_indices(replay, n)]
    finally:
        r.close()


def _arm_of(replay) -> Arm:
    info = replay.info
    return Arm(info["urdf"], info["base_position"], info["base_orientation"], info.get("paddle_link", "paddle"))


def write_video(replay, path, fps: float = 30.0, arm: Arm | None = None, width: int = 480, height: int = 360,
                camera: dict | None = None, speed: float = 1.0) -> Path:
    """MP4 of a replay (OpenCV ``VideoWriter``, fourcc ``mp4v``), written atomically.

    Frames are taken at ``fps`` in replay time divided by ``speed`` (speed < 1 = slow motion).
    """
    import cv2                          # OpenCV only when a video is written

    path = Path(path)
    arm = arm if arm is not None else _arm_of(replay)
    times = np.arange(replay.t[0], replay.t[-1] + 1e-9, speed / fps)
    idx = np.clip(np.searchsorted(replay.t, times), 0, len(replay.t) - 1)
    r = Renderer(arm, width, height, camera)
    try:
        with tempfile.TemporaryDirectory(dir=path.parent if path.parent.exists() else None) as tmp:
            tmp_file = str(Path(tmp) / "video.mp4")
            writer = cv2.VideoWriter(tmp_file, cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
            if not writer.isOpened():
                raise RuntimeError("OpenCV VideoWriter could not open an mp4v stream")
            try:
                for i in idx:
                    writer.write(cv2.cvtColor(r.render(replay.q[i]), cv2.COLOR_RGB2BGR))
            finally:
                writer.release()
            write_bytes(path, Path(tmp_file).read_bytes())
    finally:
        r.close()
    return path
