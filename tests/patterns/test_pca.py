"""Hit alignment and StrokePCA."""

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError

from mocap.base import InputError
from patterns.pca import StrokePCA, align_strokes
from segment.strokes import StrokeSet
from tests.helpers.stroke_family import CENTRE, SPREAD, make_strokes


@pytest.fixture(scope="module")
def strokes():
    return make_strokes(16, seed=3, n=60)


def test_alignment_puts_every_hit_on_one_grid_index(strokes):
    a = align_strokes(strokes)
    h = a.hit_index
    np.testing.assert_allclose(a.times[:, h], strokes.hit_times, atol=1e-12)
    np.testing.assert_allclose(a.times[:, 0], strokes.times[:, 0])
    np.testing.assert_allclose(a.times[:, -1], strokes.times[:, -1])
    assert np.all(np.abs(a.hit_positions - CENTRE) <= SPREAD + 1e-3)
    # rotation vectors are relative to the mean hitting orientation: small at the hit
    assert np.rad2deg(np.linalg.norm(a.features[:, h, 3:], axis=1)).max() < 5.0
    np.testing.assert_allclose(np.linalg.norm(a.quaternions, axis=-1), 1.0, atol=1e-12)


def test_pca_reconstructs_training_strokes_and_orders_modes(strokes):
    a = align_strokes(strokes)
    pca = StrokePCA(n_components=len(strokes) - 1).fit(a)
    rec = pca.inverse_transform(pca.scores_)
    np.testing.assert_allclose(rec, a.features, atol=1e-9)
    r = pca.explained_variance_ratio_
    assert np.all(np.diff(r) <= 1e-12) and r.sum() <= 1 + 1e-9
    np.testing.assert_allclose(pca.transform(a.features), pca.scores_, atol=1e-12)
    # reconstruct is affine in the scores
    s1, s2 = pca.scores_[0], pca.scores_[1]
    np.testing.assert_allclose(pca.inverse_transform(0.3 * s1 + 0.7 * s2),
                               0.3 * pca.inverse_transform(s1) + 0.7 * pca.inverse_transform(s2), atol=1e-12)
    # a fraction keeps at least that much variance
    pca99 = StrokePCA(0.99).fit(a)
    assert pca99.explained_variance_ratio_.sum() >= 0.99 and pca99.n_components_ < pca.n_components_


def test_fewer_strokes_than_modes_is_an_error(strokes):
    with pytest.raises(InputError, match="more strokes than modes"):
        StrokePCA(n_components=8).fit(align_strokes(strokes.subset(range(5))))


def test_nan_in_strokes_is_an_error(strokes):
    bad = strokes.subset(range(6))
    bad.records[2, 10, 1] = np.nan
    with pytest.raises(InputError, match="NaN"):
        align_strokes(bad)


def test_unequal_lengths_are_an_error():
    a, b = make_strokes(3, seed=1, n=40), make_strokes(3, seed=1, n=50)
    with pytest.raises(InputError, match="unequal length"):
        align_strokes([a, b])
    with pytest.raises(ValueError):
        StrokeSet(np.concatenate([a.records, b.records[:, :40]]), a.quaternions, a.times, a.velocities,
                  a.angular_velocities, a.hit_times, a.segment_ids)


def test_stroke_pca_is_a_scikit_learn_transformer(strokes):
    pca = StrokePCA(n_components=0.99, angle_scale=0.2)
    assert clone(pca).get_params() == {"n_components": 0.99, "angle_scale": 0.2}
    with pytest.raises(NotFittedError):
        pca.transform(np.zeros((2, strokes.n_points, 6)))
    scores = pca.fit_transform(strokes)                           # a StrokeSet is aligned first
    assert pca.get_params() == {"n_components": 0.99, "angle_scale": 0.2}   # fit set n_components_ only
    assert 1 <= pca.n_components_ < len(strokes) and scores.shape == (len(strokes), pca.n_components_)
    np.testing.assert_allclose(pca.transform(pca.aligned_.features), scores, atol=1e-12)
    np.testing.assert_allclose(pca.transform(pca.inverse_transform(scores)), scores, atol=1e-9)
