"""Serving a scoring bundle: the input its model reads, recomputed from new traffic.

A bundle (``stylepredict.models.bundle``) names what its columns are (``input``); here each
kind is rebuilt from what scoring has at hand — the engine's per-agent features and per-frame
polynomials (computed with the bundle's engine parameters) and the tracks — exactly as the
comparison built it for training (``stylepredict.models.inputs.build_inputs``):

- ``features`` (lr, svm, mlp): the per-agent feature columns;
- ``sequences`` (rnn): each agent's per-frame channels (``engine.features.SEQUENCE_COLUMNS``)
  from the polynomials (``sequences_from_polynomials``);
- ``cheung``: the trajectory features of the tracks (``models.cheung.trajectory_features``).

**Decision:** a ``dane`` bundle cannot score new traffic. Its logistic regression reads the
coordinates of a spectral embedding, which are eigenvectors of the one graph it was fitted on
(the training agents): new agents have no coordinates in that embedding, and an embedding
recomputed on new traffic has different axes (another graph, other eigenvectors). Scoring with
one is refused with a one-line error; the logged model still predicts from embedding rows.

As an MLflow model (``stylepredict.tracking.behavior_pyfunc``) a ``sequences`` model reads a
long table, one row per frame (``SEQUENCE_KEYS`` and the channels, ``step`` giving the order),
and returns one row per agent; the others read one row per agent.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import polars as pl

from stylepredict.models.base import ModelError
from stylepredict.models.bundle import ScoringModel
from stylepredict.models.inputs import ModelInputs, aligned

EXAMPLE_FILE = "example.parquet"  # a bundle's input example (a few agents' inputs)
EXAMPLE_AGENTS = 5  # agents in a flat input example
EXAMPLE_SEQUENCE_AGENTS = 2  # agents in a sequences input example (every frame of each)
KEYS = ("episode_id", "agent_id")
STEP = "step"  # frame position within an agent's sequence (0 = first)
SEQUENCE_KEYS = (*KEYS, STEP)
#: Inputs a bundle can be scored from on new traffic.
SERVED_INPUTS = ("features", "sequences", "cheung")
DANE_COLUMN = "dane_{}"  # embedding column names of a dane bundle


def _keys(features: pl.DataFrame) -> pl.DataFrame:
    return features.select(pl.col(k).cast(pl.String) for k in KEYS)


def sequence_table(
    keys: pl.DataFrame, arrays: Sequence[np.ndarray], columns: Sequence[str]
) -> pl.DataFrame:
    """Per-agent sequences as one long table: ``episode_id, agent_id, step`` and the channels.

    Args:
        keys: (episode_id, agent_id) per sequence.
        arrays: one (T_i × C) array per agent.
        columns: the C channel names.
    """
    if not arrays:
        schema = {"episode_id": pl.String, "agent_id": pl.String, STEP: pl.Int64}
        return pl.DataFrame(schema={**schema, **dict.fromkeys(columns, pl.Float64)})
    lengths = [int(np.asarray(a).shape[0]) for a in arrays]
    values = np.concatenate([np.asarray(a, dtype=np.float64) for a in arrays])
    k = _keys(keys)
    return pl.DataFrame(
        {
            "episode_id": np.repeat(k["episode_id"].to_numpy(), lengths),
            "agent_id": np.repeat(k["agent_id"].to_numpy(), lengths),
            STEP: np.concatenate([np.arange(n, dtype=np.int64) for n in lengths]),
            **{c: values[:, i] for i, c in enumerate(columns)},
        }
    )


def sequences_from_table(
    table: pl.DataFrame, columns: Sequence[str], source: str = "input"
) -> tuple[pl.DataFrame, list[np.ndarray]]:
    """The inverse of ``sequence_table``: keys (first-appearance order) and per-agent arrays,
    rows of each agent ordered by ``step`` when given (else as they come).

    Raises:
        ModelError: a key or channel column is missing.
    """
    missing = [c for c in (*KEYS, *columns) if c not in table.columns]
    if missing:
        raise ModelError(f"{source}: the sequence table lacks column(s) {missing[:3]}")
    df = table.with_columns(pl.col(k).cast(pl.String) for k in KEYS)
    keys = df.select(KEYS).unique(maintain_order=True)
    if STEP in df.columns:  # a stable sort: each agent's rows end up in step order
        df = df.sort(STEP, maintain_order=True)
    parts = df.partition_by(list(KEYS), as_dict=True, maintain_order=True)
    cols = list(columns)
    arrays = [
        parts[(ep, ag)].select(pl.col(cols).cast(pl.Float64)).to_numpy()
        for ep, ag in keys.iter_rows()
    ]
    return keys, arrays


def model_input(
    model: ScoringModel,
    features: pl.DataFrame,
    polynomials: pl.DataFrame | None = None,
    tracks: pl.DataFrame | None = None,
    source: str = "features",
) -> object:
    """What ``model.predict_proba`` reads for the agents of ``features``, in their order.

    Args:
        model: the bundle.
        features: per-agent engine features (the agents to score), computed with
            ``model.engine``.
        polynomials: the engine's per-frame polynomials (``sequences`` bundles).
        tracks: the tracks the features came from (``cheung`` bundles).
        source: the input's name, for messages.

    Returns:
        An (n × F) matrix, or a list of n (T_i × C) arrays for a ``sequences`` bundle.

    Raises:
        ModelError: a ``dane`` bundle (see the module docstring), or an input the bundle needs
            that is not given.
    """
    kind = model.input
    if kind == "features":
        return model.matrix(features, source)
    if kind == "sequences":
        from stylepredict.engine.features import SEQUENCE_COLUMNS, sequences_from_polynomials

        if polynomials is None:
            raise ModelError(
                f"{source}: model {model.name!r} reads per-frame sequences; the engine's "
                "polynomials are needed to score it"
            )
        if list(model.columns) != list(SEQUENCE_COLUMNS):
            raise ModelError(
                f"{source}: model {model.name!r} reads channels {model.columns[:3]}…, the engine "
                f"gives {list(SEQUENCE_COLUMNS)[:3]}…"
            )
        return sequences_from_polynomials(polynomials, _keys(features))[1]
    if kind == "cheung":
        from stylepredict.models.cheung import trajectory_features

        if tracks is None:
            raise ModelError(
                f"{source}: model {model.name!r} reads trajectory features; the tracks are "
                "needed to score it"
            )
        traj = trajectory_features(tracks)
        idx = aligned(_keys(features), traj.select(KEYS), f"{source}: trajectory features")
        return model.matrix(traj[idx], source)
    check_servable(model, source)
    raise ModelError(f"{source}: model {model.name!r}: unknown input {kind!r}")


def check_servable(model: ScoringModel, source: str = "model") -> None:
    """Refuse, in one line, a bundle that cannot score new traffic (a ``dane`` bundle).

    Raises:
        ModelError: the bundle's input is not in ``SERVED_INPUTS``.
    """
    if model.input not in SERVED_INPUTS:
        raise ModelError(
            f"{source}: model {model.name!r} reads a spectral embedding of the graph it was "
            "trained on (transductive: new agents have no coordinates in it) and cannot score "
            "new traffic; use an lr, svm, mlp, rnn or cheung model"
        )


def predict_agents(
    model: ScoringModel,
    features: pl.DataFrame,
    polynomials: pl.DataFrame | None = None,
    tracks: pl.DataFrame | None = None,
    source: str = "features",
) -> pl.DataFrame:
    """Per-agent predictions ``episode_id, agent_id, behavior, p_aggressive`` of any servable
    bundle (arguments as ``model_input``).

    Raises:
        ModelError: as ``model_input``.
    """
    check_servable(model, source)
    if model.input == "features" or features.height == 0:
        return model.predict_table(features, source)
    X = model_input(model, features, polynomials, tracks, source)
    return model.table_from_proba(_keys(features), model.predict_proba(X))


def input_columns(input_kind: str, inputs: ModelInputs) -> list[str]:
    """The column names of one input kind of ``inputs`` (what a bundle of that kind reads).

    Raises:
        ModelError: the inputs lack that kind.
    """
    if input_kind == "features":
        return list(inputs.feature_names)
    if input_kind == "sequences":
        from stylepredict.engine.features import SEQUENCE_COLUMNS

        return list(SEQUENCE_COLUMNS)
    if input_kind == "cheung":
        from stylepredict.engine.features import model_feature_columns
        from stylepredict.models.cheung import CHEUNG_FEATURES

        return model_feature_columns(list(CHEUNG_FEATURES))[0]
    matrix = inputs.get(input_kind)
    if matrix is None:
        raise ModelError(f"no {input_kind!r} input")
    return [DANE_COLUMN.format(i) for i in range(np.asarray(matrix).shape[1])]


def example_table(
    input_kind: str, inputs: ModelInputs, columns: Sequence[str], rows: np.ndarray | None = None
) -> pl.DataFrame:
    """A few agents' inputs of one kind as the table the MLflow model reads (its input example).

    Args:
        input_kind: the bundle's ``input``.
        inputs: the training inputs (``build_inputs``).
        columns: the bundle's columns.
        rows: the agents to take the first ``EXAMPLE_AGENTS`` (``EXAMPLE_SEQUENCE_AGENTS`` for
            sequences) from (default: every agent).

    Raises:
        ModelError: the inputs lack that kind.
    """
    n = EXAMPLE_SEQUENCE_AGENTS if input_kind == "sequences" else EXAMPLE_AGENTS
    idx = (np.arange(inputs.keys.height) if rows is None else np.asarray(rows))[:n]
    keys = inputs.keys[idx]
    if input_kind == "sequences":
        if inputs.sequences is None:
            raise ModelError("no sequences to take an input example from")
        return sequence_table(keys, [inputs.sequences[i] for i in idx], columns)
    matrix = inputs.get(input_kind)
    if matrix is None:
        raise ModelError(f"no {input_kind!r} input to take an input example from")
    names = inputs.feature_names if input_kind == "features" else list(columns)
    frame = pl.DataFrame(np.asarray(matrix)[idx], schema=list(names), orient="row")
    return keys.hstack(frame.select(list(columns)))
