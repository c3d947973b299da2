"""The models a run ships: final fits on every labelled agent, and the rule that picks the champion.

**Champion rule.** Among the models that read the engine's per-agent features (``lr``, ``svm``,
``mlp``: what ``stylepredict score`` can feed), the one with the best weighted (balanced)
accuracy in the grouped cross-validation of the comparison; a tie (within ``TIE_TOLERANCE``)
goes to the simpler model, in the order lr < svm < mlp. A champion that does not beat the
majority-class reference is still registered (scores need a model) but is tagged
``beats_majority=false`` so nobody mistakes it for a useful one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import polars as pl

from stylepredict.engine.features import EngineParams
from stylepredict.models.bundle import SCOREABLE_MODELS

TIE_TOLERANCE = 1e-9  # weighted accuracies closer than this are a tie
KEY_COLUMNS = ("episode_id", "agent_id")


def model_columns(features: pl.DataFrame) -> list[str]:
    """The numeric feature columns the classifiers read, in table order."""
    return [c for c, dt in features.schema.items() if c not in KEY_COLUMNS and dt.is_numeric()]


def fit_final_models(
    features: pl.DataFrame,
    labels: pl.DataFrame,
    out_dir: str | Path,
    params: EngineParams,
    seed: int = 0,
    names: tuple[str, ...] = SCOREABLE_MODELS,
    feature_set: str = "paper",
    tracks: pl.DataFrame | None = None,
    events: pl.DataFrame | None = None,
    detector: str = "kinematic",
) -> dict[str, str]:
    """Fit ``names`` on every labelled agent and save each as a scoring bundle (no pickle).

    Args:
        features: per-agent features (the comparison's input).
        labels: validated labels.
        out_dir: parent folder; each model goes to ``out_dir/<name>``.
        params: the engine parameters that produced ``features`` (stored in the bundle).
        seed: the models' seed.
        names: which models.
        feature_set: the feature set the models read (``models.feature_sets``; stored in the
            bundle so scoring recomputes it).
        tracks: the tracks of ``features`` (event feature sets).
        events: their detected events (default: detected with ``detector``).
        detector: the event detector (stored in the bundle).

    Returns:
        model name → bundle folder.
    """
    from stylepredict.models import make_model
    from stylepredict.models.bundle import save_scoring_model
    from stylepredict.models.feature_sets import feature_matrix
    from stylepredict.models.labels import join_labels

    X_all, columns, _ = feature_matrix(
        features, feature_set, tracks, events, detector, model_columns(features)
    )
    keys = features.select(pl.col(*KEY_COLUMNS).cast(pl.String))
    joined = join_labels(keys, labels)
    X = X_all[joined["_pos"].to_numpy()]
    y = joined["behavior"].to_numpy().astype(str)
    out: dict[str, str] = {}
    for name in names:
        model = make_model(name, random_state=seed).fit(X, y)
        folder = save_scoring_model(
            model, Path(out_dir) / name, name, columns, params, feature_set, detector
        )
        out[name] = str(folder)
    return out


def choose_champion(table: pl.DataFrame, candidates: tuple[str, ...] = SCOREABLE_MODELS) -> Any:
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
        "rule": "best grouped-CV weighted accuracy among lr, svm, mlp; ties to the simpler",
    }
