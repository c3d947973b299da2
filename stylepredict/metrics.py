"""Metrics of the method: weighted accuracy and friends, expected annotation time, TDE.

Classification (SPEC §7): "weighted accuracy" is **balanced accuracy**, the mean per-class
recall, so that a classifier answering the majority class for everyone scores 1/K (0.5 for the
two behaviours), never the majority share. It is always reported with plain accuracy, macro-F1,
the confusion matrix and the majority-class baseline (``classification_scores``).

Time Deviation Error (SPEC §8): from M annotators' intervals [s_m, e_m] (frames, inclusive),
c_t counts the intervals that contain frame t, P(T = t) = c_t / Σ_u c_u (the **normalised**
Algorithm 1; the paper's line 10 omits the division) and E[T] = Σ t·P(T = t). The predicted
moment t_SLE is the argmax of the style's SLE over an analysis window; TDE = |t_SLE − E[T]| / f
seconds. Each maneuver is scored in its own window, its reference span padded by ±``pad_s``
seconds (default 2 s) and clipped to the agent's track; a maneuver whose window holds no frame of
the agent (or only undefined SLE values) is reported *unscored*, never as zero error.

Annotation files (``schemas/parquet/annotations.md``): one row per (annotator, episode, agent,
style, start frame, end frame), CSV or Parquet. The simulator's ``maneuvers.parquet`` (no
``annotator`` column) is read as the single annotator ``"simulator"``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stylepredict.errors import StylePredictError

#: The four scored styles (SPEC §5) in the order of the paper's Table III, with abbreviations.
STYLE_ABBREVIATIONS: dict[str, str] = {
    "overspeeding": "OS",
    "overtaking": "OT",
    "sudden_lane_change": "SLC",
    "weaving": "W",
}
#: Spellings accepted in annotation files for each style (case-insensitive).
STYLE_ALIASES: dict[str, str] = {
    **{name: name for name in STYLE_ABBREVIATIONS},
    **{abbr.lower(): name for name, abbr in STYLE_ABBREVIATIONS.items()},
    "overspeed": "overspeeding",
    "speeding": "overspeeding",
    "overtake": "overtaking",
    "lane_change": "sudden_lane_change",
    "sudden lane change": "sudden_lane_change",
    "weave": "weaving",
}
DEFAULT_PAD_S = 2.0  # [s] padding of a maneuver's reference span on each side (SPEC §8)
DEFAULT_RATE_HZ = 10.0  # [Hz] frame rate when none is given (SPEC §1)

ANNOTATIONS_SCHEMA: dict[str, pl.DataType] = {
    "annotator": pl.String(),
    "episode_id": pl.String(),
    "agent_id": pl.String(),
    "style": pl.String(),
    "start_frame": pl.Int32(),
    "end_frame": pl.Int32(),
}


class MetricsError(StylePredictError, ValueError):
    """Inputs to a metric are malformed (empty, mismatched, out of range)."""


class AnnotationError(MetricsError):
    """An annotation file breaks its schema; the message names the file, row and field."""


# --------------------------------------------------------------------------------------------
# Classification
# --------------------------------------------------------------------------------------------


@dataclass
class ClassificationScores:
    """Scores of one prediction against the truth, with the majority-class baseline beside it.

    Attributes:
        weighted_accuracy: balanced accuracy, mean per-class recall over classes present in
            the truth (the paper's "weighted accuracy", SPEC §7).
        accuracy: fraction correct.
        macro_f1: unweighted mean of per-class F1 over ``labels``.
        confusion: confusion matrix, rows = true class, columns = predicted, order ``labels``.
        labels: class order of ``confusion``.
        n: number of samples.
        majority_class: the class the baseline predicts.
        majority_weighted_accuracy: the baseline's weighted accuracy (1/K when all K classes
            are present in the truth).
        majority_accuracy: the baseline's accuracy (the majority share).
        majority_macro_f1: the baseline's macro-F1.
    """

    weighted_accuracy: float
    accuracy: float
    macro_f1: float
    confusion: np.ndarray
    labels: tuple[Any, ...]
    n: int
    majority_class: Any
    majority_weighted_accuracy: float
    majority_accuracy: float
    majority_macro_f1: float

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly form (confusion as nested lists, labels as strings)."""
        return {
            "weighted_accuracy": self.weighted_accuracy,
            "accuracy": self.accuracy,
            "macro_f1": self.macro_f1,
            "confusion": self.confusion.tolist(),
            "labels": [str(v) for v in self.labels],
            "n": self.n,
            "majority_class": str(self.majority_class),
            "majority_weighted_accuracy": self.majority_weighted_accuracy,
            "majority_accuracy": self.majority_accuracy,
            "majority_macro_f1": self.majority_macro_f1,
        }


def confusion_matrix(
    y_true: Sequence[Any] | np.ndarray,
    y_pred: Sequence[Any] | np.ndarray,
    labels: Sequence[Any] | None = None,
) -> tuple[np.ndarray, tuple[Any, ...]]:
    """Count (true, predicted) pairs.

    Args:
        y_true: true classes.
        y_pred: predicted classes, same length.
        labels: class order; default the sorted union of both.

    Returns:
        (matrix of shape (K, K) with rows = true, columns = predicted; the class order).

    Raises:
        MetricsError: empty or mismatched inputs, or a class outside ``labels``.
    """
    t = np.asarray(y_true)
    p = np.asarray(y_pred)
    if t.ndim != 1 or p.ndim != 1 or t.shape != p.shape:
        raise MetricsError(f"y_true and y_pred must be 1-D of one length, got {t.shape}, {p.shape}")
    if t.size == 0:
        raise MetricsError("no samples to score")
    order = tuple(labels) if labels is not None else tuple(np.unique(np.concatenate([t, p])))
    index = {c: i for i, c in enumerate(order)}
    try:
        ti = np.array([index[v] for v in t.tolist()])
        pi = np.array([index[v] for v in p.tolist()])
    except KeyError as exc:
        raise MetricsError(f"class {exc.args[0]!r} is not among labels {list(order)}") from None
    k = len(order)
    matrix = np.zeros((k, k), dtype=np.int64)
    np.add.at(matrix, (ti, pi), 1)
    return matrix, order


def _scores_from_confusion(matrix: np.ndarray) -> tuple[float, float, float]:
    support = matrix.sum(axis=1)
    predicted = matrix.sum(axis=0)
    diag = np.diag(matrix).astype(float)
    present = support > 0
    recall = np.divide(diag, support, out=np.zeros_like(diag), where=present)
    precision = np.divide(diag, predicted, out=np.zeros_like(diag), where=predicted > 0)
    denom = precision + recall
    f1 = np.divide(2 * precision * recall, denom, out=np.zeros_like(diag), where=denom > 0)
    weighted_accuracy = float(recall[present].mean())
    accuracy = float(diag.sum() / matrix.sum())
    return weighted_accuracy, accuracy, float(f1.mean())


def weighted_accuracy(
    y_true: Sequence[Any] | np.ndarray, y_pred: Sequence[Any] | np.ndarray
) -> float:
    """Balanced accuracy: the mean over classes present in ``y_true`` of per-class recall.

    Raises:
        MetricsError: empty or mismatched inputs.
    """
    matrix, _ = confusion_matrix(y_true, y_pred)
    return _scores_from_confusion(matrix)[0]


def classification_scores(
    y_true: Sequence[Any] | np.ndarray,
    y_pred: Sequence[Any] | np.ndarray,
    labels: Sequence[Any] | None = None,
    y_train: Sequence[Any] | np.ndarray | None = None,
) -> ClassificationScores:
    """Weighted (balanced) accuracy, accuracy, macro-F1, confusion matrix and majority baseline.

    Args:
        y_true: true classes.
        y_pred: predicted classes.
        labels: class order (default: sorted union of truth and prediction).
        y_train: the training labels; the baseline predicts their majority class. Default
            ``y_true`` (ties go to the first class in sorted order).

    Returns:
        The scores.

    Raises:
        MetricsError: empty or mismatched inputs.
    """
    matrix, order = confusion_matrix(y_true, y_pred, labels)
    wa, acc, f1 = _scores_from_confusion(matrix)
    ref = np.asarray(y_train if y_train is not None else y_true)
    values, counts = np.unique(ref, return_counts=True)
    majority = values[int(np.argmax(counts))]
    if majority not in order:
        order = (*order, majority)
    t = np.asarray(y_true)
    base_matrix, _ = confusion_matrix(t, np.full(t.shape, majority, dtype=t.dtype), order)
    bwa, bacc, bf1 = _scores_from_confusion(base_matrix)
    if matrix.shape != base_matrix.shape:
        matrix, _ = confusion_matrix(y_true, y_pred, order)
    return ClassificationScores(
        weighted_accuracy=wa,
        accuracy=acc,
        macro_f1=f1,
        confusion=matrix,
        labels=order,
        n=int(t.size),
        majority_class=majority.item() if hasattr(majority, "item") else majority,
        majority_weighted_accuracy=bwa,
        majority_accuracy=bacc,
        majority_macro_f1=bf1,
    )


# --------------------------------------------------------------------------------------------
# Expected annotation time and TDE
# --------------------------------------------------------------------------------------------


def annotation_distribution(intervals: Iterable[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """P(T = t) from annotators' intervals (the normalised Algorithm 1, SPEC §8).

    Args:
        intervals: (start_frame, end_frame) pairs, both inclusive, one per annotator.

    Returns:
        (frames t, probabilities P(T = t)) over the span from the first start to the last end;
        frames no interval covers get probability 0.

    Raises:
        MetricsError: no interval, or an interval that ends before it starts.
    """
    arr = np.asarray(list(intervals), dtype=np.int64).reshape(-1, 2)
    if arr.shape[0] == 0:
        raise MetricsError("no annotation interval")
    if np.any(arr[:, 1] < arr[:, 0]):
        bad = arr[np.argmax(arr[:, 1] < arr[:, 0])]
        raise MetricsError(f"annotation interval ends before it starts: [{bad[0]}, {bad[1]}]")
    lo, hi = int(arr[:, 0].min()), int(arr[:, 1].max())
    frames = np.arange(lo, hi + 1)
    diff = np.zeros(hi - lo + 2, dtype=np.int64)  # c_t by a difference array: O(M + span)
    np.add.at(diff, arr[:, 0] - lo, 1)
    np.add.at(diff, arr[:, 1] - lo + 1, -1)
    counts = np.cumsum(diff)[:-1].astype(float)
    return frames, counts / counts.sum()


def expected_annotation_time(intervals: Iterable[tuple[int, int]]) -> float:
    """E[T] = Σ t·P(T = t) in frames, with P normalised (SPEC §8).

    The result always lies within [min start, max end] of the intervals.

    Raises:
        MetricsError: see ``annotation_distribution``.
    """
    frames, prob = annotation_distribution(intervals)
    return float(np.dot(frames, prob))


def time_deviation_error(t_sle_frame: float, expected_frame: float, rate: float) -> float:
    """TDE = |t_SLE − E[T]| / f in seconds (both times in frames, f in Hz).

    Raises:
        MetricsError: a non-positive rate.
    """
    if not rate > 0:
        raise MetricsError(f"frame rate must be positive, got {rate}")
    return abs(float(t_sle_frame) - float(expected_frame)) / float(rate)


def normalise_style(value: str) -> str | None:
    """The canonical style name for an annotation spelling, or None when unknown."""
    return STYLE_ALIASES.get(str(value).strip().lower().replace("-", "_"))


def read_annotations(path: str | Path) -> pl.DataFrame:
    """Read and validate an annotation file (CSV or Parquet) into ``ANNOTATIONS_SCHEMA``.

    A file without an ``annotator`` column (the simulator's ``maneuvers.parquet``) is read as
    annotator ``"simulator"``. Styles are normalised to the full names of
    ``STYLE_ABBREVIATIONS`` (``OS``, ``overspeeding``, ... are all accepted).

    Args:
        path: ``.csv`` or ``.parquet`` file.

    Returns:
        The annotations table.

    Raises:
        AnnotationError: unreadable file, missing column, null or uncastable value, unknown
            style, or an interval that ends before it starts (naming the row and field).
    """
    path = Path(path)
    if not path.exists():
        raise AnnotationError(f"{path}: no such file")
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            raw = pl.read_parquet(path)
        elif path.suffix.lower() == ".csv":
            raw = pl.read_csv(path, infer_schema_length=10000)
        else:
            raise AnnotationError(f"{path}: unknown annotation format {path.suffix!r}")
    except (pl.exceptions.PolarsError, OSError, UnicodeDecodeError) as exc:
        first = str(exc).strip().splitlines()
        raise AnnotationError(f"{path}: cannot read: {first[0] if first else exc}") from exc
    return validate_annotations(raw, source=str(path))


def validate_annotations(raw: pl.DataFrame, source: str = "annotations") -> pl.DataFrame:
    """Cast an annotation table to ``ANNOTATIONS_SCHEMA`` and check every row.

    Args:
        raw: a table with ``episode_id, agent_id, style, start_frame, end_frame`` and optionally
            ``annotator``.
        source: name used in error messages.

    Returns:
        The validated table with canonical style names.

    Raises:
        AnnotationError: see ``read_annotations``.
    """
    df = raw
    if "annotator" not in df.columns:
        df = df.with_columns(pl.lit("simulator").alias("annotator"))
    for name, dtype in ANNOTATIONS_SCHEMA.items():
        if name not in df.columns:
            raise AnnotationError(f"{source}: missing column {name!r}")
        try:
            df = df.with_columns(pl.col(name).cast(dtype, strict=True))
        except pl.exceptions.PolarsError:
            bad = df.with_row_index("_row").filter(
                pl.col(name).cast(dtype, strict=False).is_null() & pl.col(name).is_not_null()
            )
            row = bad["_row"][0] if bad.height else "?"
            raise AnnotationError(
                f"{source}: row {row}: field {name!r}: cannot be read as {dtype}"
            ) from None
    df = df.select(list(ANNOTATIONS_SCHEMA)).with_row_index("_row")
    for name in ANNOTATIONS_SCHEMA:
        nulls = df.filter(pl.col(name).is_null())
        if nulls.height:
            raise AnnotationError(f"{source}: row {nulls['_row'][0]}: field {name!r} is empty")
    styles = [normalise_style(s) for s in df["style"].to_list()]
    if None in styles:
        i = styles.index(None)
        raise AnnotationError(
            f"{source}: row {i}: field 'style': unknown style {df['style'][i]!r} "
            f"(expected one of {sorted(STYLE_ALIASES)})"
        )
    df = df.with_columns(pl.Series("style", styles, dtype=pl.String()))
    backwards = df.filter(pl.col("end_frame") < pl.col("start_frame"))
    if backwards.height:
        r = backwards.row(0, named=True)
        raise AnnotationError(
            f"{source}: row {r['_row']}: field 'end_frame': {r['end_frame']} is before "
            f"start_frame {r['start_frame']}"
        )
    negative = df.filter(pl.col("start_frame") < 0)
    if negative.height:
        raise AnnotationError(
            f"{source}: row {negative['_row'][0]}: field 'start_frame': negative frame"
        )
    return df.drop("_row")


def group_maneuvers(annotations: pl.DataFrame) -> list[dict[str, Any]]:
    """Group annotators' intervals into maneuvers.

    Intervals of one (episode, agent, style) that overlap or touch, transitively, are one
    maneuver (different annotators marking the same event); disjoint ones are separate
    maneuvers (an agent's first and second lane change).

    Returns:
        One dict per maneuver: episode_id, agent_id, style, intervals (list of (start, end)),
        annotators (list).
    """
    out: list[dict[str, Any]] = []
    ordered = annotations.sort("episode_id", "agent_id", "style", "start_frame", "end_frame")
    for (ep, agent, style), g in ordered.group_by(
        ["episode_id", "agent_id", "style"], maintain_order=True
    ):
        current: dict[str, Any] | None = None
        reach = -1
        for annotator, s, e in g.select("annotator", "start_frame", "end_frame").iter_rows():
            if current is None or s > reach + 1:
                current = {
                    "episode_id": ep,
                    "agent_id": agent,
                    "style": style,
                    "intervals": [],
                    "annotators": [],
                }
                out.append(current)
                reach = e
            current["intervals"].append((int(s), int(e)))
            current["annotators"].append(annotator)
            reach = max(reach, e)
    return out


TDE_COLUMNS: dict[str, pl.DataType] = {
    "episode_id": pl.String(),
    "agent_id": pl.String(),
    "style": pl.String(),
    "n_annotators": pl.Int32(),
    "start_frame": pl.Int32(),
    "end_frame": pl.Int32(),
    "expected_frame": pl.Float64(),
    "t_sle_frame": pl.Int32(),
    "tde_s": pl.Float64(),
    "scored": pl.Boolean(),
    "reason": pl.String(),
}


def tde_per_maneuver(
    style_series: pl.DataFrame,
    annotations: pl.DataFrame,
    rate: float | Mapping[str, float] = DEFAULT_RATE_HZ,
    pad_s: float = DEFAULT_PAD_S,
) -> pl.DataFrame:
    """TDE of every annotated maneuver (SPEC §8).

    Args:
        style_series: per (episode_id, agent_id, frame) the columns ``sle_<style>`` (the
            engine's ``styles.style_series``).
        annotations: validated annotations (``validate_annotations``).
        rate: frame rate [Hz], one for all or one per episode.
        pad_s: padding [s] of each maneuver's reference span on both sides.

    Returns:
        One row per maneuver (``TDE_COLUMNS``); unscored maneuvers have null ``tde_s``,
        ``scored = False`` and the reason.

    Raises:
        MetricsError: ``style_series`` lacks a needed column, or a rate is not positive.
    """
    need = {"episode_id", "agent_id", "frame"}
    missing = need - set(style_series.columns)
    if missing:
        raise MetricsError(f"style series lacks column(s) {sorted(missing)}")
    if pad_s < 0:
        raise MetricsError(f"pad_s must be non-negative, got {pad_s}")
    rows: list[dict[str, Any]] = []
    series_by_agent = {
        key: g.sort("frame")
        for key, g in style_series.group_by(["episode_id", "agent_id"], maintain_order=True)
    }
    for m in group_maneuvers(annotations):
        ep, agent, style = m["episode_id"], m["agent_id"], m["style"]
        f = float(rate.get(ep, DEFAULT_RATE_HZ)) if isinstance(rate, Mapping) else float(rate)
        if not f > 0:
            raise MetricsError(f"episode {ep!r}: frame rate must be positive, got {f}")
        column = f"sle_{style}"
        if column not in style_series.columns:
            raise MetricsError(f"style series lacks column {column!r}")
        expected = expected_annotation_time(m["intervals"])
        start = min(s for s, _ in m["intervals"])
        end = max(e for _, e in m["intervals"])
        row: dict[str, Any] = {
            "episode_id": ep,
            "agent_id": agent,
            "style": style,
            "n_annotators": len(set(m["annotators"])),
            "start_frame": start,
            "end_frame": end,
            "expected_frame": expected,
            "t_sle_frame": None,
            "tde_s": None,
            "scored": False,
            "reason": None,
        }
        g = series_by_agent.get((ep, agent))
        if g is None:
            row["reason"] = "agent not in the tracks"
            rows.append(row)
            continue
        pad = round(pad_s * f)
        window = g.filter(pl.col("frame").is_between(start - pad, end + pad))
        sle = window[column].cast(pl.Float64).fill_null(float("nan")).to_numpy()
        if window.height == 0:
            row["reason"] = "no frame of the agent in the window"
        elif not np.isfinite(sle).any():
            row["reason"] = "SLE undefined in the window"
        else:
            frames = window["frame"].to_numpy()
            t_sle = int(frames[int(np.nanargmax(np.where(np.isfinite(sle), sle, -np.inf)))])
            row["t_sle_frame"] = t_sle
            row["tde_s"] = time_deviation_error(t_sle, expected, f)
            row["scored"] = True
        rows.append(row)
    return pl.DataFrame(rows, schema=TDE_COLUMNS)


def tde_summary(per_maneuver: pl.DataFrame) -> pl.DataFrame:
    """Mean TDE per style (OS, OT, SLC, W, in that order) and overall.

    Args:
        per_maneuver: the output of ``tde_per_maneuver``.

    Returns:
        Rows ``style, abbreviation, mean_tde_s, median_tde_s, n_scored, n_unscored``; a style
        with no scored maneuver has null TDE. The last row is ``overall`` (mean over all scored
        maneuvers).
    """
    rows = []
    styles = [*STYLE_ABBREVIATIONS, "overall"]
    for style in styles:
        sub = per_maneuver if style == "overall" else per_maneuver.filter(pl.col("style") == style)
        scored = sub.filter(pl.col("scored"))
        values = scored["tde_s"].to_numpy()
        rows.append(
            {
                "style": style,
                "abbreviation": STYLE_ABBREVIATIONS.get(style, "all"),
                "mean_tde_s": float(values.mean()) if values.size else None,
                "median_tde_s": float(np.median(values)) if values.size else None,
                "n_scored": int(scored.height),
                "n_unscored": int(sub.height - scored.height),
            }
        )
    return pl.DataFrame(
        rows,
        schema={
            "style": pl.String(),
            "abbreviation": pl.String(),
            "mean_tde_s": pl.Float64(),
            "median_tde_s": pl.Float64(),
            "n_scored": pl.Int64(),
            "n_unscored": pl.Int64(),
        },
    )


# --------------------------------------------------------------------------------------------
# Robustness
# --------------------------------------------------------------------------------------------


@dataclass
class RobustnessCurve:
    """Metrics of one evaluation repeated under increasing noise (SPEC §6).

    Attributes:
        kind: what the noise is added to (``"centrality"`` or ``"positions"``).
        table: one row per noise level: ``noise_level`` then one column per metric.
    """

    kind: str
    table: pl.DataFrame = field(default_factory=pl.DataFrame)


def robustness_curve(
    evaluate: Callable[[float], Mapping[str, float]],
    levels: Sequence[float] = (0.0, 1e-4, 1e-3, 1e-2, 1e-1),
    kind: str = "centrality",
) -> RobustnessCurve:
    """Run ``evaluate(level)`` at each noise level and collect its metrics as a curve.

    The caller's ``evaluate`` adds the noise (with its own seed), recomputes what depends on it
    and returns metrics by name (e.g. weighted accuracy, mean TDE); this function only orders,
    checks and tabulates, so it can wrap any evaluation.

    Args:
        evaluate: level -> {metric name: value}; every level must return the same names.
        levels: noise levels (the paper's ε ∈ {1e-4, …, 1e-1}; 0 gives the clean reference).
        kind: label of the noise kind, kept with the curve.

    Returns:
        The curve.

    Raises:
        MetricsError: no level, a negative level, or metrics that differ between levels.
    """
    if not levels:
        raise MetricsError("no noise level")
    rows: list[dict[str, float]] = []
    names: list[str] | None = None
    for level in sorted(float(v) for v in levels):
        if level < 0:
            raise MetricsError(f"noise level must be non-negative, got {level}")
        metrics = dict(evaluate(level))
        if names is None:
            names = list(metrics)
        elif set(metrics) != set(names):
            raise MetricsError(
                f"noise level {level}: metrics {sorted(metrics)} differ from {sorted(names)}"
            )
        rows.append({"noise_level": level, **{k: float(metrics[k]) for k in names}})
    return RobustnessCurve(kind=kind, table=pl.DataFrame(rows))
