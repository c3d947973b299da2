"""MLflow tracking for the flows: one experiment per flow, metric names that say what they are.

Embedded default: with no ``MLFLOW_TRACKING_URI``, a SQLite store ``mlflow.db`` in the working
folder (artifacts under ``./mlruns``); a real server is selected by setting the variable.
Failures to reach the server become ``TrackingError`` with one clear line — the flow fails,
and what it computed stays on disk for a re-run to log without recomputing.
"""

from __future__ import annotations

import math
import os
import subprocess
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from stylepredict.errors import StylePredictError

EXPERIMENT_PREFIX = "stylepredict"
MAX_PARAM_CHARS = 500


class TrackingError(StylePredictError):
    """MLflow could not be reached or refused what was logged."""


def tracking_uri() -> str:
    """``$MLFLOW_TRACKING_URI``, else SQLite ``mlflow.db`` in the working folder."""
    return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path.cwd() / 'mlflow.db'}"


def experiment_name(flow_name: str) -> str:
    """The experiment of a flow, e.g. ``stylepredict-pipeline``."""
    return f"{EXPERIMENT_PREFIX}-{flow_name}"


def git_commit() -> str:
    """The git commit of the working tree, or "unknown"."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=Path(__file__).resolve().parent,
            check=False,
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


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


def log_run(
    flow_name: str,
    run_name: str,
    params: Mapping[str, Any],
    metrics: Mapping[str, float],
    tables: Mapping[str, Any] | None = None,
    files: Mapping[str, str | Path] | None = None,
    tags: Mapping[str, str] | None = None,
    models: Mapping[str, str | Path] | None = None,
    example_features: str | Path | None = None,
    series: Mapping[str, list[float]] | None = None,
) -> dict[str, str]:
    """Log one finished flow run: params, metrics, tables (Markdown + CSV) and files.

    Args:
        flow_name: the flow (its experiment is ``stylepredict-<flow_name>``).
        run_name: the MLflow run name.
        params: nested parameters (flattened to ``a.b`` keys).
        metrics: name → value; NaN/None values are skipped.
        tables: name → polars DataFrame, logged as ``tables/<name>.md`` and ``.csv``.
        files: artifact sub-folder → file path (plots, schemas, details).
        tags: extra tags (the git commit and package version are always added).
        models: model name → folder written by ``stylepredict.models.save_model``; logged
            under ``models/<name>`` as they are (no pickle), and scikit-learn ones also as an
            MLflow model with a signature inferred from ``example_features``.
        example_features: a feature Parquet whose first rows give the signature's input.
        series: metric name → values logged with steps 0, 1, … (e.g. a loss per iteration).

    Returns:
        ``run_id``, ``experiment_id`` and ``tracking_uri``.

    Raises:
        TrackingError: the tracking server is unreachable or refused the run.
    """
    import mlflow
    from mlflow.exceptions import MlflowException

    from stylepredict import __version__

    uri = tracking_uri()
    try:
        mlflow.set_tracking_uri(uri)
        mlflow.set_experiment(experiment_name(flow_name))
        with mlflow.start_run(run_name=run_name) as run:
            mlflow.set_tags(
                {"stylepredict.version": __version__, "git_commit": git_commit(), **(tags or {})}
            )
            mlflow.log_params(flatten_params(params))
            clean = {
                k: float(v) for k, v in metrics.items() if v is not None and math.isfinite(float(v))
            }
            if clean:
                mlflow.log_metrics(clean)
            for name, values in (series or {}).items():
                for step, value in enumerate(values):
                    if value is not None and math.isfinite(float(value)):
                        mlflow.log_metric(name, float(value), step=step)
            with tempfile.TemporaryDirectory() as tmp:
                for name, table in (tables or {}).items():
                    md = Path(tmp) / f"{name}.md"
                    csv = Path(tmp) / f"{name}.csv"
                    md.write_text(markdown_table(table))
                    table.write_csv(csv)
                    mlflow.log_artifact(str(md), artifact_path="tables")
                    mlflow.log_artifact(str(csv), artifact_path="tables")
            for sub, path in (files or {}).items():
                mlflow.log_artifact(str(path), artifact_path=sub)
            for name, model_dir in (models or {}).items():
                mlflow.log_artifacts(str(model_dir), artifact_path=f"models/{name}")
                if example_features is not None:
                    _log_sklearn_model(name, Path(model_dir), Path(example_features))
            return {
                "run_id": run.info.run_id,
                "experiment_id": run.info.experiment_id,
                "tracking_uri": uri,
            }
    except MlflowException as exc:
        raise TrackingError(f"MLflow at {uri}: {_one_line(exc)}") from exc
    except OSError as exc:
        raise TrackingError(f"MLflow at {uri}: {_one_line(exc)}") from exc


def _log_sklearn_model(name: str, folder: Path, example_features: Path) -> None:
    """Log a saved scikit-learn model as an MLflow model with its signature (torch ones are
    kept as their weights-only folders)."""
    import json

    import mlflow
    import polars as pl
    from mlflow.models import infer_signature
    from sklearn.base import BaseEstimator

    from stylepredict.models import load_model

    model = load_model(folder)
    if not isinstance(model, BaseEstimator) or hasattr(model, "network_"):
        return
    columns = json.loads((folder / "features.json").read_text())["columns"]
    example = (
        pl.read_parquet(example_features)
        .select(pl.col(columns).cast(pl.Float64))
        .head(5)
        .to_pandas()
    )
    signature = infer_signature(example, model.predict_proba(example.to_numpy()))
    mlflow.sklearn.log_model(
        model,
        name=f"{name}-sklearn",
        signature=signature,
        pip_requirements=["scikit-learn==1.9.1", "skops==0.16.0"],
    )


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text[:300] + ("…" if len(text) > 300 else "")


def markdown_table(table: Any, digits: int = 4) -> str:
    """A polars DataFrame as a GitHub Markdown table."""
    cols = list(table.columns)

    def cell(v: Any) -> str:
        if v is None:
            return ""
        if isinstance(v, float):
            return f"{v:.{digits}g}" if math.isfinite(v) else str(v)
        return str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in table.iter_rows():
        lines.append("| " + " | ".join(cell(v) for v in row) + " |")
    return "\n".join(lines) + "\n"
