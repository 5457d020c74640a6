"""Joint-space export formats (issue 16 item 8): ROS 2 / ROS 1 JointTrajectory YAML, named CSV, MCAP."""
import types

import numpy as np
import pandas as pd
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from mocap.base import InputError
from playback.robot import (joint_trajectory_yaml, write_joint_csv, write_joint_mcap, write_joint_yaml)

NAMES = [f"right_joint_{i}" for i in range(1, 8)]


@pytest.fixture
def replay():
    """A replay-like object: 1.2 s of 7 joints at 200 Hz, starting at t = 3 s."""
    t = 3.0 + np.arange(241) * 0.005
    q = np.sin(np.outer(t, np.arange(1, 8)) * 0.3)
    return types.SimpleNamespace(t=t, q=q + 0.01, q_cmd=q, info={"joints": NAMES})


def _yaml(text):
    return yaml.safe_load(text)


def test_yaml_is_ros2_by_default(replay):
    text = joint_trajectory_yaml(replay)
    assert "seq" not in text and "secs" not in text and "nsecs" not in text
    msg = _yaml(text)
    assert msg["header"] == {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}
    assert msg["joint_names"] == NAMES
    assert len(msg["points"]) == 241
    assert msg["points"][1]["time_from_start"] == {"sec": 0, "nanosec": 5_000_000}
    assert msg["points"][240]["time_from_start"] == {"sec": 1, "nanosec": 200_000_000}
    np.testing.assert_allclose(msg["points"][7]["positions"], replay.q_cmd[7], atol=1e-8)


def test_yaml_ros1_layout_on_request(replay, tmp_path):
    msg = _yaml(write_joint_yaml(replay, tmp_path / "t.yaml", ros=1).read_text())
    assert msg["header"] == {"seq": 0, "stamp": {"secs": 0, "nsecs": 0}, "frame_id": ""}
    assert msg["points"][240]["time_from_start"] == {"secs": 1, "nsecs": 200_000_000}
    with pytest.raises(InputError):
        joint_trajectory_yaml(replay, ros=3)


def test_csv_header_names_joints_and_units(replay, tmp_path):
    frame = pd.read_csv(write_joint_csv(replay, tmp_path / "joints.csv", commanded=True))
    assert list(frame.columns) == ["t_s"] + [f"{n}_rad" for n in NAMES]
    np.testing.assert_allclose(frame.iloc[:, 1:].to_numpy(), replay.q_cmd, atol=1e-8)


def test_mcap_holds_one_ros2_joint_trajectory(replay, tmp_path):
    path = write_joint_mcap(replay, tmp_path / "stroke.mcap")
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        messages = list(reader.iter_decoded_messages())
    assert len(messages) == 1
    schema, channel, _, msg = messages[0]
    assert channel.topic == "/joint_trajectory" and channel.message_encoding == "cdr"
    assert schema.name == "trajectory_msgs/msg/JointTrajectory"
    assert list(msg.joint_names) == NAMES and len(msg.points) == 241
    last = msg.points[-1]
    assert (last.time_from_start.sec, last.time_from_start.nanosec) == (1, 200_000_000)
    np.testing.assert_allclose(last.positions, replay.q_cmd[-1], atol=1e-12)
    assert [p.name for p in tmp_path.iterdir()] == ["stroke.mcap"]       # no temporary left behind
