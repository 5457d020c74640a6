"""The gait check of wrist-IMU stroke models (segment/gait.py, issue 20)."""
import numpy as np
import pandas as pd

from segment.bouts import BoutSignals
from segment.gait import WALKING_SCORE, gait_scores, gravity_up, walking
from segment.stroke_model import REJECTED_COLUMNS, StrokeModel, judge_bouts

RATE = 50.0
G = 9.81


def _walk(seconds=30.0, stride=1.04, seed=0):
    """Wrist IMU of a walker: the arm swings about the sensor's x once per stride, forwards faster
    than back (so |ω| differs between the two half-strides), and the body bounces at every step
    (twice per stride) along the world's up, which the swing turns in the sensor frame."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, seconds, 1 / RATE)
    phase = 2 * np.pi * t / stride
    rate = 3.0 * np.sin(phase) + 1.5 * np.sin(2 * phase)
    angle = np.cumsum(rate) / RATE
    up = np.column_stack([0 * t, np.sin(angle), np.cos(angle)])
    gyro = np.column_stack([rate, 0 * t, 0 * t])
    force = (G + 4.0 * np.cos(2 * phase))[:, None] * up
    return t, gyro + rng.normal(0, 0.05, gyro.shape), force + rng.normal(0, 0.2, force.shape)


def _strokes(seconds=30.0, period=1.166, seed=0):
    """Strokes: a sharp burst of rotation and force once per period, nothing at half the period."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, seconds, 1 / RATE)
    phase = (t % period) - period / 2
    burst = np.exp(-0.5 * (phase / 0.06) ** 2)
    gyro = np.column_stack([2.0 * burst, 1.0 * burst, 15.0 * burst])
    force = np.column_stack([20.0 * burst, 0 * t, G + 10.0 * burst])
    return t, gyro + rng.normal(0, 0.05, gyro.shape), force + rng.normal(0, 0.2, force.shape)


def _hits(t, period):
    return np.arange(3.0, t[-1] - 3.0, period)


def test_gravity_up_holds_a_tilt_and_follows_a_turn():
    t = np.arange(0, 10, 1 / RATE)
    tilt = np.array([0.0, np.sin(0.4), np.cos(0.4)])
    up = gravity_up(t, np.zeros((len(t), 3)), np.tile(G * tilt, (len(t), 1)))
    np.testing.assert_allclose(up, np.tile(tilt, (len(t), 1)), atol=1e-9)
    # at rest for 1 s, then a fast turn about x by 90° in 0.5 s: the gyro carries the estimate through
    # the turn (the world's up seen in the sensor frame is (0, sin θ, cos θ) for a turn θ about x)
    rate = np.where((t >= 1.0) & (t < 1.5), np.pi, 0.0)
    angle = np.cumsum(rate) / RATE
    truth = np.column_stack([0 * t, np.sin(angle), np.cos(angle)])
    wrong = truth * [1, -1, 1]                       # what the opposite sign convention would track
    force = G * truth
    force[(t >= 1.0) & (t < 1.5)] += [0.0, 0.0, 30.0]  # a burst of acceleration during the turn
    up = gravity_up(t, np.column_stack([rate, 0 * t, 0 * t]), force)
    err = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", up, truth), -1, 1)))
    assert err.max() < 10
    assert np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", up, wrong), -1, 1)))[t > 1.5].max() > 60


def test_walking_scores_high_and_strokes_low():
    t, gyro, force = _walk()
    walk = gait_scores(t, gyro, force, _hits(t, 1.04))
    t2, gyro2, force2 = _strokes()
    play = gait_scores(t2, gyro2, force2, _hits(t2, 1.166))
    assert walk.min() > WALKING_SCORE + 0.2
    assert play.max() < WALKING_SCORE - 0.2
    assert walking(t, gyro, force, _hits(t, 1.04))[0].all()
    assert not walking(t2, gyro2, force2, _hits(t2, 1.166))[0].any()


def _bouts(hits):
    return pd.DataFrame({"stroke": np.arange(len(hits)), "t_start": hits - 0.2, "t_end": hits + 0.2,
                         "duration": 0.4, "peak_speed": 3.0, "hit_time": hits})


def test_judge_bouts_rejects_walking_only_when_the_model_asks():
    t, gyro, force = _walk()
    frame = pd.DataFrame(np.column_stack([t, gyro, force]), columns=["t", "gx", "gy", "gz", "ax", "ay", "az"])
    signals = BoutSignals.from_imu(frame, G)
    bouts = _bouts(_hits(t, 1.04))
    model = StrokeModel("imu", "wrist", None, None, [], [], reject_walking=True)
    kept, rejected = judge_bouts(signals, bouts, model, rhythm=False)
    assert len(kept) == 0 and len(rejected) == len(bouts)
    assert list(rejected.columns) == REJECTED_COLUMNS
    assert rejected["reason"].str.startswith("walking").all() and rejected["p_stroke"].isna().all()
    off = StrokeModel("imu", "wrist", None, None, [], [], reject_walking=False)
    assert len(judge_bouts(signals, bouts, off, rhythm=False)[0]) == len(bouts)
    # the JSON form keeps the flag, and a file without it (older models) reads as false
    data = model.to_dict()
    assert StrokeModel.from_dict(data).reject_walking is True
    del data["reject_walking"]
    assert StrokeModel.from_dict(data).reject_walking is False
