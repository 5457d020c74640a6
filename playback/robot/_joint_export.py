"""Joint-space export of a replay: q1..q7 at the control rate as CSV and as a ROS JointTrajectory.

The YAML follows ``trajectory_msgs/JointTrajectory`` (``header``, ``joint_names``, ``points`` with
``positions``, ``velocities``, ``accelerations``, ``effort``, ``time_from_start`` {secs, nsecs}); the
joint names are the URDF's, in q order; times start at 0.  Angles in rad, velocities in rad/s.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from mocap.base import write_csv, write_text

JOINT_COLUMNS = ["t"] + [f"q{i}" for i in range(1, 8)]


def joint_frame(replay, commanded: bool = False) -> pd.DataFrame:
    """``t,q1..q7`` (s, rad) of a replay: actual joints, or the commanded ones."""
    q = replay.q_cmd if commanded else replay.q
    return pd.DataFrame(np.column_stack([replay.t, q]), columns=JOINT_COLUMNS)


def write_joint_csv(replay, path, commanded: bool = False) -> Path:
    """Write :func:`joint_frame` to ``path`` atomically."""
    return write_csv(path, joint_frame(replay, commanded), float_format="%.9g")


def _floats(values) -> str:
    return "[" + ", ".join(f"{v:.9g}" for v in values) + "]"


def joint_trajectory_yaml(replay, commanded: bool = True, frame_id: str = "") -> str:
    """A ``trajectory_msgs/JointTrajectory`` message as YAML text.

    Parameters
    ----------
    replay : playback.replay.Replay
    commanded : bool
        Export the commanded joints (what a controller should run; default) or the simulated ones.
    frame_id : str
        ``header.frame_id``.
    """
    q = replay.q_cmd if commanded else replay.q
    t = replay.t - replay.t[0]
    qd = np.gradient(q, t, axis=0) if len(t) > 1 else np.zeros_like(q)
    names = list(replay.info["joints"])
    lines = ["header:", "  seq: 0", "  stamp: {secs: 0, nsecs: 0}", f"  frame_id: '{frame_id}'",
             "joint_names: [" + ", ".join(names) + "]", "points:"]
    for ti, qi, vi in zip(t, q, qd):
        secs = int(np.floor(ti + 1e-12))
        nsecs = int(round((ti - secs) * 1e9))
        if nsecs >= 1_000_000_000:
            secs, nsecs = secs + 1, nsecs - 1_000_000_000
        lines += [f"  - positions: {_floats(qi)}", f"    velocities: {_floats(vi)}",
                  "    accelerations: []", "    effort: []",
                  f"    time_from_start: {{secs: {secs}, nsecs: {nsecs}}}"]
    return "\n".join(lines) + "\n"


def write_joint_yaml(replay, path, commanded: bool = True) -> Path:
    """Write :func:`joint_trajectory_yaml` to ``path`` atomically."""
    return write_text(path, joint_trajectory_yaml(replay, commanded))
