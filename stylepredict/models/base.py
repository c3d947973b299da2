"""What every classifier of the package shares: errors, label handling, class weights.

All classifiers present scikit-learn's estimator face (``__init__`` stores hyper-parameters
only, ``fit(X, y)`` returns self, ``predict``, ``predict_proba``, ``get_params``/``set_params``
through ``BaseEstimator``, seeds passed in as ``random_state``), so one comparison loop and
scikit-learn's model-selection tools (``clone``, ``cross_val_score``, ``GridSearchCV``) serve all.

Class imbalance (SPEC §7: real traffic is mostly conservative) is handled by **class weights**
inversely proportional to class frequency, ``w_c = n / (K · n_c)`` (scikit-learn's
``"balanced"`` rule), applied to each sample's loss term. Weights keep every training sample
and need no random resampling, so a fit is a deterministic function of data and seed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sklearn.exceptions import NotFittedError
from sklearn.utils import check_array, column_or_1d
from sklearn.utils.multiclass import check_classification_targets

from stylepredict.errors import StylePredictError

#: The two behaviour classes (SPEC §7), in the order used for class indices.
BEHAVIOURS: tuple[str, str] = ("aggressive", "conservative")


class ModelError(StylePredictError, ValueError):
    """A classifier got unusable input or parameters, or a saved model cannot be read."""


class NotFittedModelError(ModelError, NotFittedError):
    """``predict``/``predict_proba``/``save`` called before ``fit`` (also scikit-learn's
    ``NotFittedError``, so its tools recognise it)."""


class ModelInputTypeError(ModelError, TypeError):
    """Features of a type a classifier cannot read (sparse matrices, objects)."""


def encode_labels(y: Any, estimator: str = "the classifier") -> tuple[np.ndarray, np.ndarray]:
    """Classes and integer codes of a label vector (scikit-learn's target checks).

    Args:
        y: 1-D labels (strings or integers); a single column is flattened with a warning.
        estimator: the caller's name, for the messages.

    Returns:
        (sorted unique classes, codes with ``classes[codes] == y``).

    Raises:
        ModelError: no labels, not 1-D, empty, continuous, or fewer than two classes.
    """
    if y is None:
        raise ModelError(f"{estimator} requires y to be passed, but the target y is None")
    try:
        arr = column_or_1d(y, warn=True)
        check_classification_targets(arr)
    except ValueError as exc:
        raise ModelError(f"labels: {exc}") from None
    if arr.size == 0:
        raise ModelError("labels must be a non-empty 1-D vector, got none")
    classes, codes = np.unique(arr, return_inverse=True)
    if classes.size < 2:
        raise ModelError(
            f"need at least two classes to train, got 1 class ({classes.tolist()[0]!r})"
        )
    return classes, codes.astype(np.int64)


def balanced_class_weights(codes: np.ndarray, n_classes: int) -> np.ndarray:
    """``n / (K · n_c)`` per class (absent classes get weight 0)."""
    counts = np.bincount(codes, minlength=n_classes).astype(float)
    weights = np.zeros(n_classes)
    present = counts > 0
    weights[present] = codes.size / (present.sum() * counts[present])
    return weights


def as_feature_matrix(
    X: Any, n_features: int | None = None, estimator: str = "the classifier"
) -> np.ndarray:
    """A finite, dense 2-D float64 matrix with at least one row, checked against the fitted
    width (scikit-learn's ``check_array`` and its messages, so its tools recognise them).

    Raises:
        ModelError: not 2-D, empty, complex, non-finite values (row and column named), or the
            wrong number of columns.
        ModelInputTypeError: a sparse matrix or values that are not numbers.
    """
    try:
        arr = check_array(X, dtype=np.float64, ensure_all_finite=False, accept_sparse=False)
    except TypeError as exc:
        raise ModelInputTypeError(f"features: {exc}") from None
    except ValueError as exc:
        raise ModelError(f"features: {exc}") from None
    if not np.isfinite(arr).all():
        r, c = np.argwhere(~np.isfinite(arr))[0]
        raise ModelError(f"non-finite feature value (NaN or inf) at row {r}, column {c}")
    if n_features is not None and arr.shape[1] != n_features:
        raise ModelError(
            f"X has {arr.shape[1]} features, but {estimator} is expecting {n_features} "
            "features as input"
        )
    return np.asarray(arr, dtype=np.float64)
