"""Evaluation: scores, annotations, TDE with chance references, the CV protocol, uncertainty.

- ``scores``: weighted (balanced) accuracy, accuracy, macro-F1, confusion, robustness curves.
- ``annotations``: annotation files, maneuvers, the expected annotation time E[T].
- ``tde``: time deviation error beside the random-frame, window-centre and peer references.
- ``cv``: the outer splits (grouped by episode, leave-one-episode-out, or a clear error).
- ``stats``: episode bootstrap, paired bootstrap, label permutation, effect sizes.
"""

from __future__ import annotations

from stylepredict.evaluation.annotations import (
    AnnotationError,
    annotation_distribution,
    expected_annotation_time,
    read_annotations,
    validate_annotations,
)
from stylepredict.evaluation.scores import (
    MetricsError,
    classification_scores,
    robustness_curve,
    weighted_accuracy,
)
from stylepredict.evaluation.tde import tde_per_maneuver, tde_summary

__all__ = [
    "AnnotationError",
    "MetricsError",
    "annotation_distribution",
    "classification_scores",
    "expected_annotation_time",
    "read_annotations",
    "robustness_curve",
    "tde_per_maneuver",
    "tde_summary",
    "validate_annotations",
    "weighted_accuracy",
]
