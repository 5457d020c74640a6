"""Bout features, the stroke / non-stroke decision and the rhythm repair (issue 20)."""
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mocap.io import Recording
from segment.bouts import ALL_FEATURES, BoutSignals, bout_features
from segment.rhythm import refine_bouts, session_rhythm, signal_period
from segment.stroke_model import DEFAULT_MODEL, StrokeModel, judge_bouts
from segment.train import recording_bouts

DATA = Path(__file__).resolve().parent.parent / "data"


def _pulses(period=1.1, n=30, fs=50.0, width=0.08, drop_every=0, seed=0):
    """Gyro-norm-like signal (N,): Gaussian pulses of ~15 rad/s every ``period`` s on a small noise floor."""
    rng = np.random.default_rng(seed)
    t = np.arange(0, period * (n + 1), 1 / fs)
    centres = period * (np.arange(n) + 0.5)
    s = 0.3 + 0.1 * rng.random(len(t))
    s += sum(15.0 * np.exp(-0.5 * ((t - c) / width) ** 2) for c in centres)
    return t, s, centres


def _bouts(t, s, centres, half=0.15):
    rows = [{"stroke": i, "t_start": c - half, "t_end": c + half, "duration": 2 * half,
             "peak_speed": 15.0, "hit_time": c} for i, c in enumerate(centres)]
    return pd.DataFrame(rows)


def test_features_have_the_documented_columns_and_units():
    t, s, centres = _pulses()
    vec = np.zeros((len(t), 6))
    vec[:, 0] = s
    sig = BoutSignals(t, s, np.zeros(len(t)), vec, "imu")
    F = bout_features(sig, _bouts(t, s, centres))
    assert list(F.columns) == ALL_FEATURES and len(F) == len(centres)
    np.testing.assert_allclose(F["log_peak"], np.log(15.35), atol=0.02)      # pulse + noise floor, sampled
    # integral of a Gaussian pulse over ±1.9 σ: 15 · σ · √(2π) · 0.94, plus the floor
    assert np.allclose(F["log_integral"], np.log(15 * 0.08 * np.sqrt(2 * np.pi) * 0.94 + 0.35 * 0.3), atol=0.05)
    assert (F["n_peaks"] == 1).all()
    assert np.allclose(F["sum_ax"], np.exp(F["log_integral"]), rtol=0.02)


def test_gait_features_see_a_bounce_the_arm_does_not_repeat():
    """|f|-|g| bouncing every 0.5 s (steps) around a once-per-second arm swing: high gait_excess;
    a stroke whose force excess comes with its own rotation: low."""
    fs = 50.0
    t = np.arange(0, 20, 1 / fs)
    swing = 4.0 + 3.0 * np.sin(2 * np.pi * 1.0 * t)          # arm swing, period 1 s
    bounce = 8.0 * np.sin(2 * np.pi * 2.0 * t)               # steps, period 0.5 s
    vec = np.zeros((len(t), 6))
    hits = np.array([5.25, 10.25, 15.25])
    seg = pd.DataFrame({"t_start": hits - 0.2, "t_end": hits + 0.2, "hit_time": hits})
    gait = bout_features(BoutSignals(t, swing, bounce, vec, "imu"), seg)
    t2, s, centres = _pulses(period=1.1, n=15)
    stroke = bout_features(BoutSignals(t2, s, 2.0 * s, np.zeros((len(t2), 6)), "imu"), _bouts(t2, s, centres[3:-3]))
    assert (gait["gait_second"] > 0.9).all() and (gait["gait_excess"] > 0.9).all()
    assert (stroke["gait_excess"] < 0.2).all()


def test_rhythm_prefers_the_fundamental_and_matches_the_autocorrelation():
    t, s, _ = _pulses(period=1.1)
    s = s.copy()
    s[(np.round(t / 1.1 - 0.5) % 2 == 0)] *= 0.6               # alternating strong and weak strokes
    period, strength = session_rhythm(t, s)
    assert abs(period - 1.1) < 0.03 and strength > 0.25
    assert abs(signal_period(*_pulses(period=1.5)[:2]) - 1.5) < 0.03


@pytest.mark.parametrize("case", ["split", "merged", "missing"])
def test_rhythm_repair_gives_one_bout_per_stroke(case):
    t, s, centres = _pulses(period=1.0, n=30)
    bouts = _bouts(t, s, centres)
    if case == "split":                                          # stroke 10 in two bouts
        c = centres[10]
        extra = pd.DataFrame([{"t_start": c + 0.02, "t_end": c + 0.1, "hit_time": c + 0.03}])
        bouts.loc[10, ["t_end"]] = c
        bouts = pd.concat([bouts, extra]).sort_values("t_start").reset_index(drop=True)
    elif case == "merged":                                       # strokes 10 and 11 in one bout
        bouts.loc[10, "t_end"] = bouts.loc[11, "t_end"]
        bouts = bouts.drop(index=11).reset_index(drop=True)
    else:                                                        # strokes 10 and 20 lost
        bouts = bouts.drop(index=[10, 20]).reset_index(drop=True)
    out = refine_bouts(t, s, bouts)
    assert len(out) == len(centres)
    np.testing.assert_allclose(np.sort(out["hit_time"].to_numpy()), centres, atol=0.03)
    assert (out["origin"] != "detector").sum() >= 1


def test_no_repair_without_rhythm():
    rng = np.random.default_rng(3)
    t, s, centres = _pulses(period=1.0, n=20)
    bouts = _bouts(t, s, np.sort(rng.uniform(1, 20, 12)))
    out = refine_bouts(t, rng.random(len(t)), bouts)             # white noise: no rhythm
    np.testing.assert_array_equal(out["t_start"], bouts["t_start"])


@pytest.fixture(scope="module")
def shipped():
    if not DEFAULT_MODEL.is_file():
        pytest.skip("no shipped model")
    return StrokeModel.load(DEFAULT_MODEL)


def test_rest_bouts_are_rejected_on_a_real_excerpt(shipped):
    rec = Recording.load(DATA / "applewatch-rest-excerpt")
    signals, bouts, _ = recording_bouts(rec, "imu")
    kept, rejected = judge_bouts(signals, bouts, shipped)
    assert len(bouts) >= 3                                      # the detector alone calls them strokes
    assert len(kept) <= 1 and len(rejected) >= len(bouts) - 1
    assert rejected["reason"].str.startswith("not a stroke").all()
    assert (rejected["p_stroke"] < shipped.threshold).all()


def test_strokes_are_kept_on_a_real_later_day_excerpt(shipped):
    rec = Recording.load(DATA / "applewatch-topspin-excerpt")
    signals, bouts, _ = recording_bouts(rec, "imu")
    kept, _ = judge_bouts(signals, bouts, shipped)
    assert len(kept) >= 0.9 * len(bouts) and len(kept) >= 14     # 20 s at one ball per 1.166 s
    iv = np.median(np.diff(kept["hit_time"]))
    assert abs(iv / signal_period(signals.t, signals.activity) - 1) <= 0.05
    assert set(kept["stroke_type"]) <= set(shipped.types.classes_)
    assert ((kept["stroke_type_p"] > 0) & (kept["stroke_type_p"] <= 1)).all()
