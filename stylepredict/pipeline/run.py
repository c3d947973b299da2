"""One pipeline run around its tasks: its engine parameters, name and logged parameters, the
TDE and κ tables it writes, and what it logs when it ends.

The ``pipeline`` flow (``flows/pipeline.py``) wires the tasks (simulate, ingest, features,
train/compare) and calls these for everything else, in the order the run logs them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import polars as pl

from stylepredict.engine.features import EngineParams
from stylepredict.errors import ConfigError
from stylepredict.pipeline.record import log_kappa, log_tables
from stylepredict.pipeline.steps import concat_parquet, maneuvers_as_annotations, tde_step
from stylepredict.pipeline.study import kappa_table, write_table
from stylepredict.tracking import RunLogger

#: Engine parameters the pipeline uses unless told otherwise. Decision: the classifiers read the
#: centrality features *and* four speed/acceleration statistics; their Table IV rows say so
#: ("centrality + kinematics"), and the kinematics-only and speed-only reference rows beside
#: them show how much of the score the kinematics carry. ``stylepredict evaluate``, ``features``
#: and the paper tables keep the paper's centrality-only set.
CLASSIFIER_DEFAULTS: dict[str, Any] = {"kinematic_features": True}


def engine_params(params: Mapping[str, Any] | None = None) -> EngineParams:
    """The run's engine parameters: ``CLASSIFIER_DEFAULTS`` overridden by ``params``."""
    return EngineParams(**{**CLASSIFIER_DEFAULTS, **(params or {})})


def run_name(logs: list[str] | None, episodes: int, vehicles: int, seed: int) -> str:
    """A descriptive run name: what went in, and the seed."""
    if logs:
        first = Path(logs[0]).name
        more = f" +{len(logs) - 1}" if len(logs) > 1 else ""
        return f"pipeline {first}{more} seed{seed}"
    return f"pipeline sim {episodes}×{vehicles} vehicles seed{seed}"


def run_params(
    engine: EngineParams,
    logs: list[str] | None,
    episodes: int,
    vehicles: int,
    lanes: int,
    aggressive_share: float,
    duration: float,
    seed: int,
    folds: int,
    models: list[str] | None,
    permutation_rounds: int,
    feature_set: str = "paper",
) -> dict[str, Any]:
    """The run's MLflow parameters (the simulation's episodes are 0 when logs are given).

    Args:
        engine: the engine parameters.
        logs: the input logs, or None when the run simulates.
        episodes: simulated episodes.
        vehicles: vehicles per episode.
        lanes: lanes per episode.
        aggressive_share: share of aggressive drivers.
        duration: episode length [s].
        seed: first simulation seed, and the models' seed.
        folds: grouped cross-validation folds.
        models: the compared models (None: all).
        permutation_rounds: label permutations of the comparison.
        feature_set: what the StylePredict rows read (``models.feature_sets``).

    Returns:
        The nested parameter dict.
    """
    return {
        "engine": asdict(engine),
        "simulation": {
            "episodes": 0 if logs else episodes,
            "vehicles": vehicles,
            "lanes": lanes,
            "aggressive_share": aggressive_share,
            "duration_s": duration,
            "seed": seed,
        },
        "folds": folds,
        "models": ",".join(models) if models else "all",
        "permutation_rounds": permutation_rounds,
        "feature_set": feature_set,
        "inputs": len(logs) if logs else episodes,
    }


def ingested_tracks(ingested: Mapping[str, Any], n_inputs: int) -> list[str]:
    """The tracks files of an ``ingest`` fan-out (``{"ingested": [...], "failed": [...]}``).

    Raises:
        ConfigError: every input failed to ingest (the first failure is named).
    """
    if not ingested["ingested"]:
        raise ConfigError(f"every input failed to ingest ({n_inputs}): {ingested['failed'][0][1]}")
    return [r["tracks"] for r in ingested["ingested"]]


def tde_tables(
    features: Sequence[Mapping[str, Any]], maneuvers: list[str], root: str | Path
) -> tuple[pl.DataFrame, dict[str, str]]:
    """TDE of the engine's styles against the simulator's maneuvers, written as Parquet.

    Args:
        features: the results of the features step (``styles`` and ``rates`` used).
        maneuvers: the simulator's ground-truth maneuver tables (Parquet).
        root: data folder (tables go to ``root/tables/tde_<name>.parquet``).

    Returns:
        The ``tde_summary`` table, and table name (``tde_<name>``) → path.
    """
    rates = {k: v for f in features for k, v in f["rates"].items()}
    annotations = maneuvers_as_annotations(concat_parquet(maneuvers))
    tde = tde_step([f["styles"] for f in features], annotations, rates)
    paths = {f"tde_{name}": write_table(df, root, f"tde_{name}") for name, df in tde.items()}
    return tde["summary"], paths


def kappa_tables(
    windows: list[int] | None, engine: EngineParams, root: str | Path
) -> tuple[pl.DataFrame, str]:
    """κ per window length (``study.kappa_table``), written as ``condition_numbers.parquet``."""
    kappa = kappa_table(windows, engine)
    return kappa, write_table(kappa, root, "condition_numbers")


def log_run_end(
    run: RunLogger,
    kappa: pl.DataFrame,
    tables: Mapping[str, str],
    files: Mapping[str, str | Path],
    failed: list[Any],
) -> None:
    """What the run logs last: κ per window, the tables (Table IV is logged with the comparison),
    the study's files, and the number of failed inputs as a tag.

    Args:
        run: the run.
        kappa: the κ table.
        tables: table name → Parquet path.
        files: artifact folder → file (``report.figures.study_files``).
        failed: the inputs that failed to ingest.
    """
    log_kappa(run, kappa)
    log_tables(run, {k: v for k, v in tables.items() if k != "table_iv"})
    for folder, path in files.items():
        run.file(path, folder)
    if failed:
        run.tags({"stylepredict.failed_inputs": len(failed)})
