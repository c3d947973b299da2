"""The one driver of every job: plain functions on files that the CLI, the report and the
Prefect flows call (no Prefect and no MLflow imported here).

- ``cache``: data folder, cache keys (source fingerprint + inputs hashed once), step markers;
- ``steps``: simulate → ingest → engine (features) → classifier inputs → train/compare → TDE;
- ``study``: the condition-number table (κ), the feature schema and the figures of a run;
- ``run``: one pipeline run around its tasks (parameters, TDE and κ tables, what it logs last);
- ``sweep``: the robustness sweep's grid, per-point engine parameters and table rows;
- ``sim_study``: the simulated study behind the paper tables (simulate every cell → ingest →
  engine);
- ``models``: the final models a run ships and the champion rule;
- ``score``: a trained model's per-agent predictions for new logs or tracks;
- ``nightly``: new logs of a folder, the manifest, the per-log score step.
"""

from stylepredict.pipeline.cache import cache_key, data_dir, input_hash, source_fingerprint
from stylepredict.pipeline.models import choose_champion, fit_final_models
from stylepredict.pipeline.steps import (
    classifier_inputs,
    concat_parquet,
    features_step,
    ingest_step,
    maneuvers_as_annotations,
    simulate_step,
    tde_step,
    train_compare_step,
)

__all__ = [
    "cache_key",
    "choose_champion",
    "classifier_inputs",
    "concat_parquet",
    "data_dir",
    "features_step",
    "fit_final_models",
    "ingest_step",
    "input_hash",
    "maneuvers_as_annotations",
    "simulate_step",
    "source_fingerprint",
    "tde_step",
    "train_compare_step",
]
