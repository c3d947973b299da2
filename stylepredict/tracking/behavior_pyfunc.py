"""The MLflow pyfunc of a behaviour classifier, logged as code (MLflow "models from code").

MLflow copies this file into the logged model and runs it when the model is loaded; the
classifier itself travels as a scoring bundle (``stylepredict.models.bundle``: skops or
weights-only torch files, no pickle). ``predict`` takes the bundle's feature columns and returns
one row per input row: ``behavior`` (the most probable class) and ``p_aggressive``.
"""

from __future__ import annotations

from typing import Any

import mlflow
from mlflow.pyfunc.model import PythonModel

BUNDLE_ARTIFACT = "bundle"


class BehaviorModel(PythonModel):
    """Predicts ``behavior`` and ``p_aggressive`` from the engine's per-agent features."""

    def load_context(self, context: Any) -> None:
        """Load the bundle from the model's artifacts."""
        from stylepredict.models.bundle import load_scoring_model

        self._model = load_scoring_model(context.artifacts[BUNDLE_ARTIFACT])

    # no type hints: MLflow would read them as a second, conflicting signature
    def predict(self, context, model_input, params=None):  # type: ignore[no-untyped-def]
        """``behavior`` and ``p_aggressive`` per row of a DataFrame holding the feature columns."""
        import numpy as np
        import pandas as pd

        frame = model_input if isinstance(model_input, pd.DataFrame) else pd.DataFrame(model_input)
        X = frame[self._model.columns].to_numpy(dtype=np.float64)
        proba = self._model.predict_proba(X)
        classes = self._model.classes
        return pd.DataFrame(
            {
                "behavior": [classes[i] for i in np.argmax(proba, axis=1)],
                "p_aggressive": proba[:, classes.index("aggressive")],
            }
        )


mlflow.models.set_model(BehaviorModel())
