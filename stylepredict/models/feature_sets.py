"""Feature sets: which per-agent columns the summary-feature classifiers (lr, svm, mlp) read.

- ``paper``: the engine's SLE/SIE and centrality features (``engine.features``), the paper's
  inputs;
- ``events``: features of the detected events (``stylepredict.detect``,
  ``detection.features.event_features``): per style the rate per minute of observed time and
  the mean and maximum score. Counts are left out: they grow with how long an agent is
  observed (the same confound the observation-length columns carry);
- ``paper+events``: both, the engine's columns first.

``model_table`` is the one place a feature set's table is built: training
(``models.inputs.build_inputs``, ``pipeline.models.fit_final_models``) and scoring
(``pipeline.score``) call it, so a trained model reads exactly the columns it was fitted on.
Event columns are prefixed ``event_`` (the engine has columns such as ``weaving_per_min`` of
its own).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import polars as pl

from stylepredict.detection import DEFAULT_DETECTOR, EVENT_STYLES, detect
from stylepredict.detection.features import event_features
from stylepredict.errors import ConfigError
from stylepredict.models.choices import (
    DEFAULT_FEATURE_SET,
    EVENTS,
    PAPER,
    check_detector,
    check_feature_set,
)

#: Event feature kinds the classifiers read: a rate and two intensities (no counts).
EVENT_FEATURE_KINDS: tuple[str, ...] = ("per_min", "score_mean", "score_max")
EVENT_PREFIX = "event_"
KEYS = ("episode_id", "agent_id")


def event_model_columns(styles: Sequence[str] = EVENT_STYLES) -> list[str]:
    """The event columns of a model table, in order (``event_<style>_<kind>``)."""
    return [f"{EVENT_PREFIX}{s}_{k}" for s in styles for k in EVENT_FEATURE_KINDS]


def detected_events(tracks: pl.DataFrame, detector: str = DEFAULT_DETECTOR) -> pl.DataFrame:
    """The events table of ``tracks`` by ``detector`` (with its default parameters).

    Raises:
        ConfigError: an unknown detector.
        TracksError: a table that breaks the tracks schema.
    """
    return detect(tracks, detector=check_detector(detector))


def event_table(
    keys: pl.DataFrame,
    tracks: pl.DataFrame | None,
    events: pl.DataFrame | None = None,
    detector: str = DEFAULT_DETECTOR,
) -> pl.DataFrame:
    """The event columns (``event_model_columns``) of every agent of ``keys``, in its order.

    Args:
        keys: ``episode_id, agent_id`` per agent.
        tracks: the agents' tracks (observed time; detection when ``events`` is None).
        events: the events table, or None to detect it with ``detector``.
        detector: the detector used when ``events`` is None.

    Returns:
        ``episode_id, agent_id`` (strings) and the event columns; an agent without events has
        zeros.

    Raises:
        ConfigError: no tracks (the rates need the observed time), or an unknown detector.
    """
    if tracks is None:
        raise ConfigError("event features need the tracks (observed time, detection)")
    tracks = tracks.with_columns(pl.col(*KEYS).cast(pl.String))
    if events is None:
        events = detected_events(tracks, detector)
    feats = event_features(events, tracks)
    renamed = feats.select(
        *KEYS,
        *(
            pl.col(f"{s}_{k}").cast(pl.Float64).alias(f"{EVENT_PREFIX}{s}_{k}")
            for s in EVENT_STYLES
            for k in EVENT_FEATURE_KINDS
        ),
    )
    k = keys.select(pl.col(*KEYS).cast(pl.String))
    return k.join(renamed, on=list(KEYS), how="left", maintain_order="left").with_columns(
        pl.col(event_model_columns()).fill_null(0.0)
    )


def paper_columns(features: pl.DataFrame) -> list[str]:
    """The engine's numeric feature columns of a table, in table order (no event columns)."""
    return [
        c
        for c, dt in features.schema.items()
        if c not in KEYS and dt.is_numeric() and not c.startswith(EVENT_PREFIX)
    ]


def model_table(
    features: pl.DataFrame,
    feature_set: str = DEFAULT_FEATURE_SET,
    tracks: pl.DataFrame | None = None,
    events: pl.DataFrame | None = None,
    detector: str = DEFAULT_DETECTOR,
) -> tuple[pl.DataFrame, list[str]]:
    """The per-agent table of a feature set, and the columns its models read, in order.

    Args:
        features: the engine's per-agent features (``EngineResult.features``).
        feature_set: one of ``models.choices.FEATURE_SETS``.
        tracks: the tracks (needed by the event feature sets).
        events: the events table (default: detected on ``tracks`` with ``detector``).
        detector: the detector of the event features.

    Returns:
        ``features`` with the event columns joined on (event feature sets; zeros for agents
        without events) or unchanged (``paper``), and the model's columns: the engine's
        numeric columns, the event columns, or both. Observation-length columns are still in
        the list; ``engine.features.model_feature_columns`` drops them.

    Raises:
        ConfigError: an unknown feature set or detector, or event features without tracks.
    """
    check_feature_set(feature_set)
    paper = paper_columns(features)
    if feature_set == PAPER:
        return features, paper
    base = features.drop([c for c in features.columns if c.startswith(EVENT_PREFIX)])
    ev = event_table(base.select(*KEYS), tracks, events, detector)
    table = pl.concat([base, ev.drop(*KEYS)], how="horizontal")
    columns = event_model_columns() if feature_set == EVENTS else paper + event_model_columns()
    return table, columns


def feature_matrix(
    features: pl.DataFrame,
    feature_set: str = DEFAULT_FEATURE_SET,
    tracks: pl.DataFrame | None = None,
    events: pl.DataFrame | None = None,
    detector: str = DEFAULT_DETECTOR,
    paper_only: Sequence[str] | None = None,
) -> tuple[np.ndarray, list[str], list[str]]:
    """A feature set's matrix, row-aligned with ``features``: what the models are fitted on.

    Args:
        features: the engine's per-agent features.
        feature_set: one of ``models.choices.FEATURE_SETS``.
        tracks: the tracks (event feature sets).
        events: the events table (default: detected on ``tracks``).
        detector: the detector of the event features.
        paper_only: the engine columns to use (default: every numeric one).

    Returns:
        ``(X, columns, dropped)``: the float64 matrix (nulls and NaN as 0), its columns and the
        observation-length columns left out.

    Raises:
        ModelError: no feature column left.
        ConfigError: see ``model_table``.
    """
    from stylepredict.engine.features import model_feature_columns
    from stylepredict.models.base import ModelError

    table, columns = model_table(features, feature_set, tracks, events, detector)
    if paper_only is not None:
        chosen = set(paper_only)
        columns = [c for c in columns if c in chosen or c.startswith(EVENT_PREFIX)]
    columns, dropped = model_feature_columns(columns)
    if not columns:
        raise ModelError("the feature table has no numeric feature column")
    X = table.select(pl.col(columns).cast(pl.Float64).fill_null(0.0).fill_nan(0.0)).to_numpy()
    return X.astype(np.float64), columns, dropped
