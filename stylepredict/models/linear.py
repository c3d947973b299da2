"""Logistic regression and support-vector classifiers (scikit-learn pipelines with scaling).

Both standardise features first (``StandardScaler``) and weight classes by inverse frequency
(``class_weight="balanced"``).

**Decision (SVM probabilities):** the SVM is an RBF ``SVC`` trained *without* scikit-learn's
``probability=True``, which runs an internal 5-fold cross-validation and multiplies the fit time
by ~5. ``predict`` is the sign of the decision function; ``predict_proba`` is a Platt sigmoid
fitted on the training decision values without an intercept, so that P = 1/2 on the margin and
the most probable class is the predicted one (slightly over-confident, used only for ranking and
for reporting; no metric of the project depends on it).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.linear_model import LogisticRegression
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC

from stylepredict.models.base import NotFittedModelError, as_feature_matrix, encode_labels


def make_logistic_regression(
    C: float = 1.0, l1_ratio: float = 0.0, random_state: int = 0, max_iter: int = 1000
) -> Pipeline:
    """Standardise, then class-weighted logistic regression.

    Args:
        C: inverse regularisation strength.
        l1_ratio: 0 for L2 (default), 1 for lasso (L1) — the Cheung et al. baseline uses 1.
        random_state: seed (used by the liblinear solver's coordinate order).
        max_iter: solver iterations.

    Returns:
        An unfitted pipeline with steps ``scale`` and ``clf``.
    """
    solver = "liblinear" if l1_ratio > 0 else "lbfgs"
    return Pipeline(
        [
            ("scale", StandardScaler()),
            (
                "clf",
                LogisticRegression(
                    C=C,
                    l1_ratio=l1_ratio,
                    solver=solver,
                    class_weight="balanced",
                    random_state=random_state,
                    max_iter=max_iter,
                ),
            ),
        ]
    )


class SVMClassifier(ClassifierMixin, BaseEstimator):
    """Standardise, then a class-weighted RBF support-vector machine.

    Args:
        C: penalty of margin violations.
        gamma: RBF width (``"scale"`` = 1 / (F · Var X) after scaling).
        random_state: seed (SVC uses it only for probability estimates, kept for uniformity).
        cache_size: kernel cache [MB].
    """

    def __init__(
        self,
        C: float = 1.0,
        gamma: float | str = "scale",
        random_state: int = 0,
        cache_size: float = 500.0,
    ) -> None:
        self.C = C
        self.gamma = gamma
        self.random_state = random_state
        self.cache_size = cache_size

    def fit(self, X: Any, y: Any) -> SVMClassifier:
        """Train on features ``X`` (n × F) and labels ``y``; returns self.

        Raises:
            ModelError: bad features or one class only.
        """
        X_arr = as_feature_matrix(X, estimator=type(self).__name__)
        classes, codes = encode_labels(y, type(self).__name__)
        self.pipeline_ = Pipeline(
            [
                ("scale", StandardScaler()),
                (
                    "svc",
                    SVC(
                        C=self.C,
                        gamma=self.gamma,
                        kernel="rbf",
                        class_weight="balanced",
                        cache_size=self.cache_size,
                        random_state=self.random_state,
                    ),
                ),
            ]
        ).fit(X_arr, codes)
        decision = self._decision(X_arr)
        # no intercept: P = 1/2 exactly on the margin, so argmax of predict_proba is predict
        self.platt_ = LogisticRegression(C=1e6, max_iter=1000, fit_intercept=False).fit(
            decision, codes
        )
        self.classes_ = classes
        self.n_features_in_ = X_arr.shape[1]
        return self

    def _decision(self, X_arr: np.ndarray) -> np.ndarray:
        d = self.pipeline_.decision_function(X_arr)
        return np.asarray(d).reshape(X_arr.shape[0], -1)

    def _features(self, X: Any) -> np.ndarray:
        return as_feature_matrix(X, self.n_features_in_, type(self).__name__)

    def _check_fitted(self) -> None:
        if not hasattr(self, "pipeline_"):
            raise NotFittedModelError("SVMClassifier is not fitted; call fit first")

    def decision_function(self, X: Any) -> np.ndarray:
        """Signed distance to the margin (binary) or one column per class."""
        self._check_fitted()
        return np.asarray(self.pipeline_.decision_function(self._features(X)))

    def predict(self, X: Any) -> np.ndarray:
        """The SVM's class per row (decision function, not the Platt probabilities)."""
        self._check_fitted()
        codes = self.pipeline_.predict(self._features(X))
        return self.classes_[np.asarray(codes, dtype=np.int64)]

    def predict_proba(self, X: Any) -> np.ndarray:
        """Platt-scaled probabilities (n × K), columns in the order of ``classes_``."""
        self._check_fitted()
        return np.asarray(self.platt_.predict_proba(self._decision(self._features(X))))
