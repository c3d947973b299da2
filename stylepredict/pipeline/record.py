"""A pipeline run as MLflow records it (through ``stylepredict.tracking``, never mlflow itself).

The parent run holds the parameters, the input tracks (as MLflow datasets), κ per window
(stepped metrics), TDE per style, the tables and figures; one child run per model holds that
model's grouped-CV scores (``weighted_accuracy``, ``accuracy``, ``macro_f1`` as fractions,
``weighted_accuracy_std``, ``fit_seconds``) and, for every model refitted on all labelled
agents (``stylepredict.pipeline.models.fit_final_models``), the model itself. The champion
(``stylepredict.pipeline.models``) is registered as ``stylepredict-behavior@champion``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import polars as pl

from stylepredict.pipeline.models import choose_champion
from stylepredict.pipeline.study import kappa_series, paired_tde_metrics, tde_metrics
from stylepredict.tracking import RunLogger, log_behavior_model, register_champion

MODEL_METRICS = (
    "weighted_accuracy",
    "accuracy",
    "macro_f1",
    "weighted_accuracy_std",
    "fit_seconds",
)


def log_inputs(run: RunLogger, tracks: list[dict[str, Any]]) -> None:
    """Log each ingested tracks file as an input dataset (named after its source log)."""
    for rec in tracks:
        run.dataset(rec["tracks"], name=Path(str(rec["source"])).name, context="input")


def log_tables(run: RunLogger, tables: Mapping[str, str]) -> None:
    """Log Parquet tables (name → path) as Markdown + CSV artifacts."""
    for name, path in tables.items():
        run.table(name, pl.read_parquet(path))


def log_kappa(run: RunLogger, table: pl.DataFrame) -> None:
    """κ raw / scaled / regularised and α, one MLflow step per window length."""
    for window, values in kappa_series(table).items():
        run.metrics(values, step=window)


def log_tde(run: RunLogger, summary: pl.DataFrame) -> None:
    """``tde_mean_s/<STYLE>`` and ``tde_n/<STYLE>``."""
    run.metrics(tde_metrics(summary))


def _child(run: RunLogger, name: str, tags: Mapping[str, Any]) -> RunLogger:
    return run.child(name, tags=tags)


def log_comparison(
    run: RunLogger,
    run_name: str,
    comparison: Mapping[str, Any],
    example_features: str,
    register: bool = True,
) -> dict[str, Any]:
    """One child run per compared model; the shipped models as MLflow models; the champion.

    Args:
        run: the parent run.
        run_name: its name (children are ``<run_name> / <model>``).
        comparison: the result of ``train_compare_step``.
        example_features: a feature Parquet for the models' input examples.
        register: register the champion as ``stylepredict-behavior@champion``.

    Returns:
        ``models`` (name → logged model URI), ``champion`` (the rule's choice or None) and
        ``registered`` (name, version, alias, uri) when registered.
    """
    table = pl.read_parquet(comparison["table"])
    run.table("table_iv", table)
    run.file(comparison["details"], "tables")
    example = pl.read_parquet(example_features)
    bundles: Mapping[str, str] = comparison.get("models") or {}
    uris: dict[str, str] = {}
    for row in table.iter_rows(named=True):
        name = str(row["model"])
        child = _child(run, f"{run_name} / {name}", {"stylepredict.model": name})
        try:
            child.params({"model": name})
            child.metrics({k: row.get(k) for k in MODEL_METRICS})
            if name in bundles:
                uris[name] = log_behavior_model(child, bundles[name], example)
        except BaseException:
            child.end("FAILED")
            raise
        child.end("FINISHED")
    if comparison.get("metrics", {}).get("permutation_p_value") is not None:
        run.metrics({"permutation_p_value": comparison["metrics"]["permutation_p_value"]})
    champion = choose_champion(table.filter(pl.col("model").is_in([*uris, "majority"])))
    out: dict[str, Any] = {"models": uris, "champion": champion}
    if champion is None:
        return out
    run.metrics({"weighted_accuracy": champion["weighted_accuracy"]})
    run.tags(
        {
            "stylepredict.champion": champion["model"],
            "stylepredict.champion_beats_majority": str(champion["beats_majority"]).lower(),
        }
    )
    if register:
        out["registered"] = register_champion(
            uris[champion["model"]],
            run,
            description=f"{champion['model']}: {champion['rule']} (run {run_name})",
            tags={
                "weighted_accuracy": f"{champion['weighted_accuracy']:.4f}",
                "majority_weighted_accuracy": champion["majority"],
                "beats_majority": str(champion["beats_majority"]).lower(),
                "model": champion["model"],
            },
        )
    return out


def log_sweep_point(
    run: RunLogger,
    run_name: str,
    point: Mapping[str, Any],
    summary: pl.DataFrame,
    paired: pl.DataFrame | None = None,
) -> None:
    """One child run per grid point: the grid values as params, TDE per style as metrics, and
    with ``paired`` (``evaluation.tde.paired_tde_summary`` against the noise-free point) the
    paired comparison (``study.paired_tde_metrics``)."""
    label = ", ".join(f"{k}={v:g}" for k, v in point.items())
    child = run.child(f"{run_name} / {label}", tags={"stylepredict.sweep_point": label})
    try:
        child.params(dict(point))
        metrics = tde_metrics(summary)
        if paired is not None:
            metrics.update(paired_tde_metrics(paired))
        child.metrics(metrics)
    except BaseException:
        child.end("FAILED")
        raise
    child.end("FINISHED")
