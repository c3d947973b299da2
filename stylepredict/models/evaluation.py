"""The paper's Table IV comparison: every model and baseline, one protocol, one table.

Protocol (SPEC §7, issue 5):

- Without a test set: stratified k-fold cross-validation (``StratifiedGroupKFold`` by episode
  when the labels span at least k episodes, so no episode feeds both sides of a split; plain
  ``StratifiedKFold`` otherwise). Scores are computed on the pooled out-of-fold predictions; the
  spread over folds is reported beside them.
- Hyper-parameters (``PARAM_GRIDS``) are chosen by an inner cross-validation on each outer
  training fold only (nested CV) — never on the split that is reported. Torch models use fixed
  defaults.
- With a test set: every model is fitted (with the inner search) on the whole training set and
  scored once on the test set.
- The majority-class baseline is fitted like every model (majority of the training fold), so
  its weighted accuracy is 0.5 whenever both classes are in the test fold.
- A label-permutation test (``sklearn.model_selection.permutation_test_score``, on logistic
  regression with the same outer splits, balanced-accuracy scoring) says whether the labels carry
  any signal the features can see: its p-value is (1 + #permuted scores ≥ true score) / (1 + R).

Inputs per model (``MODEL_INPUTS``): the engine's per-agent features (lr, svm, mlp, majority),
per-frame sequences (rnn), the DANE embedding (dane, from the accumulated edges and the Cheung
trajectory features as node attributes), and the Cheung trajectory features (cheung). A model
whose input is missing is skipped and listed as such, never scored as zero.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stylepredict.metrics import classification_scores
from stylepredict.models.base import BEHAVIOURS, ModelError
from stylepredict.models.registry import MODEL_INPUTS, MODEL_NAMES, PARAM_GRIDS, make_model

LABEL_ID_ALIASES = ("agent_id", "track_id", "trackid", "id", "vehicle_id", "object_id")
LABEL_CLASS_ALIASES = ("behavior", "behaviour", "label", "class", "style")
LABEL_EPISODE_ALIASES = ("episode_id", "episode", "log_id", "scenario_id", "sequence_id")


class LabelsError(ModelError):
    """A labels file breaks its format; the message names the file, row and field."""


def read_labels(path: str | Path) -> pl.DataFrame:
    """Read a labels file (CSV or Parquet): ``episode_id`` (nullable), ``agent_id``, ``behavior``.

    Columns are found by name, case-insensitively: the id (``agent_id``, ``track_id``, ``id``…),
    the class (``behavior``, ``behaviour``, ``label``…) and optionally the episode
    (``episode_id``, ``log_id``…). Classes are ``aggressive`` or ``conservative`` in any case.

    Raises:
        LabelsError: unreadable file, missing column, empty or unknown value, duplicate agent.
    """
    path = Path(path)
    if not path.exists():
        raise LabelsError(f"{path}: no such file")
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            raw = pl.read_parquet(path)
        else:
            raw = pl.read_csv(path, infer_schema_length=0)  # every column as text
    except (pl.exceptions.PolarsError, OSError, UnicodeDecodeError) as exc:
        first = str(exc).strip().splitlines()
        raise LabelsError(f"{path}: cannot read labels: {first[0] if first else exc}") from None
    return validate_labels(raw, source=str(path))


def _find(columns: Sequence[str], aliases: Sequence[str]) -> str | None:
    lower = {c.lower().strip(): c for c in columns}
    for alias in aliases:
        if alias in lower:
            return lower[alias]
    return None


def validate_labels(raw: pl.DataFrame, source: str = "labels") -> pl.DataFrame:
    """Normalise a labels table (see ``read_labels``).

    Raises:
        LabelsError: see ``read_labels``.
    """
    id_col = _find(raw.columns, LABEL_ID_ALIASES)
    cls_col = _find(raw.columns, LABEL_CLASS_ALIASES)
    ep_col = _find(raw.columns, LABEL_EPISODE_ALIASES)
    if id_col is None:
        raise LabelsError(f"{source}: no agent id column (one of {list(LABEL_ID_ALIASES)})")
    if cls_col is None:
        raise LabelsError(f"{source}: no behaviour column (one of {list(LABEL_CLASS_ALIASES)})")
    if raw.height == 0:
        raise LabelsError(f"{source}: no labels")
    df = raw.select(
        (pl.col(ep_col).cast(pl.String) if ep_col else pl.lit(None, dtype=pl.String)).alias(
            "episode_id"
        ),
        pl.col(id_col).cast(pl.String).str.strip_chars().alias("agent_id"),
        pl.col(cls_col).cast(pl.String).str.strip_chars().str.to_lowercase().alias("behavior"),
    ).with_row_index("_row")
    for col, name in (("agent_id", id_col), ("behavior", cls_col)):
        empty = df.filter(pl.col(col).is_null() | (pl.col(col) == ""))
        if empty.height:
            raise LabelsError(f"{source}: row {empty['_row'][0]}: field {name!r} is empty")
    bad = df.filter(~pl.col("behavior").is_in(list(BEHAVIOURS)))
    if bad.height:
        raise LabelsError(
            f"{source}: row {bad['_row'][0]}: field {cls_col!r}: unknown behaviour "
            f"{bad['behavior'][0]!r} (expected one of {list(BEHAVIOURS)})"
        )
    dup = df.filter(pl.struct("episode_id", "agent_id").is_duplicated())
    if dup.height:
        raise LabelsError(
            f"{source}: row {dup['_row'][0]}: field {id_col!r}: agent "
            f"{dup['agent_id'][0]!r} is labelled more than once"
        )
    return df.drop("_row")


def join_labels(keys: pl.DataFrame, labels: pl.DataFrame) -> pl.DataFrame:
    """Attach each agent's behaviour to ``keys`` (episode_id, agent_id), keeping key order.

    Joined on ``agent_id`` and also on ``episode_id`` when the labels carry one. Agents without
    a label are dropped (they are not part of the evaluation).

    Returns:
        ``episode_id, agent_id, behavior, _pos`` (``_pos``: the row in ``keys``).

    Raises:
        LabelsError: no labelled agent is in the tracks, or an id matches several episodes.
    """
    k = keys.select(
        pl.col("episode_id").cast(pl.String), pl.col("agent_id").cast(pl.String)
    ).with_row_index("_pos")
    has_episode = labels["episode_id"].is_not_null().all()
    if has_episode:
        joined = k.join(labels, on=["episode_id", "agent_id"], how="inner")
    else:
        joined = k.join(labels.drop("episode_id"), on="agent_id", how="inner")
        multi = joined.filter(pl.col("agent_id").is_duplicated())
        if multi.height:
            raise LabelsError(
                f"agent id {multi['agent_id'][0]!r} occurs in several episodes; "
                "give the labels an episode_id column"
            )
    if joined.height == 0:
        raise LabelsError("no labelled agent is in the tracks (check agent and episode ids)")
    return joined.sort("_pos").select("episode_id", "agent_id", "behavior", "_pos")


@dataclass
class ModelInputs:
    """Every input a model may read, row-aligned with ``keys``.

    Attributes:
        keys: (episode_id, agent_id) per agent.
        features: engine feature matrix (n × F).
        sequences: per-agent (T_i, C) arrays, or None.
        cheung: trajectory-feature matrix, or None.
        dane: DANE embedding, or None.
        missing_reason: why an input kind could not be built (e.g. too few agents for DANE).
    """

    keys: pl.DataFrame
    features: np.ndarray
    sequences: list[np.ndarray] | None = None
    cheung: np.ndarray | None = None
    dane: np.ndarray | None = None
    missing_reason: dict[str, str] = field(default_factory=dict)

    def get(self, kind: str) -> Any:
        return {
            "features": self.features,
            "sequences": self.sequences,
            "cheung": self.cheung,
            "dane": self.dane,
        }[kind]

    def take(self, rows: np.ndarray) -> ModelInputs:
        """The inputs of the given rows."""
        return ModelInputs(
            keys=self.keys[rows],
            features=self.features[rows],
            sequences=[self.sequences[i] for i in rows] if self.sequences is not None else None,
            cheung=self.cheung[rows] if self.cheung is not None else None,
            dane=self.dane[rows] if self.dane is not None else None,
            missing_reason=dict(self.missing_reason),
        )


def _aligned(keys: pl.DataFrame, other_keys: pl.DataFrame, what: str) -> np.ndarray:
    """Row index into ``other_keys`` for every row of ``keys``."""
    k = keys.select(pl.col("episode_id").cast(pl.String), pl.col("agent_id").cast(pl.String))
    o = other_keys.select(
        pl.col("episode_id").cast(pl.String), pl.col("agent_id").cast(pl.String)
    ).with_row_index("_other")
    j = k.join(o, on=["episode_id", "agent_id"], how="left", maintain_order="left")
    if j["_other"].null_count():
        first = j.filter(pl.col("_other").is_null()).row(0)
        raise ModelError(f"{what} lack agent {first[1]!r} of episode {first[0]!r}")
    return j["_other"].to_numpy()


def build_inputs(
    features_df: pl.DataFrame,
    sequences: tuple[pl.DataFrame, list[np.ndarray]] | None = None,
    edges_df: pl.DataFrame | None = None,
    tracks: pl.DataFrame | None = None,
    feature_columns: Sequence[str] | None = None,
    dane_components: int = 16,
    random_state: int = 0,
) -> ModelInputs:
    """Assemble every model's input for the agents of ``features_df``.

    Args:
        features_df: one row per (episode_id, agent_id) with float feature columns.
        sequences: ``(keys, arrays)`` from ``features.agent_sequences`` (for the RNN).
        edges_df: ``graph.accumulated_edges`` (for DANE; needs ``tracks`` too).
        tracks: the tracks table (for the Cheung features and DANE's node attributes).
        feature_columns: which columns of ``features_df`` to use (default: every numeric one).
        dane_components: DANE embedding dimension.
        random_state: seed of the DANE eigensolver.

    Returns:
        The inputs, aligned with ``features_df``'s rows.

    Raises:
        ModelError: misaligned inputs.
    """
    from stylepredict.models.cheung import CHEUNG_FEATURES, trajectory_features
    from stylepredict.models.dane import dane_embedding

    keys = features_df.select(
        pl.col("episode_id").cast(pl.String), pl.col("agent_id").cast(pl.String)
    )
    cols = (
        list(feature_columns)
        if feature_columns is not None
        else [
            c
            for c, dt in features_df.schema.items()
            if c not in ("episode_id", "agent_id") and dt.is_numeric()
        ]
    )
    if not cols:
        raise ModelError("the feature table has no numeric feature column")
    X = features_df.select(pl.col(cols).cast(pl.Float64).fill_null(0.0).fill_nan(0.0)).to_numpy()
    inputs = ModelInputs(keys=keys, features=X)
    if sequences is not None:
        seq_keys, arrays = sequences
        idx = _aligned(keys, seq_keys, "sequences")
        inputs.sequences = [np.asarray(arrays[i], dtype=np.float64) for i in idx]
    if tracks is not None:
        traj = trajectory_features(tracks)
        idx = _aligned(keys, traj.select("episode_id", "agent_id"), "trajectory features")
        inputs.cheung = traj.select(CHEUNG_FEATURES).to_numpy()[idx]
        if edges_df is not None:
            try:
                inputs.dane = dane_embedding(
                    keys,
                    edges_df,
                    inputs.cheung,
                    n_components=dane_components,
                    random_state=random_state,
                )
            except ModelError as exc:  # e.g. fewer agents than embedding dimensions
                inputs.missing_reason["dane"] = str(exc)
    return inputs


@dataclass
class ComparisonResult:
    """The comparison table and everything needed to trust it.

    Attributes:
        table: one row per model (``model, weighted_accuracy, accuracy, macro_f1,
            weighted_accuracy_std, n, fit_seconds``), majority last.
        details: per model: confusion matrix, labels, best parameters per fold.
        permutation_test: ``score, p_value, n_permutations, model`` (or None when not run).
        protocol: how the numbers were obtained (splits, grouping, nested search).
        skipped: model -> why it was not scored.
        class_counts: behaviour -> number of labelled agents.
    """

    table: pl.DataFrame
    details: dict[str, dict[str, Any]] = field(default_factory=dict)
    permutation_test: dict[str, Any] | None = None
    protocol: dict[str, Any] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    class_counts: dict[str, int] = field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        """``{"models": [...], "permutation_test": ..., "protocol": ..., ...}`` (issue 5)."""
        models = []
        for row in self.table.iter_rows(named=True):
            models.append({**row, **self.details.get(row["model"], {})})
        return {
            "models": models,
            "permutation_test": self.permutation_test,
            "protocol": self.protocol,
            "skipped": self.skipped,
            "class_counts": self.class_counts,
        }


def _outer_splitter(y: np.ndarray, groups: np.ndarray, n_splits: int, seed: int) -> tuple[Any, str]:
    from sklearn.model_selection import StratifiedGroupKFold, StratifiedKFold

    _, counts = np.unique(y, return_counts=True)
    k = int(min(n_splits, counts.min()))
    if k < 2:
        raise ModelError(
            "each behaviour needs at least 2 labelled agents for cross-validation, "
            f"got {counts.tolist()}"
        )
    if np.unique(groups).size >= k:
        return StratifiedGroupKFold(
            n_splits=k, shuffle=True, random_state=seed
        ), f"{k}-fold stratified, grouped by episode"
    return StratifiedKFold(n_splits=k, shuffle=True, random_state=seed), f"{k}-fold stratified"


def _fit_one(
    name: str,
    X_tr: Any,
    y_tr: np.ndarray,
    g_tr: np.ndarray,
    tune: bool,
    seed: int,
    device: str,
    params: dict[str, Any] | None = None,
) -> tuple[Any, dict[str, Any]]:
    from sklearn.model_selection import GridSearchCV

    model = make_model(name, random_state=seed, device=device, **(params or {}))
    grid = PARAM_GRIDS.get(name) if tune else None
    if not grid:
        return model.fit(X_tr, y_tr), {}
    try:
        inner, _ = _outer_splitter(y_tr, g_tr, 3, seed + 1)
    except ModelError:
        return model.fit(X_tr, y_tr), {}
    splits = list(inner.split(np.zeros(len(y_tr)), y_tr, g_tr))
    search = GridSearchCV(model, grid, cv=splits, scoring="balanced_accuracy", refit=True)
    with warnings.catch_warnings():
        # small inner folds: a fold's predictions may hold a class its truth lacks
        warnings.filterwarnings("ignore", category=UserWarning, module="sklearn.metrics")
        search.fit(X_tr, y_tr)
    return search.best_estimator_, dict(search.best_params_)


def _take(X: Any, rows: np.ndarray) -> Any:
    if isinstance(X, list):
        return [X[i] for i in rows]
    return X[rows]


def compare_models(
    features_df: pl.DataFrame,
    labels_df: pl.DataFrame,
    sequences: tuple[pl.DataFrame, list[np.ndarray]] | None = None,
    edges_df: pl.DataFrame | None = None,
    tracks: pl.DataFrame | None = None,
    models: Sequence[str] = MODEL_NAMES,
    n_splits: int = 5,
    tune: bool = True,
    permutation_rounds: int = 100,
    random_state: int = 0,
    device: str = "cpu",
    test: dict[str, Any] | None = None,
    inputs: ModelInputs | None = None,
    model_params: dict[str, dict[str, Any]] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ComparisonResult:
    """Score every model and baseline with one protocol (see the module docstring).

    Args:
        features_df: per-agent features (``features.compute_features``).
        labels_df: ``validate_labels``/``read_labels`` output.
        sequences: ``features.agent_sequences`` output, for the RNN.
        edges_df: ``graph.accumulated_edges`` output, for DANE.
        tracks: the tracks table, for Cheung and DANE.
        models: names to score (``MODEL_NAMES``); ``majority`` is always added.
        n_splits: outer folds (reduced to the smallest class count when needed).
        tune: run the inner hyper-parameter search.
        permutation_rounds: label permutations of the permutation test (0: skip it).
        random_state: seed of splits, models and permutations.
        device: torch device of the MLP and RNN.
        test: optional held-out set, a dict with the same keys (``features_df``,
            ``labels_df``, ``sequences``, ``edges_df``, ``tracks``); then no CV is run.
        inputs: pre-built training inputs (skips ``build_inputs``; used by benchmarks).
        model_params: per model name, fixed hyper-parameters passed to ``make_model``
            (e.g. ``{"rnn": {"epochs": 5}}``).
        progress: called as ``progress(done, total)`` after each model fit (one per model
            and outer fold) and after the permutation test, which counts as one step.

    Returns:
        The comparison.

    Raises:
        ModelError: unknown model, misaligned inputs, too few labels.
        LabelsError: labels that match no agent.
    """
    unknown = [m for m in models if m not in MODEL_NAMES]
    if unknown:
        raise ModelError(f"unknown model(s) {unknown} (expected some of {MODEL_NAMES})")
    names = [m for m in MODEL_NAMES if m in models and m != "majority"] + ["majority"]
    extra = model_params or {}
    if inputs is None:
        inputs = build_inputs(features_df, sequences, edges_df, tracks, random_state=random_state)
    joined = join_labels(inputs.keys, labels_df)
    data = inputs.take(joined["_pos"].to_numpy())
    y = joined["behavior"].to_numpy().astype(str)
    groups = joined["episode_id"].to_numpy().astype(str)
    classes, counts = np.unique(y, return_counts=True)
    if classes.size < 2:
        found = f"only {classes[0]!r} ({counts[0]} agents)" if classes.size else "none"
        raise LabelsError(
            f"the labels matched to agents hold one class, {found}; a classifier needs "
            "both 'aggressive' and 'conservative' agents"
        )
    unmatched = labels_df.height - joined.height
    result = ComparisonResult(
        table=pl.DataFrame(),
        class_counts={str(c): int(n) for c, n in zip(classes, counts, strict=True)},
    )
    test_data: ModelInputs | None = None
    y_test: np.ndarray | None = None
    if test is not None:
        test_data, y_test = _test_inputs(test, data, inputs, random_state, edges_df)
    for name in names:
        if name == "majority":
            continue
        if data.get(MODEL_INPUTS[name]) is None:
            result.skipped[name] = data.missing_reason.get(MODEL_INPUTS[name]) or {
                "sequences": "no per-frame sequences given",
                "cheung": "no tracks given",
                "dane": "no tracks or edges given",
            }.get(MODEL_INPUTS[name], "input missing")
    scored = [n for n in names if n not in result.skipped]
    rows = []
    done = 0

    def step(total: int) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    if test_data is not None and y_test is not None:
        result.protocol = {
            "mode": "holdout",
            "tuning": "inner 3-fold CV on the training set" if tune else "none",
        }
        for name in scored:
            t0 = time.perf_counter()
            model, best = _fit_one(
                name,
                data.get(MODEL_INPUTS[name]),
                y,
                groups,
                tune,
                random_state,
                device,
                extra.get(name),
            )
            pred = model.predict(test_data.get(MODEL_INPUTS[name]))
            step(len(scored))
            elapsed = time.perf_counter() - t0
            s = classification_scores(y_test, pred, labels=list(BEHAVIOURS), y_train=y)
            rows.append(_row(name, s.weighted_accuracy, s.accuracy, s.macro_f1, None, s.n, elapsed))
            result.details[name] = {
                "confusion": s.confusion.tolist(),
                "labels": list(BEHAVIOURS),
                "best_params": [best],
            }
        splitter = None
    else:
        splitter, description = _outer_splitter(y, groups, n_splits, random_state)
        splits = list(splitter.split(np.zeros(y.size), y, groups))
        n_steps = len(scored) * len(splits) + (1 if permutation_rounds > 0 else 0)
        result.protocol = {
            "mode": "cross-validation",
            "splits": description,
            "tuning": "nested: inner 3-fold CV on each outer training fold" if tune else "none",
            "scores": "pooled out-of-fold predictions; std over folds",
        }
        for name in scored:
            X = data.get(MODEL_INPUTS[name])
            pred = np.empty(y.size, dtype=object)
            fold_wa, best_params = [], []
            t0 = time.perf_counter()
            for train, held in splits:
                model, best = _fit_one(
                    name,
                    _take(X, train),
                    y[train],
                    groups[train],
                    tune,
                    random_state,
                    device,
                    extra.get(name),
                )
                pred[held] = model.predict(_take(X, held))
                step(n_steps)
                fold_wa.append(
                    classification_scores(y[held], pred[held].astype(str)).weighted_accuracy
                )
                best_params.append(best)
            elapsed = time.perf_counter() - t0
            s = classification_scores(y, pred.astype(str), labels=list(BEHAVIOURS))
            rows.append(
                _row(
                    name,
                    s.weighted_accuracy,
                    s.accuracy,
                    s.macro_f1,
                    float(np.std(fold_wa)),
                    s.n,
                    elapsed,
                )
            )
            result.details[name] = {
                "confusion": s.confusion.tolist(),
                "labels": list(BEHAVIOURS),
                "best_params": best_params,
            }
        if permutation_rounds > 0:
            result.permutation_test = _permutation_test(
                data.features, y, groups, splits, permutation_rounds, random_state
            )
            step(n_steps)
    result.protocol["labels_not_in_tracks"] = unmatched
    result.table = pl.DataFrame(
        rows,
        schema={
            "model": pl.String(),
            "weighted_accuracy": pl.Float64(),
            "accuracy": pl.Float64(),
            "macro_f1": pl.Float64(),
            "weighted_accuracy_std": pl.Float64(),
            "n": pl.Int64(),
            "fit_seconds": pl.Float64(),
        },
    )
    return result


def _row(
    name: str, wa: float, acc: float, f1: float, std: float | None, n: int, secs: float
) -> dict[str, Any]:
    return {
        "model": name,
        "weighted_accuracy": wa,
        "accuracy": acc,
        "macro_f1": f1,
        "weighted_accuracy_std": std,
        "n": n,
        "fit_seconds": secs,
    }


def _permutation_test(
    X: np.ndarray, y: np.ndarray, groups: np.ndarray, splits: list, rounds: int, seed: int
) -> dict[str, Any]:
    from sklearn.model_selection import permutation_test_score

    score, _, p_value = permutation_test_score(
        make_model("lr", random_state=seed),
        X,
        y,
        cv=splits,
        n_permutations=rounds,
        scoring="balanced_accuracy",
        random_state=seed,
    )
    return {
        "model": "lr",
        "score": float(score),
        "p_value": float(p_value),
        "n_permutations": rounds,
    }


def _test_inputs(
    test: dict[str, Any],
    train_data: ModelInputs,
    train_all: ModelInputs,
    seed: int,
    train_edges: pl.DataFrame | None,
) -> tuple[ModelInputs, np.ndarray]:
    """Inputs and labels of the held-out set; DANE is re-embedded over train + test agents."""
    from stylepredict.models.dane import dane_embedding

    t_inputs = build_inputs(
        test["features_df"], test.get("sequences"), None, test.get("tracks"), random_state=seed
    )
    joined = join_labels(t_inputs.keys, test["labels_df"])
    if (
        train_all.cheung is not None
        and t_inputs.cheung is not None
        and test.get("edges_df") is not None
        and train_data.dane is not None
    ):
        # one transductive embedding over both sets; episode ids are prefixed so they cannot clash
        train_keys = train_all.keys.with_columns(
            ("train:" + pl.col("episode_id")).alias("episode_id")
        )
        test_keys = t_inputs.keys.with_columns(("test:" + pl.col("episode_id")).alias("episode_id"))
        edges = pl.concat(
            [
                _prefixed_edges(train_edges, "train:"),
                _prefixed_edges(test["edges_df"], "test:"),
            ],
            how="vertical_relaxed",
        )
        emb = dane_embedding(
            pl.concat([train_keys, test_keys]),
            edges,
            np.vstack([train_all.cheung, t_inputs.cheung]),
            n_components=train_data.dane.shape[1],
            random_state=seed,
        )
        n_train = train_all.keys.height
        train_all.dane = emb[:n_train]
        train_data.dane = emb[:n_train][_aligned(train_data.keys, train_all.keys, "DANE embedding")]
        t_inputs.dane = emb[n_train:]
    else:
        t_inputs.dane = None
        train_data.dane = None
    data = t_inputs.take(joined["_pos"].to_numpy())
    return data, joined["behavior"].to_numpy().astype(str)


def _prefixed_edges(edges: pl.DataFrame | None, prefix: str) -> pl.DataFrame:
    if edges is None:
        return pl.DataFrame(
            schema={"episode_id": pl.String(), "agent_i": pl.String(), "agent_j": pl.String()}
        )
    return edges.select(
        (prefix + pl.col("episode_id").cast(pl.String)).alias("episode_id"),
        pl.col("agent_i").cast(pl.String),
        pl.col("agent_j").cast(pl.String),
    )


def classification_robustness(
    tracks: pl.DataFrame,
    labels_df: pl.DataFrame,
    levels: Sequence[float] = (0.0, 1e-4, 1e-3, 1e-2, 1e-1),
    kind: str = "centrality",
    models: Sequence[str] = ("lr", "mlp"),
    n_splits: int = 5,
    random_state: int = 0,
    engine_params: dict[str, Any] | None = None,
) -> Any:
    """Weighted accuracy of ``models`` under increasing noise (SPEC §6), as a curve.

    At each level the engine reruns with ``centrality_noise`` (ε added to ζ_c, ζ_d; the
    paper's Eq. 6) or ``position_noise`` (σ in metres on x, y), seeded with ``random_state``,
    and the models are scored by the same cross-validation (no nested search, no permutation
    test, for cost).

    Args:
        tracks: the tracks table.
        labels_df: ``read_labels`` output.
        levels: noise levels.
        kind: ``"centrality"`` or ``"positions"``.
        models: feature models to score (``lr``, ``svm``, ``mlp``).
        n_splits: outer folds.
        random_state: seed of the noise, splits and models.
        engine_params: further ``EngineParams`` overrides (radius, window, ...).

    Returns:
        A ``metrics.RobustnessCurve`` with columns ``noise_level`` and
        ``<model>_weighted_accuracy``.

    Raises:
        ModelError: an unknown kind.
    """
    from stylepredict.engine.features import run_engine
    from stylepredict.metrics import robustness_curve

    field = {"centrality": "centrality_noise", "positions": "position_noise"}.get(kind)
    if field is None:
        raise ModelError(f"noise kind must be 'centrality' or 'positions', got {kind!r}")

    def evaluate(level: float) -> dict[str, float]:
        overrides = {**(engine_params or {}), field: level, "seed": random_state}
        features = run_engine(tracks, **overrides).features
        result = compare_models(
            features,
            labels_df,
            models=list(models),
            n_splits=n_splits,
            tune=False,
            permutation_rounds=0,
            random_state=random_state,
        )
        return {
            f"{row['model']}_weighted_accuracy": float(row["weighted_accuracy"])
            for row in result.table.iter_rows(named=True)
        }

    return robustness_curve(evaluate, levels, kind=kind)
