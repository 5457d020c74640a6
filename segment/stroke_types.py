"""A linear stroke classifier that is a conforming scikit-learn estimator and saves as plain JSON.

:class:`StrokeClassifier` standardises its features and fits a multinomial logistic regression
(:class:`sklearn.linear_model.LogisticRegression`, L2, strength ``1 / C``). It serves both
decisions of issue 20: stroke / non-stroke on whole-bout features, and the stroke type (block,
flip_left, flip_right, topspin_left, topspin_right) of a stroke. After ``fit`` it keeps only
arrays (``mean_``, ``scale_``, ``coef_``, ``intercept_``, ``classes_``) and computes its
probabilities from them with numpy, so :meth:`StrokeClassifier.to_dict` /
:meth:`StrokeClassifier.from_dict` round-trip it exactly through JSON (floats written with
``repr`` precision) and loading a model file never executes code (no pickle).
"""
from __future__ import annotations

from contextlib import contextmanager

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.linear_model import LogisticRegression
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from mocap.base import InputError


@contextmanager
def reading_fields(source, what: str):
    """Turn a missing key (KeyError) or a malformed value (TypeError, ValueError) met while rebuilding ``what``
    from a model file's JSON into an InputError naming the file and the field."""
    try:
        yield
    except KeyError as exc:
        raise InputError("missing field", file=source, field=str(exc.args[0])) from None
    except (TypeError, ValueError) as exc:
        raise InputError(f"malformed {what} ({exc})", file=source) from None


class StrokeClassifier(ClassifierMixin, BaseEstimator):
    """Standardised multinomial logistic regression with a JSON form.

    Parameters
    ----------
    C : float
        Inverse L2 regularisation strength (of standardised features).
    max_iter : int
        Solver iterations.
    clip : float or None
        Clip the standardised features to ``±clip`` (in training and prediction), so a stroke far
        outside the training range (e.g. a watch worn differently) cannot push a linear score
        arbitrarily far; None: no clipping.

    Attributes
    ----------
    classes_ : ndarray, shape (c,)
    mean_, scale_ : ndarray, shape (d,)
        Standardisation (``scale_`` is 1 for constant features).
    coef_ : ndarray, shape (c, d) or (1, d) for two classes
    intercept_ : ndarray, shape (c,) or (1,)
    n_features_in_ : int
    """

    def __init__(self, C: float = 0.1, max_iter: int = 3000, clip: float | None = None):
        self.C = C
        self.max_iter = max_iter
        self.clip = clip

    def _standardise(self, X: np.ndarray) -> np.ndarray:
        """``(X - mean_) / scale_``, clipped to ``±clip`` when set; shape of X (n, d)."""
        Z = (X - self.mean_) / self.scale_
        return Z if self.clip is None else np.clip(Z, -self.clip, self.clip)

    def fit(self, X, y):
        """Fit to features X (n, d) and labels y (n,)."""
        X, y = validate_data(self, X, y, dtype=np.float64)
        check_classification_targets(y)
        self.mean_ = X.mean(axis=0)
        scale = X.std(axis=0)
        self.scale_ = np.where(scale > 1e-12, scale, 1.0)
        classes = np.unique(y)
        if len(classes) < 2:
            raise ValueError(f"need at least two classes to fit, got 1 class ({classes[0]!r})")
        if self.clip is not None and not self.clip > 0:
            raise ValueError(f"clip must be positive or None, got {self.clip!r}")
        lr = LogisticRegression(C=self.C, max_iter=self.max_iter).fit(self._standardise(X), y)
        self.classes_ = lr.classes_
        self.coef_ = lr.coef_.copy()
        self.intercept_ = lr.intercept_.copy()
        self.n_iter_ = lr.n_iter_.copy()
        return self

    def decision_function(self, X) -> np.ndarray:
        """Linear scores, shape (n, c) ((n,) for two classes)."""
        check_is_fitted(self, "coef_")
        X = validate_data(self, X, dtype=np.float64, reset=False)
        z = self._standardise(X) @ self.coef_.T + self.intercept_
        return z[:, 0] if z.shape[1] == 1 else z

    def predict_proba(self, X) -> np.ndarray:
        """Class probabilities, shape (n, c), columns in ``classes_`` order."""
        z = self.decision_function(X)
        if z.ndim == 1:
            p1 = 1.0 / (1.0 + np.exp(-z))
            return np.column_stack([1.0 - p1, p1])
        z = z - z.max(axis=1, keepdims=True)
        e = np.exp(z)
        return e / e.sum(axis=1, keepdims=True)

    def predict(self, X) -> np.ndarray:
        """Most probable class, shape (n,)."""
        check_is_fitted(self, "coef_")
        return self.classes_[np.argmax(self.predict_proba(X), axis=1)]

    def to_dict(self) -> dict:
        """JSON-ready form of the fitted classifier (lists of floats and strings)."""
        check_is_fitted(self, "coef_")
        return {"kind": "standardised-logistic-regression", "C": float(self.C), "max_iter": int(self.max_iter),
                "clip": None if self.clip is None else float(self.clip),
                "classes": [str(c) for c in self.classes_], "mean": self.mean_.tolist(),
                "scale": self.scale_.tolist(), "coef": self.coef_.tolist(), "intercept": self.intercept_.tolist()}

    @classmethod
    def from_dict(cls, data: dict, source=None) -> "StrokeClassifier":
        """Rebuild from :meth:`to_dict` output; InputError naming the field on malformed data."""
        with reading_fields(source, "classifier"):
            clip = data.get("clip")
            model = cls(C=float(data["C"]), max_iter=int(data["max_iter"]),
                        clip=None if clip is None else float(clip))
            model.classes_ = np.asarray(data["classes"], dtype=str)
            model.mean_ = np.asarray(data["mean"], dtype=float)
            model.scale_ = np.asarray(data["scale"], dtype=float)
            model.coef_ = np.asarray(data["coef"], dtype=float)
            model.intercept_ = np.asarray(data["intercept"], dtype=float)
        d = len(model.mean_)
        c = len(model.classes_)
        rows = 1 if c == 2 else c
        bad_clip = model.clip is not None and not model.clip > 0
        if (bad_clip or model.scale_.shape != (d,) or model.coef_.shape != (rows, d)
                or model.intercept_.shape != (rows,) or c < 2
                or not all(np.isfinite(a).all() for a in (model.mean_, model.scale_, model.coef_, model.intercept_))):
            raise InputError(f"classifier arrays do not fit together ({c} classes, {d} features)", file=source)
        model.n_features_in_ = d
        return model
