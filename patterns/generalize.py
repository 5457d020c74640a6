"""Generalisation to unseen hitting points: PCA scores predicted from the hitting position.

Three predictors of the scores ``s`` (m,) and of the timing ``[pre, post]`` durations (s) from the
input ``x`` (hitting position, m, world frame; optionally followed by the incoming ball velocity,
m/s, world frame):

* ``"lwr"`` — locally weighted regression, as in the input–output maps of Matsushima, Hashimoto,
  Takeuchi and Miyazaki, "A Learning Approach to Robotic Table Tennis" (IEEE Trans. Robotics, 2005):
  a local linear model fitted at each query by weighted least squares with Gaussian weights
  ``exp(-|x - x_i|² / 2h²)`` on standardised inputs; the bandwidth ``h`` is chosen by leave-one-out
  cross-validation.
* ``"condition"`` — Gaussian conditioning (as ProMPs condition on a via-point): the scores'
  distribution ``N(0, diag(explained variance))`` conditioned on the hitting position, which is
  linear in the scores, ``p_hit = μ_h + C_h s``, and on any other known pose (the initial and
  final paddle poses, as the paper fits its splines "according to the initial and final poses").
* ``"lwr+condition"`` (default) — the LWR prediction as the prior mean with the LWR's
  leave-one-out residual covariance, conditioned the same way.
* ``"ridge"`` — a global linear ridge baseline (scikit-learn ``RidgeCV``).
"""
from __future__ import annotations

import warnings

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.linear_model import RidgeCV
from sklearn.utils.validation import check_is_fitted, validate_data

from mocap.base import InputError

METHODS = ("lwr+condition", "lwr", "condition", "ridge")


class ExtrapolationWarning(UserWarning):
    """A hitting point lies outside the demonstrated range (the prediction extrapolates)."""


class LWRMap(RegressorMixin, BaseEstimator):
    """Locally weighted (linear) regression, vectorised over queries.

    A conforming scikit-learn regressor (``check_estimator`` passes): inputs checked by
    ``validate_data`` (NaN, inf, shape, ``n_features_in_``), one or several outputs.

    Parameters
    ----------
    bandwidth : float or None
        Kernel width in standardised input units; None = choose from ``bandwidths`` by
        leave-one-out error.
    ridge : float
        Tikhonov term on the local slopes (standardised units), keeps sparse neighbourhoods stable.
    bandwidths : tuple of float
        Grid searched when ``bandwidth`` is None.

    Attributes
    ----------
    bandwidth_ : float
    loo_residuals_ : ndarray, shape (k, p)
        Leave-one-out residuals at the chosen bandwidth.
    x_mean_, x_std_ : ndarray, shape (d,)
        Standardisation of the inputs.
    X_ : ndarray, shape (k, d)
        Standardised training inputs.
    Y_ : ndarray, shape (k, p)
        Training outputs.
    n_features_in_ : int
    """

    def __init__(self, bandwidth=None, ridge=1e-3, bandwidths=(0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0)):
        self.bandwidth = bandwidth
        self.ridge = ridge
        self.bandwidths = bandwidths

    def fit(self, X, Y) -> "LWRMap":
        """Standardise the inputs X (k, d) and choose the bandwidth for the outputs Y (k,) or (k, p)."""
        X, Y = validate_data(self, X, Y, dtype=np.float64, multi_output=True, y_numeric=True)
        self._single_output = Y.ndim == 1
        Y = Y.reshape(len(Y), -1)
        self.x_mean_ = X.mean(axis=0)
        self.x_std_ = np.where(X.std(axis=0) > 0, X.std(axis=0), 1.0)
        self.X_ = (X - self.x_mean_) / self.x_std_
        self.Y_ = Y
        grid = [self.bandwidth] if self.bandwidth is not None else list(self.bandwidths)
        best = None
        for h in grid:
            res = Y - self._predict_standardised(self.X_, h, loo=True)
            err = float(np.sum(res**2))
            if best is None or err < best[0]:
                best = (err, h, res)
        _, self.bandwidth_, self.loo_residuals_ = best
        return self

    def _predict_standardised(self, Z: np.ndarray, h: float, loo: bool = False) -> np.ndarray:
        """Local linear fits at standardised queries Z (q, d) with kernel width h: predictions (q, p)."""
        offsets = Z[:, None, :] - self.X_[None, :, :]                         # (q, k, d)
        weights = np.exp(-0.5 * np.sum(offsets**2, axis=2) / h**2)            # (q, k)
        if loo:
            np.fill_diagonal(weights, 0.0)
        design = np.concatenate([np.ones(offsets.shape[:2] + (1,)), -offsets], axis=2)  # [1, x_i - x_q]
        gram = np.einsum("qk,qki,qkj->qij", weights, design, design)
        reg = np.full(design.shape[2], self.ridge)
        reg[0] = 1e-12
        gram += np.eye(design.shape[2]) * reg * np.maximum(weights.sum(axis=1), 1e-12)[:, None, None]
        rhs = np.einsum("qk,qki,kp->qip", weights, design, self.Y_)
        beta = np.linalg.solve(gram, rhs)
        return beta[:, 0, :]

    def predict(self, X) -> np.ndarray:
        """Predictions (q,) or (q, p) at inputs X (q, d)."""
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        out = self._predict_standardised((X - self.x_mean_) / self.x_std_, self.bandwidth_)
        return out[:, 0] if self._single_output else out

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        return tags


def condition_on_hit(prior_mean: np.ndarray, prior_cov: np.ndarray, hit_mean: np.ndarray,
                     hit_modes: np.ndarray, target: np.ndarray, noise: float = 1e-4):
    """Gaussian conditioning of scores on a linear observation of the hitting pose.

    Parameters
    ----------
    prior_mean : ndarray, shape (m,)
    prior_cov : ndarray, shape (m, m)
        Score distribution (m², PCA metric).
    hit_mean : ndarray, shape (c,)
        Mean-stroke value of the observed hit features (e.g. position, m).
    hit_modes : ndarray, shape (c, m)
        How each mode moves the observed features.
    target : ndarray, shape (c,)
        Requested hit features.
    noise : float or ndarray, shape (c,)
        Observation standard deviation (same units as ``target``), one for all rows or per row.

    Returns
    -------
    (ndarray (m,), ndarray (m, m))
        Posterior mean and covariance.
    """
    h = np.asarray(hit_modes, dtype=float)
    innovation_cov = h @ prior_cov @ h.T + np.diag(np.broadcast_to(np.asarray(noise, dtype=float) ** 2, (h.shape[0],)))
    gain = np.linalg.solve(innovation_cov, h @ prior_cov).T     # (m, c)
    innovation = np.asarray(target, dtype=float) - (hit_mean + h @ prior_mean)
    return prior_mean + gain @ innovation, prior_cov - gain @ h @ prior_cov


class ScorePredictor:
    """Predict PCA scores and timing from the hitting point (+ conditioning on known poses).

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.

    Attributes
    ----------
    X_ : ndarray, shape (k, d)
        Training inputs (hit position (m) [+ ball velocity (m/s)]).
    """

    def __init__(self, method: str = "lwr+condition"):
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        self.method = method

    def fit(self, X, scores, durations, explained_variance) -> "ScorePredictor":
        """Fit on k demonstrations.

        Parameters
        ----------
        X : ndarray, shape (k, d)
            Hit position (m, world frame), optionally followed by extra inputs.
        scores : ndarray, shape (k, m)
        durations : ndarray, shape (k, 2)
            ``[pre-hit, post-hit]`` durations (s).
        explained_variance : ndarray, shape (m,)
            Prior variance of the scores.
        """
        self.X_ = np.asarray(X, dtype=float)
        self.scores_ = np.asarray(scores, dtype=float)
        self.durations_ = np.asarray(durations, dtype=float)
        self.prior_cov_ = np.diag(np.asarray(explained_variance, dtype=float))
        if self.method in ("lwr", "lwr+condition"):
            self.score_map_ = LWRMap().fit(self.X_, self.scores_)
            self.duration_map_ = LWRMap().fit(self.X_, self.durations_)
            res = self.score_map_.loo_residuals_
            self.residual_cov_ = res.T @ res / max(len(res) - 1, 1)
        elif self.method == "ridge":
            alphas = np.logspace(-6, 2, 17)
            self._x_mean = self.X_.mean(axis=0)
            self._x_std = np.where(self.X_.std(axis=0) > 0, self.X_.std(axis=0), 1.0)
            z = (self.X_ - self._x_mean) / self._x_std
            self.score_map_ = RidgeCV(alphas=alphas).fit(z, self.scores_)
            self.duration_map_ = RidgeCV(alphas=alphas).fit(z, self.durations_)
        return self

    def predict(self, x, constraint=None, noise: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
        """Scores (m,) and ``[pre, post]`` durations (s) for one input x (d,).

        Parameters
        ----------
        x : array (d,)
            Input (hit position first).
        constraint : (ndarray (c, m), ndarray (c,), ndarray (c,)[, ndarray (c,)]), optional
            Linear observation ``(H, offset, target[, sigma])`` of the stroke, ``offset + H s = target``
            with per-row standard deviation ``sigma`` (e.g. hit, start and end poses); used by the
            conditioning methods.
        noise : float
            Observation standard deviation when the constraint carries none.
        """
        x = np.asarray(x, dtype=float).reshape(1, -1)
        if x.shape[1] != self.X_.shape[1]:
            raise ValueError(f"input must have {self.X_.shape[1]} values, got {x.shape[1]}")
        if self.method == "ridge":
            z = (x - self._x_mean) / self._x_std
            return self.score_map_.predict(z)[0], self.duration_map_.predict(z)[0]
        if self.method == "condition":
            s, cov, d = np.zeros(self.scores_.shape[1]), self.prior_cov_, self.durations_.mean(axis=0)
        else:
            s, cov, d = self.score_map_.predict(x)[0], self.residual_cov_, self.duration_map_.predict(x)[0]
        if self.method != "lwr" and constraint is not None:
            h, offset, target = constraint[:3]
            sigma = constraint[3] if len(constraint) > 3 else noise
            s, _ = condition_on_hit(s, cov, offset, h, target, sigma)
        return s, d


def extrapolation(X_train: np.ndarray, x: np.ndarray, margin: float = 0.1) -> dict:
    """How far a hitting point lies from the demonstrated ones.

    Parameters
    ----------
    X_train : ndarray, shape (k, 3)
        Demonstrated hitting positions (m).
    x : ndarray, shape (3,)
        Requested hitting position (m).
    margin : float
        The demonstrated box is widened by this fraction of its extent on each axis.

    Returns
    -------
    dict
        ``outside`` (m): distance from the widened box (0 inside); ``nearest`` (m): distance to the
        nearest demonstrated hit; ``low``, ``high`` (3,): the demonstrated box.
    """
    X_train = np.asarray(X_train, dtype=float)
    x = np.asarray(x, dtype=float).reshape(3)
    lo, hi = X_train.min(axis=0), X_train.max(axis=0)
    pad = margin * (hi - lo)
    gap = np.maximum(0.0, np.maximum(lo - pad - x, x - hi - pad))
    return {"outside": float(np.linalg.norm(gap)),
            "nearest": float(np.min(np.linalg.norm(X_train - x, axis=1))), "low": lo, "high": hi}


def check_hit(X_train: np.ndarray, x: np.ndarray, margin: float = 0.1) -> dict:
    """Validate a requested hitting position; warn (ExtrapolationWarning) when it is out of range."""
    x = np.asarray(x, dtype=float).reshape(-1)
    if x.shape != (3,) or not np.isfinite(x).all():
        raise InputError(f"hitting position must be 3 finite numbers (m), got {x.tolist()}", field="hit")
    info = extrapolation(X_train, x, margin)
    if info["outside"] > 0:
        box = ", ".join(f"{a} ∈ [{l:.3f}, {h:.3f}]" for a, l, h in zip("xyz", info["low"], info["high"]))
        warnings.warn(f"hitting point ({x[0]:.3f}, {x[1]:.3f}, {x[2]:.3f}) m is {info['outside']:.3f} m "
                      f"outside the demonstrated range ({box} m, widened by {margin:.0%}); nearest "
                      f"demonstrated hit {info['nearest']:.3f} m away: the stroke is extrapolated",
                      ExtrapolationWarning, stacklevel=3)
    return info
