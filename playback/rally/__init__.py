"""playback.rally: the simulated rally, a thin composition of :mod:`playback.ball` and
:mod:`playback.robot`.

Owns what needs both: the ball–paddle contact in pybullet and the impact model fitted to it, the
stroke planning that turns a racket solution into a retargeted pattern, and the rally loop (serve,
observe, predict, re-plan, replay, contact, landing). The stroke patterns come from the caller
(``strokelab.defaults.default_patterns()`` learns them from data/sample). Implementation in the
private modules; the public names are re-exported here (the entry point is ``playback.rally.rally``).
"""
from ._contact import PADDLE_RADIUS, PADDLE_THICKNESS, ContactSimulator, calibrate_paddle, frame_with_z
from ._planning import (TRACK_TOLERANCE, followed_plan, hitting_face, plan_stroke, stitch_plans, stitched_error,
                        trackability)
from ..robot import transform_pattern
from ._result import RALLY_COLUMNS, RallyResult, miss_reason
from ._serve import SERVE_STOP_PAST_HIT, serve_flight
from ._stitched import StitchedPlan, blend_plan
from ._rally import BallResult, Rally, RallyConfig, rally

__all__ = ["PADDLE_RADIUS", "PADDLE_THICKNESS", "ContactSimulator", "calibrate_paddle", "frame_with_z",
           "hitting_face", "plan_stroke", "stitch_plans", "transform_pattern", "TRACK_TOLERANCE", "followed_plan",
           "stitched_error", "trackability", "StitchedPlan", "blend_plan",
           "RALLY_COLUMNS", "RallyResult", "SERVE_STOP_PAST_HIT", "BallResult", "Rally", "RallyConfig", "rally",
           "serve_flight", "miss_reason"]
