"""Classification scores: weighted (balanced) accuracy and friends, and robustness curves.

"Weighted accuracy" (SPEC §7) is **balanced accuracy**, the mean per-class recall over the
classes present in the truth, so that a classifier answering the majority class for everyone
scores 1/K (0.5 for the two behaviours), never the majority share. It is always reported with
plain accuracy, macro-F1, the confusion matrix and the majority-class baseline
(``classification_scores``). The confusion matrix is ``sklearn.metrics.confusion_matrix``; the
scores are computed from it (the tests compare them with scikit-learn's own functions), because
the bootstrap in ``stylepredict.evaluation.stats`` needs them from summed per-episode counts.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import polars as pl

from stylepredict.errors import StylePredictError


class MetricsError(StylePredictError, ValueError):
    """Inputs to a metric are malformed (empty, mismatched, out of range)."""


@dataclass
class ClassificationScores:
    """Scores of one prediction against the truth, with the majority-class baseline beside it.

    Attributes:
        weighted_accuracy: balanced accuracy, mean per-class recall over classes present in
            the truth (the paper's "weighted accuracy", SPEC §7).
        accuracy: fraction correct.
        macro_f1: unweighted mean of per-class F1 over ``labels``.
        confusion: confusion matrix, rows = true class, columns = predicted, order ``labels``.
        labels: class order of ``confusion``.
        n: number of samples.
        majority_class: the class the baseline predicts.
        majority_weighted_accuracy: the baseline's weighted accuracy (1/K when all K classes
            are present in the truth).
        majority_accuracy: the baseline's accuracy (the majority share).
        majority_macro_f1: the baseline's macro-F1.
    """

    weighted_accuracy: float
    accuracy: float
    macro_f1: float
    confusion: np.ndarray
    labels: tuple[Any, ...]
    n: int
    majority_class: Any
    majority_weighted_accuracy: float
    majority_accuracy: float
    majority_macro_f1: float

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly form (confusion as nested lists, labels as strings)."""
        return {
            "weighted_accuracy": self.weighted_accuracy,
            "accuracy": self.accuracy,
            "macro_f1": self.macro_f1,
            "confusion": self.confusion.tolist(),
            "labels": [str(v) for v in self.labels],
            "n": self.n,
            "majority_class": str(self.majority_class),
            "majority_weighted_accuracy": self.majority_weighted_accuracy,
            "majority_accuracy": self.majority_accuracy,
            "majority_macro_f1": self.majority_macro_f1,
        }


def confusion_matrix(
    y_true: Sequence[Any] | np.ndarray,
    y_pred: Sequence[Any] | np.ndarray,
    labels: Sequence[Any] | None = None,
) -> tuple[np.ndarray, tuple[Any, ...]]:
    """Count (true, predicted) pairs.

    Args:
        y_true: true classes.
        y_pred: predicted classes, same length.
        labels: class order; default the sorted union of both.

    Returns:
        (matrix of shape (K, K) with rows = true, columns = predicted; the class order).

    Raises:
        MetricsError: empty or mismatched inputs, or a class outside ``labels``.
    """
    from sklearn.metrics import confusion_matrix as sk_confusion_matrix

    t = np.asarray(y_true)
    p = np.asarray(y_pred)
    if t.ndim != 1 or p.ndim != 1 or t.shape != p.shape:
        raise MetricsError(f"y_true and y_pred must be 1-D of one length, got {t.shape}, {p.shape}")
    if t.size == 0:
        raise MetricsError("no samples to score")
    order = tuple(labels) if labels is not None else tuple(np.unique(np.concatenate([t, p])))
    known = set(order)
    for v in set(t.tolist()) | set(p.tolist()):
        if v not in known:
            raise MetricsError(f"class {v!r} is not among labels {list(order)}")
    matrix = sk_confusion_matrix(t, p, labels=list(order)).astype(np.int64)
    return matrix, order


def scores_from_confusion(matrix: np.ndarray) -> tuple[float, float, float]:
    """(weighted accuracy, accuracy, macro-F1) of a confusion matrix (rows = true class).

    Raises:
        MetricsError: an empty matrix.
    """
    if matrix.sum() == 0:
        raise MetricsError("no samples to score")
    support = matrix.sum(axis=1)
    predicted = matrix.sum(axis=0)
    diag = np.diag(matrix).astype(float)
    present = support > 0
    recall = np.divide(diag, support, out=np.zeros_like(diag), where=present)
    precision = np.divide(diag, predicted, out=np.zeros_like(diag), where=predicted > 0)
    denom = precision + recall
    f1 = np.divide(2 * precision * recall, denom, out=np.zeros_like(diag), where=denom > 0)
    weighted_accuracy = float(recall[present].mean())
    accuracy = float(diag.sum() / matrix.sum())
    return weighted_accuracy, accuracy, float(f1.mean())


def weighted_accuracy(
    y_true: Sequence[Any] | np.ndarray, y_pred: Sequence[Any] | np.ndarray
) -> float:
    """Balanced accuracy: the mean over classes present in ``y_true`` of per-class recall.

    Raises:
        MetricsError: empty or mismatched inputs.
    """
    matrix, _ = confusion_matrix(y_true, y_pred)
    return scores_from_confusion(matrix)[0]


def classification_scores(
    y_true: Sequence[Any] | np.ndarray,
    y_pred: Sequence[Any] | np.ndarray,
    labels: Sequence[Any] | None = None,
    y_train: Sequence[Any] | np.ndarray | None = None,
) -> ClassificationScores:
    """Weighted (balanced) accuracy, accuracy, macro-F1, confusion matrix and majority baseline.

    Args:
        y_true: true classes.
        y_pred: predicted classes.
        labels: class order (default: sorted union of truth and prediction).
        y_train: the training labels; the baseline predicts their majority class. Default
            ``y_true`` (ties go to the first class in sorted order).

    Returns:
        The scores.

    Raises:
        MetricsError: empty or mismatched inputs.
    """
    matrix, order = confusion_matrix(y_true, y_pred, labels)
    wa, acc, f1 = scores_from_confusion(matrix)
    ref = np.asarray(y_train if y_train is not None else y_true)
    values, counts = np.unique(ref, return_counts=True)
    majority = values[int(np.argmax(counts))]
    if majority not in order:
        order = (*order, majority)
    t = np.asarray(y_true)
    base_matrix, _ = confusion_matrix(t, np.full(t.shape, majority, dtype=t.dtype), order)
    bwa, bacc, bf1 = scores_from_confusion(base_matrix)
    if matrix.shape != base_matrix.shape:
        matrix, _ = confusion_matrix(y_true, y_pred, order)
    return ClassificationScores(
        weighted_accuracy=wa,
        accuracy=acc,
        macro_f1=f1,
        confusion=matrix,
        labels=order,
        n=int(t.size),
        majority_class=majority.item() if hasattr(majority, "item") else majority,
        majority_weighted_accuracy=bwa,
        majority_accuracy=bacc,
        majority_macro_f1=bf1,
    )


@dataclass
class RobustnessCurve:
    """Metrics of one evaluation repeated under increasing noise (SPEC §6).

    Attributes:
        kind: what the noise is added to (``"centrality"`` or ``"positions"``).
        table: one row per noise level: ``noise_level`` then one column per metric.
    """

    kind: str
    table: pl.DataFrame = field(default_factory=pl.DataFrame)


def robustness_curve(
    evaluate: Callable[[float], Mapping[str, float]],
    levels: Sequence[float] = (0.0, 1e-4, 1e-3, 1e-2, 1e-1),
    kind: str = "centrality",
) -> RobustnessCurve:
    """Run ``evaluate(level)`` at each noise level and collect its metrics as a curve.

    The caller's ``evaluate`` adds the noise (with its own seed), recomputes what depends on it
    and returns metrics by name (e.g. weighted accuracy, mean TDE); this function only orders,
    checks and tabulates, so it can wrap any evaluation.

    Args:
        evaluate: level -> {metric name: value}; every level must return the same names.
        levels: noise levels (the paper's ε ∈ {1e-4, …, 1e-1}; 0 gives the clean reference).
        kind: label of the noise kind, kept with the curve.

    Returns:
        The curve.

    Raises:
        MetricsError: no level, a negative level, or metrics that differ between levels.
    """
    if not levels:
        raise MetricsError("no noise level")
    rows: list[dict[str, float]] = []
    names: list[str] | None = None
    for level in sorted(float(v) for v in levels):
        if level < 0:
            raise MetricsError(f"noise level must be non-negative, got {level}")
        metrics = dict(evaluate(level))
        if names is None:
            names = list(metrics)
        elif set(metrics) != set(names):
            raise MetricsError(
                f"noise level {level}: metrics {sorted(metrics)} differ from {sorted(names)}"
            )
        rows.append({"noise_level": level, **{k: float(metrics[k]) for k in names}})
    return RobustnessCurve(kind=kind, table=pl.DataFrame(rows))
