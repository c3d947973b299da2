"""The flows ``simulate``, ``ingest``, ``features`` and ``pipeline``: task wiring over
``stylepredict.pipeline``.

Each fan-out helper (``simulate_all``, ``ingest_all``, ``features_all``) submits one task per
item inside the calling flow, so the task runner the user chose (``runners.task_runner``: a
thread pool, or Dask) runs all of them. ``pipeline`` opens its MLflow run when it starts and
ends it FAILED on error (``stylepredict.pipeline.record`` says what is logged).
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

from prefect import flow

from stylepredict import pipeline, tracking
from stylepredict.engine.features import EngineParams
from stylepredict.errors import ConfigError
from stylepredict.pipeline import record, study
from stylepredict.report.figures import study_files

from . import settings as _settings  # noqa: F401  (Prefect defaults before any run)
from .runners import results
from .tasks import features_task, ingest_task, simulate_task, train_compare_task

#: Engine parameters the pipeline uses unless told otherwise. Decision: the classifiers read the
#: centrality features *and* four speed/acceleration statistics; their Table IV rows say so
#: ("centrality + kinematics"), and the kinematics-only and speed-only reference rows beside
#: them show how much of the score the kinematics carry. ``stylepredict evaluate``, ``features``
#: and the paper tables keep the paper's centrality-only set.
CLASSIFIER_DEFAULTS: dict[str, Any] = {"kinematic_features": True}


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


def pipeline_run_name(logs: list[str] | None, episodes: int, vehicles: int, seed: int) -> str:
    """A descriptive run name: what went in, and the seed."""
    if logs:
        first = Path(logs[0]).name
        more = f" +{len(logs) - 1}" if len(logs) > 1 else ""
        return f"pipeline {first}{more} seed{seed}"
    return f"pipeline sim {episodes}×{vehicles} vehicles seed{seed}"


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
    engine = EngineParams(**{**CLASSIFIER_DEFAULTS, **(params or {})})
    run_name = pipeline_run_name(logs, simulate_episodes, vehicles, seed)
    with tracking.start_run("pipeline", run_name) as run:
        assert run is not None
        run.params(
            {
                "engine": asdict(engine),
                "simulation": {
                    "episodes": 0 if logs else simulate_episodes,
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
                "inputs": len(logs) if logs else simulate_episodes,
            }
        )
        out: dict[str, Any] = {"tables": {}, "mlflow": run.info}
        labels: list[str] = []
        maneuvers: list[str] = []
        if logs is None:
            sims = simulate_all(
                str(Path(root) / "sim"),
                simulate_episodes,
                vehicles,
                lanes,
                aggressive_share,
                duration,
                seed,
            )
            logs = [s["mcap"] for s in sims]
            labels = [s["labels"] for s in sims]
            maneuvers = [s["maneuvers"] for s in sims]
        ingested = ingest_all(logs, root)
        out["failed"] = ingested["failed"]
        if not ingested["ingested"]:
            raise ConfigError(
                f"every input failed to ingest ({len(logs)}): {ingested['failed'][0][1]}"
            )
        record.log_inputs(run, ingested["ingested"])
        tracks_paths = [r["tracks"] for r in ingested["ingested"]]
        feats = features_all(tracks_paths, root, asdict(engine))
        out["tracks"] = tracks_paths
        out["features"] = [f["features"] for f in feats]
        if labels:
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
            out.update(
                record.log_comparison(
                    run, run_name, cmp, cmp.get("example", out["features"][0]), register_model
                )
            )
        if maneuvers:
            rates = {k: v for f in feats for k, v in f["rates"].items()}
            annotations = pipeline.maneuvers_as_annotations(pipeline.concat_parquet(maneuvers))
            tde = pipeline.tde_step([f["styles"] for f in feats], annotations, rates)
            for name, df in tde.items():
                out["tables"][f"tde_{name}"] = study.write_table(df, root, f"tde_{name}")
            record.log_tde(run, tde["summary"])
            out["tde"] = tde["summary"]
        kappa = study.kappa_table(kappa_windows, engine)
        out["tables"]["condition_numbers"] = study.write_table(kappa, root, "condition_numbers")
        record.log_kappa(run, kappa)
        record.log_tables(run, {k: v for k, v in out["tables"].items() if k != "table_iv"})
        for folder, path in study_files(root, kappa, engine, out["features"]).items():
            run.file(path, folder)
        if out["failed"]:
            run.tags({"stylepredict.failed_inputs": len(out["failed"])})
        return out
