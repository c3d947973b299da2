"""Where runs go and how MLflow is set up: the tracking-URI default, experiment names, the error.

Default store with no ``MLFLOW_TRACKING_URI``: SQLite ``mlflow.db`` in the working folder
(artifacts under ``./mlruns``). HTTP retries and the request timeout are lowered unless the
caller set them: with MLflow's defaults one call to an unreachable server blocks for about four
minutes (LIBRARY_NOTES).
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from typing import Any

from stylepredict.errors import StylePredictError

EXPERIMENT_PREFIX = "stylepredict"
DB_FILE = "mlflow.db"
GIT_TIMEOUT_S = 5  # [s] for `git rev-parse`
MAX_MESSAGE_CHARS = 300
HTTP_DEFAULTS = {
    "MLFLOW_HTTP_REQUEST_MAX_RETRIES": "1",
    "MLFLOW_HTTP_REQUEST_TIMEOUT": "10",  # [s]
    "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR": "1",
    "GIT_PYTHON_REFRESH": "quiet",
}


class TrackingError(StylePredictError):
    """MLflow could not be reached, refused what was logged, or holds no such model."""


def tracking_uri() -> str:
    """``$MLFLOW_TRACKING_URI``, else SQLite ``mlflow.db`` in the working folder."""
    return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path.cwd() / DB_FILE}"


def experiment_name(area: str) -> str:
    """The experiment of an area or flow, e.g. ``stylepredict-pipeline``."""
    return area if area.startswith(f"{EXPERIMENT_PREFIX}-") else f"{EXPERIMENT_PREFIX}-{area}"


def git_commit() -> str | None:
    """The git commit of the package's source tree, or None outside a git checkout."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=GIT_TIMEOUT_S,
            cwd=Path(__file__).resolve().parent,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def one_line(exc: BaseException) -> str:
    """An exception's text on one line, capped."""
    text = " ".join(str(exc).split())
    return text[:MAX_MESSAGE_CHARS] + ("…" if len(text) > MAX_MESSAGE_CHARS else "")


def configure() -> Any:
    """Apply the HTTP defaults, point MLflow at ``tracking_uri()`` and return the module."""
    for key, value in HTTP_DEFAULTS.items():
        os.environ.setdefault(key, value)
    import mlflow

    mlflow.set_tracking_uri(tracking_uri())
    return mlflow


def browse_hint(uri: str | None = None) -> str:
    """How to look at the runs: the server's address, or the ``mlflow ui`` command for SQLite."""
    uri = uri or tracking_uri()
    if uri.startswith("sqlite:"):
        return f"mlflow ui --backend-store-uri {uri}"
    return uri
