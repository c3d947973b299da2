"""Event-level scoring of detected events against reference events, beside chance references.

A reference event has a moment ``t_ref`` (a lane-boundary crossing, a lane-index flip, a passing
moment) and a span ``[t_start, t_end]``; its scoring window is the span widened by ``pad_s`` on
both sides and clipped to the agent's track. For every reference event, the detection of the
same agent and style nearest to ``t_ref`` inside the window gives ``dt = t_detect − t_ref``.

- **recall**: the share of reference events with ``|dt| ≤ recall_tol_s`` (default 1 s);
- **median |dt|**: over all reference events, a reference without a detection in its window
  counting as infinitely far (so it is infinite when more than half are missed), and over the
  matched ones only (``median_abs_dt_matched``);
- **precision**: the share of detections with a reference event of the same agent and style
  within ``precision_tol_s`` (default 1.5 s); detections within that distance of an *ambiguous*
  reference (a candidate the annotation could neither confirm nor reject) are left out of it and
  counted.
- **direction agreement** (where the references have a ``direction`` column): of the
  references found within the recall tolerance where the reference and its matched detection
  both state ``left`` or ``right``, the share that agree.

Chance references, exact expectations rather than draws, on the same windows (the first two
from ``stylepredict.detection.chance``, shared with the time deviation error):

- ``random``: a frame drawn uniformly from the window (recall = mean probability of landing within
  the tolerance; median |dt| = median over references of the expected |dt|);
- ``centre``: the window's centre, where every reference has a span (``t_end > t_start``;
  else NaN): a reference given as a moment alone has its window centred on the answer;
- ``random_precision``: each detection moved to a uniformly drawn frame of its agent's track.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import polars as pl

from stylepredict.detection.chance import random_frame_expectation, window_centre_error
from stylepredict.detection.schema import DIRECTIONS
from stylepredict.errors import ConfigError

REFERENCE_SCHEMA: dict[str, pl.DataType] = {
    "episode_id": pl.String(),
    "agent_id": pl.String(),
    "style": pl.String(),
    "t_ref": pl.Float64(),
    "t_start": pl.Float64(),
    "t_end": pl.Float64(),
}
DEFAULT_RECALL_TOL_S = 1.0  # [s]
DEFAULT_PRECISION_TOL_S = 1.5  # [s]
DEFAULT_PAD_S = 2.0  # [s] scoring window = reference span ± this


@dataclass(frozen=True)
class EventScore:
    """Scores of one detector on one style (see the module docstring)."""

    style: str
    n_reference: int
    n_detected: int
    recall: float
    precision: float
    n_precision_excluded: int
    median_abs_dt: float
    median_abs_dt_matched: float
    mean_signed_dt: float
    n_matched: int
    recall_random: float
    median_abs_dt_random: float
    recall_centre: float
    median_abs_dt_centre: float
    precision_random: float
    #: references found within the recall tolerance where both the reference and its matched
    #: detection state a direction (left/right)
    n_direction: int = 0
    #: the share of those whose nearest detection has the same direction (NaN: none)
    direction_agreement: float = math.nan

    def as_dict(self) -> dict[str, Any]:
        """The scores as JSON-ready data (infinities and NaN become null)."""
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in asdict(self).items()
        }


def empty_references() -> pl.DataFrame:
    """A reference table with no rows."""
    return pl.DataFrame(schema=REFERENCE_SCHEMA)


def _track_times(tracks: pl.DataFrame) -> dict[tuple[str, str], np.ndarray]:
    df = tracks.select(
        pl.col("episode_id").cast(pl.String), pl.col("agent_id").cast(pl.String), "t"
    ).sort("episode_id", "agent_id", "t")
    t = df["t"].to_numpy()
    spans = (
        df.with_row_index("_row")
        .group_by(["episode_id", "agent_id"], maintain_order=True)
        .agg(pl.col("_row").first().alias("start"), pl.len().alias("n"))
    )
    return {
        (ep, ag): t[start : start + n] for ep, ag, start, n in spans.iter_rows()
    }  # one sort and slices of it, not one frame per agent


def _by_agent(df: pl.DataFrame, column: str) -> dict[tuple[str, str], np.ndarray]:
    out: dict[tuple[str, str], list[float]] = {}
    for ep, ag, v in df.select("episode_id", "agent_id", column).iter_rows():
        out.setdefault((ep, ag), []).append(v)
    return {k: np.sort(np.asarray(v, dtype=np.float64)) for k, v in out.items()}


def _reference_windows(
    ref: pl.DataFrame, times: dict[tuple[str, str], np.ndarray], pad_s: float
) -> Iterator[tuple[str, str, float, np.ndarray]]:
    """Per reference row: episode, agent, ``t_ref`` and the frame times of its scoring window
    (the span ± ``pad_s`` clipped to the track; the frame nearest ``t_ref`` where none is in
    it)."""
    for ep, ag, t_ref, t0, t1 in ref.select(
        "episode_id", "agent_id", "t_ref", "t_start", "t_end"
    ).iter_rows():
        frames = times.get((ep, ag))
        if frames is None or frames.size == 0:
            raise ConfigError(f"reference event of {ep}/{ag} has no track")
        lo, hi = t0 - pad_s, t1 + pad_s
        window = frames[(frames >= lo - 1e-9) & (frames <= hi + 1e-9)]
        if window.size == 0:
            window = frames[[np.argmin(np.abs(frames - t_ref))]]
        yield ep, ag, t_ref, window


def _nearest_index(detections: np.ndarray, window: np.ndarray, t_ref: float) -> int:
    """The index (into the sorted ``detections``) of the one nearest ``t_ref`` inside
    ``window``; −1 where none is inside."""
    inside = np.flatnonzero((detections >= window[0] - 1e-9) & (detections <= window[-1] + 1e-9))
    if inside.size == 0:
        return -1
    return int(inside[np.argmin(np.abs(detections[inside] - t_ref))])


def _directions_by_agent(det: pl.DataFrame, column: str = "t") -> dict[tuple[str, str], np.ndarray]:
    """Per agent, the rows' directions in the order of their sorted times (``_by_agent`` of
    ``column``)."""
    times: dict[tuple[str, str], list[float]] = {}
    sides: dict[tuple[str, str], list[str | None]] = {}
    for ep, ag, t, d in det.select("episode_id", "agent_id", column, "direction").iter_rows():
        times.setdefault((ep, ag), []).append(t)
        sides.setdefault((ep, ag), []).append(d)
    # the order np.sort gives the times (NaN last), equal times in their input order
    return {
        k: np.asarray(sides[k], dtype=object)[
            np.argsort(np.asarray(t, dtype=np.float64), kind="stable")
        ]
        for k, t in times.items()
    }


TRUE, AMBIGUOUS, FALSE = "true", "ambiguous", "false"  # a detection's verdict
FOUND, OUTSIDE, NONE = "found", "outside", "none"  # a reference's: within the tolerance or not


def _verdict(t: float, refs: np.ndarray, ambiguous: np.ndarray, tol_s: float) -> str:
    """A detection at ``t`` against its agent's reference and ambiguous times: ``true`` within
    ``tol_s`` of a reference, else ``ambiguous`` within it of an ambiguous one, else ``false``
    (precision counts the true among the true and false)."""
    if refs.size and np.min(np.abs(refs - t)) <= tol_s + 1e-9:
        return TRUE
    if ambiguous.size and np.min(np.abs(ambiguous - t)) <= tol_s + 1e-9:
        return AMBIGUOUS
    return FALSE


def _check_tolerances(*values: float) -> None:
    """Refuse a negative tolerance or padding."""
    if min(values) < 0:
        raise ConfigError("tolerances and padding must be ≥ 0 s")


@dataclass(frozen=True)
class _Match:
    """A reference and the detection matched with it (``t_detect`` None: none in its window)."""

    episode_id: str
    agent_id: str
    t_ref: float
    window: np.ndarray
    direction_ref: str | None
    t_detect: float | None
    direction_detected: str | None


def _matches(
    ref: pl.DataFrame, det: pl.DataFrame, tracks: pl.DataFrame, pad_s: float
) -> Iterator[_Match]:
    """Per reference row of ``ref`` (one style), in order: the detection of ``det`` (the same
    style) nearest ``t_ref`` inside its scoring window, as the scores count it."""
    det_t = _by_agent(det, "t")
    det_dirs = _directions_by_agent(det) if "direction" in det.columns else {}
    ref_dirs = ref["direction"].to_list() if "direction" in ref.columns else [None] * ref.height
    for (ep, ag, t_ref, window), ref_dir in zip(
        _reference_windows(ref, _track_times(tracks), pad_s), ref_dirs, strict=True
    ):
        cand = det_t.get((ep, ag), np.zeros(0))
        k = _nearest_index(cand, window, t_ref)
        if k < 0 or not math.isfinite(float(cand[k]) - t_ref):
            yield _Match(ep, ag, t_ref, window, ref_dir, None, None)
            continue
        side = det_dirs[ep, ag][k] if (ep, ag) in det_dirs else None
        yield _Match(ep, ag, t_ref, window, ref_dir, float(cand[k]), side)


def _check_references(references: pl.DataFrame) -> None:
    """Refuse a reference table without the columns of ``REFERENCE_SCHEMA``."""
    missing = [c for c in REFERENCE_SCHEMA if c not in references.columns]
    if missing:
        raise ConfigError(f"reference events lack column(s) {', '.join(missing)}")


def nearest_offsets(
    events: pl.DataFrame,
    references: pl.DataFrame,
    tracks: pl.DataFrame,
    style: str,
    *,
    reference_style: str | None = None,
    pad_s: float = DEFAULT_PAD_S,
) -> np.ndarray:
    """Per reference event of the style, ``t_detect − t_ref`` [s] of the nearest detection in
    its scoring window, as ``score_events`` matches them (NaN: no detection in the window).

    Args:
        events, references, tracks, style, reference_style, pad_s: as for ``score_events``.

    Returns:
        One signed offset per reference row of the style, in the references' order.

    Raises:
        ConfigError: a reference table without its columns, or a reference whose agent has no
            track.
    """
    _check_references(references)
    ref = references.filter(pl.col("style") == (reference_style or style))
    det = events.filter(pl.col("style") == style)
    return np.array(
        [
            math.nan if m.t_detect is None else m.t_detect - m.t_ref
            for m in _matches(ref, det, tracks, pad_s)
        ],
        dtype=np.float64,
    )


def _nearest_of(
    times: dict[tuple[str, str], np.ndarray],
    sides: dict[tuple[str, str], np.ndarray],
    key: tuple[str, str],
    t: float,
) -> tuple[float, str | None] | None:
    """The time nearest ``t`` among an agent's (``_by_agent``) and its side
    (``_directions_by_agent``, None where not stated); None where the agent has none."""
    got = times.get(key)
    if got is None or got.size == 0:
        return None
    j = int(np.argmin(np.abs(got - t)))
    return float(got[j]), (sides[key][j] if key in sides else None)


def _ambiguous_by_agent(
    ambiguous: pl.DataFrame | None, style: str
) -> dict[tuple[str, str], np.ndarray]:
    """The ambiguous references' times of one style per agent (none: an empty mapping)."""
    if ambiguous is None or ambiguous.height == 0:
        return {}
    return _by_agent(ambiguous.filter(pl.col("style") == style), "t_ref")


MATCH_SCHEMA: dict[str, pl.DataType] = {
    "kind": pl.String(),  # reference | detection
    "episode_id": pl.String(),
    "agent_id": pl.String(),
    "style": pl.String(),
    "t_ref": pl.Float64(),  # the reference's moment; a detection's nearest reference (null: none)
    "t_detect": pl.Float64(),  # a reference's matched detection (null: none in its window)
    "dt": pl.Float64(),  # t_detect − t_ref
    "outcome": pl.String(),  # found | outside | none; true | ambiguous | false
    "direction_ref": pl.String(),
    "direction_detected": pl.String(),
}


def match_events(
    events: pl.DataFrame,
    references: pl.DataFrame,
    tracks: pl.DataFrame,
    style: str,
    *,
    reference_style: str | None = None,
    ambiguous: pl.DataFrame | None = None,
    recall_tol_s: float = DEFAULT_RECALL_TOL_S,
    precision_tol_s: float = DEFAULT_PRECISION_TOL_S,
    pad_s: float = DEFAULT_PAD_S,
) -> pl.DataFrame:
    """What ``score_events`` counts, one row per reference and per detection (``MATCH_SCHEMA``).

    A ``reference`` row gives the detection it is matched with (the nearest inside its window,
    as ``score_events`` matches them) and its outcome: ``found`` within ``recall_tol_s``,
    ``outside`` beyond it, ``none`` without a detection in the window. A ``detection`` row
    gives its agent's nearest reference of the style and its verdict: ``true`` within
    ``precision_tol_s`` of one, ``ambiguous`` within it of an ambiguous reference only (left
    out of precision; its ``t_ref`` and ``direction_ref`` are then that ambiguous
    reference's), ``false`` otherwise. The found references are recall's hits, the true
    detections precision's, the ambiguous ones ``n_precision_excluded``.

    Args:
        events, references, tracks, style, reference_style, ambiguous, recall_tol_s,
            precision_tol_s, pad_s: as for ``score_events``.

    Returns:
        The references' rows in their order, then the detections' in theirs.

    Raises:
        ConfigError: as ``score_events``.
    """
    _check_tolerances(recall_tol_s, precision_tol_s, pad_s)
    _check_references(references)
    ref_style = reference_style or style
    ref = references.filter(pl.col("style") == ref_style)
    det = events.filter(pl.col("style") == style)
    rows: list[tuple[Any, ...]] = []
    for m in _matches(ref, det, tracks, pad_s):
        head = ("reference", m.episode_id, m.agent_id, ref_style, m.t_ref)
        if m.t_detect is None:
            rows.append((*head, None, None, NONE, m.direction_ref, None))
            continue
        dt = m.t_detect - m.t_ref
        outcome = FOUND if abs(dt) <= recall_tol_s + 1e-9 else OUTSIDE
        rows.append((*head, m.t_detect, dt, outcome, m.direction_ref, m.direction_detected))
    ref_t = _by_agent(ref, "t_ref")
    ref_sides = _directions_by_agent(ref, "t_ref") if "direction" in ref.columns else {}
    amb_t = _ambiguous_by_agent(ambiguous, ref_style)
    amb_sides = (
        _directions_by_agent(ambiguous.filter(pl.col("style") == ref_style), "t_ref")
        if ambiguous is not None and "direction" in ambiguous.columns
        else {}
    )
    has_dir = "direction" in det.columns
    for ep, ag, t, side in det.select(
        "episode_id", "agent_id", "t", pl.col("direction") if has_dir else pl.lit(None)
    ).iter_rows():
        key = (ep, ag)
        empty = np.zeros(0)
        verdict = _verdict(t, ref_t.get(key, empty), amb_t.get(key, empty), precision_tol_s)
        # the reference it is judged by: the ambiguous one that leaves it out of precision
        near = (
            _nearest_of(amb_t, amb_sides, key, t)
            if verdict == AMBIGUOUS
            else _nearest_of(ref_t, ref_sides, key, t)
        )
        if near is None:
            rows.append(("detection", ep, ag, style, None, t, None, verdict, None, side))
            continue
        t_near, near_side = near
        rows.append(("detection", ep, ag, style, t_near, t, t - t_near, verdict, near_side, side))
    return pl.DataFrame(rows, schema=MATCH_SCHEMA, orient="row")


def score_events(
    events: pl.DataFrame,
    references: pl.DataFrame,
    tracks: pl.DataFrame,
    style: str,
    *,
    reference_style: str | None = None,
    ambiguous: pl.DataFrame | None = None,
    recall_tol_s: float = DEFAULT_RECALL_TOL_S,
    precision_tol_s: float = DEFAULT_PRECISION_TOL_S,
    pad_s: float = DEFAULT_PAD_S,
) -> EventScore:
    """Score the detections of one style against reference events.

    Args:
        events: an events table (``stylepredict.detection.schema``).
        references: ``REFERENCE_SCHEMA`` rows.
        tracks: the tracks the events were detected on (gives every agent's frames).
        style: the detected style to score.
        reference_style: the reference style to score against (default: ``style``).
        ambiguous: reference rows that are neither true nor false (see the module docstring).
        recall_tol_s, precision_tol_s, pad_s: tolerances and window padding [s].

    Returns:
        The ``EventScore``.

    Raises:
        ConfigError: a negative tolerance or a reference table without its columns.
    """
    _check_tolerances(recall_tol_s, precision_tol_s, pad_s)
    _check_references(references)
    ref = references.filter(pl.col("style") == (reference_style or style))
    det = events.filter(pl.col("style") == style)
    times = _track_times(tracks)
    ref_t = _by_agent(ref, "t_ref")
    amb_t = _ambiguous_by_agent(ambiguous, reference_style or style)
    abs_dt: list[float] = []
    signed: list[float] = []
    p_random: list[float] = []
    e_random: list[float] = []
    centre: list[float] = []
    n_direction = agree = 0  # references' directions (where stated) against their matches'
    spans = bool((ref["t_end"] > ref["t_start"]).all())
    for m in _matches(ref, det, tracks, pad_s):
        expected, within = random_frame_expectation(m.window, m.t_ref, tol_s=recall_tol_s)
        p_random.append(within)
        e_random.append(expected)
        if spans:
            centre.append(window_centre_error(m.window, m.t_ref))
        if m.t_detect is None:
            abs_dt.append(math.inf)
            continue
        dt = m.t_detect - m.t_ref
        abs_dt.append(abs(dt))
        signed.append(dt)
        sides = (m.direction_ref, m.direction_detected)
        if all(d in DIRECTIONS for d in sides) and abs(dt) <= recall_tol_s + 1e-9:
            n_direction += 1
            agree += sides[0] == sides[1]
    n_ref = ref.height
    a = np.asarray(abs_dt)
    matched = a[np.isfinite(a)]
    hits = 0
    counted = 0
    excluded = 0
    p_rand_det: list[float] = []
    for ep, ag, t in det.select("episode_id", "agent_id", "t").iter_rows():
        refs = ref_t.get((ep, ag), np.zeros(0))
        verdict = _verdict(t, refs, amb_t.get((ep, ag), np.zeros(0)), precision_tol_s)
        if verdict == AMBIGUOUS:
            excluded += 1
            continue
        counted += 1
        hits += verdict == TRUE
        frames = times.get((ep, ag), np.zeros(0))
        if frames.size and refs.size:
            near = np.min(np.abs(frames[:, None] - refs[None, :]), axis=1) <= precision_tol_s
            p_rand_det.append(float(near.mean()))
        else:
            p_rand_det.append(0.0)

    def _median(v: np.ndarray) -> float:
        return float(np.median(v)) if v.size else math.nan

    return EventScore(
        style=style,
        n_reference=n_ref,
        n_detected=det.height,
        recall=float(np.mean(a <= recall_tol_s + 1e-9)) if n_ref else math.nan,
        precision=hits / counted if counted else math.nan,
        n_precision_excluded=excluded,
        median_abs_dt=_median(a),
        median_abs_dt_matched=_median(matched),
        mean_signed_dt=float(np.mean(signed)) if signed else math.nan,
        n_matched=int(matched.size),
        recall_random=float(np.mean(p_random)) if p_random else math.nan,
        median_abs_dt_random=_median(np.asarray(e_random)),
        recall_centre=float(np.mean(np.asarray(centre) <= recall_tol_s + 1e-9))
        if centre
        else math.nan,
        median_abs_dt_centre=_median(np.asarray(centre)),
        precision_random=float(np.mean(p_rand_det)) if p_rand_det else math.nan,
        n_direction=n_direction,
        direction_agreement=agree / n_direction if n_direction else math.nan,
    )


WILSON_Z = 1.959963984540054  # [-] the standard normal quantile of a two-sided 95 % interval


def wilson_interval(successes: int, trials: int, z: float = WILSON_Z) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default).

    Args:
        successes: the number of successes k.
        trials: the number of trials n (``(nan, nan)`` when 0).
        z: the normal quantile.

    Returns:
        ``(low, high)``.

    Raises:
        ConfigError: k outside [0, n].
    """
    if not 0 <= successes <= trials:
        raise ConfigError(f"Wilson interval needs 0 ≤ k ≤ n, got k={successes}, n={trials}")
    if trials == 0:
        return math.nan, math.nan
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def score_counts(score: EventScore) -> dict[str, int]:
    """The counts behind a score's recall and precision.

    Returns:
        ``recall_hits, n_reference, precision_hits, precision_counted``.
    """
    counted = score.n_detected - score.n_precision_excluded
    recall_hits = round(score.recall * score.n_reference) if score.n_reference else 0
    precision_hits = round(score.precision * counted) if counted else 0
    return {
        "recall_hits": recall_hits,
        "n_reference": score.n_reference,
        "precision_hits": precision_hits,
        "precision_counted": counted,
    }


def score_intervals(score: EventScore) -> dict[str, tuple[float, float]]:
    """Wilson 95 % intervals of a score's recall and precision (``recall_ci``, ``precision_ci``).

    They treat every reference (detection) as an independent trial. The lane changes of one
    vehicle, or of one busy episode, are not independent, so on simulated scenes with many events
    per vehicle they are narrower than a resampling of vehicles would give."""
    c = score_counts(score)
    return {
        "recall_ci": wilson_interval(c["recall_hits"], c["n_reference"]),
        "precision_ci": wilson_interval(c["precision_hits"], c["precision_counted"]),
    }


def score_cells(score: EventScore) -> tuple[str, str]:
    """Recall and precision as report cells: ``0.71 (10/14) [0.45, 0.88]`` (Wilson 95 %)."""
    c = score_counts(score)
    ci = score_intervals(score)

    def cell(value: float, k: int, n: int, lo_hi: tuple[float, float]) -> str:
        if n == 0:
            return "– (0/0)"
        return f"{value:.2f} ({k}/{n}) [{lo_hi[0]:.2f}, {lo_hi[1]:.2f}]"

    return (
        cell(score.recall, c["recall_hits"], c["n_reference"], ci["recall_ci"]),
        cell(score.precision, c["precision_hits"], c["precision_counted"], ci["precision_ci"]),
    )


def direction_cell(score: EventScore) -> str:
    """The direction agreement as a report cell, ``k/n`` (``–`` where no match states a side
    on both ends)."""
    if not score.n_direction:
        return "–"
    return f"{round(score.direction_agreement * score.n_direction)}/{score.n_direction}"
