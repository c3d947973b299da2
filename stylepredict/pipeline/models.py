"""The models a run ships: final fits on every labelled agent, and the rule that picks the champion.

The pipeline and ``evaluate`` fit every compared model of ``LOGGED_MODELS`` once more on every
labelled agent (default hyper-parameters) and save each as a scoring bundle with its input
kind, its columns, the engine parameters and an input example (``example.parquet``: the first
training agents' inputs); ``stylepredict.pipeline.record.log_comparison`` logs them all as
MLflow models.

**Champion rule.** Among the StylePredict models (``CHAMPION_CANDIDATES``: lr, svm, mlp on
the engine's per-agent features, rnn on its per-frame sequences), the one with the best
weighted (balanced) accuracy in the grouped cross-validation of the comparison (in
``evaluate`` with ``--test-tracks``, on the held-out set); a tie (within ``TIE_TOLERANCE``)
goes to the simpler model, in the order lr < svm < mlp < rnn. The baselines (cheung, dane) are
logged but never champion. A champion that does not beat the majority-class reference is still
registered (scores need a model) but is tagged ``beats_majority=false`` so nobody mistakes it
for a useful one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stylepredict.detection.names import DEFAULT_DETECTOR
from stylepredict.engine.features import EngineParams

TIE_TOLERANCE = 1e-9  # weighted accuracies closer than this are a tie
KEY_COLUMNS = ("episode_id", "agent_id")
#: The models the pipeline and ``evaluate`` log as MLflow models (when compared).
LOGGED_MODELS: tuple[str, ...] = ("lr", "svm", "mlp", "rnn", "cheung", "dane")
#: Champion candidates, simplest first (the order breaks ties).
CHAMPION_CANDIDATES: tuple[str, ...] = ("lr", "svm", "mlp", "rnn")


def model_columns(features: pl.DataFrame) -> list[str]:
    """The numeric feature columns the classifiers read, in table order."""
    return [c for c, dt in features.schema.items() if c not in KEY_COLUMNS and dt.is_numeric()]


def fit_final_models(
    features: pl.DataFrame,
    labels: pl.DataFrame,
    out_dir: str | Path,
    params: EngineParams,
    seed: int = 0,
    names: tuple[str, ...] = LOGGED_MODELS,
    sequences: tuple[pl.DataFrame, list[np.ndarray]] | None = None,
    edges_df: pl.DataFrame | None = None,
    tracks: pl.DataFrame | None = None,
    model_params: dict[str, dict[str, Any]] | None = None,
    device: str = "cpu",
    feature_set: str = "paper",
    events: pl.DataFrame | None = None,
    detector: str = DEFAULT_DETECTOR,
) -> dict[str, str]:
    """Fit ``names`` on every labelled agent and save each as a scoring bundle (no pickle).

    Args:
        features: per-agent features (the comparison's input).
        labels: validated labels.
        out_dir: parent folder; each model goes to ``out_dir/<name>``.
        params: the engine parameters that produced ``features`` (stored in the bundle).
        seed: the models' seed.
        names: which models (``rnn`` needs ``sequences``; ``cheung`` needs ``tracks``;
            ``dane`` needs ``tracks`` and ``edges_df``).
        sequences: ``engine.features.sequences_from_result`` output.
        edges_df: ``engine.graph.accumulated_edges`` output.
        tracks: the tracks table (also the event feature sets' input).
        model_params: per model, fixed hyper-parameters passed to ``make_model``.
        device: torch device of mlp and rnn.
        feature_set: the feature set the per-agent-feature models read
            (``models.feature_sets``; stored in their bundles so scoring recomputes it).
        events: the detected events of ``tracks`` (default: detected with ``detector``).
        detector: the event detector (stored in the bundles).

    Returns:
        model name → bundle folder, for every model of ``names`` whose input could be built.
    """
    from stylepredict.models import make_model
    from stylepredict.models.bundle import save_scoring_model
    from stylepredict.models.inputs import build_inputs
    from stylepredict.models.labels import join_labels
    from stylepredict.models.registry import MODEL_INPUTS
    from stylepredict.models.serving import EXAMPLE_FILE, example_table, input_columns

    inputs = build_inputs(
        features,
        sequences=sequences,
        edges_df=edges_df,
        tracks=tracks,
        feature_columns=model_columns(features),
        random_state=seed,
        feature_set=feature_set,
        events=events,
        detector=detector,
    )
    joined = join_labels(inputs.keys, labels)
    rows = joined["_pos"].to_numpy()
    y = joined["behavior"].to_numpy().astype(str)
    out: dict[str, str] = {}
    for name in names:
        kind = MODEL_INPUTS[name]
        X_all = inputs.get(kind)
        if X_all is None:
            continue
        columns = input_columns(kind, inputs)
        X = [X_all[i] for i in rows] if kind == "sequences" else X_all[rows]
        model = make_model(
            name, random_state=seed, device=device, **(model_params or {}).get(name, {})
        )
        model.fit(X, y)
        folder = save_scoring_model(
            model,
            Path(out_dir) / name,
            name,
            columns,
            params,
            feature_set if kind == "features" else "paper",
            detector,
            input_kind=kind,
        )
        example_table(kind, inputs, columns, rows).write_parquet(folder / EXAMPLE_FILE)
        out[name] = str(folder)
    return out


def choose_champion(table: pl.DataFrame, candidates: tuple[str, ...] = CHAMPION_CANDIDATES) -> Any:
    """The champion by the rule in the module docstring.

    Args:
        table: the comparison table (``model``, ``weighted_accuracy`` per row).
        candidates: eligible models, simplest first.

    Returns:
        ``{"model", "weighted_accuracy", "majority", "beats_majority", "rule"}``, or None when no
        candidate has a score.
    """
    scores = {
        str(r["model"]): r["weighted_accuracy"]
        for r in table.iter_rows(named=True)
        if r.get("weighted_accuracy") is not None
    }
    best: tuple[str, float] | None = None
    for name in candidates:
        if name not in scores:
            continue
        value = float(scores[name])
        if best is None or value > best[1] + TIE_TOLERANCE:
            best = (name, value)
    if best is None:
        return None
    majority = scores.get("majority")
    return {
        "model": best[0],
        "weighted_accuracy": best[1],
        "majority": majority,
        "beats_majority": majority is None or best[1] > float(majority) + TIE_TOLERANCE,
        "rule": "best grouped-CV weighted accuracy among "
        + ", ".join(candidates)
        + "; ties to the simpler",
    }
