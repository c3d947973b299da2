"""The pipeline's steps as plain functions on files: what the Prefect flows call, one per task.

Each step reads its inputs from files, writes Parquet (or MCAP) outputs under a data folder at
a path derived from a cache key (``stylepredict.pipeline.cache``) and returns a small JSON-ready
dict (paths and counts). A step whose output already exists for the same key returns at once,
so re-running recomputes only what changed and a run killed half-way resumes without redoing
finished steps, with or without Prefect.

No Prefect and no MLflow here: a notebook can call these directly.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import polars as pl

from stylepredict.detection.names import DEFAULT_DETECTOR
from stylepredict.engine.features import EngineParams, run_engine, write_features
from stylepredict.pipeline.cache import cache_key, jsonable, log_stem
from stylepredict.pipeline.cache import done as _done
from stylepredict.pipeline.cache import finish as _finish


def simulate_step(
    out_dir: str | Path,
    seed: int,
    vehicles: int,
    lanes: int,
    aggressive_share: float,
    duration: float,
) -> dict[str, Any]:
    """Simulate one labelled episode into ``out_dir`` (MCAP + labels + maneuvers sidecars)."""
    from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

    config = ScenarioConfig(
        vehicles=vehicles, lanes=lanes, aggressive_share=aggressive_share, duration=duration
    )
    out = Path(out_dir)
    marker = out / f".{config.episode_id(seed)}.done.json"
    if (done := _done(marker)) is not None:
        return done
    episode = simulate_episode(config, seed)
    paths = episode.write(out)
    return _finish(
        marker,
        {
            "episode_id": episode.episode_id,
            "mcap": str(paths["mcap"]),
            "labels": str(paths["labels"]),
            "maneuvers": str(paths["maneuvers"]),
            "agents": episode.labels.height,
            "aggressive": int((episode.labels["behavior"] == "aggressive").sum()),
        },
    )


def ingest_step(
    log: str | Path, root: str | Path, rate: float = 10.0, topic: str | None = None
) -> dict[str, Any]:
    """Ingest one log or dataset file into ``root/tracks/<key>.parquet``.

    Raises:
        IngestError: the file cannot be read (the flow records it and goes on with the others).
    """
    from stylepredict.ingest import ingest_file
    from stylepredict.tracks import write_tracks

    key = cache_key("ingest", [log], rate=rate, topic=topic)
    out = Path(root) / "tracks" / f"{Path(log).stem}-{key}.parquet"
    marker = out.with_suffix(".done.json")
    if (done := _done(marker)) is not None:
        return done
    result = ingest_file(log, topic=topic, rate=rate)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_tracks(result.tracks, out, result.episodes)
    return _finish(
        marker,
        {
            "source": str(log),
            "tracks": str(out),
            "episodes": result.tracks["episode_id"].n_unique(),
            "agents": result.tracks.select("episode_id", "agent_id").n_unique(),
            "rows": result.tracks.height,
            "dropped": result.report.counts,
            "warnings": list(result.warnings),
        },
    )


def features_step(
    tracks_path: str | Path, root: str | Path, params: EngineParams
) -> dict[str, Any]:
    """Run the engine on one tracks file: features, per-frame styles and polynomials (Parquet)."""
    from stylepredict.tracks import read_tracks

    key = cache_key("features", [tracks_path], params=params)
    # names built as text: a log's name may hold dots (drive-2026.12.25), which with_suffix
    # would cut, key and all, so two logs would share one cache entry
    base = Path(root) / "features" / f"{log_stem(tracks_path)}-{key}"
    marker = base.with_name(f"{base.name}.done.json")
    if (done := _done(marker)) is not None:
        return done
    tracks, _ = read_tracks(tracks_path)
    result = run_engine(tracks, params)
    base.parent.mkdir(parents=True, exist_ok=True)
    paths = {
        "features": str(write_features(result, base.with_name(f"{base.name}.features.parquet"))),
        "styles": str(base.with_name(f"{base.name}.styles.parquet")),
        "polynomials": str(base.with_name(f"{base.name}.polynomials.parquet")),
    }
    result.styles.write_parquet(paths["styles"])
    result.polynomials.write_parquet(paths["polynomials"])
    return _finish(
        marker,
        {
            **paths,
            "tracks": str(tracks_path),
            "agents": result.features.height,
            "alpha": asdict(result.alpha),
            "rates": result.rates,
        },
    )


def classifier_inputs(
    feature_paths: list[str], tracks_paths: list[str], params: EngineParams
) -> dict[str, Any]:
    """Engine output on disk → every classifier's inputs (``models.inputs.classifier_sources``).

    Returns:
        ``features_df`` (per-agent summary features), ``sequences`` (per-frame RNN channels,
        ``(keys, arrays)``), ``edges_df`` (accumulated graph edges, for DANE) and ``tracks``
        (for the Cheung features), row-aligned by (episode_id, agent_id).
    """
    from stylepredict.models.inputs import classifier_sources

    polys = concat_parquet(
        [str(p).replace(".features.parquet", ".polynomials.parquet") for p in feature_paths]
    )
    return classifier_sources(
        concat_parquet(feature_paths), polys, concat_parquet(tracks_paths), params.radius
    )


def concat_parquet(paths: Iterable[str | Path]) -> pl.DataFrame:
    """Read and stack Parquet files (relaxed types)."""
    frames = [pl.read_parquet(p) for p in paths]
    return pl.concat(frames, how="vertical_relaxed") if frames else pl.DataFrame()


def maneuvers_as_annotations(maneuvers: pl.DataFrame) -> pl.DataFrame:
    """The simulator's ground-truth intervals in the annotation schema (annotator = simulator)."""
    return maneuvers.select(
        pl.lit("simulator").alias("annotator"),
        "episode_id",
        "agent_id",
        "style",
        "start_frame",
        "end_frame",
    )


def tde_step(
    styles_paths: Iterable[str | Path], annotations: pl.DataFrame, rates: Mapping[str, float]
) -> dict[str, pl.DataFrame]:
    """TDE per maneuver and per style against reference intervals."""
    from stylepredict.evaluation.annotations import validate_annotations
    from stylepredict.evaluation.tde import tde_per_maneuver, tde_summary

    series = concat_parquet(styles_paths)
    per = tde_per_maneuver(series, validate_annotations(annotations), dict(rates))
    return {"per_maneuver": per, "summary": tde_summary(per)}


def train_compare_step(
    feature_paths: list[str],
    label_paths: list[str],
    tracks_paths: list[str],
    root: str | Path,
    params: EngineParams,
    folds: int = 5,
    seed: int = 0,
    models: tuple[str, ...] | None = None,
    permutation_rounds: int = 200,
    feature_set: str = "paper",
    detector: str = DEFAULT_DETECTOR,
) -> dict[str, Any]:
    """Train and compare the classifiers and baselines (nested CV grouped by episode).

    The events are detected once (``detector``) and read by the event rows, by the feature set
    when it holds events, and by the final models.

    Returns:
        ``table`` (the Table IV Parquet), ``details`` (JSON with confusion matrices and the
        permutation test), ``metrics`` (``weighted_accuracy_<model>``, ``accuracy_<model>``,
        ``macro_f1_<model>``, ``permutation_p_value``), ``models`` (name → scoring bundle),
        ``feature_set`` and ``example`` (a Parquet of the final models' input table, for
        input examples).
    """
    from stylepredict.models import MODEL_NAMES
    from stylepredict.models.choices import check_detector, check_feature_set
    from stylepredict.models.evaluation import compare_models
    from stylepredict.models.feature_sets import detected_events, model_table
    from stylepredict.models.labels import validate_labels
    from stylepredict.pipeline.models import LOGGED_MODELS, fit_final_models

    check_feature_set(feature_set)
    check_detector(detector)

    key = cache_key(
        "train_compare",
        [*feature_paths, *label_paths],
        params=params,
        folds=folds,
        seed=seed,
        models=models,
        permutation_rounds=permutation_rounds,
        feature_set=feature_set,
        detector=detector,
    )
    out_dir = Path(root) / "tables"
    marker = out_dir / f"table_iv-{key}.done.json"
    if (done := _done(marker)) is not None:
        return done
    labels = validate_labels(concat_parquet(label_paths))
    inputs = classifier_inputs(feature_paths, tracks_paths, params)
    features = inputs["features_df"]
    events = detected_events(inputs["tracks"], detector)
    result = compare_models(
        labels_df=labels,
        **inputs,
        events=events,
        feature_set=feature_set,
        detector=detector,
        models=models or MODEL_NAMES,
        n_splits=folds,
        permutation_rounds=permutation_rounds,
        random_state=seed,
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    table_path = out_dir / f"table_iv-{key}.parquet"
    result.table.write_parquet(table_path)
    details_path = out_dir / f"table_iv-{key}.json"
    details_path.write_text(json.dumps(jsonable(result.as_json()), indent=1, default=str))
    metrics: dict[str, float] = {}
    for row in result.table.iter_rows(named=True):
        for name in ("weighted_accuracy", "accuracy", "macro_f1", "ci_low", "ci_high", "p_value"):
            if row.get(name) is not None:
                metrics[f"{name}_{row['model']}"] = float(row[name])
    if result.permutation_test and result.permutation_test.get("p_value") is not None:
        metrics["permutation_p_value"] = float(result.permutation_test["p_value"])
    final = fit_final_models(
        features,
        labels,
        Path(root) / "models" / key,
        params,
        seed=seed,
        names=tuple(m for m in LOGGED_MODELS if m in (models or MODEL_NAMES)),
        sequences=inputs["sequences"],
        edges_df=inputs["edges_df"],
        tracks=inputs["tracks"],
        feature_set=feature_set,
        events=events,
        detector=detector,
    )
    example_path = out_dir / f"model_inputs-{key}.parquet"
    model_table(features, feature_set, inputs["tracks"], events, detector)[0].write_parquet(
        example_path
    )
    return _finish(
        marker,
        {
            "table": str(table_path),
            "details": str(details_path),
            "metrics": metrics,
            "skipped": result.skipped,
            "class_counts": result.class_counts,
            "models": final,
            "feature_set": feature_set,
            "example": str(example_path),
        },
    )
