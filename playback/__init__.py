"""playback: the humanoid arm in pybullet, Lagrangian-network IK, replay, ball flight and rally.

Imports mocap, segment and patterns only. Three sub-packages: :mod:`playback.robot` (the arm and
its replay), :mod:`playback.ball` (flight, serve, tracking, prediction, racket; it uses the robot's
public helpers, never the reverse) and :mod:`playback.rally` (the rally composing the two). The
common public names are re-exported here, lazily (:func:`mocap.base.lazy_exports`): importing
``playback.robot`` for a replay does not import the ball and the rally. (The rally entry point stays
``playback.rally.rally``: a package-level ``rally`` function would hide the ``playback.rally``
sub-package.)
"""
from mocap.base import exports, lazy_exports

__all__ = ["DEFAULT_URDF", "Arm", "rotation_error", "LagrangianNetwork", "weighted_least_norm",
           "BodyCollisionWeighting", "JointLimitWeighting", "Weighting", "IKController", "Replay",
           "desired_from_patterns", "replay", "joint_trajectory_yaml", "write_joint_csv", "write_joint_yaml",
           "DEFAULT_BALL", "BallParams", "fly", "impact", "table_bounce", "topspin_vector", "Pitcher",
           "EMAFilter", "KalmanFilter", "StereoTracker", "DragAwarePredictor", "PlanePredictor",
           "TwoPhasePredictor", "PaddleModel", "solve_racket", "Rally", "RallyConfig", "RallyResult"]

__getattr__, __dir__ = lazy_exports(__name__, exports({
    ".robot": "DEFAULT_URDF Arm IKController LagrangianNetwork Replay BodyCollisionWeighting JointLimitWeighting "
              "Weighting desired_from_patterns joint_trajectory_yaml replay rotation_error weighted_least_norm "
              "write_joint_csv write_joint_yaml",
    ".ball": "DEFAULT_BALL BallParams DragAwarePredictor EMAFilter KalmanFilter PaddleModel Pitcher PlanePredictor "
             "StereoTracker TwoPhasePredictor fly impact solve_racket table_bounce topspin_vector",
    ".rally": "Rally RallyConfig RallyResult",
}))
