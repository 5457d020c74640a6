"""The stopping detector: an adaptive two-class Gaussian classifier (the paper's Eqs. 6–10).

Class 0 is *static*, class 1 *dynamic*. Each class ``ω_i`` has a Gaussian class-conditional
density ``p(x | ω_i) = N(μ_i, Σ_i)`` (Eq. 6) with the maximum-likelihood estimates of Eqs. 7–8
(``Σ`` divides by ``n``, not ``n - 1``) and a prior ``P(ω_i)``; a sample is assigned to the class
with the larger discriminant (Eqs. 9–10)::

    d_i(x) = -½ (x - μ_i)ᵀ Σ_i⁻¹ (x - μ_i) + ln P(ω_i) - ½ ln|Σ_i| - (r/2) ln 2π

Fitting
-------
- ``fit(X, y)``: supervised, Eqs. 7–8 per class; given the same labels the classifier is the one
  of scikit-learn's ``QuadraticDiscriminantAnalysis`` (which divides by ``n - 1``). Any two class
  labels are accepted; the per-class arrays follow ``classes_`` (the sorted labels), so with the
  labels 0 (static) and 1 (dynamic) index 0 is static.
- ``fit(X)``: unsupervised and adaptive. Initialised from quantiles of column 0 (the activity
  signal, e.g. the speed): samples below the ``init_quantiles[0]`` quantile seed the static class,
  samples above ``init_quantiles[1]`` the dynamic one; then EM iterates to a maximum of the
  two-Gaussian mixture likelihood (each M-step is Eqs. 7–8 with posterior weights). The component
  with the lower mean of column 0 is the static class.
- ``partial_fit(X[, y])``: streaming adaptation. Sufficient statistics (weights, means,
  scatter matrices) are merged exactly; with ``memory`` set, old statistics decay by
  ``exp(-n_new / memory)`` so the model follows slow changes (e.g. of sensor noise).

Degenerate input
----------------
- Exact linear dependencies between features (the paper's third feature ``s_t - s_{t-1}`` is one
  of the first two) make every covariance singular. The detector fits in the column space of the
  pooled data (directions with variance above ``1e-10`` of the largest); there the densities are
  proper and the discriminant is exact (``r`` in Eq. 9 is that rank). ``basis_`` holds the
  directions.
- A class covariance that is singular within the column space (condition number above
  ``1 / reg_covar``, e.g. a class of identical samples) gets ``reg_covar × λ_max`` added to its
  diagonal, with a :class:`DegenerateFitWarning`.
- An unsupervised fit whose classes are barely separated (the data look like one class: all
  static or all dynamic) or whose smaller class holds under ``min_prior`` of the samples warns
  with :class:`DegenerateFitWarning`; the fit is still returned. "Barely separated" is the fit's
  own Bayes error: the mean over the samples of the smaller class posterior, the misclassification
  rate the fitted classes expect. One class of sway or sensor noise split in two gives 0.26–0.28;
  the wrist-IMU sessions of ../shared/data (36, strokes and rest) give 0.012–0.092, the simulated
  sample 0.001. The separation of the class means, ``(μ_1 - μ_0) / σ_0``, is kept as
  ``separation_``: on the wrist sessions it is 1.35–14 where the split is right, so it does not
  tell one class from two.
- Too few samples, NaN or infinite features, a feature count other than the fit's:
  :class:`mocap.base.InputError` (a ValueError, as scikit-learn's conventions ask).

The detector is a conforming scikit-learn classifier (``check_estimator`` passes, see
tests/segment/test_detector.py): input checked by ``validate_data``, ``n_features_in_``,
``check_is_fitted``, binary-only tags.
"""
from __future__ import annotations

import warnings

import numpy as np
from scipy.special import logsumexp
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils.multiclass import check_classification_targets, type_of_target
from sklearn.utils.validation import check_is_fitted, validate_data

from mocap.base import InputError

STATIC, DYNAMIC = 0, 1
"""Class labels."""

_RANK_TOL = 1e-10


class DegenerateFitWarning(UserWarning):
    """The stopping detector's fit is degenerate (regularised covariance, one-class data)."""


def _weighted_stats(X: np.ndarray, R: np.ndarray):
    """Weights (2,), means (2, d) and scatter matrices (2, d, d) of ``X`` (N, d) under weights R (N, 2)."""
    W = R.sum(axis=0)
    means = (R.T @ X) / np.where(W > 0, W, 1.0)[:, None]
    scatter = np.empty((2, X.shape[1], X.shape[1]))
    for i in range(2):  # two classes, not a per-sample loop
        D = X - means[i]
        scatter[i] = (D * R[:, i:i + 1]).T @ D
    return W, means, scatter


def _merge_stats(a, b):
    """Combine two sets of (weights, means, scatter) exactly (Chan et al.'s parallel update)."""
    Wa, ma, Ca = a
    Wb, mb, Cb = b
    W = Wa + Wb
    safe = np.where(W > 0, W, 1.0)
    m = (Wa[:, None] * ma + Wb[:, None] * mb) / safe[:, None]
    d = ma - mb
    C = Ca + Cb + (Wa * Wb / safe)[:, None, None] * d[:, :, None] * d[:, None, :]
    return W, m, C


class StoppingDetector(ClassifierMixin, BaseEstimator):
    """Adaptive two-class (static / dynamic) Gaussian classifier of the paper's Eqs. 6–10.

    Parameters
    ----------
    reg_covar : float
        Relative regularisation of a singular class covariance (see the module docstring).
    max_iter : int
        Maximum EM iterations of the unsupervised fit.
    tol : float
        EM stops when the mean log-likelihood per sample changes by less than ``tol``.
    init_quantiles : (float, float)
        Quantiles of column 0 that seed the static (below the first) and dynamic (above the
        second) classes of the unsupervised fit.
    memory : float or None
        Effective memory (samples) of :meth:`partial_fit`; None keeps all statistics.
    max_bayes_error : float
        An unsupervised fit warns when its classes' expected misclassification rate (mean smaller
        posterior, ``bayes_error_``) is above this.
    min_prior : float
        An unsupervised fit warns when a class prior is below this.
    max_em_samples : int or None
        EM iterates on an evenly strided subset of at most this many samples; a final E- and
        M-step then uses every sample (None: iterate on all).

    Attributes
    ----------
    classes_ : ndarray, shape (2,)
        The labels :meth:`predict` returns: ``[0, 1]`` (static, dynamic) after an unsupervised fit,
        the sorted labels of ``y`` after a supervised one. The arrays below are indexed like
        ``classes_``: 0 static and 1 dynamic after an unsupervised fit or with 0/1 labels.
    means_ : ndarray, shape (2, d)
        Class means (Eq. 7), feature units.
    covariances_ : ndarray, shape (2, d, d)
        ML class covariances (Eq. 8), before regularisation.
    priors_ : ndarray, shape (2,)
        Class priors ``P(ω_i)``.
    counts_ : ndarray, shape (2,)
        (Weighted) number of samples behind each class.
    basis_ : ndarray, shape (d, r)
        Orthonormal basis of the column space the densities live in.
    n_iter_ : int
        M-steps of the last fit: EM iterations of an unsupervised fit, 1 for a supervised one (a
        single M-step with the given labels).
    converged_ : bool
        Whether EM converged within ``max_iter``.
    regularized_ : ndarray of bool, shape (2,)
        Which class covariances were regularised.
    separation_ : float
        ``(μ_1 - μ_0) / σ_0`` of column 0 (unsupervised fit).
    bayes_error_ : float
        Mean over the (EM) samples of the smaller class posterior (unsupervised fit).
    n_features_in_ : int
    """

    def __init__(self, reg_covar: float = 1e-9, max_iter: int = 300, tol: float = 1e-7,
                 init_quantiles=(0.25, 0.75), memory: float | None = None,
                 max_bayes_error: float = 0.15, min_prior: float = 0.005, max_em_samples: int | None = 200_000):
        self.reg_covar = reg_covar
        self.max_iter = max_iter
        self.tol = tol
        self.init_quantiles = init_quantiles
        self.memory = memory
        self.max_bayes_error = max_bayes_error
        self.min_prior = min_prior
        self.max_em_samples = max_em_samples

    # ------------------------------------------------------------------ validation
    def _validate(self, X, reset: bool, y=None):
        """``X`` as a finite float (N, d) array (and ``y`` as 1-D labels when given).

        scikit-learn's ``validate_data`` checks the shape, dtype, sparsity and ``n_features_in_``;
        its ValueErrors become :class:`InputError` with the same message. NaN and inf are found
        here so that the message names the first bad sample.
        """
        try:
            if y is None:
                X = validate_data(self, X, reset=reset, dtype=np.float64, ensure_all_finite=False)
            else:
                X, y = validate_data(self, X, y, reset=reset, dtype=np.float64, ensure_all_finite=False)
        except InputError:
            raise
        except ValueError as exc:
            raise InputError(str(exc)) from None
        if not np.isfinite(X.sum()):
            bad = ~np.isfinite(X).all(axis=1)
            raise InputError(f"features contain NaN or inf ({int(bad.sum())} samples, first at sample "
                             f"{int(np.argmax(bad))})", row=int(np.argmax(bad)) + 1)
        if reset:
            need = max(10, 2 * (X.shape[1] + 1))
            if len(X) < need:
                raise InputError(f"too short to fit the stopping detector: {len(X)} sample(s), need ≥ {need}")
        return X if y is None else (X, y)

    def _class_index(self, y) -> np.ndarray:
        """Index (0 static, 1 dynamic) of each label of ``y`` in :attr:`classes_`."""
        idx = np.searchsorted(self.classes_, y)
        known = (idx < len(self.classes_)) & (self.classes_[np.minimum(idx, len(self.classes_) - 1)] == y)
        if not known.all():
            raise InputError(f"label {y[np.argmax(~known)]!r} is not one of the fitted classes "
                             f"{self.classes_.tolist()}", row=int(np.argmax(~known)) + 1)
        return idx

    @staticmethod
    def _hard_weights(idx: np.ndarray) -> np.ndarray:
        """One-hot class weights (N, 2) of class indices (N,)."""
        return np.column_stack([idx == 0, idx == 1]).astype(float)

    # ------------------------------------------------------------------ parameters
    def _set_basis(self, X: np.ndarray) -> None:
        C = np.cov(X, rowvar=False, bias=True).reshape(X.shape[1], X.shape[1])
        lam, vec = np.linalg.eigh(C)
        keep = lam > _RANK_TOL * max(lam.max(), np.finfo(float).tiny)
        if not keep.any():
            raise InputError("features are constant: nothing to classify (no motion and no noise)")
        self.basis_ = vec[:, keep]
        self._pooled_scale = float(lam.max())

    def _set_stats(self, stats, warn: bool = True) -> None:
        W, means, scatter = stats
        self.counts_ = W
        self.means_ = means
        self.covariances_ = scatter / np.where(W > 0, W, 1.0)[:, None, None]
        self.priors_ = W / W.sum()
        self._stats = stats
        basis = self.basis_                                   # (d, r)
        rank = basis.shape[1]
        self._proj = np.empty((2, rank, basis.shape[0]))
        self._const = np.empty(2)
        self.regularized_ = np.zeros(2, dtype=bool)
        for i in range(2):
            cov = basis.T @ self.covariances_[i] @ basis      # class covariance in the column space
            lam = np.linalg.eigvalsh(cov)
            floor = self.reg_covar * max(lam.max(), self.reg_covar * self._pooled_scale, np.finfo(float).tiny)
            if lam.min() < floor:
                cov = cov + floor * np.eye(rank)
                self.regularized_[i] = True
            chol = np.linalg.cholesky(cov)
            self._proj[i] = np.linalg.solve(chol, basis.T)    # z = L⁻¹ Bᵀ (x - μ)
            logdet = 2.0 * np.log(np.diag(chol)).sum()
            with np.errstate(divide="ignore"):
                self._const[i] = np.log(self.priors_[i]) - 0.5 * logdet - 0.5 * rank * np.log(2 * np.pi)
        # d_1 - d_0 as one quadratic form xᵀQx + bᵀx + k (fast path of decision_function/predict)
        precision = np.einsum("irj,irk->ijk", self._proj, self._proj)     # Σ_i⁻¹ (pseudo-inverse), (2, d, d)
        precision_mean = np.einsum("ijk,ik->ij", precision, self.means_)
        self._quad = -0.5 * (precision[1] - precision[0])
        self._lin = precision_mean[1] - precision_mean[0]
        self._offset = float(self._const[1] - self._const[0]
                             - 0.5 * (self.means_[1] @ precision_mean[1] - self.means_[0] @ precision_mean[0]))
        # the expanded form cancels terms of size |Σ⁻¹| |μ|²: use it only where that loses < 1e-6
        self._fast = bool(np.abs(precision).max() * max(np.abs(self.means_).max(), 1.0) ** 2 < 1e10)
        if warn and self.regularized_.any():
            names = ", ".join(n for n, f in zip(("static", "dynamic"), self.regularized_) if f)
            warnings.warn(f"stopping detector: singular covariance of the {names} class regularised "
                          f"(reg_covar={self.reg_covar:g}); the features of that class are (nearly) constant",
                          DegenerateFitWarning, stacklevel=3)

    def _joint_log(self, X: np.ndarray) -> np.ndarray:
        """Discriminants d_i(x) of Eq. 9, shape (N, 2)."""
        D = np.empty((len(X), 2))
        for i in range(2):
            whitened = (X - self.means_[i]) @ self._proj[i].T
            D[:, i] = self._const[i] - 0.5 * np.einsum("ij,ij->i", whitened, whitened)
        return D

    # ------------------------------------------------------------------ fitting
    def fit(self, X, y=None):
        """Fit supervised (``y`` given: two class labels, static first) or unsupervised (EM).

        Parameters
        ----------
        X : array_like, shape (N, d)
            Features (e.g. :func:`segment.features.speed_features`); column 0 is the activity signal.
        y : array_like, shape (N,), optional
            Class labels, two distinct values (0 static and 1 dynamic, or any other two).
        """
        if y is None:
            X = self._validate(X, reset=True)
            self.classes_ = np.array([STATIC, DYNAMIC])
            self._set_basis(X)
            return self._fit_em(X)
        X, y = self._validate(X, reset=True, y=y)
        check_classification_targets(y)
        kind = type_of_target(y, input_name="y")
        if kind != "binary":
            raise InputError(f"Only binary classification is supported. The type of the target is {kind} "
                             "(the stopping detector has two classes: static and dynamic).")
        self.classes_, idx = np.unique(y, return_inverse=True)
        if len(self.classes_) != 2:
            raise InputError(f"fit(X, y) needs samples of both classes (static and dynamic), got "
                             f"{len(self.classes_)} class(es)")
        self._set_basis(X)
        self._set_stats(_weighted_stats(X, self._hard_weights(idx)))
        self.n_iter_, self.converged_ = 1, True
        return self

    def _fit_em(self, X_all: np.ndarray):
        stride = 1
        if self.max_em_samples and len(X_all) > self.max_em_samples:
            stride = int(np.ceil(len(X_all) / self.max_em_samples))
        X = X_all[::stride]
        s = X[:, 0]
        lo, hi = np.quantile(s, self.init_quantiles)
        R = np.column_stack([s <= lo, s >= hi]).astype(float)
        if R[:, 0].sum() == 0 or R[:, 1].sum() == 0 or lo >= hi:
            R = np.column_stack([s <= np.median(s), s > np.median(s)]).astype(float)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DegenerateFitWarning)
            self._set_stats(_weighted_stats(X, R), warn=False)
        ll_old = -np.inf
        self.converged_ = False
        for it in range(1, self.max_iter + 1):
            D = self._joint_log(X)
            norm = logsumexp(D, axis=1)
            R = np.exp(D - norm[:, None])
            ll = float(norm.mean())
            self._set_stats(_weighted_stats(X, R), warn=False)
            self.n_iter_ = it
            if abs(ll - ll_old) < self.tol * max(1.0, abs(ll)):
                self.converged_ = True
                break
            ll_old = ll
        if stride > 1:                                   # final E- and M-step on all samples
            D = self._joint_log(X_all)
            R = np.exp(D - logsumexp(D, axis=1)[:, None])
            self._set_stats(_weighted_stats(X_all, R), warn=False)
        if self.means_[0, 0] > self.means_[1, 0]:
            W, m, C = self._stats
            self._set_stats((W[::-1].copy(), m[::-1].copy(), C[::-1].copy()), warn=False)
        self._set_stats(self._stats, warn=True)
        self._check_degenerate(float(np.minimum(R[:, 0], R[:, 1]).mean()))
        return self

    def _check_degenerate(self, bayes_error: float) -> None:
        sep = (self.means_[1, 0] - self.means_[0, 0]) / np.sqrt(max(self.covariances_[0, 0, 0], np.finfo(float).tiny))
        self.separation_ = float(sep)
        self.bayes_error_ = bayes_error
        if bayes_error > self.max_bayes_error:
            warnings.warn(f"stopping detector: the two classes are barely separated (their expected "
                          f"misclassification {100 * bayes_error:.0f} % > {100 * self.max_bayes_error:g} %; "
                          f"(μ1-μ0)/σ0 = {sep:.2f}); the data look like one class (all static or all "
                          "dynamic), so the static/dynamic split is not meaningful", DegenerateFitWarning,
                          stacklevel=3)
        elif self.priors_.min() < self.min_prior:
            which = "static" if self.priors_[0] < self.priors_[1] else "dynamic"
            warnings.warn(f"stopping detector: the {which} class holds only {100 * self.priors_.min():.2f} % "
                          "of the samples (nearly all one class)", DegenerateFitWarning, stacklevel=3)

    def partial_fit(self, X, y=None, classes=None):
        """Adapt to a new batch while streaming.

        The first call fits (as :meth:`fit`). Later calls merge the batch's sufficient statistics
        (labels ``y`` if given, else the current posterior) into the model, after decaying the old
        ones by ``exp(-len(X) / memory)`` when ``memory`` is set. ``classes`` is accepted for
        scikit-learn's streaming convention; the classes are those of the first batch.
        """
        if not hasattr(self, "means_"):
            return self.fit(X, y)
        if y is not None:
            X, y = self._validate(X, reset=False, y=y)
            R = self._hard_weights(self._class_index(y))
        else:
            X = self._validate(X, reset=False)
            R = self._posterior(X)
        W, m, C = self._stats
        if self.memory:
            f = np.exp(-len(X) / float(self.memory))
            W, C = W * f, C * f
        self._set_stats(_merge_stats((W, m, C), _weighted_stats(X, R)))
        return self

    # ------------------------------------------------------------------ prediction
    def decision_function(self, X) -> np.ndarray:
        """``d_1(x) - d_0(x)`` (Eq. 9): the log posterior odds of ``classes_[1]`` (dynamic), shape (N,)."""
        check_is_fitted(self)
        X = self._validate(X, reset=False)
        if not self._fast:
            D = self._joint_log(X)
            return D[:, 1] - D[:, 0]
        return np.einsum("ij,ij->i", X @ self._quad + self._lin, X) + self._offset

    def predict(self, X) -> np.ndarray:
        """Class label of each sample by Eq. 10 (:attr:`classes_`: 0 static, 1 dynamic), shape (N,)."""
        second = self.decision_function(X) > 0
        return self.classes_[second.view(np.int8)]

    def _posterior(self, X: np.ndarray) -> np.ndarray:
        """Posterior class probabilities (N, 2) of validated features."""
        D = self._joint_log(X)
        return np.exp(D - logsumexp(D, axis=1)[:, None])

    def predict_proba(self, X) -> np.ndarray:
        """Posterior class probabilities, shape (N, 2)."""
        check_is_fitted(self)
        return self._posterior(self._validate(X, reset=False))

    def predict_log_proba(self, X) -> np.ndarray:
        """Log posterior class probabilities, shape (N, 2)."""
        check_is_fitted(self)
        D = self._joint_log(self._validate(X, reset=False))
        return D - logsumexp(D, axis=1)[:, None]

    def score_samples(self, X) -> np.ndarray:
        """Log density of the two-class mixture ``ln Σ_i P(ω_i) p(x | ω_i)`` per sample, shape (N,)."""
        check_is_fitted(self)
        return logsumexp(self._joint_log(self._validate(X, reset=False)), axis=1)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.classifier_tags.multi_class = False          # two classes: static and dynamic
        return tags
