"""Compile strokelab's numba kernels ahead of the first real run (``strokelab warm-up``).

strokelab's hot paths are numba kernels compiled on first use and cached on disk
(``cache=True``): the first run of a fresh install spends about a minute of CPU per group
compiling them, later runs load them. :func:`warm_up` runs a tiny workload per group so that
every kernel the group's commands use is compiled (or loaded) in the calling process and saved
in numba's cache for every later process. The groups are independent, so two processes can
compile one each at the same time.

Groups
------
``fusion``
    The fusion filter (pixel, marker and pose updates, RTS smoother, causal pass), the IMU
    preintegration, the rotation kernels and the mount / timing / camera checks of ``fuse``.
``playback``
    The arm's IK control loop and body distances, the ball flight, bounce and impact kernels
    and the drag-aware predictor's fit, via a two-ball rally and one learned flight.

Each group's workload is a sequence of :data:`PARTS` (:func:`warm_up_part`), so that processes
compiling side by side can share a group's work (the test suite's workers do): the later parts
use kernels the group's first part compiles, so they should run after it (then each compiles
only its own).
"""
from __future__ import annotations

import time
from functools import lru_cache

GROUPS = ("fusion", "playback")


@lru_cache(maxsize=1)
def _fusion_session():
    """The warm-up's 2-stroke simulated session: ``(rec, obs, (t, gyro, accel))`` (IMU arrays as
    ``fuse`` takes them, C-contiguous), made once per process for the fusion parts."""
    from mocap.io import stream_arrays
    from mocap.optical import optical_observations
    from mocap.sim import simulate_session

    rec = simulate_session(n_strokes=2, seed=5)
    return rec, optical_observations(rec), stream_arrays(rec.imu, "t", ("gx", "gy", "gz"), ("ax", "ay", "az"))


def _fuse_pixels() -> None:
    """The session fused with its pixel model, smoothed and causal (with ``fuse``'s checks)."""
    from mocap.fusion import fuse

    rec, obs, _ = _fusion_session()
    fuse(rec, observations=obs)
    fuse(rec, observations=obs, causal=True)


def _filter(kind: str) -> None:
    """The forward filter over the session with the ``kind`` measurement model."""
    from mocap.fusion import ErrorStateKF, initial_state

    rec, obs, (t, gyro, accel) = _fusion_session()
    rig = rec.rig
    init, _ = initial_state(t, gyro, accel, obs, rig.paddle, rig.gravity, rig.imu.gyro_bias_sigma,
                            rig.imu.accel_bias_sigma)
    ekf = ErrorStateKF(gyro_range=rig.imu.gyro_range, accel_range=rig.imu.accel_range)
    ekf.run(t, gyro, accel, obs, kind, rig.paddle, rig.cameras, rig.gravity, init)


def _flights() -> None:
    """Two incoming flights: one learned by the drag-aware predictor (its Gauss–Newton fit), one
    predicted (the ball flight, crossing and impact kernels)."""
    from playback.ball import DragAwarePredictor, incoming_flights

    flights = incoming_flights(2, seed=0)
    predictor = DragAwarePredictor()
    predictor.hit_x = flights.hit_x[0]
    predictor.partial_fit(flights.t[0], flights.p[0])
    predictor.hit_x = flights.hit_x[1]
    t_now = flights.t_cross[1] - 0.05
    seen = flights.t[1] <= t_now
    predictor.predict(flights.t[1][seen], flights.p[1][seen], t_now)


def _rally() -> None:
    """A two-ball rally (the arm's IK control loop and body distances, ball flight, impact)."""
    from playback.rally import rally
    from strokelab.defaults import default_patterns

    rally(balls=2, seed=0, patterns=default_patterns())


PARTS = {
    "fusion": {"fusion-pixels": _fuse_pixels,
               "fusion-markers3d": lambda: _filter("markers3d"),
               "fusion-pose": lambda: _filter("pose")},
    "playback": {"playback-flights": _flights, "playback-rally": _rally},
}
"""group → {part name → workload}, in the order the group runs them. The first part compiles the
kernels the others share: the fusion filter's (preintegration, propagation, smoother, checks) with
the one compiled epoch loop of every measurement model (so the other models' parts only load it:
they check that it serves them); the ball flight's, then the arm's with the rally."""


def warm_up_part(part: str) -> float:
    """Compile (or load) the kernels of one part of a group (a key of a :data:`PARTS` entry);
    returns the CPU time it took (s)."""
    for parts in PARTS.values():
        if part in parts:
            start = time.process_time()
            parts[part]()
            return time.process_time() - start
    raise ValueError(f"unknown kernel group part {part!r}: one of "
                     f"{', '.join(p for parts in PARTS.values() for p in parts)}")


def warm_up(group: str) -> float:
    """Compile (or load from numba's cache) the kernels of ``group`` (one of :data:`GROUPS`);
    returns the CPU time it took (s)."""
    if group not in PARTS:
        raise ValueError(f"unknown kernel group {group!r}: one of {', '.join(GROUPS)}")
    return sum(warm_up_part(part) for part in PARTS[group])
