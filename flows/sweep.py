"""The ``robustness_sweep`` flow: TDE against the simulator's ground truth over ε × r × T.

One features task per (tracks file, grid point), all submitted at once to the flow's task
runner; one MLflow child run per grid point (grid values as params, ``tde_mean_s/<STYLE>``
as metrics, and for ε > 0 the paired comparison with the ε = 0 point of the same (r, T):
``delta_tde_s/<STYLE>`` and the rest of ``pipeline.study.paired_tde_metrics``) under a parent
run in ``stylepredict-robustness_sweep``, unless ``track`` is off (``stylepredict sweep
--no-mlflow``: no store is touched, the table is still written).
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import polars as pl
from prefect import flow

from stylepredict import pipeline, tracking
from stylepredict.pipeline import record, study, sweep

from . import settings as _settings  # noqa: F401  (Prefect defaults before any run)
from .pipeline import ingest_all, simulate_all
from .runners import results
from .tasks import features_task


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
    track: bool = True,
) -> dict[str, Any]:
    """The sweep table (one row per grid point and style) as Parquet, tracked in MLflow
    unless ``track`` is off (then ``mlflow`` is None)."""
    eps_grid, radius_grid, window_grid, grid = sweep.sweep_grid(epsilons, radii, windows)
    run_name = f"sweep {len(grid)} points, {simulate_episodes}×{vehicles} vehicles seed{seed}"
    with tracking.start_run("robustness_sweep", run_name, enabled=track) as run:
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
        if run is not None:
            run.params(params)
        sims = simulate_all(
            str(Path(root) / "sim"),
            simulate_episodes,
            vehicles,
            lanes,
            sweep.SWEEP_SHARE,
            duration,
            seed,
        )
        ingested = ingest_all([s["mcap"] for s in sims], root)
        if run is not None:
            record.log_inputs(run, ingested["ingested"])
        tracks_paths = [r["tracks"] for r in ingested["ingested"]]
        annotations = pipeline.maneuvers_as_annotations(
            pipeline.concat_parquet([s["maneuvers"] for s in sims])
        )
        futures = {
            point: [
                features_task.submit(path, root, asdict(sweep.point_params(point, seed)))
                for path in tracks_paths
            ]
            for point in grid
        }
        tde = {}
        for point, futs in futures.items():
            feats, failed = results(futs, tracks_paths)
            if failed:
                eps, radius, window = point
                raise RuntimeError(
                    f"features failed at eps={eps}, r={radius}, T={window}: {failed[0][1]}"
                )
            tde[point] = sweep.point_tde(feats, annotations)
        paired = sweep.paired_points({p: t["per_maneuver"] for p, t in tde.items()}, seed)
        rows = []
        for point, t in tde.items():
            named, point_rows = sweep.point_rows(point, t["summary"], paired[point])
            if run is not None:
                record.log_sweep_point(run, run_name, named, t["summary"], paired[point])
            rows += point_rows
        path = study.write_table(pl.DataFrame(rows), root, "robustness")
        if run is None:
            return {"table": path, "mlflow": None, "tables": {"robustness": path}}
        run.table("robustness", pl.read_parquet(path))
        return {"table": path, "mlflow": run.info, "tables": {"robustness": path}}
