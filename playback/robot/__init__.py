"""playback.robot: the humanoid arm and how it replays a stroke.

Owns the arm model (URDF in a headless pybullet client, float64 kinematics), the Lagrangian
network of Wang, Hu & Jiang (1999) and the weighting that keeps joints off their limits and the arm
off the body, the closed-loop IK controller, the replay (time scaling, workspace clipping,
dynamics), joint-space export and rendering. Knows nothing of the ball (:mod:`playback.ball`
knows nothing of the robot either; :mod:`playback.rally` composes the two). Implementation in the private modules; the public names
are re-exported here.
"""
from ._client import PybulletClient
from ._arm import (ARM_COLLISION_LINKS, BODY_LINKS, DEFAULT_BASE_ORIENTATION, DEFAULT_BASE_POSITION, DEFAULT_URDF,
                   PADDLE_LINK, Arm, rotation_error)
from ._lagrangian import LagrangianNetwork, weighted_least_norm
from ._weighting import BodyCollisionWeighting, JointLimitWeighting, Weighting
from ._distance import CollisionShapes, core_distance, core_penetration, gjk_scratch
from ._ik import READY_POSE, ControlStep, IKController, IKResult, TrackState
from ._pose import PoseEvaluation, TaskStep
from ._dynamics import simulate_dynamics, windowed_dynamics
from ._replay import (REPLAY_COLUMNS, KinematicPlan, Replay, clip_to_workspace, desired_from_patterns,
                      plan_time_scale, replay, replay_metrics, resample, synthetic_stroke, time_scaled)
from ._retiming import max_velocity_curve, retimed_times, speed_profile
from ._embodiment import (ROBOT_HITTING_AREA, EmbodimentMap, MappedStroke, acceleration_limits, body_clearance,
                          flip_blade, mirror_pattern, stroke_side, transform_pattern, translate_pattern)
from ._request import embodied_stroke, replay_embodied, verdict
from ._joint_export import (ROS_VERSIONS, TOPIC, WRITERS, joint_columns, joint_frame, joint_trajectory_message,
                            joint_trajectory_yaml, write_joint_csv, write_joint_mcap, write_joint_yaml)
from ._render import DEFAULT_CAMERA, Renderer, render_stills, still_indices, write_video

__all__ = ["PybulletClient", "ARM_COLLISION_LINKS", "BODY_LINKS", "DEFAULT_BASE_ORIENTATION",
           "DEFAULT_BASE_POSITION", "DEFAULT_URDF", "PADDLE_LINK", "Arm", "rotation_error",
           "LagrangianNetwork", "weighted_least_norm", "BodyCollisionWeighting", "JointLimitWeighting",
           "CollisionShapes", "core_distance", "core_penetration", "gjk_scratch",
           "Weighting", "READY_POSE", "ControlStep", "IKController", "IKResult", "PoseEvaluation", "TaskStep",
           "TrackState",
           "simulate_dynamics", "windowed_dynamics", "REPLAY_COLUMNS", "KinematicPlan", "Replay", "clip_to_workspace",
           "desired_from_patterns", "plan_time_scale", "replay", "replay_metrics", "resample",
           "synthetic_stroke", "time_scaled", "ROS_VERSIONS", "TOPIC", "WRITERS", "joint_columns", "joint_frame", "joint_trajectory_message", "write_joint_mcap", "joint_trajectory_yaml",
           "write_joint_csv", "write_joint_yaml", "DEFAULT_CAMERA", "Renderer", "render_stills",
           "still_indices", "write_video", "max_velocity_curve", "retimed_times", "speed_profile",
           "ROBOT_HITTING_AREA", "EmbodimentMap", "MappedStroke", "acceleration_limits", "body_clearance",
           "flip_blade", "mirror_pattern", "stroke_side", "transform_pattern", "translate_pattern", "embodied_stroke",
           "replay_embodied", "verdict"]
