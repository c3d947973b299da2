"""Shared helpers of the orchestration tests: example traffic and a registered champion."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def example_traffic(n: int, first_seed: int) -> tuple[Any, Any]:
    """``n`` hand-built example episodes (tracks, labels), one aggressive driver each."""
    import polars as pl

    from stylepredict.examples import example_episode

    tracks, labels = [], []
    for k in range(first_seed, first_seed + n):
        t, lab = example_episode(
            duration_s=20.0,
            vehicles_per_lane=3,
            aggressive_speed=30.0 + 2 * k,
            seed=k,
            episode_id=f"ep{k}",
        )
        tracks.append(t)
        labels.append(lab)
    return pl.concat(tracks), pl.concat(labels)


def register_example_champion(
    root: Path, engine: Any, names: tuple[str, ...] = ("lr", "mlp")
) -> dict[str, Any]:
    """Fit ``names`` on four example episodes and log them to ``$MLFLOW_TRACKING_URI``; the
    comparison table is a tie, so the champion rule registers the simplest (``names[0]``)."""
    import polars as pl

    from stylepredict import tracking
    from stylepredict.engine.features import compute_features
    from stylepredict.pipeline import fit_final_models
    from stylepredict.pipeline.record import log_comparison

    tracks, labels = example_traffic(4, 0)
    feats = compute_features(tracks, engine)
    feats_path = root / "features.parquet"
    feats.write_parquet(feats_path)
    bundles = fit_final_models(feats, labels, root / "models", engine, names=names)
    table = pl.DataFrame(
        {
            "model": [*names, "majority"],
            "weighted_accuracy": [0.9] * len(names) + [0.5],
            "accuracy": [0.9] * len(names) + [0.6],
        }
    )
    table.write_parquet(root / "table.parquet")
    (root / "details.json").write_text("{}")
    cmp = {
        "table": str(root / "table.parquet"),
        "details": str(root / "details.json"),
        "models": bundles,
    }
    with tracking.start_run("test-registry", "registry test") as run:
        assert run is not None
        logged = log_comparison(run, "registry test", cmp, str(feats_path))
        info = run.info
    return {"bundles": bundles, "logged": logged, "run": info}
