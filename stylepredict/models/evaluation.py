"""The paper's Table IV comparison: every model, baseline and reference row, one protocol.

Protocol (SPEC §7):

- Without a test set: the outer splits of ``stylepredict.evaluation.cv.outer_splits``
  (stratified k-fold grouped by episode; leave-one-episode-out with fewer episodes than folds;
  an error with one episode — never a silent ungrouped split). Scores are computed on the
  pooled out-of-fold predictions; the spread over folds is reported beside them.
- Hyper-parameters (``PARAM_GRIDS``) are chosen by an inner cross-validation on each outer
  training fold only (nested CV), grouped by the same rule. Torch models use fixed defaults.
- With a test set: every row is fitted (with the inner search) on the whole training set and
  scored once on the test set.
- Uncertainty on every row: an episode-bootstrap 95 % interval of weighted accuracy
  (``n_bootstrap`` resamples), the difference to the best baseline (``BASELINES``) with a
  paired episode-bootstrap interval and a paired randomization p (``stats.paired_swap_p``),
  and a label-permutation p-value from refitting the row on ``permutation_rounds`` permuted
  label vectors (across all agents by default). The permuted refits reuse the
  hyper-parameters each fold chose on the true labels. Torch rows (mlp, rnn) are refitted only
  when ``permute_torch`` is set (their p-value is otherwise null, with the reason).
- No confound by default: the observation-length columns
  (``features.OBSERVATION_LENGTH_COLUMNS``) are dropped from every input and listed in the
  protocol; the reference rows "observation length only" and "speed only" show what such
  trivial inputs reach.

Rows (``ROW_SPECS``: estimator and input): the engine's per-agent features (lr, svm, mlp,
majority), per-frame sequences (rnn), the spectral embedding of the attributed traffic graph
(dane) and of the graph alone (dane_graph), the Cheung trajectory features (cheung), and the
reference rows on kinematic summaries (``lr_kinematics``, ``lr_centrality_kinematics``),
observation length (``ref_length``) and speed (``ref_speed``), and on the detected events'
rates and intensities alone (``lr_events``) and beside the centrality features
(``lr_paper_events``; ``models.feature_sets``). ``feature_set`` chooses what the per-agent
feature rows read (the paper's features by default); the event row that would repeat it is left
out. A row whose input is missing is skipped and listed as such, never scored as zero.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import polars as pl

from stylepredict.evaluation.cv import SplitError, outer_splits
from stylepredict.evaluation.scores import classification_scores
from stylepredict.evaluation.stats import (
    DEFAULT_BOOTSTRAP,
    DEFAULT_PERMUTATIONS,
    PermutationScheme,
    bootstrap_ci,
    draw_permutations,
    paired_bootstrap,
    permutation_result,
)
from stylepredict.models._refit import permuted_scores, timed_fit_predict
from stylepredict.models.base import BEHAVIOURS, ModelError
from stylepredict.models.inputs import ModelInputs, aligned, build_inputs
from stylepredict.models.labels import LabelsError, join_labels
from stylepredict.models.registry import MODEL_INPUTS, MODEL_NAMES


class ProtocolError(ModelError):
    """The labelled agents cannot be split as the protocol requires (e.g. one episode)."""


#: Table IV rows: row name → (estimator of ``registry.make_model``, input kind of
#: ``ModelInputs.get``). The registry's names are rows of their own.
ROW_SPECS: dict[str, tuple[str, str]] = {
    **{name: (name, MODEL_INPUTS[name]) for name in MODEL_NAMES},
    "dane_graph": ("dane", "dane_graph"),
    "lr_centrality_kinematics": ("lr", "centrality_kinematics"),
    "lr_kinematics": ("lr", "kinematics"),
    "ref_length": ("lr", "observation"),
    "ref_speed": ("lr", "speed"),
    "lr_events": ("lr", "events"),
    "lr_paper_events": ("lr", "paper_events"),
}
#: Reference rows added when ``references`` is on (they need the tracks).
REFERENCE_ROWS: tuple[str, ...] = (
    "dane_graph",
    "lr_centrality_kinematics",
    "lr_kinematics",
    "ref_length",
    "ref_speed",
    "lr_events",
    "lr_paper_events",
)
#: The event reference row that reads the same input as the StylePredict rows of a feature set
#: (left out then: it would repeat the ``lr`` row).
SAME_AS_FEATURES: dict[str, str] = {"events": "lr_events", "paper+events": "lr_paper_events"}
#: Tasks the permuted refits of one row are split into (fewer where ``MIN_CHUNK`` asks).
PERMUTATION_CHUNKS = 8
#: Fewest permutations per task, by estimator: each svm task computes its folds' kernel
#: matrices once (``_refit.svm_permuted_predictions``), seconds at the paper's sizes.
MIN_CHUNK: dict[str, int] = {"svm": 10}
#: Rows that are baselines: each other row is compared (paired) with the best of them.
BASELINES: tuple[str, ...] = ("cheung", "dane", "dane_graph", "ref_length", "ref_speed", "majority")
#: Estimators whose permuted refits are skipped unless asked for (minutes per 200 refits).
TORCH_ESTIMATORS = ("mlp", "rnn")
ROW_ORDER: tuple[str, ...] = (
    "lr",
    "svm",
    "rnn",
    "mlp",
    "lr_centrality_kinematics",
    "lr_kinematics",
    "lr_events",
    "lr_paper_events",
    "cheung",
    "dane",
    "dane_graph",
    "ref_length",
    "ref_speed",
    "majority",
)
#: What each row is, in words (tables and the CLI print these).
ROW_LABELS: dict[str, str] = {
    "lr": "StylePredict (centrality) + LR",
    "svm": "StylePredict (centrality) + SVM",
    "rnn": "StylePredict (centrality) + RNN",
    "mlp": "StylePredict (centrality) + MLP",
    "lr_centrality_kinematics": "centrality + kinematics (LR)",
    "lr_kinematics": "kinematics only (LR)",
    "lr_events": "detected events (LR)",
    "lr_paper_events": "centrality + detected events (LR)",
    "cheung": "Cheung et al. (kinematic lasso)",
    "dane": "spectral embedding + attributes (DANE stand-in)",
    "dane_graph": "spectral embedding, graph only",
    "ref_length": "observation length only (LR)",
    "ref_speed": "speed only (LR)",
    "majority": "majority class",
}
TABLE_SCHEMA: dict[str, pl.DataType] = {
    "model": pl.String(),
    "label": pl.String(),
    "weighted_accuracy": pl.Float64(),
    "ci_low": pl.Float64(),
    "ci_high": pl.Float64(),
    "accuracy": pl.Float64(),
    "macro_f1": pl.Float64(),
    "weighted_accuracy_std": pl.Float64(),
    "p_value": pl.Float64(),
    "n_permutations": pl.Int64(),
    "baseline": pl.String(),
    "diff_vs_baseline": pl.Float64(),
    "diff_ci_low": pl.Float64(),
    "diff_ci_high": pl.Float64(),
    "p_vs_baseline": pl.Float64(),
    "n": pl.Int64(),
    "fit_seconds": pl.Float64(),
}


def row_label(name: str, feature_names: Sequence[str] = (), feature_set: str = "paper") -> str:
    """The words for a row; StylePredict rows say their feature set and when it includes
    kinematics."""
    from stylepredict.engine.features import KINEMATIC_COLUMNS

    label = ROW_LABELS.get(name, name)
    if not label.startswith("StylePredict (centrality)"):
        return label
    reads_set = ROW_SPECS.get(name, ("", ""))[1] == "features"
    words = (
        {"events": "events", "paper+events": "centrality + events"}.get(feature_set, "centrality")
        if reads_set
        else "centrality"
    )
    if set(KINEMATIC_COLUMNS) & set(feature_names):
        words += " + kinematics"
    return label.replace("(centrality)", f"({words})")


@dataclass
class ComparisonResult:
    """The comparison table and everything needed to trust it.

    Attributes:
        table: one row per scored row (``TABLE_SCHEMA``), in ``ROW_ORDER``.
        details: per row: confusion matrix, labels, best parameters per fold, permutation.
        predictions: per row, the pooled out-of-fold (or test) predictions.
        permutation_test: the permutation test of the first StylePredict row (or None).
        protocol: how the numbers were obtained (splitter, grouping, nested search, dropped
            columns, bootstrap and permutation settings).
        skipped: row -> why it was not scored.
        class_counts: behaviour -> number of labelled agents.
    """

    table: pl.DataFrame
    details: dict[str, dict[str, Any]] = field(default_factory=dict)
    predictions: dict[str, np.ndarray] = field(default_factory=dict)
    permutation_test: dict[str, Any] | None = None
    protocol: dict[str, Any] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    class_counts: dict[str, int] = field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        """``{"models": [{"model", "weighted_accuracy", "ci_low", "ci_high", "p_value",
        "n_permutations", ...}], "permutation_test", "protocol", "skipped", "class_counts"}``."""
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


def compare_models(
    features_df: pl.DataFrame,
    labels_df: pl.DataFrame,
    sequences: tuple[pl.DataFrame, list[np.ndarray]] | None = None,
    edges_df: pl.DataFrame | None = None,
    tracks: pl.DataFrame | None = None,
    models: Sequence[str] = MODEL_NAMES,
    n_splits: int = 5,
    tune: bool = True,
    permutation_rounds: int = DEFAULT_PERMUTATIONS,
    random_state: int = 0,
    device: str = "cpu",
    test: dict[str, Any] | None = None,
    inputs: ModelInputs | None = None,
    model_params: dict[str, dict[str, Any]] | None = None,
    references: bool = True,
    n_bootstrap: int = DEFAULT_BOOTSTRAP,
    permutation_scheme: PermutationScheme = "all",
    permute_torch: bool = False,
    permutation_rounds_by_estimator: Mapping[str, int] | None = None,
    grouped: bool = True,
    progress: Callable[[int, int], None] | None = None,
    feature_set: str = "paper",
    events: pl.DataFrame | None = None,
    detector: str | None = None,
    executor: Executor | None = None,
) -> ComparisonResult:
    """Score every row with one protocol (see the module docstring).

    Args:
        features_df: per-agent features (``features.compute_features``).
        labels_df: ``validate_labels``/``read_labels`` output.
        sequences: ``features.agent_sequences`` output, for the RNN.
        edges_df: ``graph.accumulated_edges`` output, for the spectral embeddings.
        tracks: the tracks table, for Cheung, the embeddings and the reference rows.
        models: row names to score (``ROW_SPECS``); ``majority`` is always added.
        n_splits: outer folds (reduced to the smallest class count when needed).
        tune: run the inner hyper-parameter search.
        permutation_rounds: label permutations per row (0: no p-values).
        random_state: seed of splits, models, bootstrap and permutations.
        device: torch device of the MLP and RNN.
        test: optional held-out set, a dict with the same keys (``features_df``,
            ``labels_df``, ``sequences``, ``edges_df``, ``tracks``); then no CV is run.
        inputs: pre-built training inputs (skips ``build_inputs``; used by benchmarks).
        model_params: per estimator name, fixed hyper-parameters passed to ``make_model``
            (e.g. ``{"rnn": {"epochs": 5}}``).
        references: add ``REFERENCE_ROWS`` (when their inputs exist).
        n_bootstrap: episode-bootstrap resamples of the intervals (0: none).
        permutation_scheme: ``"all"`` (labels permuted across all agents) or
            ``"within-episode"``.
        permute_torch: also refit the torch rows on permuted labels.
        permutation_rounds_by_estimator: permutations of the rows of an estimator, instead of
            ``permutation_rounds`` (e.g. ``{"svm": 39}``: the RBF-SVM refits cost most at the
            paper's sizes); each row's ``n_permutations`` says how many it got, and its p-value
            resolves down to 1 / (1 + that).
        grouped: keep episodes on one side of every split (False: ungrouped, said so).
        progress: called as ``progress(done, total)`` after each row is scored (its folds,
            interval and permutation test).
        feature_set: what the summary-feature rows (lr, svm, mlp, majority) read
            (``models.choices.FEATURE_SETS``); the reference rows ``lr_events`` and
            ``lr_paper_events`` read the event sets whatever this is (when tracks are given).
        events: the detected events of ``tracks`` (default: detected with ``detector``); the
            ``test`` dict may hold its own under ``events``.
        detector: the detector of the event features (default: the default detector).
        executor: where the rows' own fits (one task per row, all submitted first) and their
            permuted refits (up to ``PERMUTATION_CHUNKS`` tasks per row, at least
            ``MIN_CHUNK`` permutations each) run, e.g. local processes or a Dask cluster's
            workers; None: in this process. The permutations and every fit are the same
            either way, so is the table (``fit_seconds`` aside).

    Returns:
        The comparison.

    Raises:
        ModelError: unknown row, misaligned inputs.
        ProtocolError: too few labels or episodes to split.
        LabelsError: labels that match no agent.
    """
    rounds_by = dict(permutation_rounds_by_estimator or {})
    bad = {k: v for k, v in rounds_by.items() if k not in MODEL_NAMES or v < 0}
    if bad:
        raise ModelError(
            f"permutation rounds by estimator must map estimators {MODEL_NAMES} to counts "
            f">= 0, got {bad}"
        )
    unknown = [m for m in models if m not in ROW_SPECS]
    if unknown:
        raise ModelError(f"unknown model(s) {unknown} (expected some of {tuple(ROW_SPECS)})")
    wanted = set(models) | {"majority"} | (set(REFERENCE_ROWS) if references else set())
    wanted.discard(SAME_AS_FEATURES.get(feature_set, ""))
    names = [m for m in ROW_ORDER if m in wanted]
    extra = model_params or {}
    if inputs is None:
        inputs = build_inputs(
            features_df,
            sequences,
            edges_df,
            tracks,
            random_state=random_state,
            feature_set=feature_set,
            events=events,
            detector=detector,
        )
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
    result = ComparisonResult(
        table=pl.DataFrame(schema=TABLE_SCHEMA),
        class_counts={str(c): int(n) for c, n in zip(classes, counts, strict=True)},
    )
    test_data: ModelInputs | None = None
    y_test: np.ndarray | None = None
    g_test: np.ndarray | None = None
    if test is not None:
        test_data, y_test, g_test = _test_inputs(
            test, data, inputs, random_state, edges_df, detector
        )
    for name in names:
        kind = ROW_SPECS[name][1]
        source = test_data if test_data is not None else data
        if data.get(kind) is None or source.get(kind) is None:
            result.skipped[name] = data.missing_reason.get(kind) or {
                "sequences": "no per-frame sequences given",
                "dane": "no tracks or edges given",
                "dane_graph": "no tracks or edges given",
                "events": "no tracks or events given",
                "paper_events": "no tracks or events given",
            }.get(kind, "no tracks given")
    scored = [n for n in names if n not in result.skipped]
    if test_data is not None and y_test is not None and g_test is not None:
        splits = [(np.arange(y.size), np.arange(y_test.size))]
        description = "held-out test set"
        truth, truth_groups = y_test, g_test
    else:
        try:
            splits, description = outer_splits(y, groups, n_splits, random_state, grouped)
        except SplitError as exc:
            raise ProtocolError(str(exc)) from None
        truth, truth_groups = y, groups
    result.protocol = {
        "mode": "holdout" if test_data is not None else "cross-validation",
        "splitter": description,
        "tuning": (
            "nested: inner 3-fold CV grouped by episode on each training fold" if tune else "none"
        ),
        "scores": "pooled out-of-fold predictions; std over folds",
        "dropped_columns": list(data.dropped),
        "feature_set": data.feature_set,
        "feature_columns": list(data.feature_names),
        "bootstrap": f"{n_bootstrap} episode resamples, 95 % percentile interval",
        "permutation": (
            f"{permutation_rounds} label permutations ({permutation_scheme}), each row refitted; "
            "permuted refits reuse each fold's chosen hyper-parameters"
            + "".join(f"; {k} rows: {v}" for k, v in sorted(rounds_by.items()))
            + ("" if permute_torch else "; torch rows not permuted")
            if permutation_rounds > 0 or any(rounds_by.values())
            else "off"
        ),
        "labels_not_in_tracks": labels_df.height - joined.height,
    }

    pool: Executor = executor if executor is not None else _InProcess()
    holdout = test_data is not None

    def row_inputs(name: str) -> tuple[str, Any, Any]:
        estimator, kind = ROW_SPECS[name]
        X = data.get(kind)
        return estimator, X, (test_data.get(kind) if test_data is not None else X)

    # Every row's own fit is submitted first, all at once: on an executor the rows' fits run
    # side by side on its workers. Each row's permuted refits follow as soon as its chosen
    # hyper-parameters are known. Every task is deterministic and independent of where and
    # in which order it runs, so the table is the same with or without an executor.
    fits = {}
    for name in scored:
        estimator, X, X_eval = row_inputs(name)
        fits[name] = pool.submit(
            timed_fit_predict, estimator, X, X_eval, splits, groups, truth, y, None,
            extra.get(estimator, {}), tune, random_state, device,
        )  # fmt: skip
    observed: dict[str, tuple[Any, ...]] = {}
    pending: dict[str, list[Future[list[float]]]] = {}
    for name in scored:
        estimator, X, X_eval = row_inputs(name)
        pred, fold_wa, best_params, elapsed = fits[name].result()
        s = classification_scores(truth, pred, labels=list(BEHAVIOURS), y_train=y)
        why_not = None
        rounds = rounds_by.get(estimator, permutation_rounds)
        if rounds > 0 and (permute_torch or estimator not in TORCH_ESTIMATORS):
            perms = draw_permutations(y, rounds, random_state, groups, permutation_scheme)
            size = max(-(-len(perms) // PERMUTATION_CHUNKS), MIN_CHUNK.get(estimator, 1))
            tail = (best_params, extra.get(estimator, {}), random_state, device, holdout)
            pending[name] = [
                pool.submit(
                    permuted_scores,
                    *(estimator, X, X_eval, splits, groups, truth, perms[k : k + size], *tail),
                )
                for k in range(0, len(perms), size)
            ]
        elif rounds > 0:
            why_not = "torch row: permuted refits not run (permute_torch off)"
        elif estimator in rounds_by:
            why_not = f"permutation_rounds_by_estimator: 0 for {estimator!r}"
        low, high = (  # in this process, while the workers refit
            bootstrap_ci(
                truth, pred, truth_groups, list(BEHAVIOURS), n_bootstrap, seed=random_state
            )
            if n_bootstrap > 0
            else (None, None)
        )
        observed[name] = (pred, fold_wa, best_params, elapsed, s, low, high, why_not)

    rows = []
    for done, name in enumerate(scored, start=1):
        pred, fold_wa, best_params, elapsed, s, low, high, why_not = observed[name]
        perm: dict[str, Any] | None = None
        if name in pending:
            null = [v for f in pending[name] for v in f.result()]
            perm = permutation_result(s.weighted_accuracy, null, permutation_scheme)
        result.predictions[name] = pred
        rows.append(
            {
                "model": name,
                "label": row_label(name, data.feature_names, data.feature_set),
                "weighted_accuracy": s.weighted_accuracy,
                "ci_low": low,
                "ci_high": high,
                "accuracy": s.accuracy,
                "macro_f1": s.macro_f1,
                "weighted_accuracy_std": float(np.std(fold_wa)) if len(fold_wa) > 1 else None,
                "p_value": perm["p_value"] if perm else None,
                "n_permutations": perm["n_permutations"] if perm else 0,
                "n": s.n,
                "fit_seconds": elapsed,
            }
        )
        result.details[name] = {
            "confusion": s.confusion.tolist(),
            "labels": list(BEHAVIOURS),
            "best_params": best_params,
            "permutation": perm or {"not_run": why_not or "permutation_rounds = 0"},
        }
        if perm and result.permutation_test is None and name in ("lr", "svm", "mlp", "rnn"):
            result.permutation_test = {"model": name, **perm}
        if progress is not None:
            progress(done, len(scored))
    not_judged = _add_paired(
        rows, result.predictions, truth, truth_groups, n_bootstrap, random_state
    )
    if not_judged:
        result.protocol["paired_not_judged"] = not_judged
    result.table = pl.DataFrame(rows, schema=TABLE_SCHEMA)
    return result


class _Deferred(Future[Any]):
    """A task of ``_InProcess``: run in this process when its result is first asked for."""

    def __init__(self, fn: Callable[..., Any], args: tuple[Any, ...], kwargs: dict[str, Any]):
        super().__init__()
        self._task: tuple[Callable[..., Any], tuple[Any, ...], dict[str, Any]] | None = (
            fn,
            args,
            kwargs,
        )

    def result(self, timeout: float | None = None) -> Any:
        if self._task is not None:
            fn, args, kwargs = self._task
            self._task = None
            try:
                self.set_result(fn(*args, **kwargs))
            except BaseException as exc:  # re-raised below at once, as a pool's future does
                self.set_exception(exc)
        return super().result(timeout)


class _InProcess(Executor):
    """``compare_models`` without an executor: each task runs in this process when its result
    is first asked for (every row's own fit in table order, then each row's permuted refits
    just before ``progress`` reports the row), so the first error stops the comparison and an
    interrupt is not held back until every row's fit has run."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        return _Deferred(fn, args, kwargs)


def _add_paired(
    rows: list[dict[str, Any]],
    predictions: dict[str, np.ndarray],
    truth: np.ndarray,
    groups: np.ndarray,
    n_bootstrap: int,
    seed: int,
) -> dict[str, str]:
    """Fill each row's paired comparison with the best-scoring baseline row.

    Returns:
        row → why its interval and p are left out (too few episodes, or no spread between
        resamples: ``stats.paired_judgeable``); the difference itself is kept.
    """
    not_judged: dict[str, str] = {}
    baselines = [r for r in rows if r["model"] in BASELINES]
    if not baselines or n_bootstrap <= 0:
        return not_judged
    best = max(baselines, key=lambda r: r["weighted_accuracy"])["model"]
    for r in rows:
        if r["model"] == best:
            continue
        cmp = paired_bootstrap(
            truth,
            predictions[r["model"]],
            predictions[best],
            groups,
            list(BEHAVIOURS),
            n_bootstrap,
            seed=seed,
        )
        judged = cmp["not_judged"] is None  # else NaN: null in the table, "—" when printed
        r.update(
            baseline=best,
            diff_vs_baseline=cmp["diff"],
            diff_ci_low=cmp["ci_low"] if judged else None,
            diff_ci_high=cmp["ci_high"] if judged else None,
            p_vs_baseline=cmp["p_value"] if judged else None,
        )
        if not judged:
            not_judged[r["model"]] = cmp["not_judged"]
    return not_judged


def _test_inputs(
    test: dict[str, Any],
    train_data: ModelInputs,
    train_all: ModelInputs,
    seed: int,
    train_edges: pl.DataFrame | None,
    detector: str | None = None,
) -> tuple[ModelInputs, np.ndarray, np.ndarray]:
    """Inputs, labels and episodes of the held-out set; the spectral embeddings are recomputed
    over train + test agents (one transductive embedding, as DANE does)."""
    from stylepredict.models.dane import dane_embedding

    t_inputs = build_inputs(
        test["features_df"],
        test.get("sequences"),
        None,
        test.get("tracks"),
        random_state=seed,
        feature_set=train_data.feature_set,
        events=test.get("events"),
        detector=detector,
    )
    joined = join_labels(t_inputs.keys, test["labels_df"])
    for kind, weight in (("dane", 1.0), ("dane_graph", 0.0)):
        train_emb = train_data.matrices.pop(kind, None)  # train_data is our own copy
        if (
            train_all.cheung is None
            or t_inputs.cheung is None
            or test.get("edges_df") is None
            or train_emb is None
        ):
            continue
        # episode ids are prefixed so the two sets cannot clash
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
            n_components=train_emb.shape[1],
            attribute_weight=weight,
            random_state=seed,
        )
        n_train = train_all.keys.height  # train_all (the caller's inputs) is left as it was
        train_data.matrices[kind] = emb[:n_train][
            aligned(train_data.keys, train_all.keys, "spectral embedding")
        ]
        t_inputs.matrices[kind] = emb[n_train:]
    data = t_inputs.take(joined["_pos"].to_numpy())
    return (
        data,
        joined["behavior"].to_numpy().astype(str),
        joined["episode_id"].to_numpy().astype(str),
    )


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
        A ``evaluation.scores.RobustnessCurve`` with columns ``noise_level`` and
        ``<model>_weighted_accuracy``.

    Raises:
        ModelError: an unknown kind.
    """
    from stylepredict.engine.features import run_engine
    from stylepredict.evaluation.scores import robustness_curve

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
            references=False,
            n_bootstrap=0,
        )
        return {
            f"{row['model']}_weighted_accuracy": float(row["weighted_accuracy"])
            for row in result.table.iter_rows(named=True)
        }

    return robustness_curve(evaluate, levels, kind=kind)
