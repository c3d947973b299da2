"""Annotation files and the expected annotation time E[T] of SPEC §8.

Annotation files (``schemas/parquet/annotations.md``): one row per (annotator, episode, agent,
style, start frame, end frame), CSV or Parquet, with an optional ``event_frame`` (the frame,
fractional, of an instantaneous event inside the interval, e.g. a lane-boundary crossing). The
simulator's ``maneuvers.parquet`` (no ``annotator`` column) is read as the single annotator
``"simulator"``. A lane-change event table (``t_cross, t_start, t_end, confirmed`` in seconds,
as in ``ngsim_arterial/lane_changes.csv``) is read as annotator ``"lane_geometry"``: its
confirmed rows become ``sudden_lane_change`` intervals [t_start, t_end] with the crossing as
their event frame.

Maneuvers (``group_maneuvers``): one annotator's intervals are never merged with each other —
each is its own maneuver, however close two of them lie. An interval of another annotator that
overlaps or touches a maneuver joins it (several people marking the same event, the paper's
Algorithm 1); a maneuver takes at most one interval per annotator.

E[T] (``expected_annotation_time``): c_t counts the intervals that contain frame t,
P(T = t) = c_t / Σ_u c_u (the **normalised** Algorithm 1; the paper's line 10 omits the
division) and E[T] = Σ t·P(T = t).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stylepredict.evaluation.scores import MetricsError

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
DEFAULT_RATE_HZ = 10.0  # [Hz] frame rate when none is given (SPEC §1)
LANE_GEOMETRY_ANNOTATOR = "lane_geometry"  # annotator name of a lane-change event table
LANE_CHANGE_EVENT_COLUMNS = ("episode_id", "agent_id", "t_cross", "t_start", "t_end", "confirmed")

ANNOTATIONS_SCHEMA: dict[str, pl.DataType] = {
    "annotator": pl.String(),
    "episode_id": pl.String(),
    "agent_id": pl.String(),
    "style": pl.String(),
    "start_frame": pl.Int32(),
    "end_frame": pl.Int32(),
    "event_frame": pl.Float64(),
}
#: Columns that may be absent (filled: annotator "simulator", event_frame null).
OPTIONAL_COLUMNS = ("annotator", "event_frame")


class AnnotationError(MetricsError):
    """An annotation file breaks its schema; the message names the file, row and field."""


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


def normalise_style(value: str) -> str | None:
    """The canonical style name for an annotation spelling, or None when unknown."""
    return STYLE_ALIASES.get(str(value).strip().lower().replace("-", "_"))


def read_annotations(path: str | Path, rate: float = DEFAULT_RATE_HZ) -> pl.DataFrame:
    """Read and validate an annotation file (CSV or Parquet) into ``ANNOTATIONS_SCHEMA``.

    A file without an ``annotator`` column (the simulator's ``maneuvers.parquet``) is read as
    annotator ``"simulator"``. A lane-change event table (``LANE_CHANGE_EVENT_COLUMNS``) is
    converted by ``lane_change_events_as_annotations``. Styles are normalised to the full names
    of ``STYLE_ABBREVIATIONS`` (``OS``, ``overspeeding``, ... are all accepted).

    Args:
        path: ``.csv`` or ``.parquet`` file.
        rate: frame rate [Hz] that turns a lane-change event table's seconds into frames.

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
            # ids as written ("007" stays "007", as the tracks' ids do)
            header = pl.read_csv(path, n_rows=0).columns
            ids = {c: pl.String for c in header if c in ("episode_id", "agent_id")}
            raw = pl.read_csv(path, infer_schema_length=10000, schema_overrides=ids)
        else:
            raise AnnotationError(f"{path}: unknown annotation format {path.suffix!r}")
    except (pl.exceptions.PolarsError, OSError, UnicodeDecodeError) as exc:
        first = str(exc).strip().splitlines()
        raise AnnotationError(f"{path}: cannot read: {first[0] if first else exc}") from exc
    if set(LANE_CHANGE_EVENT_COLUMNS) <= set(raw.columns) and "start_frame" not in raw.columns:
        raw = lane_change_events_as_annotations(raw, rate=rate, source=str(path))
    return validate_annotations(raw, source=str(path))


def lane_change_events_as_annotations(
    events: pl.DataFrame, rate: float = DEFAULT_RATE_HZ, source: str = "lane changes"
) -> pl.DataFrame:
    """Confirmed lane-change events (seconds) as annotation rows with an event frame.

    Args:
        events: ``episode_id, agent_id, t_cross, t_start, t_end, confirmed`` (times in s,
            ``frame = t · rate``; on the input's own axis, ``annotations_on_tracks_axis``).
        rate: frame rate [Hz].
        source: name used in error messages.

    Returns:
        One ``sudden_lane_change`` row per confirmed event, annotator ``"lane_geometry"``,
        interval [round(t_start·rate), round(t_end·rate)], event frame t_cross·rate.

    Raises:
        AnnotationError: a missing column, a non-positive rate or an unreadable value.
    """
    missing = [c for c in LANE_CHANGE_EVENT_COLUMNS if c not in events.columns]
    if missing:
        raise AnnotationError(f"{source}: missing column {missing[0]!r}")
    if not rate > 0:
        raise AnnotationError(f"{source}: frame rate must be positive, got {rate}")
    try:
        confirmed = events.with_columns(
            pl.col("confirmed").cast(pl.String).str.to_lowercase().is_in(["true", "1"])
        ).filter(pl.col("confirmed"))
        return confirmed.select(
            pl.lit(LANE_GEOMETRY_ANNOTATOR).alias("annotator"),
            pl.col("episode_id").cast(pl.String),
            pl.col("agent_id").cast(pl.String),
            pl.lit("sudden_lane_change").alias("style"),
            (pl.col("t_start").cast(pl.Float64) * rate).round().cast(pl.Int32).alias("start_frame"),
            (pl.col("t_end").cast(pl.Float64) * rate).round().cast(pl.Int32).alias("end_frame"),
            (pl.col("t_cross").cast(pl.Float64) * rate).alias("event_frame"),
        )
    except pl.exceptions.PolarsError as exc:
        first = str(exc).strip().splitlines()
        raise AnnotationError(f"{source}: cannot read the lane-change times: {first[0]}") from None


def annotations_on_tracks_axis(
    annotations: pl.DataFrame, origins: Mapping[str, float], rates: Mapping[str, float] | float
) -> pl.DataFrame:
    """Annotation frames moved from the input's own time axis onto the tracks grid.

    Annotation frames (and a lane-change table's seconds) are on the time axis of the file the
    tracks were read from, the axis of ``stylepredict detect``'s events (``frame = t · rate``).
    The tracks table counts each episode from its first frame (SPEC §1); ``origins`` (from
    ``stylepredict.ingest.read_input``) says where that frame lies on the input's axis, so an
    annotated frame f is tracks frame ``f − origin · rate``. Episodes without an origin are
    unchanged (a log, a simulated episode, a tracks table starting at 0).

    Args:
        annotations: an ``ANNOTATIONS_SCHEMA`` table.
        origins: per episode, the input time [s] of the tracks' ``t = 0``.
        rates: the tracks' frame rate [Hz], per episode (the engine's ``rates``) or one for all.

    Returns:
        The table with ``start_frame`` and ``end_frame`` shifted by the same whole number of
        frames (``origin · rate`` rounded, halves up) and ``event_frame`` shifted exactly;
        frames before the track's start become negative (the TDE window is clipped to the
        agent's frames).
    """
    if not origins or annotations.height == 0:
        return annotations
    rate_of = rates if isinstance(rates, Mapping) else {}
    default_rate = float(rates) if not isinstance(rates, Mapping) else DEFAULT_RATE_HZ
    shifts = {
        ep: float(origin) * float(rate_of.get(ep, default_rate)) for ep, origin in origins.items()
    }
    # one whole number of frames per episode for both ends (an interval keeps its length;
    # half a frame rounds up), the event frame moved exactly
    whole = {ep: float(math.floor(v + 0.5)) for ep, v in shifts.items()}
    shift = pl.col("episode_id").replace_strict(shifts, default=0.0, return_dtype=pl.Float64)
    frames = pl.col("episode_id").replace_strict(whole, default=0.0, return_dtype=pl.Float64)
    return annotations.with_columns(
        (pl.col("start_frame") - frames).cast(pl.Int32),
        (pl.col("end_frame") - frames).cast(pl.Int32),
        (pl.col("event_frame") - shift).cast(pl.Float64),
    )


def validate_annotations(raw: pl.DataFrame, source: str = "annotations") -> pl.DataFrame:
    """Cast an annotation table to ``ANNOTATIONS_SCHEMA`` and check every row.

    Args:
        raw: a table with ``episode_id, agent_id, style, start_frame, end_frame`` and optionally
            ``annotator`` and ``event_frame``.
        source: name used in error messages.

    Returns:
        The validated table with canonical style names.

    Raises:
        AnnotationError: see ``read_annotations``; also an event frame outside its interval.
    """
    df = raw
    if "annotator" not in df.columns:
        df = df.with_columns(pl.lit("simulator").alias("annotator"))
    if "event_frame" not in df.columns:
        df = df.with_columns(pl.lit(None, dtype=pl.Float64).alias("event_frame"))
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
        if name in OPTIONAL_COLUMNS[1:]:
            continue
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
    outside = df.filter(
        pl.col("event_frame").is_not_null()
        & (
            ~pl.col("event_frame").is_finite()
            | (pl.col("event_frame") < pl.col("start_frame") - 1)
            | (pl.col("event_frame") > pl.col("end_frame") + 1)
        )
    )
    if outside.height:
        r = outside.row(0, named=True)
        raise AnnotationError(
            f"{source}: row {r['_row']}: field 'event_frame': {r['event_frame']} is not within "
            f"one frame of its interval [{r['start_frame']}, {r['end_frame']}]"
        )
    return df.drop("_row")


def group_maneuvers(annotations: pl.DataFrame) -> list[dict[str, Any]]:
    """Group annotators' intervals into maneuvers (see the module docstring).

    Args:
        annotations: validated annotations (``validate_annotations``).

    Returns:
        One dict per maneuver: ``episode_id, agent_id, style, intervals`` (list of (start,
        end)), ``annotators`` (list, one per interval) and ``event_frames`` (the intervals'
        event frames that are not null).
    """
    out: list[dict[str, Any]] = []
    ordered = annotations.sort("episode_id", "agent_id", "style", "start_frame", "end_frame")
    has_event = "event_frame" in ordered.columns
    for (ep, agent, style), g in ordered.group_by(
        ["episode_id", "agent_id", "style"], maintain_order=True
    ):
        open_maneuvers: list[dict[str, Any]] = []
        cols = ["annotator", "start_frame", "end_frame"] + (["event_frame"] if has_event else [])
        for values in g.select(cols).iter_rows():
            annotator, s, e = values[0], int(values[1]), int(values[2])
            event = values[3] if has_event else None
            home = None
            for m in open_maneuvers:
                if annotator not in m["annotators"] and s <= m["_reach"] + 1:
                    home = m
                    break
            if home is None:
                home = {
                    "episode_id": ep,
                    "agent_id": agent,
                    "style": style,
                    "intervals": [],
                    "annotators": [],
                    "event_frames": [],
                    "_reach": e,
                }
                open_maneuvers.append(home)
                out.append(home)
            home["intervals"].append((s, e))
            home["annotators"].append(annotator)
            if event is not None:
                home["event_frames"].append(float(event))
            home["_reach"] = max(home["_reach"], e)
    for m in out:
        del m["_reach"]
    return out
