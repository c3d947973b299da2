"""The flows ``simulate``, ``ingest``, ``features`` and ``pipeline``: task wiring over
``stylepredict.pipeline``.

Each fan-out helper (``simulate_all``, ``ingest_all``, ``features_all``) submits one task per
item inside the calling flow, so the task runner the user chose (``runners.task_runner``: a
thread pool, or Dask) runs all of them. ``pipeline`` opens its MLflow run when it starts and
ends it FAILED on error (``stylepredict.pipeline.record`` says what is logged); its parameters,
TDE and κ tables come from ``stylepredict.pipeline.run``.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

from prefect import flow

from stylepredict import tracking
from stylepredict.engine.features import EngineParams
from stylepredict.pipeline import record, run
from stylepredict.report.figures import study_files

from . import settings as _settings  # noqa: F401  (Prefect defaults before any run)
from .runners import results
from .tasks import features_task, ingest_task, simulate_task, train_compare_task


def simulate_all(
    out_dir: str, episodes: int, vehicles: int, lanes: int, share: float, duration: float, seed: int
) -> list[dict[str, Any]]:
    """Simulate ``episodes`` labelled episodes (seeds ``seed …``), one task each."""
    futures = [
        simulate_task.submit(out_dir, seed + k, vehicles, lanes, share, duration)
        for k in range(episodes)
    ]
    ok, failed = results(futures, [f"episode seed {seed + k}" for k in range(episodes)])
    if failed:
        raise RuntimeError(f"{len(failed)} of {episodes} episodes failed: {failed[0][1]}")
    return ok


def ingest_all(
    logs: list[str], root: str, rate: float = 10.0, topic: str | None = None
) -> dict[str, Any]:
    """Ingest every log (one task each); failures are listed, the others still processed."""
    futures = [ingest_task.submit(log, root, rate=rate, topic=topic) for log in logs]
    ok, failed = results(futures, list(logs))
    return {"ingested": ok, "failed": failed}


def features_all(
    tracks_paths: list[str], root: str, params: dict[str, Any]
) -> list[dict[str, Any]]:
    """Run the engine on every tracks file (one task each)."""
    futures = [features_task.submit(path, root, params) for path in tracks_paths]
    ok, failed = results(futures, list(tracks_paths))
    if failed:
        raise RuntimeError(f"features failed for {len(failed)} file(s): {failed[0][1]}")
    return ok


@flow(name="simulate")
def simulate_flow(
    out_dir: str,
    episodes: int = 4,
    vehicles: int = 12,
    lanes: int = 4,
    aggressive_share: float = 0.3,
    duration: float = 30.0,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Simulate ``episodes`` labelled episodes as MCAP."""
    return simulate_all(out_dir, episodes, vehicles, lanes, aggressive_share, duration, seed)


@flow(name="ingest")
def ingest_flow(
    logs: list[str], root: str, rate: float = 10.0, topic: str | None = None
) -> dict[str, Any]:
    """Ingest every log into tracks Parquet; failures are listed, the others still processed."""
    return ingest_all(logs, root, rate, topic)


@flow(name="features")
def features_flow(
    tracks_paths: list[str], root: str, params: dict[str, Any] | None = None
) -> list[dict[str, Any]]:
    """Run the engine on every tracks file."""
    return features_all(tracks_paths, root, asdict(EngineParams(**(params or {}))))


@flow(name="pipeline")
def pipeline_flow(
    root: str,
    logs: list[str] | None = None,
    simulate_episodes: int = 4,
    vehicles: int = 12,
    lanes: int = 4,
    aggressive_share: float = 0.3,
    duration: float = 30.0,
    seed: int = 0,
    params: dict[str, Any] | None = None,
    folds: int = 3,
    kappa_windows: list[int] | None = None,
    models: list[str] | None = None,
    permutation_rounds: int = 200,
    register_model: bool = True,
    feature_set: str = "paper",
) -> dict[str, Any]:
    """Simulate (unless logs are given) → ingest → features → train/compare → TDE → κ, tracked.

    Returns:
        ``tables`` (name → Parquet), ``tracks``, ``features``, ``failed`` inputs, the
        ``comparison``, the ``champion`` and ``registered`` model, and the MLflow run.

    Raises:
        ConfigError: every input failed to ingest.
        TrackingError: MLflow unreachable (before anything is computed).
    """
    engine = run.engine_params(params)
    name = run.run_name(logs, simulate_episodes, vehicles, seed)
    sim = (simulate_episodes, vehicles, lanes, aggressive_share, duration, seed)
    with tracking.start_run("pipeline", name) as logger:
        assert logger is not None
        logger.params(
            run.run_params(engine, logs, *sim, folds, models, permutation_rounds, feature_set)
        )
        out: dict[str, Any] = {"tables": {}, "mlflow": logger.info}
        sims = [] if logs is not None else simulate_all(str(Path(root) / "sim"), *sim)
        logs = logs if logs is not None else [s["mcap"] for s in sims]
        ingested = ingest_all(logs, root)
        out["failed"] = ingested["failed"]
        tracks_paths = run.ingested_tracks(ingested, len(logs))
        record.log_inputs(logger, ingested["ingested"])
        feats = features_all(tracks_paths, root, asdict(engine))
        out["tracks"] = tracks_paths
        out["features"] = [f["features"] for f in feats]
        if sims:
            labels = [s["labels"] for s in sims]
            cmp = train_compare_task(
                out["features"],
                labels,
                tracks_paths,
                root,
                asdict(engine),
                folds=folds,
                seed=seed,
                models=models,
                permutation_rounds=permutation_rounds,
                feature_set=feature_set,
            )
            out["comparison"] = cmp
            out["tables"]["table_iv"] = cmp["table"]
            example = cmp.get("example", out["features"][0])
            out.update(record.log_comparison(logger, name, cmp, example, register_model))
            out["tde"], tde_paths = run.tde_tables(feats, [s["maneuvers"] for s in sims], root)
            out["tables"].update(tde_paths)
            record.log_tde(logger, out["tde"])
        kappa, out["tables"]["condition_numbers"] = run.kappa_tables(kappa_windows, engine, root)
        files = study_files(root, kappa, engine, out["features"])
        run.log_run_end(logger, kappa, out["tables"], files, out["failed"])
        return out
