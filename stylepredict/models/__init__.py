"""Behaviour classifiers and the paper's baselines, all with scikit-learn's estimator API.

``make_model(name)`` for ``name`` in ``MODEL_NAMES`` (lr, svm, rnn, mlp, dane, cheung,
majority); ``save_model``/``load_model`` without pickle; ``compare_models`` (in
``stylepredict.models.evaluation``) runs the paper's Table IV comparison. torch is imported
only by the modules that need it.
"""

from __future__ import annotations

from stylepredict.models.base import BEHAVIOURS, ModelError, NotFittedModelError
from stylepredict.models.registry import (
    MODEL_INPUTS,
    MODEL_NAMES,
    PARAM_GRIDS,
    load_model,
    make_model,
    save_model,
)

__all__ = [
    "BEHAVIOURS",
    "MODEL_INPUTS",
    "MODEL_NAMES",
    "PARAM_GRIDS",
    "ModelError",
    "NotFittedModelError",
    "load_model",
    "make_model",
    "save_model",
]
