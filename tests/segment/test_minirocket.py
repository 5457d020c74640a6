"""The MiniRocket transform (segment.minirocket): PPV by definition, JSON round trip, a conforming transformer."""
import json

import numpy as np
import pytest

from mocap.base import InputError
from segment.minirocket import KERNELS, MiniRocket


def _series(n=24, c=2, T=41, seed=0):
    """Two classes: a slow and a fast sine on channel 0, noise elsewhere (n, c, T), labels (n,)."""
    rng = np.random.default_rng(seed)
    y = np.arange(n) % 2
    t = np.arange(T) / T
    X = rng.normal(0, 0.3, (n, c, T))
    X[:, 0] += np.sin(2 * np.pi * np.where(y == 0, 2.0, 6.0)[:, None] * t + rng.uniform(0, 6, (n, 1)))
    return X, y


def test_features_are_the_proportion_of_positive_values_by_definition():
    X, _ = _series()
    m = MiniRocket(n_features=168, max_channels=2, random_state=1).fit(X)
    Z = m.transform(X[:3])
    assert Z.shape == (3, m.biases_.size) and ((Z >= 0) & (Z <= 1)).all()
    # feature 0: dilation dilations_[0], kernel 0, first bias; padded pair (kernel 0 at dilation index 0)
    d, T = int(m.dilations_[0]), X.shape[2]
    s = (X[0] / m.scale_[:, None])[m.channels_[0, 0]].sum(axis=0)
    padded = np.concatenate([np.zeros(4 * d), s, np.zeros(4 * d)])
    conv = np.array([padded[t:t + 8 * d + 1:d] @ KERNELS[0] for t in range(T)])
    assert Z[0, 0] == pytest.approx(np.mean(conv > m.biases_[0]))
    # the next kernel (index 1) is an unpadded pair: PPV over the samples where the kernel fits
    j = m.per_pair_[0]
    s1 = (X[0] / m.scale_[:, None])[m.channels_[0, 1]].sum(axis=0)
    valid = np.array([s1[t:t + 8 * d + 1:d] @ KERNELS[1] for t in range(T - 8 * d)])
    assert Z[0, j] == pytest.approx(np.mean(valid > m.biases_[j]))


def test_round_trips_through_json_exactly_and_refuses_malformed_data():
    X, _ = _series()
    m = MiniRocket(n_features=168).fit(X)
    data = json.loads(json.dumps(m.to_dict()))
    np.testing.assert_array_equal(MiniRocket.from_dict(data).transform(X), m.transform(X))
    data["biases"] = data["biases"][:-1]
    with pytest.raises(InputError, match="do not fit"):
        MiniRocket.from_dict(data)
    with pytest.raises(InputError, match="missing field"):
        MiniRocket.from_dict({k: v for k, v in m.to_dict().items() if k != "scale"})


def test_is_a_conforming_transformer_that_separates_rhythms():
    from sklearn.base import clone
    from sklearn.linear_model import RidgeClassifierCV
    from sklearn.model_selection import cross_val_score
    from sklearn.pipeline import make_pipeline

    X, y = _series(30)
    pipe = make_pipeline(clone(MiniRocket(n_features=168)), RidgeClassifierCV(alphas=np.logspace(-2, 2, 5)))
    assert cross_val_score(pipe, X, y, cv=3).mean() > 0.9
    with pytest.raises(ValueError, match="must be"):
        MiniRocket().fit(X[:, 0])
    with pytest.raises(ValueError, match="must be"):
        MiniRocket(n_features=168).fit(X).transform(X[:, :, :30])
