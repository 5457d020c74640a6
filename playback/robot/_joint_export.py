"""Joint-space export of a replay: the arm's joint angles at the control rate for a robot controller.

Three formats, all of the same joints (the URDF's names, in q order; angles in rad, velocities in
rad/s by finite differences; times from 0 s):

- CSV: ``t_s,<joint>_rad,...`` (one column per joint, named after it);
- ``trajectory_msgs/JointTrajectory`` as YAML, in the ROS 2 layout (``header: {stamp: {sec,
  nanosec}, frame_id}``, ``time_from_start: {sec, nanosec}``; default) or the ROS 1 layout
  (``header: {seq, stamp: {secs, nsecs}, frame_id}``, ``time_from_start: {secs, nsecs}``);
- MCAP (ROS 2 profile, CDR): one ``trajectory_msgs/msg/JointTrajectory`` message on topic
  ``/joint_trajectory`` that ``ros2 bag play`` publishes (needs the ``ros`` extra: mcap,
  mcap-ros2-support).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from mocap.base import InputError, atomic_path, write_csv, write_text

ROS_VERSIONS = (1, 2)
TOPIC = "/joint_trajectory"
"""The topic of the MCAP export (remap it to the controller's, e.g. ``/arm_controller/joint_trajectory``)."""

MSGDEF = """std_msgs/Header header
string[] joint_names
trajectory_msgs/JointTrajectoryPoint[] points
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: trajectory_msgs/JointTrajectoryPoint
float64[] positions
float64[] velocities
float64[] accelerations
float64[] effort
builtin_interfaces/Duration time_from_start
================================================================================
MSG: builtin_interfaces/Duration
int32 sec
uint32 nanosec
"""
"""The ROS 2 message definition of ``trajectory_msgs/msg/JointTrajectory`` with its dependencies."""


def joint_columns(names) -> list:
    """CSV header: ``["t_s", "<joint>_rad", ...]``."""
    return ["t_s"] + [f"{n}_rad" for n in names]


def joint_frame(replay, commanded: bool = False) -> pd.DataFrame:
    """``t_s,<joint>_rad,...`` (s, rad) of a replay: actual joints, or the commanded ones."""
    q = replay.q_cmd if commanded else replay.q
    return pd.DataFrame(np.column_stack([replay.t, q]), columns=joint_columns(replay.info["joints"]))


def write_joint_csv(replay, path, commanded: bool = False) -> Path:
    """Write :func:`joint_frame` to ``path`` atomically."""
    return write_csv(path, joint_frame(replay, commanded), float_format="%.9g")


def _points(replay, commanded: bool):
    """Times from 0 (s, (N,)), joint angles (rad, (N, 7)) and velocities (rad/s, (N, 7))."""
    q = replay.q_cmd if commanded else replay.q
    t = replay.t - replay.t[0]
    qd = np.gradient(q, t, axis=0) if len(t) > 1 else np.zeros_like(q)
    return t, q, qd


def _sec_nsec(t: np.ndarray):
    """Times (s, (N,)) → whole seconds and nanoseconds (int arrays, 0 <= ns < 1e9)."""
    ns = np.round(np.asarray(t, float) * 1e9).astype(np.int64)
    return ns // 1_000_000_000, ns % 1_000_000_000


def _floats(values) -> str:
    return "[" + ", ".join(f"{v:.9g}" for v in values) + "]"


def joint_trajectory_yaml(replay, commanded: bool = True, frame_id: str = "", ros: int = 2) -> str:
    """A ``trajectory_msgs/JointTrajectory`` message as YAML text.

    Parameters
    ----------
    replay : playback.robot.Replay
    commanded : bool
        Export the commanded joints (what a controller should run; default) or the simulated ones.
    frame_id : str
        ``header.frame_id``.
    ros : {2, 1}
        Message layout: ROS 2 (``sec``/``nanosec``, no ``seq``) or ROS 1 (``seq``, ``secs``/``nsecs``).
    """
    if ros not in ROS_VERSIONS:
        raise InputError(f"must be 1 or 2, got {ros}", field="ros")
    t, q, qd = _points(replay, commanded)
    secs, nsecs = _sec_nsec(t)
    s_key, ns_key = ("sec", "nanosec") if ros == 2 else ("secs", "nsecs")
    header = ["header:"] + (["  seq: 0"] if ros == 1 else [])
    lines = header + [f"  stamp: {{{s_key}: 0, {ns_key}: 0}}", f"  frame_id: '{frame_id}'",
                      "joint_names: [" + ", ".join(replay.info["joints"]) + "]", "points:"]
    for qi, vi, si, ni in zip(q, qd, secs, nsecs):
        lines += [f"  - positions: {_floats(qi)}", f"    velocities: {_floats(vi)}",
                  "    accelerations: []", "    effort: []",
                  f"    time_from_start: {{{s_key}: {si}, {ns_key}: {ni}}}"]
    return "\n".join(lines) + "\n"


def write_joint_yaml(replay, path, commanded: bool = True, ros: int = 2) -> Path:
    """Write :func:`joint_trajectory_yaml` to ``path`` atomically."""
    return write_text(path, joint_trajectory_yaml(replay, commanded, ros=ros))


def joint_trajectory_message(replay, commanded: bool = True, frame_id: str = "") -> dict:
    """The ROS 2 ``trajectory_msgs/msg/JointTrajectory`` message as a dict (the MCAP writer's input)."""
    t, q, qd = _points(replay, commanded)
    secs, nsecs = _sec_nsec(t)
    points = [{"positions": qi.tolist(), "velocities": vi.tolist(), "accelerations": [], "effort": [],
               "time_from_start": {"sec": int(si), "nanosec": int(ni)}}
              for qi, vi, si, ni in zip(q, qd, secs, nsecs)]
    return {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": frame_id},
            "joint_names": list(replay.info["joints"]), "points": points}


def write_joint_mcap(replay, path, commanded: bool = True, topic: str = TOPIC) -> Path:
    """Write the trajectory as one message on ``topic`` of a ROS 2 MCAP file, atomically."""
    try:
        from mcap_ros2.writer import Writer
    except ImportError:
        raise InputError("MCAP export needs the ros extra: pip install 'strokelab[ros]'", field="--format") from None
    message = joint_trajectory_message(replay, commanded)
    with atomic_path(path) as tmp, open(tmp, "wb") as stream:
        writer = Writer(stream)
        schema = writer.register_msgdef("trajectory_msgs/msg/JointTrajectory", MSGDEF)
        writer.write_message(topic, schema, message, log_time=0, publish_time=0)
        writer.finish()
    return Path(path)


WRITERS = {"csv": write_joint_csv, "yaml": write_joint_yaml, "mcap": write_joint_mcap}
"""Joint-space writers by format: ``writer(replay, path, commanded=...)``."""
