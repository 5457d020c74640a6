"""Per-camera pixel streams of a recording: ``markers.csv`` (IR blobs) and ``ball2d.csv`` (ball
detections), ``t,camera,u,v``, both checked by the same rules (recording v1: ball2d.csv is "like
markers.csv").

Rules (each violation raises :class:`mocap.base.InputError` naming file, 1-based data row, field):
``camera`` names a camera of ``session.json``; times (s) never decrease over the file (the rows of
one camera frame share its time); ``u,v`` (px, raw image, OpenCV convention) both given or both
empty, finite, inside the camera's image; a frame in which the camera saw nothing is one row with
``u,v`` empty, alone in its frame; no detection twice in one frame; not every detection of a camera
within 1 px of the corner (normalised coordinates); each camera's frame times follow its ``rate_hz``
(:func:`mocap.io._plausible.check_rate`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..base import InputError
from ._csv import all_or_none_empty, first_true, require_increasing
from ._plausible import MERGE_RATIO, check_rate

SESSION_FILE = "session.json"
NORMALISED_MIN = 10
"""Detections of one camera needed before all of them within [-1, 1] px reads as normalised coordinates."""


def check_pixel_stream(frame, path: Path, rig, session: dict, what: str = "blob") -> None:
    """Validate a ``t,camera,u,v`` stream already parsed (``camera`` categorical, float64 others).

    Parameters
    ----------
    frame : DataFrame
        The parsed stream, one row per detection (or per empty camera frame).
    path : Path
        The file (for the messages).
    rig : Rig
        Its cameras give the names, image sizes (px) and frame rates (Hz).
    session : dict
        session.json (whether a camera's ``rate_hz`` is declared).
    what : str
        What a row detects, for the messages (``"blob"``, ``"ball"``).
    """
    cam = frame["camera"]
    codes = cam.cat.codes.to_numpy()
    if (i := first_true(codes < 0)) is not None:
        raise InputError("empty camera name", file=path, row=i + 1, field="camera")
    known = rig.camera_names
    categories = list(cam.cat.categories)
    for k, name in enumerate(categories):
        if str(name) not in known:
            i = first_true(codes == k)
            raise InputError(f"unknown camera {str(name)!r} (session.json cameras: {', '.join(known) or 'none'})",
                             file=path, row=i + 1, field="camera")
    empty = all_or_none_empty(frame, path, ("u", "v"))
    t = frame["t"].to_numpy()
    require_increasing(t, path, strict=False)      # one clock: rows in time order over all cameras
    u = frame["u"].to_numpy()
    v = frame["v"].to_numpy()
    for k, name in enumerate(categories):
        # one camera at a time; temporaries are freed as soon as a check is done (memory: a
        # 1-hour session must not be held twice), file rows are looked up only on error
        sel = codes == k
        _check_camera(t[sel], u[sel], v[sel], empty[sel], lambda i, sel=sel: int(np.flatnonzero(sel)[i]) + 1,
                      rig.camera(str(name)), path, rig, session, what)


def _check_camera(tk, uk, vk, ek, row_of, camera, path, rig, session, what) -> None:
    """The rows of one camera (times ``tk`` (s), pixels ``uk, vk`` (px), empty mask ``ek``);
    ``row_of(i)``: the file row of the camera's ``i``-th row."""
    frame_id = np.empty(len(tk), dtype=np.int32 if len(tk) < 2 ** 31 else np.int64)
    if len(tk):
        frame_id[0] = 0
        np.cumsum(np.diff(tk) > 0, out=frame_id[1:])
    _camera_rate(tk, camera, path, rig, session)
    for a, size, field in ((uk, camera.width, "u"), (vk, camera.height, "v")):
        outside = ~ek & ~((a >= -1.5) & (a <= size + 0.5))
        if (i := first_true(outside)) is not None:
            raise InputError(f"{what} ({uk[i]:.6g}, {vk[i]:.6g}) px lies outside the {camera.width}x"
                             f"{camera.height} image of camera {camera.name!r}", file=path, row=row_of(i), field=field)
    seen = ~ek
    if seen.sum() >= NORMALISED_MIN and camera.width > 4 and camera.height > 4 \
            and max(np.abs(uk[seen]).max(), np.abs(vk[seen]).max()) <= 1.0:
        raise InputError(f"every {what} of camera {camera.name!r} lies within 1 px of the image's corner: normalised "
                         "coordinates (fractions of the image, or x/z in the camera frame)? u,v must be pixels of the "
                         f"raw (distorted) {camera.width}x{camera.height} image", file=path,
                         row=row_of(int(np.flatnonzero(seen)[0])), field="u,v")
    if len(tk) < 2:
        return
    sizes = np.bincount(frame_id)
    lonely = ek & (sizes[frame_id] > 1)
    if (i := first_true(lonely)) is not None:
        raise InputError(f"an empty 'camera saw nothing' row shares its frame with detected {what}s",
                         file=path, row=row_of(i), field="u")
    del lonely
    dup = _first_duplicate(frame_id, uk, vk, ek, sizes)
    if dup is not None:
        raise InputError(f"duplicate {what}: camera {camera.name!r} at t = {float(tk[dup])!r} already has "
                         f"a {what} at this pixel", file=path, row=row_of(dup), field="u")


def _camera_rate(t, camera, path, rig, session) -> None:
    """One camera's frame times against its ``rate_hz`` (without one: its default, held only where
    frames would merge)."""
    i = rig.camera_names.index(camera.name)
    declared = "rate_hz" in session["cameras"][i]
    check_rate(t, camera.rate_hz, path, path.parent / SESSION_FILE, f"cameras[{i}].rate_hz",
               declared=declared, default_low=MERGE_RATIO)


_SMALL_FRAME = 8
"""Frames with up to this many detections are checked for duplicates by shifted comparison."""


def _first_duplicate(frame_id, u, v, empty, sizes):
    """Index of the first row repeating an earlier (frame, u, v) of the same camera, or None.

    Rows of a frame are contiguous; detections within ``_SMALL_FRAME`` rows of each other are
    compared by shifted arrays (a few vectorised passes), larger frames by sorting just their rows.
    """
    hits = []
    for r in range(1, min(int(sizes.max()), _SMALL_FRAME + 1)):
        same = frame_id[r:] == frame_id[:-r]
        same &= u[r:] == u[:-r]
        same &= v[r:] == v[:-r]
        same &= ~empty[r:]
        if (i := first_true(same)) is not None:
            hits.append(i + r)
    if sizes.max() > _SMALL_FRAME + 1:
        big = np.flatnonzero(sizes[frame_id] > _SMALL_FRAME + 1)
        order = np.lexsort((big, v[big], u[big], frame_id[big]))
        fb, ub, vb = frame_id[big][order], u[big][order], v[big][order]
        same = (np.diff(fb) == 0) & (np.diff(ub) == 0) & (np.diff(vb) == 0) & ~empty[big][order][1:]
        hits.extend(int(big[order[i + 1]]) for i in np.flatnonzero(same)[:1])
    return min(hits) if hits else None
