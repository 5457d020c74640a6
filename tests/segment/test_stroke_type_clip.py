"""StrokeClassifier's clipping of standardised features (the shipped type classifier, issue 20)."""
import json

import numpy as np
import pytest

from mocap.base import InputError
from segment.stroke_types import StrokeClassifier


def _data(seed=0, n=60):
    rng = np.random.default_rng(seed)
    y = np.repeat(["a", "b", "c"], n)
    X = rng.normal(0, 1, (len(y), 4)) + np.repeat(rng.normal(0, 2, (3, 4)), n, axis=0)
    return X, y


def test_clipped_scores_stop_growing_outside_the_training_range():
    X, y = _data()
    model = StrokeClassifier(C=1.0, clip=2.0).fit(X, y)
    edge = model.mean_ + 2.0 * model.scale_
    far = model.mean_ + np.array([50.0, 2.0, 9.0, 3.0]) * model.scale_
    np.testing.assert_allclose(model.decision_function(far[None]), model.decision_function(edge[None]))
    plain = StrokeClassifier(C=1.0).fit(X, y)
    assert not np.allclose(plain.decision_function(far[None]), plain.decision_function(edge[None]))
    assert (model.predict(X) == y).mean() > 0.9


def test_clip_round_trips_and_old_files_load_without_it():
    X, y = _data(1)
    model = StrokeClassifier(C=1.0, clip=2.0).fit(X, y)
    data = json.loads(json.dumps(model.to_dict()))
    again = StrokeClassifier.from_dict(data)
    assert again.clip == 2.0
    np.testing.assert_array_equal(again.predict_proba(X * 3), model.predict_proba(X * 3))
    del data["clip"]                                   # a model file written before clipping existed
    assert StrokeClassifier.from_dict(data).clip is None


@pytest.mark.parametrize("clip", [0.0, -1.0])
def test_non_positive_clip_is_refused(clip):
    X, y = _data(2, 10)
    with pytest.raises(ValueError):
        StrokeClassifier(clip=clip).fit(X, y)
    data = StrokeClassifier(clip=1.0).fit(X, y).to_dict()
    data["clip"] = clip
    with pytest.raises(InputError):
        StrokeClassifier.from_dict(data)
