"""Rig variety for the simulator: marker layouts, camera sets around the player, rates.

:func:`make_rig` derives a rig from a base rig (default: ``data/rigs/default.json``): the paddle's
marker layout (:data:`LAYOUTS`, or explicit positions), 2–8 cameras on an arc around the hitting
area behind the player (where they see the LED face in backhand strokes), the cameras' frame rate
and the IMU's sample rate. Triggers are staggered at simulation time
(``simulate_session(camera_offset=...)``; :func:`stagger_offset` gives the offset that spreads N
cameras evenly over one frame). :func:`hide_marker` removes one marker's blobs for a while (a
marker hidden by the hand, say); :func:`offset_camera_clocks` gives cameras clocks of their own.
"""
from __future__ import annotations

import copy

import numpy as np

from ..base import Trajectory
from ..base import rotations as quat
from ..io import Camera, Recording, Rig, load_rig, look_at

BLADE_RADIUS = 0.075
"""Radius (m) of the circle the generated markers sit on, paddle frame (the default rig's LEDs are 6.8–7.6 cm out)."""
LED_TILT = np.arctan2(0.4472135955, 0.894427191)
"""Outward tilt (rad) of a generated LED's emission axis from the blade normal (+z), as on the default rig."""
MARKER_HEIGHT = 0.004
"""Height (m) of the LEDs above the blade plane, paddle frame."""
HIT_CENTER = np.array([-0.30, 0.15, 0.25])
"""Backhand hitting-area centre (m, table frame) the generated cameras look at."""


def _on_circle(angles_deg) -> np.ndarray:
    a = np.deg2rad(np.asarray(angles_deg, dtype=float))
    return np.column_stack([BLADE_RADIUS * np.sin(a), BLADE_RADIUS * np.cos(a), np.full(len(a), MARKER_HEIGHT)])


LAYOUTS = {
    "equilateral": _on_circle([0.0, 120.0, 240.0]),
    "near-equilateral": _on_circle([0.0, 118.5, 240.5]),
    "isosceles": _on_circle([0.0, 135.0, 225.0]),
    "near-collinear": np.array([[0.0, 0.075, MARKER_HEIGHT], [-0.02, 0.0, MARKER_HEIGHT],
                                [0.0, -0.075, MARKER_HEIGHT]]),
    "square": _on_circle([0.0, 90.0, 180.0, 270.0]),
    "kite": _on_circle([0.0, 100.0, 180.0, 260.0]),
    "pentagon": _on_circle(np.arange(5) * 72.0),
    "hexagon": _on_circle(np.arange(6) * 60.0),
    "asymmetric5": _on_circle([0.0, 62.0, 150.0, 218.0, 290.0]),
}
"""Marker layouts (M, 3), paddle frame (m): exactly symmetric ones (equilateral, isosceles, square,
pentagon, hexagon, kite), a near-equilateral triangle (sides within 2 mm), a near-collinear
triangle (a 20 mm bend over 15 cm) and an asymmetric 5."""


def led_axes(markers: np.ndarray) -> np.ndarray:
    """Unit LED axes (M, 3), paddle frame: the blade normal tilted outwards by :data:`LED_TILT`."""
    m = np.asarray(markers, dtype=float)
    radial = m[:, :2] - m[:, :2].mean(0)
    n = np.linalg.norm(radial, axis=1, keepdims=True)
    radial = np.where(n > 1e-9, radial / np.where(n > 1e-9, n, 1.0), 0.0)
    axis = np.column_stack([np.sin(LED_TILT) * radial, np.full(len(m), np.cos(LED_TILT))])
    return axis / np.linalg.norm(axis, axis=1, keepdims=True)


def camera_arc(n_cameras: int, template: Camera, rate_hz: float, spread_deg: float = 60.0,
               distance: float = 2.2, heights=(1.1, 0.9, 1.3), target=HIT_CENTER) -> list:
    """``n_cameras`` cameras on an arc behind the player, each looking at ``target``.

    Azimuths (about ``target``, from +x) are spread evenly over ``180° ± spread_deg / 2``; the
    cameras stand ``distance`` (m) from the target, at heights above it (m) taken in turn (at 1.75 m
    and 1.5 m up, or beyond ±40°, the LED face turns away from a camera in many strokes). Intrinsics
    and distortion are the template's; names ``ir0 … ir{N-1}``.
    """
    if not 2 <= n_cameras <= 8:
        raise ValueError("n_cameras must be between 2 and 8")
    az = np.deg2rad(180.0 + np.linspace(-spread_deg / 2, spread_deg / 2, n_cameras))
    cams = []
    for i, a in enumerate(az):
        h = heights[i % len(heights)]
        horiz = np.sqrt(max(distance ** 2 - h ** 2, 0.01))
        eye = np.asarray(target) + np.array([horiz * np.cos(a), horiz * np.sin(a), h])
        R, t = look_at(eye, target)
        cams.append(Camera(f"ir{i}", template.K.copy(), template.dist.copy(), R, t, template.width,
                           template.height, float(rate_hz)))
    return cams


def make_rig(layout="default", n_cameras: int | None = None, camera_rate_hz: float | None = None,
             imu_rate_hz: float | None = None, base: Rig | None = None) -> Rig:
    """A rig for the simulator, derived from ``base`` (default ``load_rig()``).

    Parameters
    ----------
    layout : str or array-like (M, 3)
        ``"default"`` (the base paddle's markers), a name of :data:`LAYOUTS`, or marker positions
        (m, paddle frame); generated layouts get :func:`led_axes`.
    n_cameras : int, optional
        2–8 cameras on :func:`camera_arc`; default the base rig's cameras.
    camera_rate_hz : float, optional
        Frame rate of every camera (60–240 Hz typical); also the rig's nominal optical rate.
    imu_rate_hz : float, optional
        IMU sample rate (200–1000 Hz typical).
    base : Rig, optional

    Returns
    -------
    Rig
        A new rig (``base`` is not modified).
    """
    rig = copy.deepcopy(base if base is not None else load_rig())
    if not (isinstance(layout, str) and layout == "default"):
        markers = LAYOUTS[layout] if isinstance(layout, str) else np.asarray(layout, dtype=float).reshape(-1, 3)
        rig.paddle.markers = markers.copy()
        rig.paddle.led_axis = led_axes(markers)
    rate = camera_rate_hz if camera_rate_hz is not None else rig.optical_rate_hz
    if n_cameras is not None:
        rig.cameras = camera_arc(int(n_cameras), rig.cameras[0], rate)
    for cam in rig.cameras:
        cam.rate_hz = float(rate)
    rig.optical_rate_hz = float(rate)
    if imu_rate_hz is not None:
        rig.imu.rate_hz = float(imu_rate_hz)
    return rig


def stagger_offset(rig: Rig) -> float:
    """Trigger offset (s) spreading the rig's N cameras evenly over one frame (camera ``i`` at ``i / N`` of a period)."""
    return 1.0 / (len(rig.cameras) * rig.optical_rate_hz)


def hide_marker(rec: Recording, marker: int, hidden, cameras=None) -> Recording:
    """A copy of a simulated recording without one marker's blobs where ``hidden(t)`` holds.

    Parameters
    ----------
    rec : Recording
        Needs ``markers`` and ``truth`` streams (a simulated session).
    marker : int
        Index of the paddle marker to hide.
    hidden : callable
        ``hidden(t) -> bool array`` for row times ``t`` (s).
    cameras : list of str, optional
        Hide it from these cameras only (default: all).

    Returns
    -------
    Recording
        The blobs within 2 px of the marker's true projection are removed in those rows.
    """
    df = rec.markers
    truth = Trajectory.from_frame(rec.truth).interpolate(df["t"].to_numpy())
    X = quat.rotate(truth.q, rec.rig.paddle.markers[marker]) + truth.p
    drop = np.zeros(len(df), dtype=bool)
    uv = df[["u", "v"]].to_numpy()
    for cam in rec.rig.cameras:
        if cameras is not None and cam.name not in cameras:
            continue
        rows = (df["camera"] == cam.name).to_numpy()
        near = np.linalg.norm(uv[rows] - cam.project(X[rows]), axis=1) < 2.0
        drop[np.flatnonzero(rows)[near]] = True
    drop &= np.asarray(hidden(df["t"].to_numpy()), dtype=bool)
    streams = dict(rec.streams, markers=df[~drop].reset_index(drop=True))
    return Recording(session=rec.session, rig=rec.rig, streams=streams)


def offset_camera_clocks(rec: Recording, offsets: dict) -> Recording:
    """A copy of a recording whose cameras stamp their frames on clocks of their own.

    Parameters
    ----------
    rec : Recording
        Needs a ``markers`` stream.
    offsets : dict
        Camera name → clock offset (s): that camera's stamps read ``true time + offset`` (its clock
        runs ``offset`` ahead of the IMU's). Cameras not named keep the common clock.

    Returns
    -------
    Recording
        markers.csv rows re-stamped (and re-sorted by time); ``session.json`` ``simulation``
        gains ``camera_clock_offsets_s``.
    """
    df = rec.markers.copy()
    shift = df["camera"].map(lambda name: float(offsets.get(name, 0.0))).to_numpy(dtype=float)
    df["t"] = df["t"].to_numpy(dtype=float) + shift
    df = df.sort_values("t", kind="stable").reset_index(drop=True)
    session = copy.deepcopy(rec.session)
    session.setdefault("simulation", {})["camera_clock_offsets_s"] = {c.name: float(offsets.get(c.name, 0.0))
                                                                      for c in rec.rig.cameras}
    return Recording(session=session, rig=rec.rig, streams=dict(rec.streams, markers=df))
