"""The flows: simulate, ingest, features, train_compare, robustness_sweep, paper_tables, pipeline.

Thin by design: a flow fans tasks out (per episode, per file, per grid point) and logs one
MLflow run in its own experiment (``stylepredict-<flow>``); every computation is a plain
function of ``stylepredict.pipeline`` and is cached by content hash (see ``flows.tasks``).

Task runner: Prefect's thread pool (capped at ``max_workers``) by default;
``task_runner(dask_address=...)`` or ``dask_local=True`` switches to prefect-dask's
``DaskTaskRunner`` on a real Dask cluster — the results are identical.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import polars as pl
from prefect import flow, task
from prefect.futures import wait
from prefect.task_runners import ThreadPoolTaskRunner

from flows import tracking
from flows.tasks import features_task, ingest_task, simulate_task, train_compare_task
from stylepredict import pipeline
from stylepredict.features import EngineParams
from stylepredict.regression import condition_table

#: Engine parameters the pipeline uses unless told otherwise. Decision: the classifiers read the
#: centrality features *and* four speed/acceleration statistics; their Table IV rows say so
#: ("centrality + kinematics"), and the kinematics-only and speed-only reference rows beside
#: them show how much of the score the kinematics carry. ``stylepredict evaluate``, ``features``
#: and the paper tables keep the paper's centrality-only set.
CLASSIFIER_DEFAULTS: dict[str, Any] = {"kinematic_features": True}
DEFAULT_WORKERS = 2  # the machine's cores; decoding and the engine are mostly GIL-bound numpy


def task_runner(
    dask_address: str | None = None, dask_local: bool = False, max_workers: int = DEFAULT_WORKERS
) -> Any:
    """The task runner: thread pool, or Dask (an existing scheduler, or a local cluster)."""
    if dask_address or dask_local:
        from prefect_dask import DaskTaskRunner

        if dask_address:
            return DaskTaskRunner(address=dask_address)
        return DaskTaskRunner(
            cluster_kwargs={
                "n_workers": max_workers,
                "threads_per_worker": 1,
                "dashboard_address": None,
            }
        )
    return ThreadPoolTaskRunner(max_workers=max_workers)


def _results(futures: list[Any]) -> tuple[list[dict[str, Any]], list[tuple[str, str]]]:
    """Results of finished futures, and (input, error) for the ones that failed."""
    wait(futures)
    ok, failed = [], []
    for fut in futures:
        state = fut.state
        if state.is_completed():
            ok.append(fut.result())
        else:
            try:
                fut.result()
            except Exception as exc:
                failed.append(
                    (str(getattr(fut, "_stylepredict_input", "?")), " ".join(str(exc).split()))
                )
    return ok, failed


@flow(name="simulate", log_prints=False)
def simulate_flow(
    out_dir: str,
    episodes: int = 4,
    vehicles: int = 12,
    lanes: int = 4,
    aggressive_share: float = 0.3,
    duration: float = 30.0,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Simulate ``episodes`` labelled episodes (seeds ``seed .. seed+episodes-1``) as MCAP."""
    futures = [
        simulate_task.submit(out_dir, seed + k, vehicles, lanes, aggressive_share, duration)
        for k in range(episodes)
    ]
    ok, failed = _results(futures)
    if failed:
        raise RuntimeError(f"{len(failed)} of {episodes} episodes failed: {failed[0][1]}")
    return ok


@flow(name="ingest")
def ingest_flow(
    logs: list[str], root: str, rate: float = 10.0, topic: str | None = None
) -> dict[str, Any]:
    """Ingest every log into tracks Parquet; failures are listed, the others still processed."""
    futures = []
    for log in logs:
        fut = ingest_task.submit(log, root, rate=rate, topic=topic)
        fut._stylepredict_input = log  # type: ignore[attr-defined]
        futures.append(fut)
    ok, failed = _results(futures)
    return {"ingested": ok, "failed": failed}


@flow(name="features")
def features_flow(
    tracks_paths: list[str], root: str, params: dict[str, Any] | None = None
) -> list[dict[str, Any]]:
    """Run the engine on every tracks file (one task each)."""
    p = asdict(EngineParams(**(params or {})))
    futures = [features_task.submit(path, root, p) for path in tracks_paths]
    ok, failed = _results(futures)
    if failed:
        raise RuntimeError(f"features failed for {len(failed)} file(s): {failed[0][1]}")
    return ok


@task(name="track", retries=0)
def track_task(
    flow_name: str,
    run_name: str,
    params: dict[str, Any],
    metrics: dict[str, float],
    table_paths: dict[str, str],
    files: dict[str, str] | None = None,
    models: dict[str, str] | None = None,
    example_features: str | None = None,
) -> dict[str, str]:
    """Log a finished flow to MLflow (never cached: a re-run after an outage logs again)."""
    tables = {name: pl.read_parquet(path) for name, path in table_paths.items()}
    return tracking.log_run(
        flow_name,
        run_name,
        params,
        metrics,
        tables,
        files,
        models=models,
        example_features=example_features,
    )


def _figures_and_schema(
    root: Path, kappa_table: pl.DataFrame, params: EngineParams, feature_paths: list[str]
) -> dict[str, str]:
    """Fig. 5 (condition numbers against window length) and the feature schema, as files."""
    from stylepredict.report.figures import figure_condition

    files = {
        "figures": str(
            figure_condition(
                kappa_table, root / "figures" / "fig5_condition.png", params.target_kappa
            )
        )
    }
    if feature_paths:
        files["schema"] = str(
            feature_schema(feature_paths[0], params, root / "features_schema.json")
        )
    return files


def feature_schema(feature_path: str, params: EngineParams, out: Path) -> Path:
    """The feature table's columns and types, with the engine parameters, as JSON."""
    import json

    schema = pl.read_parquet_schema(feature_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {"columns": {k: str(v) for k, v in schema.items()}, "engine": asdict(params)}, indent=1
        )
    )
    return out


def kappa_metrics(
    windows: list[int], params: EngineParams
) -> tuple[dict[str, float], pl.DataFrame]:
    """κ raw, scaled and regularised (and α) per window length, as metrics and a table."""
    rule = params.alpha_rule()
    table = condition_table(
        windows,
        params.degree,
        params.basis,
        "condition" if rule == "gcv" else rule,
        params.target_kappa,
    )
    metrics: dict[str, float] = {}
    for row in table.iter_rows(named=True):
        t = row["window"]
        metrics[f"kappa_raw_T{t}"] = row["kappa_raw"]
        metrics[f"kappa_scaled_T{t}"] = row["kappa_scaled"]
        metrics[f"kappa_reg_T{t}"] = row["kappa_reg"]
        metrics[f"alpha_T{t}"] = row["alpha"]
    return metrics, table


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
) -> dict[str, Any]:
    """The whole pipeline: simulate (unless logs are given) → ingest → features → train/compare
    → TDE → MLflow.

    Returns:
        Paths of the tables, the comparison and TDE tables' locations, and the MLflow run.
    """
    root_path = Path(root)
    engine = EngineParams(**{**CLASSIFIER_DEFAULTS, **(params or {})})
    label_paths: list[str] = []
    maneuver_paths: list[str] = []
    if logs is None:
        sims = simulate_flow(
            str(root_path / "sim"),
            simulate_episodes,
            vehicles,
            lanes,
            aggressive_share,
            duration,
            seed,
        )
        logs = [s["mcap"] for s in sims]
        label_paths = [s["labels"] for s in sims]
        maneuver_paths = [s["maneuvers"] for s in sims]
    ingested = ingest_flow(logs, str(root_path))
    tracks_paths = [r["tracks"] for r in ingested["ingested"]]
    feats = features_flow(tracks_paths, str(root_path), asdict(engine))
    feature_paths = [f["features"] for f in feats]
    tables: dict[str, str] = {}
    metrics: dict[str, float] = {}
    out: dict[str, Any] = {
        "failed": ingested["failed"],
        "tracks": tracks_paths,
        "features": feature_paths,
    }
    if label_paths:
        cmp = train_compare_task(
            feature_paths,
            label_paths,
            tracks_paths,
            str(root_path),
            asdict(engine),
            folds=folds,
            seed=seed,
            models=models,
            permutation_rounds=permutation_rounds,
        )
        tables["table_iv"] = cmp["table"]
        metrics.update(cmp["metrics"])
        out["comparison"] = cmp
    if maneuver_paths:
        rates: dict[str, float] = {}
        for f in feats:
            rates.update(f["rates"])
        annotations = pipeline.maneuvers_as_annotations(pipeline.concat_parquet(maneuver_paths))
        tde = pipeline.tde_step([f["styles"] for f in feats], annotations, rates)
        for name, df in tde.items():
            path = root_path / "tables" / f"tde_{name}.parquet"
            path.parent.mkdir(parents=True, exist_ok=True)
            df.write_parquet(path)
            tables[f"tde_{name}"] = str(path)
        for row in tde["summary"].iter_rows(named=True):
            if row["mean_tde_s"] is not None:
                metrics[f"tde_{row['abbreviation'].lower()}_s"] = row["mean_tde_s"]
            metrics[f"tde_{row['abbreviation'].lower()}_n"] = row["n_scored"]
        out["tde"] = tde["summary"]
    windows = kappa_windows or sorted({5, 9, 15, 21, 31, 45, 61, engine.window})
    kappas, kappa_table = kappa_metrics(windows, engine)
    metrics.update(kappas)
    kpath = root_path / "tables" / "condition_numbers.parquet"
    kpath.parent.mkdir(parents=True, exist_ok=True)
    kappa_table.write_parquet(kpath)
    tables["condition_numbers"] = str(kpath)
    files = _figures_and_schema(root_path, kappa_table, engine, feature_paths)
    if "comparison" in out:
        files["tables"] = out["comparison"]["details"]
    params_logged = {
        "engine": asdict(engine),
        "simulation": {
            "episodes": simulate_episodes if label_paths else 0,
            "vehicles": vehicles,
            "lanes": lanes,
            "aggressive_share": aggressive_share,
            "duration_s": duration,
            "seed": seed,
        },
        "folds": folds,
        "models": models or "all",
        "permutation_rounds": permutation_rounds,
        "inputs": {Path(p).name: pipeline.cache_key("input", [p]) for p in logs},
    }
    run = track_task(
        "pipeline",
        f"pipeline-seed{seed}",
        params_logged,
        metrics,
        tables,
        files,
        models=out["comparison"]["models"] if "comparison" in out else None,
        example_features=feature_paths[0] if feature_paths else None,
    )
    out.update({"tables": tables, "metrics": metrics, "mlflow": run})
    return out


@flow(name="robustness_sweep")
def robustness_sweep_flow(
    root: str,
    epsilons: list[float] | None = None,
    radii: list[float] | None = None,
    windows: list[int] | None = None,
    simulate_episodes: int = 4,
    vehicles: int = 12,
    lanes: int = 4,
    duration: float = 30.0,
    seed: int = 0,
) -> dict[str, Any]:
    """TDE against the simulator's ground truth over a grid of noise ε × radius × window.

    One features task per (tracks file, grid point), fanned out; the table (one row per grid
    point and style) is written as Parquet and logged to MLflow (``stylepredict-robustness_sweep``).
    """
    from stylepredict.noise import PAPER_EPSILONS

    root_path = Path(root)
    eps_grid = epsilons if epsilons is not None else [0.0, *PAPER_EPSILONS]
    radius_grid = radii or [20.0]
    window_grid = windows or [15]
    sims = simulate_flow(
        str(root_path / "sim"), simulate_episodes, vehicles, lanes, 0.3, duration, seed
    )
    ingested = ingest_flow([s["mcap"] for s in sims], str(root_path))
    tracks_paths = [r["tracks"] for r in ingested["ingested"]]
    annotations = pipeline.maneuvers_as_annotations(
        pipeline.concat_parquet([s["maneuvers"] for s in sims])
    )
    grid = [(e, r, w) for e in eps_grid for r in radius_grid for w in window_grid]
    futures = {
        point: [
            features_task.submit(
                path,
                str(root_path),
                asdict(
                    EngineParams(
                        radius=point[1], window=point[2], centrality_noise=point[0], seed=seed
                    )
                ),
            )
            for path in tracks_paths
        ]
        for point in grid
    }
    rows = []
    metrics: dict[str, float] = {}
    for (eps, radius, window), futs in futures.items():
        feats, failed = _results(futs)
        if failed:
            raise RuntimeError(
                f"features failed at eps={eps}, r={radius}, T={window}: {failed[0][1]}"
            )
        rates = {k: v for f in feats for k, v in f["rates"].items()}
        tde = pipeline.tde_step([f["styles"] for f in feats], annotations, rates)["summary"]
        for row in tde.iter_rows(named=True):
            rows.append({"epsilon": eps, "radius": radius, "window": window, **row})
            if row["mean_tde_s"] is not None:
                metrics[f"tde_{row['abbreviation'].lower()}_s_eps{eps:g}_r{radius:g}_T{window}"] = (
                    row["mean_tde_s"]
                )
    table = pl.DataFrame(rows)
    path = root_path / "tables" / "robustness.parquet"
    path.parent.mkdir(parents=True, exist_ok=True)
    table.write_parquet(path)
    params = {
        "epsilons": eps_grid,
        "radii": radius_grid,
        "windows": window_grid,
        "episodes": simulate_episodes,
        "vehicles": vehicles,
        "lanes": lanes,
        "duration_s": duration,
        "seed": seed,
    }
    run = track_task(
        "robustness_sweep", f"sweep-seed{seed}", params, metrics, {"robustness": str(path)}
    )
    return {"table": str(path), "mlflow": run, "tables": {"robustness": str(path)}}
