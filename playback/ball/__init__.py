"""playback.ball: the ball game without the robot — flight, serve, perception, prediction, racket.

Owns the ball's flight physics (gravity, drag, Magnus force, table bounce, net; RK4 with events
located inside their step), the pitching machine, the simulated stereo tracker and its state
filters with the one bounce rule (:func:`bounce_index`), the hitting-point predictors and the
racket solve (paddle normal and speed that return the ball to a target), the ball parameters
fitted to recorded flights (:func:`fit_ball_params`) and rally-like incoming flights for the
benchmarks (:func:`incoming_flights`). The fits' and predictors' free-flight loops are compiled
(numba, :mod:`playback.ball._kernels`). Table frame throughout
(see :mod:`playback.ball._flight`). Imports nothing of :mod:`playback.robot`; the rally
(:mod:`playback.rally`) composes the two. Implementation in
the private modules; the public names are re-exported here.
"""
from ._flight import (DEFAULT_BALL, FLOOR, FLOOR_Z, FLYING, GRAVITY, NET, NET_HALF_SPAN, NET_HEIGHT, NET_X,
                      TABLE_LENGTH, TABLE_WIDTH, BallParams, Flight, FlightField, acceleration, acceleration_one,
                      crossing_fraction,
                      hermite, impact, rk4_step, table_bounce)
from ._fly import (crosses_net, first_bounces, fly, integrate_free, net_crossing, over_table, plane_crossings,
                   propagate, topspin_vector)
from ._pitcher import SERVE_DISTRIBUTIONS, Pitcher, Serves
from ._tracking import (BOUNCE_Z_MAX, EMAFilter, KalmanFilter, Observations, StereoTracker, ball_camera,
                        bounce_at_end, bounce_index, default_stereo, detect_bounce, triangulate)
from ._prediction import HIT_X, HitPrediction, PlanePredictor, TwoPhasePredictor, prediction_history
from ._despike import repair_spikes
from ._dragaware import DragAwarePredictor
from ._calibration import Calibration, local_crossing
from ._ballfit import PRIOR_SD, BallFit, FlightEstimate, combine_estimates, estimate_flight, fit_ball_params
from ._trajfit import SegmentFit, fit_segment, robust_start, segment_positions
from ._incoming import RALLY, IncomingFlights, incoming_flights, launches
from ._recorded import PREDICTION_COLUMNS, predict_recorded, recorded_flights
from ._racket import (PLAN_DT, PaddleModel, RacketSolution, ballistic_return, frictionless_racket, on_court,
                      return_flight, return_landing, solve_racket, virtual_landing)

__all__ = ["DEFAULT_BALL", "FLOOR", "FLOOR_Z", "FLYING", "GRAVITY", "NET", "NET_HALF_SPAN", "NET_HEIGHT", "NET_X",
           "TABLE_LENGTH", "TABLE_WIDTH", "BallParams", "Flight", "FlightField", "acceleration", "acceleration_one",
           "crossing_fraction", "hermite", "impact", "rk4_step", "table_bounce", "crosses_net", "first_bounces", "fly",
           "integrate_free", "net_crossing", "over_table", "propagate", "topspin_vector", "Pitcher", "Serves",
           "SERVE_DISTRIBUTIONS", "launches", "plane_crossings", "segment_positions",
           "BOUNCE_Z_MAX", "EMAFilter", "KalmanFilter", "Observations", "StereoTracker", "ball_camera",
           "bounce_at_end", "bounce_index", "default_stereo", "detect_bounce", "triangulate", "HIT_X", "DragAwarePredictor", "Calibration",
           "local_crossing",
           "HitPrediction", "PlanePredictor", "TwoPhasePredictor", "prediction_history", "repair_spikes",
           "PLAN_DT", "PaddleModel",
           "RacketSolution", "ballistic_return", "frictionless_racket", "on_court", "return_flight",
           "return_landing", "solve_racket", "virtual_landing", "PRIOR_SD", "BallFit", "FlightEstimate",
           "combine_estimates", "estimate_flight", "fit_ball_params", "SegmentFit", "fit_segment", "robust_start", "RALLY",
           "IncomingFlights", "incoming_flights", "recorded_flights", "PREDICTION_COLUMNS", "predict_recorded"]
