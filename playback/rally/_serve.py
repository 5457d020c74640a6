"""The true flight of one served ball up to the hitting plane (:func:`serve_flight`), held on the
rally's clock after that. Table frame as in :mod:`playback.ball`."""
from __future__ import annotations

import numpy as np

from ..ball import BallParams, Flight


#: the true serve is integrated until the ball is this far (m) past the hitting plane (towards -x)
SERVE_STOP_PAST_HIT = 0.30


def serve_flight(serve, duration: float, dt: float, params: BallParams, stop_x: float | None,
                 clock_dt: float = 1e-3):
    """The true flight of a one-ball serve: RK4 steps of ``dt`` until the ball is at ``x < stop_x``
    moving towards -x.

    Parameters
    ----------
    serve : playback.ball.Serves
        One ball.
    duration : float
        The grid ends at ``clock_dt * ceil(duration / clock_dt)`` (s) after the serve.
    dt : float
        RK4 step (s). The flight is smooth between the bounce (located inside its step) and the
        hit, so 10 ms gives positions within 0.01 um and velocities within 1 um/s of the 1 ms
        integration (``tests/playback/test_rally.py``).
    stop_x : float or None
        Plane (m, table frame) ending the integration.
    clock_dt : float
        Spacing (s) of the grid the flight is held on after the stop.

    Returns
    -------
    flight : Flight
        The integrated part, then the rest of the grid ``clock_dt * arange(ceil(duration / clock_dt) + 1)``
        holding the ball at its last position with zero velocity (as for a stopped ball). The grid
        keeps its full length because the tracker's frame clock (and so its random draws) depends
        on it; frames after the hit are discarded by the tracker anyway.
    t_end : float
        End (s) of the integrated part.
    """
    steps = int(np.ceil(duration / clock_dt - 1e-9))
    t_full = clock_dt * np.arange(steps + 1)
    fl = serve.fly(t_full[-1], dt=dt, params=params, stop_x=stop_x)
    t_end = float(fl.t[-1])
    if t_end > t_full[-1] - 1e-9:                   # integrated to the end: the clock grid's end
        fl.t[-1] = t_full[-1]
        return fl, t_end
    tail = t_full[t_full > t_end + 1e-9]
    n = len(tail)
    return (Flight(np.concatenate([fl.t, tail]), _held(fl.p, n), _held(fl.v, n, 0.0), _held(fl.w, n), fl.status,
                   fl.bounces, fl.stops), t_end)


def _held(a: np.ndarray, n: int, fill: float | None = None) -> np.ndarray:
    """``a`` (N, T, 3) extended by ``n`` samples holding its last value (or ``fill``)."""
    rest = np.repeat(a[:, -1:], n, axis=1) if fill is None else np.full((len(a), n, 3), fill)
    return np.concatenate([a, rest], axis=1)
