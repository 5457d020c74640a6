"""A population of simulated players (private to :mod:`mocap.sim`).

A :class:`Player` says who plays the simulated strokes: body height, hand, stroke type, where the
player stands and how big and fast the strokes are. :meth:`Player.motion` draws a session with
:func:`mocap.sim._motion.generate_motion` (the right-handed stroke model) and changes it in three
ways, each exact for the analytic splines:

* **stance and height** move the centre of the hitting area: ``stance_back`` m behind the end line
  (the default player's paddle meets the ball 0.30 m behind it from a stance 0.5 m behind), ``stance_side``
  m to the player's left (+y, table frame), and ``0.55 (height − 1.75)`` m up (the hitting area sits at
  about elbow height, 0.55 of the body height below the shoulder line scaling with it);
* **stroke size** scales the backswing and follow-through offsets by ``stroke_scale · height / 1.75``
  (the arm's length grows with the body); **hit speed** (m/s) narrows the level's peak-speed
  range to ±10 % around it;
* a **left-handed** player is the mirror image of a right-handed one in the table's x–z plane
  (y → −y): positions ``M p`` and orientations ``M R N`` with ``M = diag(1, −1, 1)`` and
  ``N = diag(−1, 1, 1)`` (the paddle's handle → tip axis y and face normal z are the mirror images
  of the right-hander's; x = y × z keeps the frame right-handed). The rotation-vector spline of
  :class:`~mocap.sim.Motion` then maps linearly: ``r' = diag(1, −1, −1) r`` (body frame of the
  mirrored ``q_ref``).

The default player (:data:`PLAYERS` ``["default"]``) draws exactly the same random numbers as
:func:`generate_motion` called directly, so a session without a player is unchanged byte for byte.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from ..base import QuinticSpline
from ..base import rotations as quat
from ._motion import LEVELS, STYLES, Motion, generate_motion

MIRROR = np.diag([1.0, -1.0, 1.0])
"""Reflection of the table frame in its x–z plane (y → −y)."""
PADDLE_FLIP = np.diag([-1.0, 1.0, 1.0])
"""Paddle-frame reflection that keeps the mirrored paddle frame right-handed (x → −x)."""
ROTVEC_MIRROR = np.array([1.0, -1.0, -1.0])
"""How a body-frame rotation vector of the orientation spline changes under the mirror."""

DEFAULT_HEIGHT = 1.75
DEFAULT_STANCE_BACK = 0.5
HEIGHT_TO_HIT = 0.55
"""Rise of the hitting area (m) per metre of body height."""

RANGES = {"height": (1.55, 1.95), "stance_back": (0.2, 0.8), "stance_side": (-0.4, 0.4),
          "stroke_scale": (0.7, 1.5), "hit_speed": (2.0, 8.0)}
"""Allowed range of each numeric setting (m, m, m, ×, m/s)."""


def mirror_quaternion(q: np.ndarray) -> np.ndarray:
    """Orientations ``M R N`` (mirrored paddle → world) of quaternions ``q`` (..., 4)."""
    R = quat.to_matrix(q)
    return quat.from_matrix(MIRROR @ R @ PADDLE_FLIP)


def mirror_motion(motion: Motion) -> Motion:
    """The mirror image of a motion in the table's x–z plane (see the module docstring)."""
    def rebuilt(spline, sign):
        x, v, a = spline.evaluate(spline.t, 2)
        # a Hermite spline is linear in its knot data: the knots' mirror images give the mirror image
        return QuinticSpline(spline.t, x * sign, v * sign, a * sign)

    q_ref = mirror_quaternion(motion.q_ref)
    return Motion(rebuilt(motion.position, np.diag(MIRROR)), rebuilt(motion.rotation, ROTVEC_MIRROR),
                  q_ref, motion.strokes.copy(), motion.hit_times.copy(), motion.hit_points * np.diag(MIRROR),
                  motion.duration)


@dataclass(frozen=True)
class Player:
    """Who plays the simulated strokes.

    Attributes
    ----------
    name : str
    height : float
        Body height (m), 1.55–1.95.
    handed : {"right", "left"}
    style : {"backhand", "forehand"}
    stance_back : float
        Stance behind the end line (m), 0.2–0.8.
    stance_side : float
        Sideways offset of the stance (m, along the table frame's +y), ±0.4.
    stroke_scale : float
        Stroke size factor, 0.7–1.5.
    hit_speed : float or None
        Paddle speed at the hit (m/s), 2–8; None = the level's range.
    """

    name: str = "default"
    height: float = DEFAULT_HEIGHT
    handed: str = "right"
    style: str = "backhand"
    stance_back: float = DEFAULT_STANCE_BACK
    stance_side: float = 0.0
    stroke_scale: float = 1.0
    hit_speed: float | None = None

    def __post_init__(self):
        if self.handed not in ("right", "left"):
            raise ValueError(f"handed must be 'right' or 'left', got {self.handed!r}")
        if self.style not in STYLES:
            raise ValueError(f"style must be one of {sorted(STYLES)}, got {self.style!r}")
        for key, (lo, hi) in RANGES.items():
            value = getattr(self, key)
            if value is not None and not (lo - 1e-9 <= value <= hi + 1e-9):
                raise ValueError(f"{key} must be in [{lo}, {hi}], got {value}")

    @property
    def is_default_body(self) -> bool:
        """True when the player changes nothing of :func:`generate_motion`'s right-handed default."""
        return (self.height == DEFAULT_HEIGHT and self.handed == "right" and self.stance_back == DEFAULT_STANCE_BACK
                and self.stance_side == 0.0 and self.stroke_scale == 1.0 and self.hit_speed is None)

    def hit_center(self) -> np.ndarray:
        """Centre of the right-handed hitting area (m, table frame) before any mirror."""
        c = np.array(STYLES[self.style]["center"], float)
        side = self.stance_side if self.handed == "right" else -self.stance_side
        return c + np.array([-(self.stance_back - DEFAULT_STANCE_BACK), side,
                             HEIGHT_TO_HIT * (self.height - DEFAULT_HEIGHT)])

    def level_overrides(self, level: str) -> dict:
        """The changes to :data:`LEVELS` ``[level]`` this player makes (empty for the default)."""
        out = {}
        size = self.stroke_scale * self.height / DEFAULT_HEIGHT
        if size != 1.0:
            out["scale"] = LEVELS[level]["scale"] * size
        if self.hit_speed is not None:
            out["speed"] = (0.9 * self.hit_speed, 1.1 * self.hit_speed)
        return out

    def motion(self, rng: np.random.Generator, n_strokes: int, level: str = "normal") -> Motion:
        """A session of this player's strokes (see the module docstring)."""
        if self.is_default_body:
            return generate_motion(rng, n_strokes, self.style, level)
        motion = generate_motion(rng, n_strokes, self.style, level, self.hit_center(),
                                 level_overrides=self.level_overrides(level))
        return mirror_motion(motion) if self.handed == "left" else motion

    def to_dict(self) -> dict:
        return asdict(self)


PLAYERS = {
    "default": Player(),
    "left": Player("left", handed="left"),
    "tall": Player("tall", height=1.95, stance_back=0.7, stroke_scale=1.2),
    "short": Player("short", height=1.55, stance_back=0.3, stroke_scale=0.8, hit_speed=3.5),
    "fast-forehand": Player("fast-forehand", style="forehand", hit_speed=8.0, stroke_scale=1.3),
    "wide": Player("wide", stance_side=0.4, stance_back=0.6, stroke_scale=1.5, hit_speed=6.0),
    "left-forehand": Player("left-forehand", handed="left", style="forehand", height=1.65, stance_side=-0.2),
    "slow-close": Player("slow-close", stance_back=0.2, stroke_scale=0.7, hit_speed=2.0),
}
"""Named presets (``strokelab simulate --player NAME``)."""


def player(name: str = "default", **settings) -> Player:
    """The preset ``name`` with individual ``settings`` changed (None values are ignored)."""
    if name not in PLAYERS:
        raise ValueError(f"player must be one of {sorted(PLAYERS)}, got {name!r}")
    settings = {k: v for k, v in settings.items() if v is not None}
    base = PLAYERS[name]
    return replace(base, **settings) if settings else base
