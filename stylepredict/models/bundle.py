"""A scoring bundle: a saved classifier with the feature list and engine parameters it reads.

A bundle is a ``save_model`` folder plus ``scoring.json``::

    {"name": "lr", "input": "features", "columns": [...], "engine": {...EngineParams fields...},
     "classes": [...], "feature_set": "paper", "detector": "lanes"}

``input`` says what the columns are (``stylepredict.models.serving``): the engine's per-agent
features (``features``), the per-frame channels of each agent's sequence (``sequences``, the
RNN), the Cheung trajectory features (``cheung``) or the spectral embedding (``dane``); a
bundle without it reads ``features``. ``feature_set`` (``models.feature_sets``) says which
per-agent features a ``features`` bundle reads (with events, ``detector`` is their detector); a
bundle without it reads the paper's features. So whoever scores new traffic with it
(``stylepredict score``, the nightly flow, ``annotate --model``, the MLflow pyfunc wrapper)
recomputes exactly the inputs the model was trained on: the same engine parameters, the same
feature set and detector, the same columns, in the same order.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stylepredict.detection.names import DEFAULT_DETECTOR
from stylepredict.engine.features import EngineParams
from stylepredict.models.base import ModelError

SCORING_FILE = "scoring.json"
#: What a bundle's ``columns`` can be (``stylepredict.models.registry.MODEL_INPUTS`` values).
BUNDLE_INPUTS: tuple[str, ...] = ("features", "sequences", "cheung", "dane")
#: Models that read the engine's per-agent summary features (``input`` ``features``).
SCOREABLE_MODELS: tuple[str, ...] = ("lr", "svm", "mlp")
AGGRESSIVE = "aggressive"


@dataclass
class ScoringModel:
    """A fitted classifier and what it reads.

    Attributes:
        estimator: the fitted model (``predict_proba`` and ``classes_``).
        name: its name in ``MODEL_NAMES``.
        columns: the feature columns it reads, in order.
        engine: the engine parameters that produce those columns.
        feature_set: the feature set of ``columns`` (``models.choices.FEATURE_SETS``).
        detector: the event detector of the event columns.
        input: what the columns are (``BUNDLE_INPUTS``).
    """

    estimator: Any
    name: str
    columns: list[str]
    engine: EngineParams
    feature_set: str = "paper"
    detector: str = DEFAULT_DETECTOR
    input: str = "features"

    @property
    def classes(self) -> list[str]:
        """The class labels, in the column order of ``predict_proba``."""
        return [str(c) for c in getattr(self.estimator, "classes_", [])]

    def matrix(self, features: pl.DataFrame, source: str = "features") -> np.ndarray:
        """The model's input matrix from a feature table (its columns, in its order).

        Raises:
            ModelError: a column the model reads is missing.
        """
        missing = [c for c in self.columns if c not in features.columns]
        if missing:
            raise ModelError(
                f"{source}: model {self.name!r} reads column(s) {missing[:3]} that the feature "
                "table lacks (recompute the features with the model's engine parameters)"
            )
        return (
            features.select(pl.col(self.columns).cast(pl.Float64).fill_null(0.0).fill_nan(0.0))
            .to_numpy()
            .astype(np.float64)
        )

    def predict_table(self, features: pl.DataFrame, source: str = "features") -> pl.DataFrame:
        """Per-agent predictions: ``episode_id, agent_id, behavior, p_aggressive``.

        Raises:
            ModelError: missing columns, or a model without an ``aggressive`` class.
        """
        keys = features.select(
            pl.col("episode_id").cast(pl.String), pl.col("agent_id").cast(pl.String)
        )
        if features.height == 0:
            return keys.with_columns(
                pl.lit(None, pl.String).alias("behavior"),
                pl.lit(None, pl.Float64).alias("p_aggressive"),
            )
        return self.table_from_proba(keys, self.predict_proba(self.matrix(features, source)))

    def table_from_proba(self, keys: pl.DataFrame, proba: np.ndarray) -> pl.DataFrame:
        """``keys`` with ``behavior`` (the most probable class) and ``p_aggressive``.

        Raises:
            ModelError: a model without an ``aggressive`` class.
        """
        classes = self.classes
        if AGGRESSIVE not in classes:
            raise ModelError(f"model {self.name!r}: classes {classes} lack {AGGRESSIVE!r}")
        behavior = np.asarray(classes, dtype=object)[np.argmax(proba, axis=1)]
        return keys.with_columns(
            pl.Series("behavior", [str(b) for b in behavior], dtype=pl.String),
            pl.Series("p_aggressive", proba[:, classes.index(AGGRESSIVE)], dtype=pl.Float64),
        )

    def predict_proba(self, X: Any) -> np.ndarray:
        """``predict_proba`` of the estimator as a float64 (n × K) array.

        Args:
            X: an (n × F) matrix of ``columns``, or for a ``sequences`` bundle a list of n
                (T_i × F) per-frame arrays.
        """
        return np.asarray(self.estimator.predict_proba(X), dtype=np.float64)


def save_scoring_model(
    estimator: Any,
    folder: str | Path,
    name: str,
    columns: list[str],
    engine: EngineParams,
    feature_set: str = "paper",
    detector: str = DEFAULT_DETECTOR,
    *,
    input_kind: str = "features",
) -> Path:
    """Save ``estimator`` (no pickle) with ``scoring.json`` into ``folder``.

    Args:
        estimator: the fitted model.
        folder: where to write it.
        name: its name in ``MODEL_NAMES``.
        columns: the columns it reads, in order (per-frame channels for ``sequences``).
        engine: the engine parameters that produce them.
        feature_set: the feature set of ``columns`` (``models.feature_sets.model_table``).
        detector: the event detector of the event columns.
        input_kind: what the columns are (``BUNDLE_INPUTS``).

    Returns:
        The folder.

    Raises:
        ModelError: unfitted model or unwritable folder.
    """
    from stylepredict.models.registry import save_model

    if input_kind not in BUNDLE_INPUTS:
        raise ModelError(f"unknown bundle input {input_kind!r} (expected one of {BUNDLE_INPUTS})")
    out = save_model(estimator, folder)
    spec = {
        "name": name,
        "input": input_kind,
        "columns": list(columns),
        "engine": asdict(engine),
        "classes": [str(c) for c in getattr(estimator, "classes_", [])],
        "feature_set": feature_set,
        "detector": detector,
    }
    try:
        (out / SCORING_FILE).write_text(json.dumps(spec, indent=1))
    except OSError as exc:
        raise ModelError(f"{out}: cannot write {SCORING_FILE}: {exc}") from exc
    return out


def read_scoring_spec(folder: str | Path) -> dict[str, Any]:
    """The ``scoring.json`` of a bundle folder.

    Raises:
        ModelError: missing or malformed file.
    """
    path = Path(folder) / SCORING_FILE
    try:
        spec = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ModelError(
            f"{path}: not a scoring model (needs {SCORING_FILE} with the feature list and engine "
            f"parameters): {' '.join(str(exc).split())}"
        ) from None
    if not isinstance(spec, dict) or not isinstance(spec.get("columns"), list):
        raise ModelError(f"{path}: field 'columns' must be a list of feature names")
    if not isinstance(spec.get("engine"), dict):
        raise ModelError(f"{path}: field 'engine' must be the engine parameters")
    from stylepredict.models.choices import FEATURE_SETS, check_detector

    spec.setdefault("feature_set", "paper")
    spec.setdefault("detector", "kinematic")
    if spec["feature_set"] not in FEATURE_SETS:
        raise ModelError(
            f"{path}: field 'feature_set' must be one of {', '.join(FEATURE_SETS)}, "
            f"got {spec['feature_set']!r}"
        )
    try:
        check_detector(str(spec["detector"]))
    except ValueError as exc:
        raise ModelError(f"{path}: field 'detector': {exc}") from None
    if spec.setdefault("input", "features") not in BUNDLE_INPUTS:
        raise ModelError(f"{path}: field 'input' must be one of {BUNDLE_INPUTS}")
    return spec


def engine_params_from(spec: dict[str, Any], source: str) -> EngineParams:
    """``EngineParams`` from a spec's ``engine`` field (unknown keys refused).

    Raises:
        ModelError: unknown or invalid parameters.
    """
    known = {f.name for f in fields(EngineParams)}
    unknown = sorted(set(spec["engine"]) - known)
    if unknown:
        raise ModelError(f"{source}: field 'engine' has unknown parameter(s) {unknown}")
    try:
        return EngineParams(**spec["engine"]).validate()
    except Exception as exc:
        raise ModelError(f"{source}: field 'engine': {' '.join(str(exc).split())}") from None


def load_scoring_model(folder: str | Path) -> ScoringModel:
    """Load a bundle written by ``save_scoring_model``.

    Raises:
        ModelError: missing files, an unusable model, or a spec that does not match it.
    """
    from stylepredict.models.registry import load_model

    spec = read_scoring_spec(folder)
    source = str(Path(folder) / SCORING_FILE)
    engine = engine_params_from(spec, source)
    estimator = load_model(folder)
    if not hasattr(estimator, "predict_proba"):
        raise ModelError(f"{folder}: the model has no predict_proba")
    n_in = getattr(estimator, "n_features_in_", None)
    columns = [str(c) for c in spec["columns"]]
    if n_in is not None and int(n_in) != len(columns):
        raise ModelError(
            f"{source}: the model reads {n_in} features but 'columns' names {len(columns)}"
        )
    return ScoringModel(
        estimator,
        str(spec.get("name", Path(folder).name)),
        columns,
        engine,
        feature_set=str(spec["feature_set"]),
        detector=str(spec["detector"]),
        input=str(spec["input"]),
    )
