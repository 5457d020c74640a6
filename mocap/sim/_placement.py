"""Whether a rig's cameras see a simulated player's markers, and the rig's cameras turned to face a
player (private to :mod:`mocap.sim`).

The paddle's LEDs sit on one face (the forehand face). In a backhand that face turns towards the
player, in a forehand towards the opponent and the floor: cameras set up behind a backhand player
(``data/rigs/default.json`` and the generated arcs) see a forehand's LEDs from behind, and the
forehand rig's cameras in front of the player see a backhand's from behind. Both are placed right
for the style they were built for; what does not carry over is the face's direction.

:func:`facing_rig` moves a rig's camera set as one rigid body by the rotation that takes the other
style's hitting orientation (same hand) to this player's, about the point the cameras look at,
which it puts on the player's hitting area. Each camera then sees this player's LED face as it saw
the other style's: for a forehand the cameras come to stand low in front of the player (about over
the net), for a backhand high behind the player. Intrinsics, image size and rate are kept.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..base import rotations as quat
from ..io import Rig
from ._motion import STYLES, _frame_quaternion
from ._optics import frame_times, project_markers
from ._players import mirror_quaternion

IN_VIEW_MIN = 0.2
"""Fraction of frames in view below which a rig's cameras are said to hardly see the markers."""
_CHUNK = 65536
"""Frames evaluated at a time."""


def frames_in_view(motion, rig: Rig) -> tuple:
    """How many frames have at least two cameras that each see at least three markers.

    Ideal visibility (in front, inside the image, inside the LED cone; no dropouts, blackouts or
    merging) of every camera at the first camera's frame times ``k / rate`` (s).

    Returns
    -------
    (int, int)
        Frames in view, frames.
    """
    times = frame_times(rig.cameras[0], motion.duration)
    seen = 0
    for i in range(0, len(times), _CHUNK):
        state = motion.state(times[i:i + _CHUNK])
        cams = sum((project_markers(state, rig.paddle, cam)[1].sum(axis=1) >= 3).astype(int)
                   for cam in rig.cameras)
        seen += int(np.count_nonzero(cams >= 2))
    return seen, len(times)


def aim_point(rig: Rig) -> np.ndarray:
    """The point (m, world) nearest all cameras' optical axes in the least-squares sense, (3,)."""
    A, b = np.zeros((3, 3)), np.zeros(3)
    for cam in rig.cameras:
        d = cam.R[2]                           # optical axis (world), the camera's +z
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ cam.center
    return np.linalg.lstsq(A, b, rcond=None)[0]


def hit_frame(style: str, handed: str = "right") -> np.ndarray:
    """Paddle → world rotation (3, 3) of the reference hitting orientation of a style and hand."""
    q = _frame_quaternion(STYLES[style]["hit_y"], STYLES[style]["hit_z"])
    return quat.to_matrix(mirror_quaternion(q) if handed == "left" else q)


def facing_rig(rig: Rig, style: str, handed: str, centre) -> Rig:
    """A copy of ``rig`` whose cameras face the LED face of ``style`` strokes (see the module docstring).

    Parameters
    ----------
    rig : Rig
        Built for the other style (its cameras aim at that style's hitting area).
    style : {"backhand", "forehand"}
        The player's style.
    handed : {"right", "left"}
    centre : array-like (3,)
        The player's hitting-area centre (m, world).
    """
    other = "forehand" if style == "backhand" else "backhand"
    turn = hit_frame(style, handed) @ hit_frame(other, handed).T      # other style's hit frame → this one's
    pivot = aim_point(rig)
    cams = []
    for cam in rig.cameras:
        eye = np.asarray(centre, float) + turn @ (cam.center - pivot)
        R = cam.R @ turn.T                                             # world → camera
        cams.append(replace(cam, R=R, t=-R @ eye))
    return replace(rig, cameras=cams)
