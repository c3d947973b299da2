"""The ``robustness_sweep`` flow: TDE against the simulator's ground truth over ε × r × T.

One features task per (tracks file, grid point), all submitted at once to the flow's task
runner; one MLflow child run per grid point (grid values as params, ``tde_mean_s/<STYLE>``
as metrics) under a parent run in ``stylepredict-robustness_sweep``.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import polars as pl
from prefect import flow

from stylepredict import pipeline, tracking
from stylepredict.engine.features import EngineParams
from stylepredict.pipeline import record, study

from . import settings as _settings  # noqa: F401  (Prefect defaults before any run)
from .pipeline import ingest_all, simulate_all
from .runners import results
from .tasks import features_task

SWEEP_SHARE = 0.3  # aggressive share of the simulated drivers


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
    """The sweep table (one row per grid point and style) as Parquet, tracked in MLflow."""
    from stylepredict.engine.noise import PAPER_EPSILONS

    eps_grid = epsilons if epsilons is not None else [0.0, *PAPER_EPSILONS]
    radius_grid = radii or [20.0]
    window_grid = windows or [15]
    grid = [(e, r, w) for e in eps_grid for r in radius_grid for w in window_grid]
    run_name = f"sweep {len(grid)} points, {simulate_episodes}×{vehicles} vehicles seed{seed}"
    with tracking.start_run("robustness_sweep", run_name) as run:
        assert run is not None
        run.params(
            {
                "epsilons": eps_grid,
                "radii": radius_grid,
                "windows": window_grid,
                "episodes": simulate_episodes,
                "vehicles": vehicles,
                "lanes": lanes,
                "duration_s": duration,
                "seed": seed,
            }
        )
        sims = simulate_all(
            str(Path(root) / "sim"),
            simulate_episodes,
            vehicles,
            lanes,
            SWEEP_SHARE,
            duration,
            seed,
        )
        ingested = ingest_all([s["mcap"] for s in sims], root)
        record.log_inputs(run, ingested["ingested"])
        tracks_paths = [r["tracks"] for r in ingested["ingested"]]
        annotations = pipeline.maneuvers_as_annotations(
            pipeline.concat_parquet([s["maneuvers"] for s in sims])
        )
        futures = {
            point: [
                features_task.submit(
                    path,
                    root,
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
        for (eps, radius, window), futs in futures.items():
            feats, failed = results(futs, tracks_paths)
            if failed:
                raise RuntimeError(
                    f"features failed at eps={eps}, r={radius}, T={window}: {failed[0][1]}"
                )
            rates = {k: v for f in feats for k, v in f["rates"].items()}
            summary = pipeline.tde_step([f["styles"] for f in feats], annotations, rates)["summary"]
            point = {"epsilon": eps, "radius": radius, "window": window}
            record.log_sweep_point(run, run_name, point, summary)
            rows += [{**point, **row} for row in summary.iter_rows(named=True)]
        path = study.write_table(pl.DataFrame(rows), root, "robustness")
        run.table("robustness", pl.read_parquet(path))
        return {"table": path, "mlflow": run.info, "tables": {"robustness": path}}
