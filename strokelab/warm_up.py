"""Compile strokelab's numba kernels ahead of the first real run (``strokelab warm-up``).

strokelab's hot paths are numba kernels compiled on first use and cached on disk
(``cache=True``): the first run of a fresh install spends about a minute of CPU per group
compiling them, later runs load them. :func:`warm_up` runs a tiny workload per group so that
every kernel the group's commands use is compiled (or loaded) in the calling process and saved
in numba's cache for every later process. The groups are independent, so two processes can
compile one each at the same time (the test suite does this, one group per worker).

Groups
------
``fusion``
    The fusion filter (pixel, marker and pose updates, RTS smoother, causal pass), the IMU
    preintegration, the rotation kernels and the mount / timing / camera checks of ``fuse``.
``playback``
    The arm's IK control loop and body distances, the ball flight, bounce and impact kernels
    and the drag-aware predictor's fit, via a two-ball rally and one learned flight.
"""
from __future__ import annotations

import time

GROUPS = ("fusion", "playback")


def _warm_fusion() -> None:
    """A 2-stroke simulated session fused with each measurement model, smoothed and causal."""
    from mocap.fusion import ErrorStateKF, fuse, initial_state
    from mocap.optical import optical_observations
    from mocap.sim import simulate_session

    rec = simulate_session(n_strokes=2, seed=5)
    obs = optical_observations(rec)
    fuse(rec, observations=obs)
    fuse(rec, observations=obs, causal=True)
    imu, rig = rec.imu, rec.rig
    t, gyro, accel = imu["t"].to_numpy(), imu[["gx", "gy", "gz"]].to_numpy(), imu[["ax", "ay", "az"]].to_numpy()
    init, _ = initial_state(t, gyro, accel, obs, rig.paddle, rig.gravity, rig.imu.gyro_bias_sigma,
                            rig.imu.accel_bias_sigma)
    ekf = ErrorStateKF(gyro_range=rig.imu.gyro_range, accel_range=rig.imu.accel_range)
    for kind in ("markers3d", "pose"):
        ekf.run(t, gyro, accel, obs, kind, rig.paddle, rig.cameras, rig.gravity, init)


def _warm_playback() -> None:
    """A two-ball rally (IK control loop, ball flight, impact) and two incoming flights: one
    learned by the drag-aware predictor (its Gauss–Newton fit), one predicted."""
    from playback.ball import DragAwarePredictor, incoming_flights
    from playback.rally import rally
    from strokelab.defaults import default_patterns

    rally(balls=2, seed=0, patterns=default_patterns())
    flights = incoming_flights(2, seed=0)
    predictor = DragAwarePredictor()
    predictor.hit_x = flights.hit_x[0]
    predictor.partial_fit(flights.t[0], flights.p[0])
    predictor.hit_x = flights.hit_x[1]
    t_now = flights.t_cross[1] - 0.05
    seen = flights.t[1] <= t_now
    predictor.predict(flights.t[1][seen], flights.p[1][seen], t_now)


_WORKLOADS = {"fusion": _warm_fusion, "playback": _warm_playback}


def warm_up(group: str) -> float:
    """Compile (or load from numba's cache) the kernels of ``group`` (one of :data:`GROUPS`);
    returns the CPU time it took (s)."""
    if group not in _WORKLOADS:
        raise ValueError(f"unknown kernel group {group!r}: one of {', '.join(GROUPS)}")
    start = time.process_time()
    _WORKLOADS[group]()
    return time.process_time() - start
