"""Every classifier input, built once per agent set and row-aligned with its keys.

Engine output becomes classifier inputs in two steps, each written once here (the CLI, the
report, the pipeline and the comparison all call them): ``classifier_sources`` gathers what the
rows read from one engine run (per-agent features, per-frame sequences, graph edges, tracks),
and ``build_inputs`` turns those into the matrices the rows of Table IV read
(``ModelInputs.get``):

- ``features``: the columns of the chosen feature set (``models.feature_sets``: the engine's
  SLE/SIE and centrality features, the detected events' rates and intensities, or both),
  **without** the observation-length columns (``features.OBSERVATION_LENGTH_COLUMNS``; they
  are dropped and listed in ``dropped``);
- ``events``, ``paper_events``: the event feature set and the paper + events set (for the
  reference rows, whatever set ``features`` holds);
- ``sequences``: per-frame arrays for the RNN;
- ``cheung``: the Cheung trajectory features, observation-length columns dropped likewise;
- ``dane``: the spectral embedding of the traffic graph with the Cheung features as node
  attributes; ``dane_graph``: the same embedding of the graph alone (attribute weight 0);
- ``kinematics``: per-agent speed and acceleration summaries (``features.kinematic_summary``);
  ``centrality_kinematics``: ``features`` and ``kinematics`` side by side;
- ``observation``: track length in frames and seconds (the "observation length only" row);
- ``speed``: mean and maximum speed (the "speed only" row).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import polars as pl

from stylepredict.errors import ConfigError
from stylepredict.models.base import ModelError

INPUT_KINDS = (
    "features",
    "events",
    "paper_events",
    "sequences",
    "cheung",
    "dane",
    "dane_graph",
    "kinematics",
    "centrality_kinematics",
    "observation",
    "speed",
)


@dataclass
class ModelInputs:
    """Every input a row may read, row-aligned with ``keys`` (see the module docstring).

    Attributes:
        keys: (episode_id, agent_id) per agent.
        features: the feature set's matrix (n × F).
        feature_names: the F column names of ``features``.
        feature_set: the feature set ``features`` holds (``models.feature_sets``).
        dropped: observation-length columns left out of ``features`` and ``cheung``.
        matrices: the other inputs by kind (absent kinds are missing).
        sequences: per-agent (T_i, C) arrays, or None.
        missing_reason: why an input kind could not be built (e.g. too few agents for DANE).
    """

    keys: pl.DataFrame
    features: np.ndarray
    feature_names: list[str] = field(default_factory=list)
    feature_set: str = "paper"
    dropped: list[str] = field(default_factory=list)
    matrices: dict[str, np.ndarray] = field(default_factory=dict)
    sequences: list[np.ndarray] | None = None
    missing_reason: dict[str, str] = field(default_factory=dict)

    @property
    def cheung(self) -> np.ndarray | None:
        """The Cheung trajectory features, or None."""
        return self.matrices.get("cheung")

    @property
    def dane(self) -> np.ndarray | None:
        """The attributed spectral embedding, or None."""
        return self.matrices.get("dane")

    def get(self, kind: str) -> Any:
        """The input of one kind (``INPUT_KINDS``), or None when it was not built."""
        if kind == "features":
            return self.features
        if kind == "sequences":
            return self.sequences
        return self.matrices.get(kind)

    def take(self, rows: np.ndarray) -> ModelInputs:
        """The inputs of the given rows."""
        return ModelInputs(
            keys=self.keys[rows],
            features=self.features[rows],
            feature_names=list(self.feature_names),
            feature_set=self.feature_set,
            dropped=list(self.dropped),
            matrices={k: v[rows] for k, v in self.matrices.items()},
            sequences=[self.sequences[i] for i in rows] if self.sequences is not None else None,
            missing_reason=dict(self.missing_reason),
        )


def aligned(keys: pl.DataFrame, other_keys: pl.DataFrame, what: str) -> np.ndarray:
    """Row index into ``other_keys`` for every row of ``keys``.

    Raises:
        ModelError: an agent of ``keys`` is not in ``other_keys``.
    """
    k = keys.select(pl.col("episode_id").cast(pl.String), pl.col("agent_id").cast(pl.String))
    o = other_keys.select(
        pl.col("episode_id").cast(pl.String), pl.col("agent_id").cast(pl.String)
    ).with_row_index("_other")
    j = k.join(o, on=["episode_id", "agent_id"], how="left", maintain_order="left")
    if j["_other"].null_count():
        first = j.filter(pl.col("_other").is_null()).row(0)
        raise ModelError(f"{what} lack agent {first[1]!r} of episode {first[0]!r}")
    return j["_other"].to_numpy()


def _observation(tracks: pl.DataFrame) -> pl.DataFrame:
    return tracks.group_by(["episode_id", "agent_id"]).agg(
        pl.len().cast(pl.Float64).alias("n_frames"),
        (pl.col("t").max() - pl.col("t").min()).cast(pl.Float64).alias("duration_s"),
    )


def classifier_sources(
    features_df: pl.DataFrame,
    polynomials: pl.DataFrame | None,
    tracks: pl.DataFrame | None,
    radius: float,
    edges: bool = True,
) -> dict[str, Any]:
    """The engine output every classifier row reads, as ``compare_models`` takes it.

    Args:
        features_df: the engine's per-agent features (``EngineResult.features``).
        polynomials: the engine's per-frame polynomial table (for the RNN's sequences), or None.
        tracks: the tracks the engine ran on (Cheung, kinematic and reference rows), or None.
        radius: the engine's graph radius [m] (the graph the spectral embeddings read).
        edges: build the accumulated graph edges (needs ``tracks``; only the spectral
            embeddings read them).

    Returns:
        ``features_df``, ``sequences`` (``(keys, arrays)`` in ``features_df`` order, or None),
        ``edges_df`` (or None) and ``tracks``: the keyword arguments of ``compare_models`` and
        the keys of its ``test`` set.
    """
    from stylepredict.engine.features import sequences_from_polynomials
    from stylepredict.engine.graph import accumulated_edges

    return {
        "features_df": features_df,
        "sequences": (
            sequences_from_polynomials(polynomials, features_df.select("episode_id", "agent_id"))
            if polynomials is not None
            else None
        ),
        "edges_df": accumulated_edges(tracks, radius) if edges and tracks is not None else None,
        "tracks": tracks,
    }


def build_inputs(
    features_df: pl.DataFrame,
    sequences: tuple[pl.DataFrame, list[np.ndarray]] | None = None,
    edges_df: pl.DataFrame | None = None,
    tracks: pl.DataFrame | None = None,
    feature_columns: Sequence[str] | None = None,
    dane_components: int = 16,
    random_state: int = 0,
    feature_set: str = "paper",
    events: pl.DataFrame | None = None,
    detector: str | None = None,
) -> ModelInputs:
    """Assemble every row's input for the agents of ``features_df``.

    Args:
        features_df: one row per (episode_id, agent_id) with float feature columns.
        sequences: ``(keys, arrays)`` from ``features.agent_sequences`` (for the RNN).
        edges_df: ``graph.accumulated_edges`` (for the spectral embeddings; needs ``tracks``).
        tracks: the tracks table (Cheung, kinematic, observation and speed inputs).
        feature_columns: which engine columns of ``features_df`` the paper set uses (default:
            every numeric one); observation-length columns are dropped either way.
        dane_components: embedding dimension.
        random_state: seed of the eigensolver.
        feature_set: what ``features`` holds (``models.choices.FEATURE_SETS``).
        events: the detected events of ``tracks`` (default: detected with ``detector`` when
            the event inputs are built).
        detector: the detector of the event features (default:
            ``stylepredict.detection.DEFAULT_DETECTOR``). The ``events`` and ``paper_events``
            inputs are built when ``tracks`` is given or the feature set reads events.

    Returns:
        The inputs, aligned with ``features_df``'s rows.

    Raises:
        ModelError: misaligned inputs, or no feature column left.
        ConfigError: an unknown feature set or detector, or event features without tracks.
    """
    from stylepredict.detection import DEFAULT_DETECTOR
    from stylepredict.engine.features import (
        OBSERVATION_COLUMNS,
        SPEED_COLUMNS,
        kinematic_summary,
        model_feature_columns,
    )
    from stylepredict.models.cheung import CHEUNG_FEATURES, trajectory_features
    from stylepredict.models.choices import EVENTS, PAPER, PAPER_EVENTS, uses_events
    from stylepredict.models.dane import dane_embedding
    from stylepredict.models.feature_sets import detected_events, feature_matrix

    detector = detector or DEFAULT_DETECTOR
    keys = features_df.select(
        pl.col("episode_id").cast(pl.String), pl.col("agent_id").cast(pl.String)
    )
    if events is None and (tracks is not None or uses_events(feature_set)):
        if tracks is None:
            raise ConfigError(f"feature set {feature_set!r} needs the tracks (event detection)")
        events = detected_events(tracks, detector)
    X, cols, dropped = feature_matrix(
        features_df, feature_set, tracks, events, detector, feature_columns
    )
    inputs = ModelInputs(keys=keys, features=X, feature_names=cols, feature_set=feature_set)
    if events is not None:
        for kind, name in ((EVENTS, EVENTS), ("paper_events", PAPER_EVENTS)):
            inputs.matrices[kind] = feature_matrix(
                features_df, name, tracks, events, detector, feature_columns
            )[0]
    X_paper = (
        X
        if feature_set == PAPER
        else feature_matrix(features_df, PAPER, None, None, detector, feature_columns)[0]
    )
    if sequences is not None:
        seq_keys, arrays = sequences
        idx = aligned(keys, seq_keys, "sequences")
        inputs.sequences = [np.asarray(arrays[i], dtype=np.float64) for i in idx]
    if tracks is None:
        inputs.dropped = dropped
        return inputs
    traj = trajectory_features(tracks)
    cheung_cols, cheung_dropped = model_feature_columns(list(CHEUNG_FEATURES))
    idx = aligned(keys, traj.select("episode_id", "agent_id"), "trajectory features")
    inputs.matrices["cheung"] = traj.select(cheung_cols).to_numpy().astype(np.float64)[idx]
    inputs.dropped = dropped + [f"cheung:{c}" for c in cheung_dropped]
    kin = kinematic_summary(tracks.with_columns(pl.col("episode_id", "agent_id").cast(pl.String)))
    kin_idx = aligned(keys, kin.select("episode_id", "agent_id"), "kinematic summaries")
    kin = kin[kin_idx]
    inputs.matrices["kinematics"] = kin.drop("episode_id", "agent_id").to_numpy()
    # the paper's features beside kinematics, whatever set ``features`` holds
    inputs.matrices["centrality_kinematics"] = np.hstack([X_paper, inputs.matrices["kinematics"]])
    inputs.matrices["speed"] = kin.select(SPEED_COLUMNS).to_numpy()
    obs = _observation(tracks.with_columns(pl.col("episode_id", "agent_id").cast(pl.String)))
    obs_idx = aligned(keys, obs.select("episode_id", "agent_id"), "observation lengths")
    inputs.matrices["observation"] = obs.select(OBSERVATION_COLUMNS).to_numpy()[obs_idx]
    if edges_df is not None:
        for kind, weight in (("dane", 1.0), ("dane_graph", 0.0)):
            try:
                inputs.matrices[kind] = dane_embedding(
                    keys,
                    edges_df,
                    inputs.matrices["cheung"],
                    n_components=dane_components,
                    attribute_weight=weight,
                    random_state=random_state,
                )
            except ModelError as exc:  # e.g. fewer agents than embedding dimensions
                inputs.missing_reason[kind] = str(exc)
    return inputs
