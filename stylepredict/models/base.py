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

from stylepredict.errors import StylePredictError

#: The two behaviour classes (SPEC §7), in the order used for class indices.
BEHAVIOURS: tuple[str, str] = ("aggressive", "conservative")


class ModelError(StylePredictError, ValueError):
    """A classifier got unusable input or parameters, or a saved model cannot be read."""


class NotFittedModelError(ModelError):
    """``predict``/``predict_proba``/``save`` called before ``fit``."""


def encode_labels(y: Any) -> tuple[np.ndarray, np.ndarray]:
    """Classes and integer codes of a label vector.

    Args:
        y: 1-D labels (strings or integers).

    Returns:
        (sorted unique classes, codes with ``classes[codes] == y``).

    Raises:
        ModelError: not 1-D, empty, or fewer than two classes.
    """
    arr = np.asarray(y)
    if arr.ndim != 1 or arr.size == 0:
        raise ModelError(f"labels must be a non-empty 1-D vector, got shape {arr.shape}")
    classes, codes = np.unique(arr, return_inverse=True)
    if classes.size < 2:
        raise ModelError(f"need at least two classes to train, got {classes.tolist()}")
    return classes, codes.astype(np.int64)


def balanced_class_weights(codes: np.ndarray, n_classes: int) -> np.ndarray:
    """``n / (K · n_c)`` per class (absent classes get weight 0)."""
    counts = np.bincount(codes, minlength=n_classes).astype(float)
    weights = np.zeros(n_classes)
    present = counts > 0
    weights[present] = codes.size / (present.sum() * counts[present])
    return weights


def as_feature_matrix(X: Any, n_features: int | None = None) -> np.ndarray:
    """A finite 2-D float64 matrix, checked against the fitted width.

    Raises:
        ModelError: not 2-D, non-finite values, or the wrong number of columns.
    """
    try:
        arr = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"features must be numeric: {exc}") from None
    if arr.ndim != 2:
        raise ModelError(f"features must be a 2-D matrix, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        r, c = np.argwhere(~np.isfinite(arr))[0]
        raise ModelError(f"non-finite feature value at row {r}, column {c}")
    if n_features is not None and arr.shape[1] != n_features:
        raise ModelError(f"expected {n_features} feature columns, got {arr.shape[1]}")
    return arr
