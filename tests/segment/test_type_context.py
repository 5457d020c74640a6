"""Stroke types smoothed along a recording's strokes (segment.type_context, issue 20)."""
import json

import numpy as np
import pandas as pd
import pytest

from mocap.base import InputError
from segment.stroke_model import RAW_TYPE_COLUMNS, TYPE_COLUMNS, StrokeModel
from segment.train import TYPE_FEATURES, TYPE_SWITCH, fit_stroke_model
from segment.type_context import smooth_types


def _probabilities(labels, right=0.9, k=5):
    """One row per stroke: ``right`` on its label, the rest shared."""
    p = np.full((len(labels), k), (1 - right) / (k - 1))
    p[np.arange(len(labels)), labels] = right
    return p


def test_uniform_transitions_leave_the_classifier_unchanged():
    p = np.random.default_rng(0).dirichlet(np.ones(5), size=30)
    np.testing.assert_allclose(smooth_types(p, 0.8), p, atol=1e-12)


def test_a_doubtful_stroke_in_a_run_takes_the_run_type_and_real_switches_survive():
    labels = np.repeat([0, 3, 1], 8)                               # three runs of 8 strokes
    p = _probabilities(labels, right=0.7)
    doubtful = 4
    p[doubtful] = [0.3, 0.0, 0.0, 0.4, 0.3]                         # a stroke of run 0 called type 3
    post = smooth_types(p, TYPE_SWITCH)
    np.testing.assert_allclose(post.sum(axis=1), 1.0)
    assert p.argmax(axis=1)[doubtful] == 3 and post.argmax(axis=1)[doubtful] == 0
    np.testing.assert_array_equal(np.delete(post.argmax(axis=1), doubtful), np.delete(labels, doubtful))


def test_a_confident_single_stroke_of_another_type_is_kept():
    labels = np.array([0] * 6 + [2] + [0] * 6)
    post = smooth_types(_probabilities(labels, right=0.97), TYPE_SWITCH)
    np.testing.assert_array_equal(post.argmax(axis=1), labels)


@pytest.mark.parametrize("switch", [0.0, 1.0, -0.1])
def test_switch_outside_zero_one_is_refused(switch):
    with pytest.raises(ValueError, match="switch"):
        smooth_types(np.full((3, 5), 0.2), switch)


@pytest.fixture(scope="module")
def fitted():
    """A fitted three-type model and its training features (one fit for the module)."""
    rng = np.random.default_rng(1)
    labels = np.repeat(["block", "flip_left", "topspin_right"], 30).astype(object)
    centres = rng.normal(0, 3, (3, len(TYPE_FEATURES)))
    X = np.repeat(centres, 30, axis=0) + rng.normal(0, 1, (90, len(TYPE_FEATURES)))
    return fit_stroke_model(pd.DataFrame(X, columns=TYPE_FEATURES), labels, "imu", "wrist"), X


def test_model_smooths_by_default_keeps_the_raw_call_and_round_trips(tmp_path, fitted):
    model, X = fitted
    assert model.type_switch == TYPE_SWITCH
    F = pd.DataFrame(X, columns=TYPE_FEATURES)
    cols = model.type_columns(F)
    assert list(cols) == TYPE_COLUMNS + RAW_TYPE_COLUMNS
    raw_type, raw_p = model.classify(F)
    np.testing.assert_array_equal(cols["stroke_type_raw"], raw_type)
    np.testing.assert_array_equal(cols["stroke_type_raw_p"], raw_p)
    again = StrokeModel.load(model.save(tmp_path / "m.json"))
    assert again.type_switch == TYPE_SWITCH
    np.testing.assert_array_equal(again.type_columns(F)["stroke_type_p"], cols["stroke_type_p"])
    again.type_switch = None                                      # off: the classifier's columns only
    assert list(again.type_columns(F)) == TYPE_COLUMNS


@pytest.mark.parametrize("bad", [0, 1.5, "0.3", True])
def test_bad_type_switch_in_the_file_is_bad_input(tmp_path, fitted, bad):
    data = fitted[0].to_dict()
    data["type_switch"] = bad
    path = tmp_path / "m.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match="type_switch"):
        StrokeModel.load(path)
