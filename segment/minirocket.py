"""MiniRocket-style random convolutional features of fixed-length multichannel series (issue 20).

Dempster, Schmidt & Webb, *MiniRocket: a very fast (almost) deterministic transform for time
series classification* (KDD 2021), in numpy. The 84 fixed kernels of length 9 (weights −1 with three
2s, so every kernel sums to 0) are applied at several dilations to the sum of a random subset of the
input channels; the bias of every (dilation, kernel) pair is a set of quantiles of that pair's
convolution output on one random training series (the only thing :meth:`MiniRocket.fit` learns),
and each feature is the *proportion of positive values* (PPV) of the convolution output minus one
bias. Half of the (dilation, kernel) pairs see the series zero-padded (their PPV over all T samples),
the other half only the samples where the dilated kernel fits ("valid"). The channels may carry
different units (rad/s, m/s²), so each is first divided by its standard deviation over the training
series (``scale_``) before channels are summed.

Everything the transform needs is a few small integer and float arrays (:meth:`MiniRocket.to_dict`),
so a fitted transform saves as plain JSON and loading it executes nothing.
"""
from __future__ import annotations

import itertools

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils.validation import check_is_fitted

from mocap.base import InputError

from .stroke_types import reading_fields

TAPS = 9
"""Kernel length (samples)."""
KERNELS = np.full((84, TAPS), -1.0)
KERNELS[np.arange(84)[:, None], np.array(list(itertools.combinations(range(TAPS), 3)))] = 2.0
"""The 84 MiniRocket kernels (84, 9): −1 everywhere, 2 at three of the nine taps."""
_PHI = (np.sqrt(5.0) - 1.0) / 2.0


def _dilations(length: int, n_features: int, max_dilations: int) -> tuple:
    """Dilations (D,) and features per (dilation, kernel) pair (D,) for series of ``length`` samples."""
    per_kernel = max(1, n_features // 84)
    top = max(1.0, (length - 1) / (TAPS - 1))
    d = np.floor(2.0 ** np.linspace(0.0, np.log2(top), min(max_dilations, per_kernel))).astype(int)
    dilations, counts = np.unique(d, return_counts=True)
    per = counts * (per_kernel // counts.sum())
    per[: per_kernel % counts.sum()] += 1                   # the remainder, at most one per dilation
    per = np.maximum(per, 1)
    return dilations, per


def _convolve(S: np.ndarray, dilation: int) -> np.ndarray:
    """Kernel j at one dilation over series ``S[:, j]`` (n, 84, T), zero-padded: (n, 84, T)."""
    n, k, T = S.shape
    pad = (TAPS // 2) * dilation
    padded = np.zeros((n, k, T + 2 * pad), dtype=S.dtype)
    padded[:, :, pad:pad + T] = S
    taps = sliding_window_view(padded, (TAPS - 1) * dilation + 1, axis=2)[..., ::dilation]   # (n, 84, T, 9)
    return np.einsum("njtk,jk->njt", taps, KERNELS.astype(S.dtype))


class MiniRocket(TransformerMixin, BaseEstimator):
    """MiniRocket features (PPV) of multichannel series of one length, a conforming transformer.

    Parameters
    ----------
    n_features : int
        At most this many features (84 per bias level). ``n_features // 84`` grid points spaced
        exponentially from dilation 1 to ``(T − 1) / 8`` (at most ``max_dilations``) are floored to whole
        dilations; each dilation gets as many biases per kernel as grid points fall on it, plus one more per
        dilation for the remainder, so short series get fewer (81 samples, 4 200 asked: 3 444 features).
    max_dilations : int
        At most this many dilations per kernel, spaced exponentially from 1 to ``(T − 1) / 8``.
    max_channels : int
        Each (dilation, kernel) pair sums a random subset of 1 … ``min(max_channels, c)`` channels.
    random_state : int
        Seed of the channel subsets, of the training series the biases come from.

    Attributes
    ----------
    length_ : int
        Series length T the transform was fitted to.
    dilations_ : ndarray of int, shape (D,)
    per_pair_ : ndarray of int, shape (D,)
        Features (biases) per kernel at each dilation.
    channels_ : ndarray of bool, shape (D, 84, c)
        Channels each (dilation, kernel) pair sums.
    scale_ : ndarray, shape (c,)
        Standard deviation of each channel over the training series (1 for a constant channel).
    biases_ : ndarray, shape (n_features_out,)
        Bias of every feature, ordered by dilation, kernel, quantile.
    n_features_in_ : int
        Channels c.
    """

    def __init__(self, n_features: int = 4200, max_dilations: int = 32, max_channels: int = 3,
                 random_state: int = 0):
        self.n_features = n_features
        self.max_dilations = max_dilations
        self.max_channels = max_channels
        self.random_state = random_state

    @staticmethod
    def _check(X) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 3 or X.shape[2] < TAPS:
            raise ValueError(f"X must be (n, channels, T ≥ {TAPS}), got shape {X.shape}")
        if not np.isfinite(X).all():
            raise ValueError("X holds NaN or infinite values")
        return X

    def fit(self, X, y=None):
        """Draw the channel subsets and learn the biases from training series X (n, c, T)."""
        X = self._check(X)
        n, c, T = X.shape
        if c > 62:
            raise ValueError(f"at most 62 channels, got {c}")
        rng = np.random.default_rng(self.random_state)
        self.length_, self.n_features_in_ = T, c
        scale = X.std(axis=(0, 2))
        self.scale_ = np.where(scale > 1e-12, scale, 1.0)
        X = X / self.scale_[None, :, None]
        self.dilations_, self.per_pair_ = _dilations(T, self.n_features, self.max_dilations)
        D = len(self.dilations_)
        top = min(self.max_channels, c)
        k = rng.integers(1, top + 1, size=(D, 84))
        order = np.argsort(rng.random((D, 84, c)), axis=2)
        self.channels_ = order < k[:, :, None]
        pick = rng.integers(0, n, size=(D, 84))
        biases = []
        for i, d in enumerate(self.dilations_):
            out = self._pair_outputs(X[pick[i]], i, d, diagonal=True)                   # (84, T)
            q = np.mod(np.arange(1, self.per_pair_[i] + 1)[None, :] * _PHI
                       + np.arange(84)[:, None] * self.per_pair_[i] * _PHI, 1.0)          # low-discrepancy
            biases.append(np.stack([np.quantile(out[j], q[j]) for j in range(84)]).ravel())
        self.biases_ = np.concatenate(biases)
        return self

    def _pair_outputs(self, X: np.ndarray, i: int, d: int, diagonal: bool = False) -> np.ndarray:
        """Convolution outputs of the channel sums at dilation index i (the convolution is linear, so
        the channels are summed first): (n, 84, T), or with ``diagonal`` kernel j on row j of X only (84, T)."""
        mask = self.channels_[i].astype(X.dtype)                                      # (84, c)
        if diagonal:
            return _convolve(np.einsum("jct,jc->jt", X, mask)[None], int(d))[0]
        return _convolve(np.einsum("nct,jc->njt", X, mask), int(d))

    def transform(self, X) -> np.ndarray:
        """PPV features (n, ``biases_.size``) of series X (n, c, T), in [0, 1]."""
        check_is_fitted(self, "biases_")
        X = self._check(X)
        if X.shape[1:] != (self.n_features_in_, self.length_):
            raise ValueError(f"X must be (n, {self.n_features_in_}, {self.length_}), got {X.shape}")
        X = X / self.scale_[None, :, None]
        T = self.length_
        out, start = [], 0
        for i, d in enumerate(self.dilations_):
            m = int(self.per_pair_[i])
            bias = self.biases_[start:start + 84 * m].reshape(84, m)
            start += 84 * m
            edge = min((TAPS // 2) * int(d), (T - 1) // 2)
            valid = np.zeros((84, T), dtype=bool)
            valid[:, edge:T - edge] = True
            valid[(np.arange(84) + i) % 2 == 0] = True                                 # padded pairs: all of T
            rows = []
            for a in range(0, len(X), 256):                                            # bounded memory
                o = self._pair_outputs(X[a:a + 256], i, d)                             # (b, 84, T)
                o[:, ~valid] = -np.inf                                                 # never above a bias
                hit = (o[:, :, None, :] > bias[None, :, :, None]).view(np.uint8)
                rows.append((hit.sum(axis=3, dtype=np.uint16) / valid.sum(axis=1)[None, :, None]).reshape(len(o), -1))
            out.append(np.concatenate(rows))
        return np.hstack(out)

    def to_dict(self) -> dict:
        """JSON-ready form (parameters and fitted arrays; ``channel_sets``: the channels of every pair as a
        bit mask, bit k for channel k)."""
        check_is_fitted(self, "biases_")
        return {"kind": "minirocket", "n_features": int(self.n_features), "max_dilations": int(self.max_dilations),
                "max_channels": int(self.max_channels), "random_state": int(self.random_state),
                "length": int(self.length_), "channels": int(self.n_features_in_),
                "dilations": self.dilations_.tolist(), "per_pair": self.per_pair_.tolist(),
                "scale": self.scale_.tolist(),
                "channel_sets": (self.channels_ * (1 << np.arange(self.n_features_in_))).sum(axis=2).tolist(),
                "biases": self.biases_.tolist()}

    @classmethod
    def from_dict(cls, data: dict, source=None) -> "MiniRocket":
        """Rebuild from :meth:`to_dict` output; InputError naming the field on malformed data."""
        with reading_fields(source, "MiniRocket transform"):
            m = cls(int(data["n_features"]), int(data["max_dilations"]), int(data["max_channels"]),
                    int(data["random_state"]))
            m.length_, m.n_features_in_ = int(data["length"]), int(data["channels"])
            m.dilations_ = np.asarray(data["dilations"], dtype=int)
            m.per_pair_ = np.asarray(data["per_pair"], dtype=int)
            m.scale_ = np.asarray(data["scale"], dtype=float)
            bits = np.asarray(data["channel_sets"], dtype=np.int64)
            m.biases_ = np.asarray(data["biases"], dtype=float)
        D = len(m.dilations_)
        c = m.n_features_in_
        if (not 1 <= c <= 62 or m.length_ < TAPS or bits.shape != (D, 84) or (bits < 1).any() or (bits >= 1 << c).any()
                or m.scale_.shape != (m.n_features_in_,) or not (m.scale_ > 0).all()
                or m.per_pair_.shape != (D,) or (m.per_pair_ < 1).any() or (m.dilations_ < 1).any()
                or m.biases_.shape != (84 * int(m.per_pair_.sum()),) or not np.isfinite(m.biases_).all()):
            raise InputError("MiniRocket arrays do not fit together", file=source, field="transform")
        m.channels_ = ((bits[..., None] >> np.arange(c)) & 1).astype(bool)
        return m
