"""One run logger over ``MlflowClient``: params, stepped metrics, tables, figures, datasets.

A run is opened when the work starts (``start_run`` or ``open_run``) and ended FINISHED on
success, FAILED on error. The logger addresses its run by id through a client, never through
MLflow's thread-local "active run", so a run opened in one Prefect task can be logged to from
another task, thread or Dask worker (``attach``). Every MLflow failure becomes a
``TrackingError`` naming the server and the experiment.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any, TypeVar

from stylepredict.tracking.config import (
    TrackingError,
    configure,
    experiment_name,
    git_commit,
    one_line,
    tracking_uri,
)
from stylepredict.tracking.markdown import markdown_table

MAX_PARAM_CHARS = 500  # MLflow's limit on a parameter value
PARAM_BATCH = 100  # MLflow's limit on parameters per log_batch call
METRIC_BATCH = 1000  # MLflow's limit on metrics per log_batch call
GIT_COMMIT_TAG = "mlflow.source.git.commit"
PARENT_TAG = "mlflow.parentRunId"
VERSION_TAG = "stylepredict.version"
T = TypeVar("T")


def _flat(prefix: str, value: Any, out: dict[str, str]) -> None:
    if isinstance(value, Mapping):
        for k, v in value.items():
            _flat(f"{prefix}.{k}" if prefix else str(k), v, out)
    else:
        out[prefix] = str(value)[:MAX_PARAM_CHARS]


def flatten_params(params: Mapping[str, Any]) -> dict[str, str]:
    """Nested parameters as ``a.b.c`` keys with string values (MLflow's 500-char limit)."""
    out: dict[str, str] = {}
    _flat("", params, out)
    return out


def finite_metrics(metrics: Mapping[str, Any]) -> dict[str, float]:
    """The metrics whose values are finite numbers (None, NaN and inf are left out)."""
    out: dict[str, float] = {}
    for key, value in metrics.items():
        if value is None or isinstance(value, bool | str):
            continue
        number = float(value)
        if math.isfinite(number):
            out[key] = number
    return out


class RunLogger:
    """A handle on one MLflow run, addressed by id.

    Args:
        client: an ``MlflowClient``.
        run_id: the run.
        experiment: the experiment's name (for messages).
        uri: the tracking URI (for messages).
    """

    def __init__(self, client: Any, run_id: str, experiment: str, uri: str) -> None:
        self._client = client
        self.run_id = run_id
        self.experiment = experiment
        self.uri = uri

    @property
    def client(self) -> Any:
        """The ``MlflowClient`` this logger writes through."""
        return self._client

    @property
    def experiment_id(self) -> str:
        """The id of the run's experiment."""
        run = self._call("get_run", self._client.get_run, self.run_id)
        return str(run.info.experiment_id)

    @property
    def info(self) -> dict[str, str]:
        """``run_id``, ``experiment_id``, ``experiment`` and ``tracking_uri`` (JSON-ready)."""
        run = self._call("get_run", self._client.get_run, self.run_id)
        return {
            "run_id": self.run_id,
            "experiment_id": run.info.experiment_id,
            "experiment": self.experiment,
            "tracking_uri": self.uri,
        }

    def _call(self, what: str, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        from mlflow.exceptions import MlflowException

        try:
            return fn(*args, **kwargs)
        except (MlflowException, OSError) as exc:
            raise TrackingError(
                f"MLflow at {self.uri} (experiment {self.experiment}): {what} failed: "
                f"{one_line(exc)}"
            ) from exc

    def params(self, params: Mapping[str, Any]) -> None:
        """Log parameters; nested mappings become ``a.b`` keys."""
        from mlflow.entities import Param

        flat = [Param(k, v) for k, v in flatten_params(params).items()]
        for i in range(0, len(flat), PARAM_BATCH):
            self._call(
                "log_params", self._client.log_batch, self.run_id, params=flat[i : i + PARAM_BATCH]
            )

    def metrics(self, metrics: Mapping[str, Any], step: int = 0) -> None:
        """Log the finite metrics at ``step``."""
        import time

        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        items = [Metric(k, v, now, step) for k, v in finite_metrics(metrics).items()]
        for i in range(0, len(items), METRIC_BATCH):
            self._call(
                "log_metrics",
                self._client.log_batch,
                self.run_id,
                metrics=items[i : i + METRIC_BATCH],
            )

    def series(self, name: str, values: Sequence[Any]) -> None:
        """Log ``values`` as metric ``name`` at steps 0, 1, … (non-finite values skipped)."""
        import time

        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        items = [
            Metric(name, float(v), now, step)
            for step, v in enumerate(values)
            if v is not None and math.isfinite(float(v))
        ]
        for i in range(0, len(items), METRIC_BATCH):
            self._call(
                "log_metrics",
                self._client.log_batch,
                self.run_id,
                metrics=items[i : i + METRIC_BATCH],
            )

    def tags(self, tags: Mapping[str, Any]) -> None:
        """Set run tags (values stringified)."""
        from mlflow.entities import RunTag

        items = [RunTag(k, str(v)) for k, v in tags.items()]
        if items:
            self._call("set_tags", self._client.log_batch, self.run_id, tags=items)

    def file(self, path: str | Path, folder: str | None = None) -> None:
        """Upload one file under artifact ``folder``."""
        self._call("log_artifact", self._client.log_artifact, self.run_id, str(path), folder)

    def folder(self, path: str | Path, folder: str | None = None) -> None:
        """Upload every file of a local folder under artifact ``folder``."""
        self._call("log_artifacts", self._client.log_artifacts, self.run_id, str(path), folder)

    def figure(self, path: str | Path) -> None:
        """Upload a figure file under ``figures/``."""
        self.file(path, "figures")

    def table(self, name: str, table: Any) -> None:
        """Log a polars DataFrame as ``tables/<name>.md`` and ``tables/<name>.csv``."""
        with tempfile.TemporaryDirectory() as tmp:
            md = Path(tmp) / f"{name}.md"
            csv = Path(tmp) / f"{name}.csv"
            md.write_text(markdown_table(table))
            table.write_csv(csv)
            self.file(md, "tables")
            self.file(csv, "tables")

    def dataset(
        self,
        path: str | Path,
        name: str,
        digest: str | None = None,
        context: str = "input",
    ) -> None:
        """Log a Parquet file (e.g. the input tracks) as an MLflow dataset of this run.

        Args:
            path: the Parquet file.
            name: the dataset's name.
            digest: its content hash when already known (else MLflow computes one).
            context: the dataset's role (``input``, ``training``, ``scoring``).
        """
        import polars as pl
        from mlflow.data.polars_dataset import from_polars
        from mlflow.entities import DatasetInput, InputTag
        from mlflow.utils.mlflow_tags import MLFLOW_DATASET_CONTEXT

        try:
            frame = pl.read_parquet(path)
        except (OSError, pl.exceptions.PolarsError) as exc:
            raise TrackingError(f"{path}: cannot read dataset to log: {one_line(exc)}") from exc
        ds = from_polars(
            frame, source=str(Path(path).resolve()), name=name, digest=(digest or None)
        )
        entry = DatasetInput(
            ds._to_mlflow_entity(), tags=[InputTag(MLFLOW_DATASET_CONTEXT, context)]
        )
        self._call("log_inputs", self._client.log_inputs, self.run_id, datasets=[entry])

    def child(self, run_name: str, tags: Mapping[str, Any] | None = None) -> RunLogger:
        """Open a child run (nested under this one in the MLflow UI); end it with ``end``."""
        return open_run(self.experiment, run_name, tags={**(tags or {}), PARENT_TAG: self.run_id})

    def end(self, status: str = "FINISHED") -> None:
        """End the run as ``FINISHED``, ``FAILED`` or ``KILLED``."""
        self._call("end_run", self._client.set_terminated, self.run_id, status)


def _client() -> tuple[Any, str]:
    configure()
    from mlflow.tracking import MlflowClient

    uri = tracking_uri()
    return MlflowClient(uri), uri


def open_run(area: str, run_name: str, tags: Mapping[str, Any] | None = None) -> RunLogger:
    """Create a RUNNING run in experiment ``stylepredict-<area>`` (created if missing).

    The git commit (``mlflow.source.git.commit``) and the package version are tagged.

    Raises:
        TrackingError: the store cannot be reached or refuses the run.
    """
    from mlflow.exceptions import MlflowException

    from stylepredict import __version__

    client, uri = _client()
    experiment = experiment_name(area)
    base: dict[str, str] = {VERSION_TAG: __version__, "mlflow.runName": run_name}
    commit = git_commit()
    if commit:
        base[GIT_COMMIT_TAG] = commit
    try:
        found = client.get_experiment_by_name(experiment)
        exp_id = found.experiment_id if found else client.create_experiment(experiment)
        run = client.create_run(
            exp_id, run_name=run_name, tags={**base, **{k: str(v) for k, v in (tags or {}).items()}}
        )
    except (MlflowException, OSError) as exc:
        raise TrackingError(
            f"MLflow at {uri} (experiment {experiment}): cannot open run: {one_line(exc)}"
        ) from exc
    return RunLogger(client, run.info.run_id, experiment, uri)


def attach(run_id: str, experiment: str) -> RunLogger:
    """A logger for an existing run (e.g. opened by another task)."""
    client, uri = _client()
    return RunLogger(client, run_id, experiment_name(experiment), uri)


@contextmanager
def start_run(
    area: str, run_name: str, tags: Mapping[str, Any] | None = None, enabled: bool = True
) -> Iterator[RunLogger | None]:
    """Open a run for the duration of a block: FINISHED on success, FAILED on any error.

    Args:
        area: the experiment is ``stylepredict-<area>``.
        run_name: a descriptive run name.
        tags: extra tags.
        enabled: False yields None and touches no store.

    Yields:
        The run's logger (None when disabled).

    Raises:
        TrackingError: the store cannot be reached.
    """
    if not enabled:
        yield None
        return
    run = open_run(area, run_name, tags)
    try:
        yield run
    except BaseException:
        with suppress(TrackingError):  # the original error is the one to report
            run.end("FAILED")
        raise
    run.end("FINISHED")


def log_run(
    area: str,
    run_name: str,
    params: Mapping[str, Any],
    metrics: Mapping[str, Any],
    tables: Mapping[str, Any] | None = None,
    files: Mapping[str, str | Path] | None = None,
    tags: Mapping[str, str] | None = None,
    series: Mapping[str, Sequence[Any]] | None = None,
) -> dict[str, str]:
    """Log one piece of finished work as a run: params, metrics, tables, files and series.

    Args:
        area: the experiment is ``stylepredict-<area>``.
        run_name: the run name.
        params: nested parameters (flattened to ``a.b`` keys).
        metrics: name → value; non-finite values are skipped.
        tables: name → polars DataFrame, logged as ``tables/<name>.md`` and ``.csv``.
        files: artifact folder → file path (plots, schemas, details).
        tags: extra tags.
        series: metric name → values logged at steps 0, 1, …

    Returns:
        The run's ``info`` (``run_id``, ``experiment_id``, ``experiment``, ``tracking_uri``).

    Raises:
        TrackingError: the store is unreachable or refused the run.
    """
    with start_run(area, run_name, tags) as run:
        assert run is not None
        run.params(params)
        run.metrics(metrics)
        for name, values in (series or {}).items():
            run.series(name, values)
        for name, table in (tables or {}).items():
            run.table(name, table)
        for folder, path in (files or {}).items():
            run.file(path, folder)
        return run.info
