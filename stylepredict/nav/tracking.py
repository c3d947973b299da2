"""MLflow tracking for navigation runs (used directly, no wrapper library).

The tracking URI is ``MLFLOW_TRACKING_URI`` when set, else ``sqlite:///mlflow.db`` in the working
folder (artifacts then go to ``./mlruns``, MLflow's default for a SQLite store). HTTP retries and
timeouts are lowered (``MLFLOW_HTTP_REQUEST_MAX_RETRIES=1``, ``MLFLOW_HTTP_REQUEST_TIMEOUT=10``)
unless the caller set them, because with MLflow's defaults one call to an unreachable server
blocks for about four minutes (LIBRARY_NOTES). Failures become :class:`NavTrackingError`.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

from stylepredict.nav.errors import NavTrackingError

DEFAULT_TRACKING_URI = "sqlite:///mlflow.db"
DEFAULT_EXPERIMENT = "stylepredict-nav"


def tracking_uri() -> str:
    """Return the tracking URI in use (``MLFLOW_TRACKING_URI`` or the SQLite default)."""
    return os.environ.get("MLFLOW_TRACKING_URI") or DEFAULT_TRACKING_URI


def _configure() -> Any:
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "1")
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "10")
    import mlflow

    mlflow.set_tracking_uri(tracking_uri())
    return mlflow


class RunLogger:
    """Thin handle on an active MLflow run; every call turns MLflow errors into NavTrackingError.

    Args:
        mlflow: the imported ``mlflow`` module.
        run_id: id of the active run.
    """

    def __init__(self, mlflow: Any, run_id: str) -> None:
        self._mlflow = mlflow
        self.run_id = run_id

    def _call(self, what: str, fn: Any, *args: Any, **kwargs: Any) -> None:
        from mlflow.exceptions import MlflowException

        try:
            fn(*args, **kwargs)
        except (MlflowException, OSError) as exc:
            message = " ".join(str(exc).split())[:300]
            raise NavTrackingError(f"MLflow {what} failed at {tracking_uri()}: {message}") from None

    def params(self, params: Mapping[str, Any]) -> None:
        """Log parameters (values stringified by MLflow)."""
        self._call("log_params", self._mlflow.log_params, dict(params))

    def metrics(self, metrics: Mapping[str, float], step: int | None = None) -> None:
        """Log metrics at ``step``."""
        self._call("log_metrics", self._mlflow.log_metrics, dict(metrics), step=step)

    def artifacts(self, folder: str | Path, artifact_path: str) -> None:
        """Upload every file of ``folder`` under ``artifact_path``."""
        self._call(
            "log_artifacts", self._mlflow.log_artifacts, str(folder), artifact_path=artifact_path
        )

    def tags(self, tags: Mapping[str, str]) -> None:
        """Set run tags."""
        self._call("set_tags", self._mlflow.set_tags, dict(tags))


@contextmanager
def mlflow_run(
    run_name: str, *, experiment: str = DEFAULT_EXPERIMENT, enabled: bool = True
) -> Iterator[RunLogger | None]:
    """Open an MLflow run (or nothing when ``enabled`` is False).

    Args:
        run_name: the run's name.
        experiment: experiment name (created if missing).
        enabled: False yields None and touches no store.

    Yields:
        A :class:`RunLogger`, or None when disabled.

    Raises:
        NavTrackingError: the store cannot be opened.
    """
    if not enabled:
        yield None
        return
    mlflow = _configure()
    from mlflow.exceptions import MlflowException

    try:
        mlflow.set_experiment(experiment)
        run = mlflow.start_run(run_name=run_name)
    except (MlflowException, OSError) as exc:
        message = " ".join(str(exc).split())[:300]
        raise NavTrackingError(f"cannot open MLflow run at {tracking_uri()}: {message}") from None
    status = "FAILED"
    try:
        yield RunLogger(mlflow, run.info.run_id)
        status = "FINISHED"
    finally:
        with suppress(MlflowException):
            mlflow.end_run(status=status)
