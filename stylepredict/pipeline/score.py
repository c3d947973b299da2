"""Scoring: a trained model's predictions for every agent of new logs or tracks.

``score_inputs(paths, bundle)`` reads each input (a log through ``stylepredict.ingest``, or a
tracks Parquet/CSV), runs the engine **with the model's own engine parameters**, takes the
model's feature columns in its order, and returns one row per agent::

    episode_id, agent_id, behavior, p_aggressive, dominant_style, source

``behavior`` is the most probable class and ``p_aggressive`` its probability of
``aggressive``. ``dominant_style`` is the style whose per-agent SLE_max is largest relative to
the log's own traffic (SLE_max divided by its 75th percentile over the log's agents; empty when
the agent shows none), which is the running-SLE rule of ``stylepredict.report.annotate`` at the
end of the track.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import polars as pl

from stylepredict.engine.features import run_engine
from stylepredict.engine.styles import STYLE_ABBREVIATIONS, STYLES
from stylepredict.models.bundle import ScoringModel

SCORE_COLUMNS = ("episode_id", "agent_id", "behavior", "p_aggressive", "dominant_style", "source")
DOMINANT_QUANTILE = 0.75  # per-agent SLE_max quantile that normalises each style
TRACKS_SUFFIXES = (".parquet", ".csv")
DEFAULT_RATE_HZ = 10.0


def dominant_styles(features: pl.DataFrame) -> pl.DataFrame:
    """``episode_id, agent_id, dominant_style`` from the per-agent ``sle_max_<style>`` columns."""
    keys = features.select(pl.col("episode_id").cast(pl.String), pl.col("agent_id").cast(pl.String))
    if features.height == 0:
        return keys.with_columns(pl.lit("", pl.String).alias("dominant_style"))
    ratios = []
    for style in STYLES:
        values = features[f"sle_max_{style}"].cast(pl.Float64).fill_null(0.0).fill_nan(0.0)
        q = values.quantile(DOMINANT_QUANTILE)
        scale = float(q) if q is not None and math.isfinite(q) and q > 0 else math.inf
        ratios.append(values.to_numpy() / scale)
    r = np.column_stack(ratios)
    abbrev = np.array([STYLE_ABBREVIATIONS[s] for s in STYLES], dtype=object)
    best = abbrev[np.argmax(r, axis=1)]
    dominant = np.where(r.max(axis=1) > 0, best, "")
    return keys.with_columns(pl.Series("dominant_style", [str(d) for d in dominant]))


def score_features(
    features: pl.DataFrame,
    model: ScoringModel,
    source: str,
    polynomials: pl.DataFrame | None = None,
    tracks: pl.DataFrame | None = None,
) -> pl.DataFrame:
    """Predictions and dominant styles for a per-agent feature table (``SCORE_COLUMNS``).

    Args:
        features: the engine's per-agent features (computed with ``model.engine``).
        model: the bundle.
        source: the input's name.
        polynomials: the engine's per-frame polynomials (needed by an rnn bundle).
        tracks: the tracks (needed by a cheung bundle).

    Raises:
        ModelError: the table lacks a column the model reads, an input the model needs is not
            given, or the model cannot score new traffic (``models.serving``).
    """
    from stylepredict.models.serving import predict_agents

    preds = predict_agents(model, features, polynomials, tracks, source)
    styles = dominant_styles(features)
    return preds.join(styles, on=["episode_id", "agent_id"], how="left").select(
        *SCORE_COLUMNS[:-1], pl.lit(source).alias("source")
    )


def read_input_tracks(
    path: str | Path, rate: float = DEFAULT_RATE_HZ, topic: str | None = None
) -> pl.DataFrame:
    """The tracks of one input: a tracks Parquet/CSV, else a log ingested by ``ingest_file``.

    Raises:
        IngestError, TracksError: the input cannot be read (naming the file).
    """
    from stylepredict.errors import ConfigError

    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{p}: no such file or folder")
    if p.is_file() and p.suffix.lower() in TRACKS_SUFFIXES and _is_tracks_table(p):
        from stylepredict.tracks import read_tracks

        return read_tracks(p, rate=rate)[0]
    from stylepredict.ingest import ingest_file

    return ingest_file(p, topic=topic, rate=rate).tracks


def _is_tracks_table(path: Path) -> bool:
    """A Parquet is a tracks table; a CSV is one unless it is a dataset the ingesters know."""
    if path.suffix.lower() == ".parquet":
        return True
    from stylepredict.ingest.datasets import detect

    return detect(path) == "generic"


def score_tracks(tracks: pl.DataFrame, model: ScoringModel, source: str) -> pl.DataFrame:
    """Run the engine with the model's parameters on ``tracks`` and score every agent."""
    result = run_engine(tracks, model.engine)
    return score_features(result.features, model, source, result.polynomials, tracks)


def score_inputs(
    paths: Iterable[str | Path],
    model: ScoringModel,
    rate: float = DEFAULT_RATE_HZ,
    topic: str | None = None,
) -> pl.DataFrame:
    """Score every agent of every input (``SCORE_COLUMNS``, inputs in the given order).

    Raises:
        ConfigError, IngestError, TracksError, ModelError: an input that cannot be scored.
    """
    frames = [
        score_tracks(read_input_tracks(p, rate=rate, topic=topic), model, str(p)) for p in paths
    ]
    if not frames:
        return pl.DataFrame(schema=dict.fromkeys(SCORE_COLUMNS, pl.String)).with_columns(
            pl.col("p_aggressive").cast(pl.Float64)
        )
    return pl.concat(frames, how="vertical_relaxed")
