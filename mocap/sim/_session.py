"""Simulated paddle rig: strokes against a pitching machine, with exact ground truth.

:func:`simulate_session` builds an in-memory v1 :class:`~mocap.io.Recording` with the
streams ``imu`` (imu.csv), ``markers`` (markers.csv, unlabelled 2-D blobs), ``truth``
(truth.csv) and ``strokes`` (truth_strokes.csv); :func:`simulate` writes one atomically (with
``frames=True`` also 8-bit IR frames, :func:`render_frames`).

Motion
------
A player (right-handed by default) plays a series of strokes, each
``ready (rest) → backswing → forward swing → hit → follow-through → return to rest``, 1–2 s long,
separated by rests of 0.5–3 s in which the hand sways by a few mm and a few tenths of a degree.
Position and orientation are piecewise quintic Hermite splines through via poses (C2); the
orientation is ``q_ref ⊗ exp(r(t))`` with a quintic spline ``r(t)``. Velocities, accelerations,
angular velocities and angular accelerations are the analytic derivatives of the splines.
Level ``normal``: peak paddle speed 3–7.5 m/s; ``vigorous``: 7–15 m/s and up to ~2700 °/s, so
the accelerometer (±16 g) and the gyro (±2000 °/s) saturate on some strokes.

Stroke labels (truth_strokes.csv, scored by segmentation)
---------------------------------------------------------
``t_start`` is the time the stroke's motion leaves the rest pose: the last knot of the rest
sway, where velocity and acceleration of the stroke spline are exactly zero; ``t_end`` is the
time the return motion arrives at the next rest pose (velocity and acceleration exactly zero
again); in between there is no rest. Speed rises from 0 like a min-jerk start (∝ τ², with
the acceleration growing linearly), so a 0.1 m/s speed threshold crosses about 25–40 ms after
``t_start`` (and before ``t_end``).
During rests the paddle-origin speed stays below ~0.05 m/s. Strokes are numbered from 0.

Sensors
-------
IMU (see :mod:`mocap.sim._imu`): specific force at the IMU point
``a + α × r + ω × (ω × r) − g`` and body angular velocity, rotated into the sensor frame
(``paddle.imu.quaternion`` sensor → paddle), plus turn-on bias, bias random walk, white noise
``density · √rate``, clipping at the ranges, 16-bit quantisation and timestamp jitter. The
sensor samples on its regular clock ``k / rate``; truth.csv is sampled at these instants,
imu.csv carries the jittered stamps.

Cameras (see :mod:`mocap.sim._optics`): by default all cameras are synchronous, frame ``k`` at
``k / rate_hz`` (s) on the common clock, so rows of different cameras share frame times;
``camera_offset`` staggers the cameras' triggers (camera ``i`` at ``+ i · camera_offset``).
Projection with distortion, pixel noise, the LED emission cone, random dropouts (runs of ~3
frames per marker), markers closer than 2.5 px merged into one blob, spurious reflections;
``occlusion`` > 0 adds one total optical blackout of that length inside every stroke (no blobs
at all, listed in ``session["simulation"]["blackouts"]``).

Frames (see :func:`render_frames`): blurred bright blobs on a dark noisy background, motion blur
over the exposure, occasional large bright distractors that are not markers.

Everything is drawn from ``numpy.random.default_rng`` streams spawned from ``seed``: the same
arguments give byte-identical files. ``session["simulation"]`` records the arguments, the
blackout intervals, the IMU turn-on biases (sensor frame) and the hit times and points.

Rigs: the default rig's cameras stand behind the player, so they see the LEDs (on the forehand
face) during backhand strokes. In a forehand the forehand face turns towards the opponent, so
with ``rig=None`` a ``forehand`` session uses ``data/rigs/forehand.json``, whose cameras stand in
front of the player. An explicit rig built for the other style has its camera set turned to face
this player's LED face (``place_cameras="auto"``, :mod:`mocap.sim._placement`) when its cameras
would see the markers in almost no frame; ``place_cameras="rig"`` keeps them as given.
"""
from __future__ import annotations

import warnings
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from . import _imu, _motion, _optics
from ._placement import IN_VIEW_MIN, facing_rig, frames_in_view
from ._players import Player
from ..base import InputError
from ..base import Trajectory, write_csv
from ..io import DEFAULT_FILES, STREAM_COLUMNS, Recording
from ..io import DATA_DIR, DEFAULT_RIG, Rig, load_rig
from ..base import TRAJECTORY_COLUMNS as TRUTH_COLUMNS

__all__ = ["simulate_session", "simulate", "render_frames", "STYLES", "LEVELS"]

STYLES = tuple(_motion.STYLES)
STYLE_RIGS = {"backhand": DEFAULT_RIG, "forehand": DATA_DIR / "rigs" / "forehand.json"}
"""Rig used for each stroke style when no rig is given (cameras where they see the LED face)."""
LEVELS = tuple(_motion.LEVELS)

DEFAULT_PIXEL_NOISE = 0.25
"""Blob position noise (px, standard deviation per coordinate)."""
DEFAULT_DROPOUT_RATE = 0.01
"""Probability that a visible marker is missed in one camera frame."""
DEFAULT_SPURIOUS_RATE = 0.02
"""Mean number of spurious reflections per camera frame."""
_CHUNK = 65536
"""IMU samples evaluated at a time."""


def _blackouts(rng, strokes: np.ndarray, occlusion: float) -> list:
    """One ``[t0, t0 + occlusion)`` blackout inside each stroke (the whole stroke if shorter)."""
    if occlusion <= 0:
        return []
    out = []
    for t0, t1 in strokes:
        span = t1 - t0
        if occlusion >= span:
            out.append((float(t0), float(t1)))
        else:
            start = t0 + rng.uniform(0.0, span - occlusion)
            out.append((float(start), float(start + occlusion)))
    return out


def _check_arguments(rig, occlusion, spurious_rate, dropout_rate, pixel_noise, camera_offset, place_cameras) -> None:
    """ValueError for arguments of :func:`simulate_session` out of range."""
    if place_cameras not in ("auto", "rig"):
        raise ValueError(f"place_cameras must be 'auto' or 'rig', got {place_cameras!r}")
    if occlusion < 0 or not np.isfinite(occlusion):
        raise ValueError("occlusion must be a non-negative number of seconds")
    for name, value in (("spurious_rate", spurious_rate), ("dropout_rate", dropout_rate),
                        ("pixel_noise", pixel_noise)):
        if not (value >= 0 and np.isfinite(value)):
            raise ValueError(f"{name} must be non-negative")
    period = min((1.0 / c.rate_hz for c in rig.cameras), default=np.inf)
    if not (camera_offset >= 0 and (len(rig.cameras) - 1) * camera_offset < period):
        raise ValueError("camera_offset must be >= 0 and every camera's offset below one frame period")
    if dropout_rate > 1:
        raise ValueError("dropout_rate must be at most 1")


def _imu_and_truth(motion, rig, rng, noise, bias) -> tuple:
    """imu.csv and truth.csv frames at the IMU's regular sample instants, and the IMU's errors."""
    spec = rig.imu
    n_imu = int(np.floor(motion.duration * spec.rate_hz + 1e-9)) + 1
    t_imu = np.arange(n_imu) / spec.rate_hz
    block = np.empty((n_imu, 19))
    for i in range(0, n_imu, _CHUNK):                # bounded memory for hour-long sessions
        st = motion.state(t_imu[i:i + _CHUNK])
        block[i:i + _CHUNK] = np.column_stack([st["p"], st["q"], st["v"], st["w"],
                                               *_imu.ideal_imu(st, rig.gravity, rig.paddle.imu_position,
                                                               rig.paddle.imu_quaternion)])
    gyro, accel = block[:, 13:16], block[:, 16:19]
    t_stamp, gyro, accel, errors = _imu.add_errors(rng, t_imu, gyro, accel, spec, noise=noise, bias=bias)
    imu = pd.DataFrame(np.column_stack([t_stamp, gyro, accel]), columns=STREAM_COLUMNS["imu"])
    truth = pd.DataFrame(np.column_stack([t_imu, block[:, 0:13]]), columns=TRUTH_COLUMNS)
    return imu, truth, errors


def _markers(motion, rig, rng_optics, rng_order, blackouts, camera_offset, pixel_noise, dropout_rate,
             spurious_rate) -> pd.DataFrame:
    """markers.csv: every camera's blobs (camera ``i`` triggered ``i · camera_offset`` s late)."""
    times, blobs = [], []
    for cam in rig.cameras:
        tc = _optics.frame_times(cam, motion.duration, len(times) * float(camera_offset))
        uv, visible = _optics.project_markers(motion.state(tc), rig.paddle, cam)
        blobs.append(_optics.camera_blobs(rng_optics, cam, tc, uv, visible, pixel_noise, dropout_rate,
                                          spurious_rate, blackouts))
        times.append(tc)
    return _optics.markers_frame(rng_order, rig.cameras, times, blobs)


def simulate_session(rig: Rig | None = None, n_strokes: int = 50, seed: int = 0, style: str = "backhand",
                     level: str = "normal", occlusion: float = 0.0,
                     spurious_rate: float = DEFAULT_SPURIOUS_RATE, dropout_rate: float = DEFAULT_DROPOUT_RATE,
                     pixel_noise: float = DEFAULT_PIXEL_NOISE, noise: bool = True, imu_bias: bool = True,
                     hit_center=None, camera_offset: float = 0.0, progress=None,
                     player: Player | None = None, place_cameras: str = "auto") -> Recording:
    """Simulate a session of strokes in memory.

    Parameters
    ----------
    rig : Rig, optional
        Capture rig; default ``load_rig(DEFAULT_RIG)``. Needs markers and cameras for the
        markers stream (without cameras no markers stream is produced).
    n_strokes : int
        Number of strokes (≥ 1).
    seed : int
        Seed of all random draws.
    style : {"backhand", "forehand"}
        Right-handed stroke type.
    level : {"normal", "vigorous"}
        Peak paddle speed 3–7.5 m/s, or 7–15 m/s with IMU saturation on some strokes.
    occlusion : float
        Length (s) of one total optical blackout inside every stroke; 0 = none.
    spurious_rate : float
        Mean number of spurious reflections per camera frame.
    dropout_rate : float
        Probability that a visible marker is missed in a camera frame.
    pixel_noise : float
        Blob noise (px, standard deviation per coordinate).
    noise : bool
        False switches off all random sensor errors (IMU white noise, bias walk, timestamp jitter,
        pixel noise, dropouts, spurious blobs) for exact consistency checks. The motion itself is
        still random (drawn from ``seed``).
    imu_bias : bool
        Draw IMU turn-on biases (False: zero bias).
    hit_center : array-like (3,), optional
        Centre of the hitting area (m, table frame); default per style
        (backhand: (-0.30, 0.15, 0.25)).
    camera_offset : float
        Trigger offset (s) between consecutive cameras: camera ``i`` captures at
        ``k / rate_hz + i · camera_offset``. Default 0: all cameras synchronous.
    progress : callable, optional
        Called as ``progress(done, total)`` after each of the simulation steps.
    player : Player, optional
        Who plays (:class:`mocap.sim.Player`): its style replaces ``style``; ``hit_center`` is
        ignored. None = the default right-handed player of ``style``.
    place_cameras : {"auto", "rig"}
        ``"auto"``: when fewer than :data:`IN_VIEW_MIN` of the frames have two cameras that each
        see three markers and the rig's camera set turned to face this player's LED face
        (:func:`mocap.sim.facing_rig`) sees more, the turned cameras are used (a warning says so;
        session.json holds them). ``"rig"``: the rig's cameras as given. Either way a warning
        follows when the markers are in view in fewer than that fraction of the frames, and
        ``session["simulation"]["frames_in_view"]`` says how many were (absent when enough were).

    Returns
    -------
    Recording
        Streams ``imu``, ``markers`` (if the rig has cameras and markers), ``truth``, ``strokes``;
        ``session`` = ``rig.to_session()`` + ``files`` + ``simulation`` metadata.
    """
    style = player.style if player is not None else style
    if rig is None:
        rig = load_rig(STYLE_RIGS.get(style, DEFAULT_RIG))
    _check_arguments(rig, occlusion, spurious_rate, dropout_rate, pixel_noise, camera_offset, place_cameras)
    report = progress or (lambda done, total: None)
    seeds = np.random.SeedSequence(int(seed)).spawn(4)
    rng_motion, rng_imu, rng_optics, rng_order = (np.random.default_rng(s) for s in seeds)

    if player is None:
        motion = _motion.generate_motion(rng_motion, int(n_strokes), style, level, hit_center)
    else:
        motion = player.motion(rng_motion, int(n_strokes), level)
    handed = player.handed if player is not None else "right"
    rig, in_view = _placed(rig, motion, style, handed, place_cameras)
    report(1, 4)

    imu, truth, errors = _imu_and_truth(motion, rig, rng_imu, noise, imu_bias)
    strokes = pd.DataFrame({"stroke": np.arange(len(motion.strokes)),
                            "t_start": motion.strokes[:, 0], "t_end": motion.strokes[:, 1]})
    streams = {"imu": imu}
    report(2, 4)

    blackouts = _blackouts(rng_optics, motion.strokes, float(occlusion))
    if rig.cameras and len(rig.paddle.markers):
        streams["markers"] = _markers(motion, rig, rng_optics, rng_order, blackouts, camera_offset,
                                      pixel_noise if noise else 0.0, dropout_rate if noise else 0.0,
                                      spurious_rate if noise else 0.0)
    streams["truth"] = truth
    streams["strokes"] = strokes
    report(3, 4)

    session = _session_json(rig, streams, motion, blackouts, errors, player, in_view, dict(
        seed=int(seed), n_strokes=int(n_strokes), style=style, level=level, occlusion=float(occlusion),
        spurious_rate=float(spurious_rate), dropout_rate=float(dropout_rate), pixel_noise=float(pixel_noise),
        noise=bool(noise), camera_offset=float(camera_offset)))
    report(4, 4)
    return Recording(session=session, rig=rig, streams=streams)


def _placed(rig, motion, style, handed, place_cameras) -> tuple:
    """The rig whose cameras the session uses and session.json's ``frames_in_view`` entry (see
    ``simulate_session(place_cameras=...)``), None when the rig's cameras see the markers in enough
    frames (the recording is then as before); warnings when the cameras are moved or hardly see the markers."""
    if not (rig.cameras and len(rig.paddle.markers)):
        return rig, None
    seen, frames = frames_in_view(motion, rig)
    if seen >= IN_VIEW_MIN * frames:
        return rig, None
    info = {"frames": frames, "in_view": seen, "cameras_moved": False,
            "rule": "frames in which at least two cameras each see at least three markers (ideal visibility)"}
    who = f"{handed}-handed {style}"
    if place_cameras == "auto":
        turned = facing_rig(rig, style, handed, motion.hit_points.mean(axis=0))
        seen_turned = frames_in_view(motion, turned)[0]
        if seen_turned > seen:
            warnings.warn(f"the rig's cameras see this {who} player's markers in {seen} of {frames} frames "
                          f"(the LED face turns away from them): the camera set is turned to face the player "
                          f"as it faces the other stroke style ({seen_turned} frames in view; session.json "
                          f"holds the moved cameras; --place-cameras rig keeps the rig's own)", stacklevel=3)
            info.update(in_view=seen_turned, cameras_moved=True, in_view_as_given=seen)
            rig, seen = turned, seen_turned
    if seen < IN_VIEW_MIN * frames:
        warnings.warn(f"only {seen} of {frames} frames ({100 * seen / max(frames, 1):.1f} %) have two cameras "
                      f"that each see three markers of this {who} player: fuse will fail or track poorly; "
                      f"use a rig whose cameras face the LED face (data/rigs/forehand.json for forehands, "
                      f"default.json for backhands), another player or style, or move the cameras", stacklevel=3)
    return rig, info


def _session_json(rig, streams, motion, blackouts, errors, player, in_view, settings: dict) -> dict:
    """session.json of a simulated recording: the rig, the files present and the simulation settings."""
    session = rig.to_session()
    session["description"] = (f"strokelab simulated session: {settings['n_strokes']} {settings['level']} "
                              f"{settings['style']} strokes, seed {settings['seed']}")
    session["files"] = {role: DEFAULT_FILES[role] for role in STREAM_COLUMNS if role in streams}
    session["simulation"] = {
        "generator": "mocap.simulate",
        "seed": settings["seed"], "n_strokes": settings["n_strokes"], "style": settings["style"],
        "level": settings["level"], "occlusion": settings["occlusion"], "spurious_rate": settings["spurious_rate"],
        "dropout_rate": settings["dropout_rate"], "pixel_noise": settings["pixel_noise"],
        "noise": settings["noise"], "camera_offset": settings["camera_offset"],
        "camera_sync": "camera i captures frame k at k / rate_hz + i * camera_offset (s)",
        "blackouts": [list(b) for b in blackouts],
        "imu_turn_on_bias": {"gyro": errors.gyro_bias0.tolist(), "accel": errors.accel_bias0.tolist(),
                             "frame": "sensor"},
        "hit_times": motion.hit_times.tolist(),
        "hit_points": motion.hit_points.tolist(),
    }
    if player is not None:
        session["simulation"]["player"] = player.to_dict()
    if in_view is not None:
        session["simulation"]["frames_in_view"] = in_view
    return session


def simulate(out: str | Path, rig: Rig | str | Path | None = None, n_strokes: int = 50, seed: int = 0,
             frames: bool = False, progress=None, **kwargs) -> Recording:
    """Simulate a session and write it to the new folder ``out`` atomically.

    Parameters
    ----------
    out : str or Path
        Recording folder to create; FileExistsError if it exists (nothing is written).
    rig : Rig, str or Path, optional
        Rig or rig-file path; default rig if None.
    n_strokes, seed
        See :func:`simulate_session`.
    frames : bool
        Also render IR frames into ``out/frames/`` (:func:`render_frames`).
    progress : callable, optional
        ``progress(done, total)``: the simulation steps, then (``frames=True``) the frames rendered.
    **kwargs
        Further :func:`simulate_session` parameters (style, level, occlusion, ...).

    Returns
    -------
    Recording
        The simulated recording (``path`` set to ``out``).
    """
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"{out}: already exists (will not overwrite)")
    if rig is not None and not isinstance(rig, Rig):
        rig = load_rig(rig)
    if frames and rig is not None and not (rig.cameras and len(rig.paddle.markers)):
        raise InputError("the rig needs cameras and paddle markers to render frames", field="cameras")
    rec = simulate_session(rig, n_strokes=n_strokes, seed=seed, progress=progress, **kwargs)
    extra = None
    if frames:
        extra = lambda tmp: render_frames(rec, tmp, seed=seed, progress=progress)
    rec.save(out, extra=extra)
    rec.path = out
    return rec


def render_frames(rec: Recording, folder: str | Path, exposure: float = 0.002, seed: int = 0,
                  cameras=None, t_range=None, distractor_rate: float = 0.01, chunk: int = 16,
                  progress=None) -> dict:
    """Render 8-bit IR frames of a recording's blobs into ``folder/frames/<camera>/``.

    Each camera frame of markers.csv becomes ``<index:06d>.png`` (grayscale, camera size, index =
    the frame's position in that camera's sequence) listed in ``times.csv`` (``index, t``). Every
    blob of markers.csv is drawn as a blurred bright spot whose intensity centroid is the blob
    position; marker blobs are smeared along their truth motion over ``exposure`` (motion blur)
    and are dimmer towards the edge of the LED's emission cone; spurious ones stay still. The
    background is dark (a faint glow, vignetting) with read noise; occasional large bright
    distractors (not markers, not in markers.csv) are added. Files are written into ``folder``
    directly: pass the temporary folder of :meth:`Recording.save` (``extra=``) or another new
    folder — never an existing recording.

    Parameters
    ----------
    rec : Recording
        Needs a markers stream; truth (if present) gives the motion blur.
    folder : str or Path
        Where ``frames/`` is created.
    exposure : float
        Exposure time (s), centred on the frame time.
    seed : int
        Seed of the background noise and distractors.
    cameras : list of str, optional
        Cameras to render (default all with blobs).
    t_range : (float, float), optional
        Only frames with ``t0 <= t <= t1``.
    distractor_rate : float
        Probability of a large bright distractor per frame.
    chunk : int
        Frames rendered per vectorised batch (memory ≈ chunk × 1.2 MB × 3).
    progress : callable, optional
        ``progress(done, total)`` in frames.

    Returns
    -------
    dict of str → DataFrame
        ``index, t`` per camera rendered (also set as ``rec.frames``).
    """

    markers = rec.markers
    if markers is None:
        raise ValueError("render_frames needs a recording with a markers stream")
    folder = Path(folder)
    truth = Trajectory.from_frame(rec.truth) if rec.truth is not None else None
    names = list(cameras) if cameras is not None else [c for c in rec.rig.camera_names
                                                         if (markers["camera"] == c).any()]
    groups = {}
    total = 0
    for name in names:
        rows = markers[markers["camera"] == name]
        t_all = rows["t"].to_numpy()
        t_frames, start = np.unique(t_all, return_index=True)
        index = np.arange(len(t_frames))
        if t_range is not None:
            keep = (t_frames >= t_range[0]) & (t_frames <= t_range[1])
        else:
            keep = np.ones(len(t_frames), bool)
        uv = rows[["u", "v"]].to_numpy()
        bounds = np.append(start, len(t_all))
        groups[name] = (t_frames, index, keep, uv, bounds)
        total += int(keep.sum())
    rng = np.random.default_rng(np.random.SeedSequence(int(seed)).spawn(5)[4])
    done = 0
    out = {}
    for name in names:
        cam = rec.rig.camera(name)
        t_frames, index, keep, uv, bounds = groups[name]
        target = folder / "frames" / name
        target.mkdir(parents=True, exist_ok=True)
        sel = np.nonzero(keep)[0]
        ambient = _optics.ambient_image(rng, cam)
        for c0 in range(0, len(sel), chunk):
            ids = sel[c0:c0 + chunk]
            blobs = [uv[bounds[i]:bounds[i + 1]] for i in ids]
            blobs = [b[np.isfinite(b).all(axis=1)] for b in blobs]
            streaks, gains = _optics.blob_streaks(cam, rec.rig.paddle, t_frames[ids], blobs, truth,
                                                      exposure, 7)
            images = _optics.render_chunk(rng, cam, streaks, gains, ambient,
                                              distractor_rate=distractor_rate)
            for i, image in zip(ids, images):
                if not cv2.imwrite(str(target / f"{int(index[i]):06d}.png"), image):
                    raise OSError(f"could not write frame {index[i]} of {name} into {target}")
            done += len(ids)
            if progress is not None:
                progress(done, total)
        times = pd.DataFrame({"index": index[sel], "t": t_frames[sel]})
        write_csv(target / "times.csv", times)
        out[name] = times
    rec.frames = out
    return out
