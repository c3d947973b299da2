"""Behaviour classifiers and the paper's baselines, all with scikit-learn's estimator API.

``make_model(name)`` for ``name`` in ``MODEL_NAMES`` (lr, svm, rnn, mlp, dane, cheung,
majority); ``save_model``/``load_model`` without pickle; ``compare_models`` (in
``stylepredict.models.evaluation``) runs the paper's Table IV comparison. torch is imported
only by the modules that need it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from stylepredict._lazy import lazy_exports

if TYPE_CHECKING:
    from stylepredict.models.base import BEHAVIOURS, ModelError, NotFittedModelError
    from stylepredict.models.registry import (
        MODEL_INPUTS,
        MODEL_NAMES,
        PARAM_GRIDS,
        load_model,
        make_model,
        save_model,
    )

# loaded on first use (stylepredict/_lazy.py): the submodules a command's option check needs
# (``stylepredict.models.feature_sets``) come without scikit-learn
__getattr__, __dir__ = lazy_exports(
    globals(),
    {
        "BEHAVIOURS": ("stylepredict.models.base", "BEHAVIOURS"),
        "ModelError": ("stylepredict.models.base", "ModelError"),
        "NotFittedModelError": ("stylepredict.models.base", "NotFittedModelError"),
        "MODEL_INPUTS": ("stylepredict.models.registry", "MODEL_INPUTS"),
        "MODEL_NAMES": ("stylepredict.models.registry", "MODEL_NAMES"),
        "PARAM_GRIDS": ("stylepredict.models.registry", "PARAM_GRIDS"),
        "load_model": ("stylepredict.models.registry", "load_model"),
        "make_model": ("stylepredict.models.registry", "make_model"),
        "save_model": ("stylepredict.models.registry", "save_model"),
    },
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
