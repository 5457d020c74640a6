"""A pitching machine on the opponent's side that serves balls towards the player.

Table frame as in :mod:`playback.ball`. The machine's mouth sits above the opponent's court
(default ``(2.2, 0, 0.35)`` m; a 4-5 m/s ball launched from behind the far end cannot reach the
player's court, so machines for slow robot play sit on the table). Each serve draws

* a launch speed ``|v0| ~ U(speed[0], speed[1])`` (m/s; default 4-5 m/s, the paper's speed),
* a bounce point on the player's court ``~ N(target, diag(placement_sd)^2)`` (m),
* topspin ``~ N(topspin[0], topspin[1]^2)`` and sidespin ``~ N(sidespin[0], sidespin[1]^2)`` (rad/s),

and the machine aims (elevation and azimuth, solved through the full flight model with drag and
Magnus force by Newton's method) so that the ball's first bounce lands on the drawn point. Serves
that cannot reach the drawn point at the drawn speed, or that would hit the net, are redrawn.

A machine that fires serves like an opponent's rally hits instead draws each serve at its bounce
(``at_bounce``, a distribution like :data:`playback.ball.RALLY`) and flies it back to the hit
(:mod:`playback.ball._incoming`). :data:`SERVE_DISTRIBUTIONS` names the two (:meth:`Pitcher.named`):
``nominal`` (the defaults, slow topspin balls for the paper's robot) and ``rally`` (the real
amateur rallies of issue 15: incoming speeds 3.5-11 m/s over the net, 3.5-10 m/s at the bounce,
topspin and backspin, bounces anywhere on the receiver's half, hit from behind the far end line; ``tests/playback/test_pitcher.py``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._flight import DEFAULT_BALL, BallParams, Flight
from ._fly import first_bounces, fly, topspin_vector
from ._incoming import RALLY, launches


@dataclass
class Serves:
    """A batch of N serves.

    Attributes
    ----------
    p0, v0, w0 : ndarray, shape (N, 3)
        Launch position (m), velocity (m/s) and spin (rad/s), table frame, at time 0.
    speed : ndarray, shape (N,)
        Launch speed (m/s).
    bounce_target : ndarray, shape (N, 2)
        Aimed (or, for serves drawn at the bounce, drawn) first-bounce point (x, y) on the player's court (m).
    topspin, sidespin : ndarray, shape (N,)
        Spin components (rad/s), see :func:`playback.ball.topspin_vector`.
    """

    p0: np.ndarray
    v0: np.ndarray
    w0: np.ndarray
    speed: np.ndarray
    bounce_target: np.ndarray
    topspin: np.ndarray
    sidespin: np.ndarray

    def __len__(self) -> int:
        return len(self.p0)

    def fly(self, duration: float = 1.2, dt: float = 1e-3, params: BallParams = DEFAULT_BALL, **kw) -> Flight:
        """The true flights of the serves (see :func:`playback.ball.fly`)."""
        return fly(self.p0, self.v0, self.w0, duration, dt=dt, params=params, **kw)

    def subset(self, index) -> "Serves":
        """Serves ``index`` (an index array or slice) as a new batch."""
        return Serves(*(np.atleast_1d(getattr(self, k)[index]) if getattr(self, k).ndim == 1
                        else np.atleast_2d(getattr(self, k)[index])
                        for k in ("p0", "v0", "w0", "speed", "bounce_target", "topspin", "sidespin")))


@dataclass
class Pitcher:
    """Pitching machine and its serve distribution (see the module docstring).

    Parameters
    ----------
    position : tuple of 3 floats
        Launch point (m), table frame.
    speed : (float, float)
        Launch speed range (m/s), uniform.
    target : (float, float)
        Mean first-bounce point (x, y) on the player's court (m).
    placement_sd : (float, float)
        Standard deviations of the bounce point in x and y (m).
    topspin, sidespin : (float, float)
        Mean and standard deviation (rad/s).
    params : BallParams
        The ball the machine is aimed with (and that flies).
    """

    position: tuple = (2.2, 0.0, 0.35)
    speed: tuple = (4.0, 5.0)
    target: tuple = (0.45, 0.15)
    placement_sd: tuple = (0.04, 0.04)
    topspin: tuple = (30.0, 10.0)
    sidespin: tuple = (0.0, 10.0)
    params: BallParams = field(default_factory=lambda: DEFAULT_BALL)
    at_bounce: dict | None = None

    @classmethod
    def named(cls, name: str, params: BallParams = DEFAULT_BALL) -> "Pitcher":
        """The machine of :data:`SERVE_DISTRIBUTIONS` ``name`` (``nominal`` or ``rally``) with ball ``params``."""
        if name not in SERVE_DISTRIBUTIONS:
            raise ValueError(f"unknown serve distribution {name!r}: one of {', '.join(SERVE_DISTRIBUTIONS)}")
        return cls(params=params, **SERVE_DISTRIBUTIONS[name])

    def describe(self) -> str:
        """One-line statement of the serve distribution."""
        if self.at_bounce is not None:
            d = self.at_bounce
            return (f"rally-like serves drawn at the bounce: x U{d['bounce_x']} m, y U{d['bounce_y']} m, speed "
                    f"U{d['speed']} m/s descending U{d['descent_deg']} deg, topspin |N({d['spin'][0]:g}, "
                    f"{d['spin'][1]:g}^2)| rad/s, {100 * d['backspin_fraction']:g} % backspin, sidespin "
                    f"N(0, {d['sidespin_sd']:g}^2) rad/s; hit from x U{d['launch_x']} m, z U{d['launch_z']} m")
        return (f"pitcher at ({self.position[0]:.2f}, {self.position[1]:.2f}, {self.position[2]:.2f}) m, "
                f"launch speed U({self.speed[0]:g}, {self.speed[1]:g}) m/s, first bounce "
                f"N(({self.target[0]:g}, {self.target[1]:g}) m, sd ({self.placement_sd[0]:g}, "
                f"{self.placement_sd[1]:g}) m), topspin N({self.topspin[0]:g}, {self.topspin[1]:g}^2) rad/s, "
                f"sidespin N({self.sidespin[0]:g}, {self.sidespin[1]:g}^2) rad/s")

    def serve(self, n: int, seed=None) -> Serves:
        """Draw ``n`` serves and aim each of them.

        Parameters
        ----------
        n : int
        seed : int or numpy Generator, optional

        Returns
        -------
        Serves
        """
        rng = np.random.default_rng(seed)
        if self.at_bounce is not None:
            return self._rally_serves(n, rng)
        out = []
        need = n
        for _ in range(20):
            speed = rng.uniform(self.speed[0], self.speed[1], need)
            target = np.asarray(self.target) + rng.normal(size=(need, 2)) * np.asarray(self.placement_sd)
            top = rng.normal(self.topspin[0], self.topspin[1], need)
            side = rng.normal(self.sidespin[0], self.sidespin[1], need)
            v0, w0, ok = self._aim(speed, target, top, side)
            p0 = np.broadcast_to(np.asarray(self.position, dtype=float), (need, 3)).copy()
            out.append(Serves(p0[ok], v0[ok], w0[ok], speed[ok], target[ok], top[ok], side[ok]))
            need -= int(ok.sum())
            if need <= 0:
                break
        if need > 0:
            raise ValueError(f"pitcher cannot reach the serve distribution ({self.describe()})")
        return Serves(*(np.concatenate([getattr(s, k) for s in out])[:n]
                        for k in ("p0", "v0", "w0", "speed", "bounce_target", "topspin", "sidespin")))

    def _rally_serves(self, n: int, rng) -> Serves:
        """``n`` serves drawn at their bounce from ``at_bounce`` (module docstring)."""
        out = []
        for _ in range(20):
            p0, v0, w0, bounce, top, side = launches(2 * n + 8, self.params, rng, self.at_bounce)
            out.append(Serves(p0, v0, w0, np.linalg.norm(v0, axis=1), bounce, top, side))
            if sum(map(len, out)) >= n:
                return Serves(*(np.concatenate([getattr(s, k) for s in out])[:n]
                                for k in ("p0", "v0", "w0", "speed", "bounce_target", "topspin", "sidespin")))
        raise ValueError(f"cannot draw the serve distribution ({self.describe()})")

    # -- aiming --------------------------------------------------------------------------------
    def _launch(self, speed, elev, azim, top, side):
        d = np.stack([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)], axis=1)
        return speed[:, None] * d, topspin_vector(d, top, side)

    def _bounce(self, speed, elev, azim, top, side):
        v0, w0 = self._launch(speed, elev, azim, top, side)
        p0 = np.broadcast_to(np.asarray(self.position, dtype=float), v0.shape)
        # fly(..., until_bounce=True)'s first bounces, ball by ball compiled (the same numbers)
        pb, flying = first_bounces(p0, v0, w0, 2.0, 2e-3, self.params)
        return pb[:, :2], flying & np.isfinite(pb[:, 0])

    def _aim(self, speed, target, top, side, iterations: int = 8):
        g = -self.params.gravity[2]
        pos = np.asarray(self.position, dtype=float)
        rel = target - pos[:2]
        dist = np.linalg.norm(rel, axis=1)
        azim = np.arctan2(rel[:, 1], rel[:, 0])
        dz = self.params.radius - pos[2]
        disc = speed ** 4 - g * (g * dist ** 2 + 2 * dz * speed ** 2)
        elev = np.where(disc > 0, np.arctan((speed ** 2 - np.sqrt(np.maximum(disc, 0))) / (g * dist)), np.pi / 4)
        x = np.stack([elev, azim], axis=1)
        eps = 1e-4
        n = len(speed)
        for _ in range(iterations):
            xs = np.concatenate([x, x + [eps, 0.0], x + [0.0, eps]])
            rep = lambda a: np.concatenate([a, a, a])
            pb, ok = self._bounce(rep(speed), xs[:, 0], xs[:, 1], rep(top), rep(side))
            f = pb[:n] - target
            J = np.stack([(pb[n:2 * n] - pb[:n]) / eps, (pb[2 * n:] - pb[:n]) / eps], axis=2)   # (n, 2, 2)
            good = ok[:n] & ok[n:2 * n] & ok[2 * n:] & (np.abs(np.linalg.det(J)) > 1e-9)
            step = np.zeros_like(x)
            step[good] = np.linalg.solve(J[good], f[good][..., None])[..., 0]
            x = x - np.clip(step, -0.2, 0.2)
        pb, ok = self._bounce(speed, x[:, 0], x[:, 1], top, side)
        ok &= np.linalg.norm(pb - target, axis=1) < 2e-3
        ok &= x[:, 0] < np.radians(60)              # the low arc only
        v0, w0 = self._launch(speed, x[:, 0], x[:, 1], top, side)
        return v0, w0, ok


SERVE_DISTRIBUTIONS = {"nominal": {}, "rally": {"at_bounce": RALLY}}
"""Named serve distributions (:meth:`Pitcher.named`): overrides of the :class:`Pitcher` defaults."""
