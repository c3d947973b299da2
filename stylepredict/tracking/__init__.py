"""Experiment tracking: the only code that imports ``mlflow``.

- ``config``: the tracking-URI default (SQLite ``mlflow.db`` in the working folder), experiment
  names (``stylepredict-<area>``), ``TrackingError``;
- ``runs``: the run logger (params, stepped metrics, tables, figures, datasets, child runs),
  opened when work starts and ended FAILED on error;
- ``models``: behaviour classifiers as MLflow models, the ``stylepredict-behavior`` registry
  entry and its ``champion`` alias;
- ``markdown``: tables as Markdown (logged beside their CSV).

Importing this package does not import mlflow; the functions do, when called.
"""

from stylepredict.tracking.config import (
    TrackingError,
    browse_hint,
    experiment_name,
    tracking_uri,
)
from stylepredict.tracking.markdown import markdown_table
from stylepredict.tracking.models import (
    CHAMPION_ALIAS,
    DEFAULT_MODEL_URI,
    REGISTERED_MODEL,
    download_model,
    log_behavior_model,
    register_champion,
    resolve_model_uri,
)
from stylepredict.tracking.runs import (
    RunLogger,
    attach,
    flatten_params,
    log_run,
    open_run,
    start_run,
)

__all__ = [
    "CHAMPION_ALIAS",
    "DEFAULT_MODEL_URI",
    "REGISTERED_MODEL",
    "RunLogger",
    "TrackingError",
    "attach",
    "browse_hint",
    "download_model",
    "experiment_name",
    "flatten_params",
    "log_behavior_model",
    "log_run",
    "markdown_table",
    "open_run",
    "register_champion",
    "resolve_model_uri",
    "start_run",
    "tracking_uri",
]
