"""The MLflow pyfunc of a behaviour classifier, logged as code (MLflow "models from code").

MLflow copies this file into the logged model and runs it when the model is loaded; the
classifier itself travels as a scoring bundle (``stylepredict.models.bundle``: skops or
weights-only torch files, no pickle). ``predict`` takes the bundle's columns and returns
``behavior`` (the most probable class) and ``p_aggressive``: one row per input row for the
models that read one row per agent (features, Cheung features, DANE embedding); for a
``sequences`` model (the RNN), one row per agent of a long per-frame table
(``episode_id, agent_id, step`` and the channels), with ``episode_id`` and ``agent_id``.
"""

from __future__ import annotations

from typing import Any

import mlflow
import pandas as pd
from mlflow.pyfunc.model import PythonModel

BUNDLE_ARTIFACT = "bundle"


class BehaviorModel(PythonModel):
    """Predicts ``behavior`` and ``p_aggressive`` from what the bundle's classifier reads."""

    def load_context(self, context: Any) -> None:
        """Load the bundle from the model's artifacts."""
        from stylepredict.models.bundle import load_scoring_model

        self._model = load_scoring_model(context.artifacts[BUNDLE_ARTIFACT])

    # ``pd.DataFrame`` is a hint MLflow accepts without inferring a schema from it (its
    # ``type_hints_no_signature_inference``): no second signature beside the one logged, no
    # data validation wrapper, and no "Add type hints to the `predict` method" warning.
    def predict(
        self, context: Any, model_input: pd.DataFrame, params: dict[str, Any] | None = None
    ) -> pd.DataFrame:
        """Predictions per row (or per agent, for sequences) of a DataFrame of the columns."""
        import numpy as np
        import polars as pl

        frame = model_input if isinstance(model_input, pd.DataFrame) else pd.DataFrame(model_input)
        model = self._model
        if model.input == "sequences":
            from stylepredict.models.serving import sequences_from_table

            keys, arrays = sequences_from_table(pl.from_pandas(frame), model.columns)
            return model.table_from_proba(keys, model.predict_proba(arrays)).to_pandas()
        X = frame[model.columns].to_numpy(dtype=np.float64)
        rows = pl.DataFrame({"_row": np.arange(X.shape[0])})
        out = model.table_from_proba(rows, model.predict_proba(X))
        return out.drop("_row").to_pandas()


mlflow.models.set_model(BehaviorModel())
