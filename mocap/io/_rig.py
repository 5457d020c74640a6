"""The capture rig: paddle geometry, IMU specification and cameras.

Frames (recording v1): world = table frame (x towards the opponent, y to the player's left,
z up, origin at the centre of the player's end line on the table surface). Paddle frame:
origin at the blade centre, z = forehand-face normal, y = handle → tip, x = y × z. Cameras use
OpenCV axes (x right, y down, z forward) with ``x_cam = R · x_world + t``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from itertools import permutations
from pathlib import Path

import numpy as np

from ..base import rotations as quat
from ..base import InputError, project_pixels, undistort_pixels
from ._jsonio import read_json_object

DATA_DIR = Path(__file__).resolve().parents[2] / "data"
"""The project's ``data/`` folder (rigs, robots, sample recording); a wheel installs it as ``strokelab_data``."""
if not (DATA_DIR / "rigs" / "default.json").is_file():    # not a source checkout: the wheel's copy
    from importlib.resources import files
    DATA_DIR = Path(str(files("strokelab_data")))

DEFAULT_RIG = DATA_DIR / "rigs" / "default.json"


def _is_number(value) -> bool:
    """A JSON number (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _array(value, shape, source, field_name) -> np.ndarray:
    if isinstance(value, (str, bytes, dict, bool)) or value is None:
        raise InputError(f"must be a numeric array of shape {shape}", file=source, field=field_name)
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"must be a numeric array of shape {shape}", file=source, field=field_name) from None
    if a.shape != shape:
        raise InputError(f"must have shape {shape}, got {a.shape}", file=source, field=field_name)
    if not np.isfinite(a).all():
        raise InputError("must be finite", file=source, field=field_name)
    return a


@dataclass
class Camera:
    """A pinhole camera with OpenCV distortion.

    Attributes
    ----------
    name : str
    K : ndarray, shape (3, 3)
        Intrinsics (px).
    dist : ndarray, shape (5,)
        OpenCV distortion ``[k1, k2, p1, p2, k3]``.
    R : ndarray, shape (3, 3)
        World → camera rotation.
    t : ndarray, shape (3,)
        World → camera translation (m): ``x_cam = R x_world + t``.
    width, height : int
        Image size (px).
    rate_hz : float
        Frame rate (Hz).
    """

    name: str
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int = 640
    height: int = 480
    rate_hz: float = 60.0

    @property
    def center(self) -> np.ndarray:
        """Camera centre in the world frame (m), shape (3,)."""
        return -self.R.T @ self.t

    @property
    def projection_matrix(self) -> np.ndarray:
        """``K [R | t]``, shape (3, 4), for undistorted pixel coordinates."""
        return self.K @ np.column_stack([self.R, self.t])

    def to_camera(self, points_world: np.ndarray) -> np.ndarray:
        """World points ``(..., 3)`` → camera-frame points ``(..., 3)`` (m)."""
        return np.asarray(points_world, dtype=float) @ self.R.T + self.t

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """Project world points ``(..., 3)`` to distorted pixels ``(..., 2)`` (:func:`mocap.base.project_pixels`).

        Points behind the camera give NaN.
        """
        return project_pixels(self.K, self.dist, self.R, self.t, points_world)

    def undistort(self, uv: np.ndarray) -> np.ndarray:
        """Raw pixels ``(..., 2)`` → normalised undistorted coordinates ``(..., 2)`` (:func:`mocap.base.undistort_pixels`)."""
        return undistort_pixels(self.K, self.dist, uv)

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Boolean mask ``(...)`` of pixels ``(..., 2)`` inside the image (with ``margin`` px)."""
        u, v = uv[..., 0], uv[..., 1]
        return (u >= -0.5 + margin) & (u <= self.width - 0.5 - margin) & \
               (v >= -0.5 + margin) & (v <= self.height - 0.5 - margin)

    def to_dict(self) -> dict:
        return {"name": self.name, "rate_hz": self.rate_hz, "width": self.width, "height": self.height,
                "K": self.K.tolist(), "dist": self.dist.tolist(), "R": self.R.tolist(), "t": self.t.tolist()}

    @classmethod
    def from_dict(cls, d: dict, source=None, index: int = 0) -> "Camera":
        key = f"cameras[{index}]"
        if not isinstance(d, dict):
            raise InputError("must be an object", file=source, field=key)
        for k in ("name", "K", "dist", "R", "t"):
            if k not in d:
                raise InputError("missing key", file=source, field=f"{key}.{k}")
        name = d["name"]
        if not isinstance(name, str) or not name:
            raise InputError("must be a non-empty string", file=source, field=f"{key}.name")
        if "/" in name or "\\" in name or name in (".", "..") or name.startswith("."):
            raise InputError(f"{name!r} is not a plain name (it names the frames/<camera>/ folder)",
                             file=source, field=f"{key}.name")
        K = _array(d["K"], (3, 3), source, f"{key}.K")
        if K[0, 0] <= 0 or K[1, 1] <= 0 or abs(K[2, 2] - 1) > 1e-9 or np.any(K[2, :2] != 0):
            raise InputError("is not a camera matrix (fx, fy > 0, last row [0, 0, 1])", file=source, field=f"{key}.K")
        try:
            dist = np.asarray(d["dist"], dtype=float) if isinstance(d["dist"], list) else None
        except (TypeError, ValueError, OverflowError):
            dist = None
        if dist is None or dist.ndim != 1 or len(dist) not in (4, 5, 8) or not np.isfinite(dist).all():
            raise InputError("must be [k1, k2, p1, p2, k3]", file=source, field=f"{key}.dist")
        if np.any(dist[5:] != 0):      # OpenCV's rational model: dropping k4..k6 would move every pixel
            raise InputError(f"the rational model's k4, k5, k6 ({', '.join(f'{k:g}' for k in dist[5:])}) are not "
                             "supported: calibrate with [k1, k2, p1, p2, k3]", file=source, field=f"{key}.dist")
        dist = np.concatenate([dist, np.zeros(5)])[:5] if len(dist) < 5 else dist[:5]
        R = _array(d["R"], (3, 3), source, f"{key}.R")
        if np.abs(R @ R.T - np.eye(3)).max() > 1e-5 or np.linalg.det(R) < 0:
            raise InputError("is not a rotation matrix", file=source, field=f"{key}.R")
        t = _array(d["t"], (3,), source, f"{key}.t")
        size = {}
        for k, default in (("width", 640), ("height", 480)):
            v = d.get(k, default)
            if not _is_number(v) or not np.isfinite(v) or v <= 0 or int(v) != v:
                raise InputError("must be a positive integer", file=source, field=f"{key}.{k}")
            size[k] = int(v)
        rate = d.get("rate_hz", 60.0)
        if not _is_number(rate) or not np.isfinite(rate) or not rate > 0:
            raise InputError("must be a positive number", file=source, field=f"{key}.rate_hz")
        return cls(name, K, dist, R, t, size["width"], size["height"], float(rate))


@dataclass
class Paddle:
    """Paddle geometry in the paddle frame.

    Attributes
    ----------
    markers : ndarray, shape (M, 3)
        IR marker positions (m), paddle frame. May be empty (no optical markers).
    imu_position : ndarray, shape (3,)
        IMU sensor origin (m), paddle frame.
    imu_quaternion : ndarray, shape (4,)
        Sensor → paddle rotation ``[w, x, y, z]``.
    led_axis : ndarray, shape (M, 3)
        Emission axis of each LED, paddle frame (unit).
    led_half_angle : float
        Half-angle of the LED emission cone (rad): a camera outside the cone sees nothing.
    """

    markers: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    imu_position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    imu_quaternion: np.ndarray = field(default_factory=lambda: quat.IDENTITY.copy())
    led_axis: np.ndarray | None = None
    led_half_angle: float = np.deg2rad(80.0)

    def __post_init__(self):
        self.markers = np.asarray(self.markers, dtype=float).reshape(-1, 3)
        if self.led_axis is None:
            self.led_axis = np.tile([0.0, 0.0, 1.0], (len(self.markers), 1))
        self.led_axis = np.asarray(self.led_axis, dtype=float).reshape(-1, 3)

    def check_geometry(self, source=None) -> None:
        """Raise InputError if the markers cannot define a pose (duplicate or collinear)."""
        m = self.markers
        if len(m) < 3:
            raise InputError(f"needs at least 3 markers for a pose, got {len(m)}", file=source, field="paddle.markers")
        d = np.linalg.norm(m[:, None] - m[None], axis=-1)
        iu = np.triu_indices(len(m), 1)
        if d[iu].min() < 1e-3:
            raise InputError("two markers coincide", file=source, field="paddle.markers")
        centred = m - m.mean(axis=0)
        s = np.linalg.svd(centred, compute_uv=False)
        if s[1] < 1e-3 * max(s[0], 1e-12) or s[1] < 1e-4:
            raise InputError("markers are collinear", file=source, field="paddle.markers")


@dataclass
class ImuSpec:
    """IMU specification (SI units).

    Attributes
    ----------
    rate_hz : float
        Sample rate (Hz).
    gyro_range : float
        Full-scale range (rad/s).
    accel_range : float
        Full-scale range (m/s²).
    gyro_noise_density : float
        White-noise density (rad/s/√Hz).
    accel_noise_density : float
        White-noise density (m/s²/√Hz).
    gyro_bias_sigma : float
        Turn-on bias standard deviation per axis (rad/s).
    accel_bias_sigma : float
        Turn-on bias standard deviation per axis (m/s²).
    gyro_bias_walk : float
        Bias random walk (rad/s²/√Hz).
    accel_bias_walk : float
        Bias random walk (m/s³/√Hz).
    timestamp_jitter : float
        Standard deviation of timestamp jitter (s).
    """

    rate_hz: float = 400.0
    gyro_range: float = np.deg2rad(2000.0)
    accel_range: float = 16 * 9.80665
    gyro_noise_density: float = np.deg2rad(0.005)
    accel_noise_density: float = 120e-6 * 9.80665
    gyro_bias_sigma: float = np.deg2rad(2.0)
    accel_bias_sigma: float = 0.03 * 9.80665
    gyro_bias_walk: float = np.deg2rad(0.002)
    accel_bias_walk: float = 0.0005
    timestamp_jitter: float = 2e-6


@dataclass
class Rig:
    """A whole capture rig.

    Attributes
    ----------
    paddle : Paddle
    imu : ImuSpec
    cameras : list of Camera
    optical_rate_hz : float
        Nominal optical rate (Hz).
    gravity : ndarray, shape (3,)
        Gravity in the world frame (m/s²).
    """

    paddle: Paddle
    imu: ImuSpec
    cameras: list
    optical_rate_hz: float = 60.0
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))

    def camera(self, name: str) -> Camera:
        for cam in self.cameras:
            if cam.name == name:
                return cam
        raise KeyError(name)

    @property
    def camera_names(self) -> list:
        return [c.name for c in self.cameras]

    def to_session(self) -> dict:
        """The rig part of a v1 ``session.json`` (format, version, gravity, paddle, imu, cameras, optical)."""
        p, imu = self.paddle, self.imu
        return {
            "format": "strokelab-recording",
            "version": 1,
            "gravity": self.gravity.tolist(),
            "paddle": {
                "markers": p.markers.tolist(),
                "imu": {"position": p.imu_position.tolist(), "quaternion": p.imu_quaternion.tolist()},
                "led_axis": p.led_axis.tolist(),
                "led_half_angle_deg": float(np.rad2deg(p.led_half_angle)),
            },
            "imu": {
                "rate_hz": imu.rate_hz,
                "gyro_range_dps": float(np.rad2deg(imu.gyro_range)),
                "accel_range_g": float(imu.accel_range / 9.80665),
                "gyro_noise_density": imu.gyro_noise_density,
                "accel_noise_density": imu.accel_noise_density,
                "gyro_bias_sigma": imu.gyro_bias_sigma,
                "accel_bias_sigma": imu.accel_bias_sigma,
                "gyro_bias_walk": imu.gyro_bias_walk,
                "accel_bias_walk": imu.accel_bias_walk,
                "timestamp_jitter": imu.timestamp_jitter,
            },
            "cameras": [c.to_dict() for c in self.cameras],
            "optical": {"rate_hz": self.optical_rate_hz},
        }

    @classmethod
    def from_session(cls, d: dict, source=None) -> "Rig":
        """Build from a v1 ``session.json`` dict (or a rig file of the same form).

        Parts that are absent (no cameras, no markers) are left empty; the recording reader decides
        which parts its streams require.
        """
        if not isinstance(d, dict):
            raise InputError("must be a JSON object", file=source)
        g = _array(d.get("gravity", [0.0, 0.0, -9.81]), (3,), source, "gravity")
        pd_ = d.get("paddle", {}) or {}
        if not isinstance(pd_, dict):
            raise InputError("must be an object", file=source, field="paddle")
        markers = pd_.get("markers", [])
        if markers is None or (isinstance(markers, list) and not markers):
            markers = np.zeros((0, 3))
        elif not isinstance(markers, list):
            raise InputError("must be a list of [x, y, z] positions (m)", file=source, field="paddle.markers")
        else:
            markers = _array(markers, (len(markers), 3), source, "paddle.markers")
        imu_mount = pd_.get("imu", {}) or {}
        if not isinstance(imu_mount, dict):
            raise InputError("must be an object", file=source, field="paddle.imu")
        imu_pos = _array(imu_mount.get("position", [0, 0, 0]), (3,), source, "paddle.imu.position")
        imu_q = _array(imu_mount.get("quaternion", [1, 0, 0, 0]), (4,), source, "paddle.imu.quaternion")
        if abs(np.linalg.norm(imu_q) - 1) > 1e-3:
            raise InputError("is not a unit quaternion", file=source, field="paddle.imu.quaternion")
        imu_q = imu_q / np.linalg.norm(imu_q)
        led_axis = pd_.get("led_axis")
        if isinstance(led_axis, list) and not led_axis and not len(markers):
            led_axis = None                 # no markers, no axes: [] is how a (0, 3) array is written
        if led_axis is not None:
            led_axis = _array(led_axis, (len(markers), 3), source, "paddle.led_axis")
        half = pd_.get("led_half_angle_deg", 80.0)
        if not _is_number(half) or not 0 < half <= 180:
            raise InputError("must be a number in (0, 180] (degrees)", file=source, field="paddle.led_half_angle_deg")
        paddle = Paddle(markers, imu_pos, imu_q, led_axis, float(np.deg2rad(half)))

        imu_d = d.get("imu", {}) or {}
        if not isinstance(imu_d, dict):
            raise InputError("must be an object", file=source, field="imu")
        spec = ImuSpec()
        for key in imu_d:
            if key in ("gyro_noise_density", "accel_noise_density", "gyro_bias_sigma", "accel_bias_sigma",
                       "gyro_bias_walk", "accel_bias_walk", "timestamp_jitter") and not (
                    _is_number(imu_d[key]) and 0 <= imu_d[key] < np.inf):
                raise InputError("must be a non-negative number", file=source, field=f"imu.{key}")
            if key in ("rate_hz", "gyro_range_dps", "accel_range_g") and not (
                    _is_number(imu_d[key]) and 0 < imu_d[key] < np.inf):
                raise InputError("must be a positive number", file=source, field=f"imu.{key}")
        if "rate_hz" in imu_d:
            spec.rate_hz = float(imu_d["rate_hz"])
        if "gyro_range_dps" in imu_d:
            spec.gyro_range = float(np.deg2rad(imu_d["gyro_range_dps"]))
        if "accel_range_g" in imu_d:
            spec.accel_range = float(imu_d["accel_range_g"]) * 9.80665
        for k in ("gyro_noise_density", "accel_noise_density", "gyro_bias_sigma", "accel_bias_sigma",
                  "gyro_bias_walk", "accel_bias_walk", "timestamp_jitter"):
            if k in imu_d:
                setattr(spec, k, float(imu_d[k]))

        cams_d = d.get("cameras", []) or []
        if not isinstance(cams_d, list):
            raise InputError("must be a list", file=source, field="cameras")
        cameras = [Camera.from_dict(c, source, i) for i, c in enumerate(cams_d)]
        names = [c.name for c in cameras]
        if len(set(names)) != len(names):
            raise InputError("camera names must be unique", file=source, field="cameras")
        optical = d.get("optical", {}) or {}
        rate = optical.get("rate_hz", cameras[0].rate_hz if cameras else 60.0) if isinstance(optical, dict) else None
        if not _is_number(rate) or not 0 < rate < np.inf:
            raise InputError("must be a positive number", file=source, field="optical.rate_hz")
        return cls(paddle, spec, cameras, float(rate), g)


def layout_ambiguity(model: np.ndarray) -> dict:
    """How well inter-marker distances alone tell a marker layout's labellings apart.

    Parameters
    ----------
    model : ndarray, shape (M, 3)
        Marker positions, paddle frame (m).

    Returns
    -------
    dict
        ``min_distance_difference_m``: the smallest difference between two inter-marker distances
        (0 for a layout with a symmetry); ``relabelling_rms_m``: the RMS distance error (m) of the
        relabelling of the markers that fits the layout's own distances best (0: a relabelling is
        indistinguishable by distances).
    """
    m = np.asarray(model, dtype=float)
    M = len(m)
    D = np.linalg.norm(m[:, None] - m[None], axis=-1)
    iu, ju = np.triu_indices(M, 1)
    d = np.sort(D[iu, ju])
    perms = np.array([p for p in permutations(range(M)) if p != tuple(range(M))], dtype=int)
    err = D[perms[:, iu], perms[:, ju]] - D[iu, ju]
    return {"min_distance_difference_m": float(np.min(np.diff(d))) if len(d) > 1 else float("inf"),
            "relabelling_rms_m": float(np.sqrt(np.min(np.mean(err ** 2, 1)))) if len(perms) else float("inf")}


DISTANCE_NOISE = 0.0015
"""Standard deviation (m) of a triangulated inter-marker distance the labeller assumes
(``mocap.optical.OpticalTracker.sigma_distance``); the layout warning compares against it."""


def layout_warning(model: np.ndarray, noise: float = DISTANCE_NOISE) -> str | None:
    """One-line warning when a marker layout is ambiguous by distances alone (None otherwise).

    Ambiguous: the relabelling of the markers that best fits the layout's own inter-marker
    distances is off by less than ``noise`` (m) RMS, so one frame's distances cannot tell it apart.
    """
    m = np.asarray(model, dtype=float)
    if len(m) < 3:
        return None
    a = layout_ambiguity(m)
    if not a["relabelling_rms_m"] < noise:
        return None
    return (f"paddle.markers: the marker layout is ambiguous by distance alone: the smallest difference "
            f"between inter-marker distances is {a['min_distance_difference_m'] * 1e3:.2f} mm and the "
            f"best-fitting relabelling is off by {a['relabelling_rms_m'] * 1e3:.2f} mm RMS, against "
            f"{noise * 1e3:.1f} mm triangulation noise of a distance ({a['relabelling_rms_m'] / noise:.2f} sigma); "
            f"labels then rest on continuity, the LED cones and the accelerometer at rests, and frames that "
            f"stay ambiguous get no optical pose (fusion.json ambiguous_frames)")


def load_rig(path: str | Path = DEFAULT_RIG) -> Rig:
    """Read a rig JSON file (the rig part of a session.json); raises InputError on bad content."""
    path = Path(path)
    return Rig.from_session(read_json_object(path, missing="rig file not found"), source=path)


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> tuple:
    """World → camera ``(R, t)`` for a camera at ``eye`` (m, world) looking at ``target``.

    OpenCV axes: z forward (towards the target), x right, y down.
    """
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ eye
