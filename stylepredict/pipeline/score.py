"""Scoring: a trained model's predictions for every agent of new logs or tracks.

``score_inputs(paths, bundle)`` (or ``score_batch``, which goes on past an input that cannot
be scored and lists it) reads each input (a log through ``stylepredict.ingest``, or a
tracks Parquet/CSV), runs the engine **with the model's own engine parameters**, detects the
events with the model's detector, builds the model's own feature set
(``models.feature_sets.model_table``), takes the model's feature columns in its order, and
returns one row per agent::

    episode_id, agent_id, behavior, p_aggressive, dominant_style, n_frames, duration_s,
    n_lane_change, n_sudden_lane_change, n_overtaking, n_weaving, n_overspeeding,
    events, event_detector, model, model_uri, source

``behavior`` is the most probable class and ``p_aggressive`` its probability of
``aggressive``. ``n_frames`` and ``duration_s`` say how long the agent was observed (an agent
seen for fewer frames than the model's window is judged on less than one window: filter on
them). ``model`` names the classifier and ``model_uri`` where it came from (the registered
version an alias pointed to, ``models:/stylepredict-behavior/3``, or the bundle folder), so
two score files made by different models can be told apart. ``n_<style>`` counts the agent's
detected events of each style (a sudden lane change is also counted as a lane change),
``events`` lists them in time order as structs
``{style, t, t_start, t_end, direction, score}`` (times in seconds on the input's own ``t``
axis), ``event_detector`` names the detector. Scored from a feature table without its tracks
(``score_features(..., tracks=None)``), the event columns are null.

``dominant_style`` is the style whose per-agent SLE_max is largest relative to
the log's own traffic (SLE_max divided by its 75th percentile over the log's agents; empty when
the agent shows none), which is the running-SLE rule of ``stylepredict.report.annotate`` at the
end of the track.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import polars as pl

from stylepredict.detection import EVENT_STYLES, on_input_axis
from stylepredict.engine.features import OBSERVATION_COLUMNS, run_engine
from stylepredict.engine.styles import STYLE_ABBREVIATIONS, STYLES
from stylepredict.errors import StylePredictError
from stylepredict.models.bundle import ScoringModel
from stylepredict.models.feature_sets import detected_events, model_table

if TYPE_CHECKING:
    from stylepredict.ingest import InputTracks

EVENT_COUNT_COLUMNS = tuple(f"n_{s}" for s in EVENT_STYLES)
SCORE_COLUMNS = (
    "episode_id",
    "agent_id",
    "behavior",
    "p_aggressive",
    "dominant_style",
    "n_frames",
    "duration_s",
    *EVENT_COUNT_COLUMNS,
    "events",
    "event_detector",
    "model",
    "model_uri",
    "source",
)
EVENT_FIELDS: dict[str, pl.DataType] = {
    "style": pl.String(),
    "t": pl.Float64(),
    "t_start": pl.Float64(),
    "t_end": pl.Float64(),
    "direction": pl.String(),
    "score": pl.Float64(),
}
SCORE_SCHEMA: dict[str, pl.DataType] = {
    "episode_id": pl.String(),
    "agent_id": pl.String(),
    "behavior": pl.String(),
    "p_aggressive": pl.Float64(),
    "dominant_style": pl.String(),
    "n_frames": pl.Int64(),
    "duration_s": pl.Float64(),
    **{c: pl.Int64() for c in EVENT_COUNT_COLUMNS},
    "events": pl.List(pl.Struct(EVENT_FIELDS)),
    "event_detector": pl.String(),
    "model": pl.String(),
    "model_uri": pl.String(),
    "source": pl.String(),
}
DOMINANT_QUANTILE = 0.75  # per-agent SLE_max quantile that normalises each style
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


def agent_events(keys: pl.DataFrame, events: pl.DataFrame | None, detector: str) -> pl.DataFrame:
    """Per agent of ``keys`` (in its order): event counts per style, the events, the detector.

    Args:
        keys: ``episode_id, agent_id``.
        events: the events table, or None (then every event column is null).
        detector: the detector that produced ``events``.

    Returns:
        ``episode_id, agent_id``, ``EVENT_COUNT_COLUMNS``, ``events`` and ``event_detector``.
    """
    k = keys.select(pl.col("episode_id", "agent_id").cast(pl.String))
    if events is None:
        return k.with_columns(
            *(pl.lit(None, SCORE_SCHEMA[c]).alias(c) for c in (*EVENT_COUNT_COLUMNS, "events")),
            pl.lit(None, pl.String).alias("event_detector"),
        )
    per = (
        events.sort("episode_id", "agent_id", "t", "style")
        .group_by("episode_id", "agent_id", maintain_order=True)
        .agg(
            *((pl.col("style") == s).sum().cast(pl.Int64).alias(f"n_{s}") for s in EVENT_STYLES),
            pl.struct(*EVENT_FIELDS).alias("events"),
        )
    )
    return (
        k.join(per, on=["episode_id", "agent_id"], how="left", maintain_order="left")
        .with_columns(
            *(pl.col(c).fill_null(0) for c in EVENT_COUNT_COLUMNS),
            pl.col("events").fill_null(pl.lit([], SCORE_SCHEMA["events"])),
            pl.lit(detector, pl.String).alias("event_detector"),
        )
        .cast({c: SCORE_SCHEMA[c] for c in (*EVENT_COUNT_COLUMNS, "events")})
    )


def score_features(
    features: pl.DataFrame,
    model: ScoringModel,
    source: str,
    polynomials: pl.DataFrame | None = None,
    tracks: pl.DataFrame | None = None,
    events: pl.DataFrame | None = None,
    origins: dict[str, float] | None = None,
    model_uri: str = "",
) -> pl.DataFrame:
    """Predictions, dominant styles and events for a per-agent feature table (``SCORE_SCHEMA``).

    Args:
        features: the engine's per-agent features, computed with the model's engine parameters.
        model: the scoring model.
        source: the input's name (the ``source`` column, error messages).
        polynomials: the engine's per-frame polynomials (needed by an rnn bundle).
        tracks: the tracks of ``features`` (events; needed when the model reads events, and by
            a cheung bundle).
        events: their events (default: detected on ``tracks`` with the model's detector).
        origins: per episode, where the tracks' ``t = 0`` lies on the input's clock
            (``ingest.read_input``): the listed events' times are given on that clock.
        model_uri: where the model came from (the ``model_uri`` column; empty if not given).

    Raises:
        ModelError: the table lacks a column the model reads, an input the model needs is not
            given, or the model cannot score new traffic (``models.serving``).
        ConfigError: a model that reads events, scored without tracks.
    """
    from stylepredict.models.serving import predict_agents

    if events is None and tracks is not None:
        events = detected_events(tracks, model.detector)
    table, _ = model_table(features, model.feature_set, tracks, events, model.detector)
    preds = predict_agents(model, table, polynomials, tracks, source)
    keys = preds.select("episode_id", "agent_id")
    return (
        preds.join(dominant_styles(features), on=["episode_id", "agent_id"], how="left")
        .join(observed(features), on=["episode_id", "agent_id"], how="left")
        .join(
            agent_events(
                keys,
                on_input_axis(events, origins) if events is not None and origins else events,
                model.detector,
            ),
            on=["episode_id", "agent_id"],
        )
        .with_columns(
            pl.lit(model.name, pl.String).alias("model"),
            pl.lit(model_uri, pl.String).alias("model_uri"),
            pl.lit(source, pl.String).alias("source"),
        )
        .select(pl.col(c).cast(dt) for c, dt in SCORE_SCHEMA.items())
    )


def observed(features: pl.DataFrame) -> pl.DataFrame:
    """``episode_id, agent_id, n_frames, duration_s``: how long each agent was observed (null
    where the feature table lacks the engine's observation columns)."""
    return features.select(
        pl.col("episode_id").cast(pl.String),
        pl.col("agent_id").cast(pl.String),
        *(
            pl.col(c) if c in features.columns else pl.lit(None, SCORE_SCHEMA[c]).alias(c)
            for c in OBSERVATION_COLUMNS
        ),
    )


def _read(path: str | Path, rate: float, topic: str | None) -> InputTracks:
    """One input read by ``ingest.read_input`` (a tracks table, a log or a dataset).

    Raises:
        ConfigError: no such file or folder.
        IngestError, TracksError: the input cannot be read (naming the file).
    """
    from stylepredict.errors import ConfigError
    from stylepredict.ingest import read_input

    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{p}: no such file or folder")
    return read_input(p, topic=topic, rate=rate)


def score_tracks(
    tracks: pl.DataFrame,
    model: ScoringModel,
    source: str,
    origins: dict[str, float] | None = None,
    model_uri: str = "",
) -> pl.DataFrame:
    """Run the engine with the model's parameters on ``tracks`` and score every agent (event
    times on the input's clock where ``origins`` are given: ``score_features``)."""
    result = run_engine(tracks, model.engine)
    return score_features(
        result.features,
        model,
        source,
        result.polynomials,
        tracks,
        origins=origins,
        model_uri=model_uri,
    )


@dataclass
class ScoredBatch:
    """The scores of the inputs that could be scored, why the others could not, and what the
    readers assumed (``InputTracks.warnings``)."""

    scores: pl.DataFrame
    failures: list[tuple[str, StylePredictError]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def score_batch(
    paths: Iterable[str | Path],
    model: ScoringModel,
    rate: float = DEFAULT_RATE_HZ,
    topic: str | None = None,
    model_uri: str = "",
    progress: Callable[[str], None] | None = None,
    stop_at_first: bool = False,
) -> ScoredBatch:
    """Score every agent of every input that can be scored (``SCORE_COLUMNS``, inputs in the
    given order); an input that cannot be read or scored is listed in ``failures`` with its
    error and the others are still scored.

    Args:
        paths: logs, dataset files or tracks tables.
        model: the scoring model.
        rate: the grid rate for logs and CSV [Hz].
        topic: the topic to read the tracks from.
        model_uri: where the model came from (the ``model_uri`` column).
        progress: called with each input's path once it is done (scored or failed).
        stop_at_first: raise the first input's error instead of listing it.

    Raises:
        ConfigError, IngestError, TracksError, ModelError: with ``stop_at_first``, the first
            input that cannot be scored.
    """
    frames = []
    failures: list[tuple[str, StylePredictError]] = []
    warnings: list[str] = []
    for p in paths:
        try:
            read = _read(p, rate=rate, topic=topic)
            warnings += read.warnings
            frames.append(
                score_tracks(read.tracks, model, str(p), origins=read.origins, model_uri=model_uri)
            )
        except StylePredictError as exc:
            if stop_at_first:
                raise
            failures.append((str(p), exc))
        if progress is not None:
            progress(str(p))
    scores = (
        pl.concat(frames, how="vertical_relaxed") if frames else pl.DataFrame(schema=SCORE_SCHEMA)
    )
    return ScoredBatch(scores, failures, warnings)


def score_inputs(
    paths: Iterable[str | Path],
    model: ScoringModel,
    rate: float = DEFAULT_RATE_HZ,
    topic: str | None = None,
    model_uri: str = "",
) -> pl.DataFrame:
    """Score every agent of every input (``SCORE_COLUMNS``, inputs in the given order).

    Raises:
        ConfigError, IngestError, TracksError, ModelError: an input that cannot be scored (the
            first one; ``score_batch`` scores the others and lists every failure).
    """
    return score_batch(paths, model, rate, topic, model_uri, stop_at_first=True).scores
