"""playback: the humanoid arm in pybullet, Lagrangian-network IK, replay, ball flight and rally.

Imports mocap, segment and patterns only. Implementation in the submodules; the public names
are re-exported here. (The rally entry point stays ``playback.rally.rally``: a package-level
``rally`` function would hide the ``playback.rally`` module.)
"""
from .arm import DEFAULT_URDF, Arm, rotation_error
from .lagrangian import LagrangianNetwork, weighted_least_norm
from .weighting import BodyCollisionWeighting, JointLimitWeighting, Weighting
from .replay import IKController, Replay, desired_from_patterns, replay
from .joint_export import joint_trajectory_yaml, write_joint_csv, write_joint_yaml
from .ball import DEFAULT_BALL, BallParams, fly, impact, table_bounce, topspin_vector
from .pitcher import Pitcher
from .ball_tracking import EMAFilter, KalmanFilter, StereoTracker
from .hit_prediction import DragAwarePredictor, PlanePredictor, TwoPhasePredictor
from .racket import PaddleModel, solve_racket
from .rally import Rally, RallyConfig, RallyResult

__all__ = ["DEFAULT_URDF", "Arm", "rotation_error", "LagrangianNetwork", "weighted_least_norm",
           "BodyCollisionWeighting", "JointLimitWeighting", "Weighting", "IKController", "Replay",
           "desired_from_patterns", "replay", "joint_trajectory_yaml", "write_joint_csv", "write_joint_yaml",
           "DEFAULT_BALL", "BallParams", "fly", "impact", "table_bounce", "topspin_vector", "Pitcher",
           "EMAFilter", "KalmanFilter", "StereoTracker", "DragAwarePredictor", "PlanePredictor",
           "TwoPhasePredictor", "PaddleModel", "solve_racket", "Rally", "RallyConfig", "RallyResult"]
