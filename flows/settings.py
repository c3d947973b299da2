"""Environment defaults for embedded runs, applied before Prefect or MLflow is imported.

Measured on this kind of machine (``LIBRARY_NOTES.md``): Prefect's temporary server takes
8–14 s to start while its default start-up timeout is 20 s, too tight on a busy machine, so
it is raised to 90 s; analytics off removes a "database is locked" traceback at start-up; an
unreachable MLflow server blocks ~4 minutes per call with default retries, so retries and the
timeout are cut. Every value is only a default: what the environment sets wins.
"""

from __future__ import annotations

import os
from pathlib import Path

DEFAULTS = {
    "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "90",
    "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
    "PREFECT_LOGGING_LEVEL": "WARNING",
    "PREFECT_RESULTS_PERSIST_BY_DEFAULT": "true",
    "MLFLOW_HTTP_REQUEST_MAX_RETRIES": "1",
    "MLFLOW_HTTP_REQUEST_TIMEOUT": "10",
    "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR": "1",
    "GIT_PYTHON_REFRESH": "quiet",
}


def apply_defaults(data_dir: str | Path | None = None) -> None:
    """Set the defaults above (and Prefect's result folder under ``data_dir``) if unset."""
    for key, value in DEFAULTS.items():
        os.environ.setdefault(key, value)
    if data_dir is not None:
        root = Path(data_dir).resolve()
        os.environ["STYLEPREDICT_DATA_DIR"] = str(root)
        os.environ["PREFECT_LOCAL_STORAGE_PATH"] = str(root / "prefect-results")
    else:
        root = Path(os.environ.get("STYLEPREDICT_DATA_DIR", "stylepredict-data")).resolve()
        os.environ.setdefault("PREFECT_LOCAL_STORAGE_PATH", str(root / "prefect-results"))


apply_defaults()
