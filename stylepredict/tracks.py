"""The canonical tracks table: schema, validation, resampling, velocities, Parquet/CSV I/O.

Everything downstream consumes one table (SPEC §1), one row per (episode, frame, agent):

    episode_id str · frame int32 · t float64 [s] · agent_id str · x, y float64 [m]
    vx, vy float64 [m/s] (nullable) · agent_type str (nullable) · lane int16 (nullable)

Sources deliver asynchronous stamps. ``resample`` puts each track on the episode's fixed grid
(default 10 Hz) by linear interpolation, never across a gap longer than ``max_gap`` (default
0.5 s) and never extrapolating. ``lane`` and ``agent_type`` are not interpolated: a grid point
takes the value of the nearer of its two bracketing stamps.

Episode metadata (rate, source file, topic, content hash) travels in the Parquet file's
key-value metadata under ``stylepredict.episodes`` as JSON (see ``write_tracks``).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import polars as pl

from stylepredict.errors import TracksError

DEFAULT_RATE_HZ = 10.0  # [Hz] the episode grid (SPEC §1)
DEFAULT_MAX_GAP_S = 0.5  # [s] never interpolate across a longer gap (SPEC §1)
METADATA_KEY = "stylepredict.episodes"

TRACKS_SCHEMA: dict[str, pl.DataType] = {
    "episode_id": pl.String(),
    "frame": pl.Int32(),
    "t": pl.Float64(),
    "agent_id": pl.String(),
    "x": pl.Float64(),
    "y": pl.Float64(),
    "vx": pl.Float64(),
    "vy": pl.Float64(),
    "agent_type": pl.String(),
    "lane": pl.Int16(),
}
TRACK_COLUMNS: tuple[str, ...] = tuple(TRACKS_SCHEMA)
REQUIRED_COLUMNS: tuple[str, ...] = ("episode_id", "frame", "t", "agent_id", "x", "y")
OPTIONAL_COLUMNS: tuple[str, ...] = ("vx", "vy", "agent_type", "lane")
AGENT_TYPES = ("car", "truck", "bus", "motorcycle", "bicycle", "pedestrian", "unknown")

#: Raw (asynchronous) observations: the input of ``resample``. ``t`` is any clock in seconds.
RAW_SCHEMA: dict[str, pl.DataType] = {
    "episode_id": pl.String(),
    "agent_id": pl.String(),
    "t": pl.Float64(),
    "x": pl.Float64(),
    "y": pl.Float64(),
    "vx": pl.Float64(),
    "vy": pl.Float64(),
    "agent_type": pl.String(),
    "lane": pl.Int16(),
}

OnInvalid = Literal["raise", "drop"]


@dataclass
class EpisodeMeta:
    """What travels with an episode besides its rows.

    Attributes:
        episode_id: the episode.
        rate_hz: the grid rate [Hz].
        source_file: the file it was read from ("" when generated in memory).
        topic: the topic or table it came from ("" when not applicable).
        content_hash: sha256 of the source file's bytes (or of the raw table); for an
            indexed MCAP, ingest's framing hash that skips the chunk payloads (kind in
            ``extra["content_hash_kind"]``, see docs/INGEST.md).
        extra: anything else a reader wants to keep (JSON-serialisable).
    """

    episode_id: str
    rate_hz: float = DEFAULT_RATE_HZ
    source_file: str = ""
    topic: str = ""
    content_hash: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class DropReport:
    """What validation or resampling removed, counted by reason (nothing is dropped silently)."""

    counts: dict[str, int] = field(default_factory=dict)
    details: list[str] = field(default_factory=list)

    def add(self, reason: str, n: int, detail: str | None = None) -> None:
        if n <= 0:
            return
        self.counts[reason] = self.counts.get(reason, 0) + n
        if detail:
            self.details.append(detail)

    def merge(self, other: DropReport) -> None:
        for reason, n in other.counts.items():
            self.add(reason, n)
        self.details.extend(other.details)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def summary(self) -> str:
        if not self.counts:
            return "nothing dropped"
        return ", ".join(f"{n} {reason}" for reason, n in sorted(self.counts.items()))


def empty_tracks() -> pl.DataFrame:
    """An empty table with the tracks schema."""
    return pl.DataFrame(schema=TRACKS_SCHEMA)


def _conform(
    df: pl.DataFrame, schema: Mapping[str, pl.DataType], source: str | None
) -> pl.DataFrame:
    """Cast to ``schema``, adding missing nullable columns; columns outside it are dropped."""
    exprs = []
    for name, dtype in schema.items():
        if name in df.columns:
            try:
                exprs.append(pl.col(name).cast(dtype, strict=True))
            except Exception as exc:  # pragma: no cover - cast errors surface at collect
                raise TracksError(
                    f"cannot cast to {dtype}: {exc}", source=source, field=name
                ) from exc
        else:
            exprs.append(pl.lit(None, dtype=dtype).alias(name))
    try:
        return df.select(exprs)
    except pl.exceptions.PolarsError as exc:
        raise TracksError(
            f"column types do not fit the schema: {_first_line(exc)}", source=source
        ) from exc


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def conform_tracks(df: pl.DataFrame, source: str | None = None) -> pl.DataFrame:
    """Cast a table to the tracks schema (missing optional columns become null).

    Raises:
        TracksError: a required column is missing or a column cannot be cast.
    """
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise TracksError(f"missing required column(s) {missing}", source=source, field=missing[0])
    return _conform(df, TRACKS_SCHEMA, source)


def _check_finite(
    df: pl.DataFrame,
    columns: Iterable[str],
    source: str | None,
    on_invalid: OnInvalid,
    report: DropReport,
) -> pl.DataFrame:
    present = [c for c in columns if c in df.columns]
    if not present:
        return df

    def bad_expr(c: str) -> pl.Expr:
        if c in ("vx", "vy"):  # nullable: null means "unknown", only NaN/inf are bad
            return pl.col(c).is_not_null() & ~pl.col(c).is_finite()
        return ~pl.col(c).is_finite() | pl.col(c).is_null()

    def all_good(c: str) -> bool:
        s = df[c]
        if c in ("vx", "vy"):  # any() skips the nulls
            return not (~s.is_finite()).any()
        return s.null_count() == 0 and bool(np.isfinite(s.to_numpy()).all())

    # the usual case, all finite, column by column; the pass below describes the rest
    if all(all_good(c) for c in present):
        return df
    for col in present:
        bad = df.filter(bad_expr(col))
        if bad.height == 0:
            continue
        first = bad.row(0, named=True)
        if on_invalid == "raise":
            raise TracksError(
                f"{bad.height} row(s) with NaN, inf or missing value (first: t={first.get('t')}, "
                f"frame={first.get('frame')})",
                source=source,
                episode_id=first.get("episode_id"),
                agent_id=first.get("agent_id"),
                field=col,
            )
        report.add(f"rows with non-finite {col}", bad.height)
        if col in ("vx", "vy"):
            df = df.with_columns(
                pl.when(pl.col(col).is_finite()).then(pl.col(col)).otherwise(None).alias(col)
            )
        else:
            df = df.filter(pl.col(col).is_finite() & pl.col(col).is_not_null())
    return df


def _lex_codes(s: pl.Series) -> np.ndarray:
    """Integer codes of a column that sort as polars sorts the column (nulls first, -1).

    Ids repeat: Arrow dictionary-encodes the column, the few distinct values are sorted
    (byte order, as polars sorts strings), and each row gets its value's rank; numpy then
    sorts integers instead of strings. A column of one value (an episode id) takes a shortcut.
    """
    import pyarrow.compute as pc

    n = s.len()
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    if s.null_count() == 0 and bool((s == s[0]).all()):
        return np.zeros(n, dtype=np.int64)
    enc = pc.dictionary_encode(s.to_arrow())
    words = enc.dictionary
    rank = np.empty(len(words), dtype=np.int64)
    rank[pc.array_sort_indices(words).to_numpy()] = np.arange(len(words))
    index = enc.indices
    if index.null_count:  # nulls point at an extra slot
        return np.append(rank, -1)[index.fill_null(len(words)).to_numpy()]
    return rank[index.to_numpy()]


def _sorted_keys(
    df: pl.DataFrame, ids: tuple[str, str], value: str, *more: str
) -> tuple[np.ndarray, ...]:
    """Codes of two id columns, a numeric column (null → NaN) and any ``more`` numeric
    columns, all sorted by (id 1, id 2, value)."""
    a, b = _lex_codes(df[ids[0]]), _lex_codes(df[ids[1]])
    v = df[value].to_numpy().astype(np.float64)
    order = np.lexsort((v, b, a))
    rest = tuple(df[c].to_numpy().astype(np.float64)[order] for c in more)
    return (a[order], b[order], v[order], *rest)


def _adjacent_equal(a: np.ndarray, b: np.ndarray, v: np.ndarray) -> bool:
    """Whether two neighbouring rows of sorted keys are equal in all three."""
    if len(a) < 2:
        return False
    return bool(((a[1:] == a[:-1]) & (b[1:] == b[:-1]) & (v[1:] == v[:-1])).any())


def _any_backwards(df: pl.DataFrame) -> bool:
    """Whether any agent's ``t`` stands still or goes back while its frame advances.

    The same predicate as the polars check in ``validate_tracks`` (rows of an agent ordered by
    frame), computed with numpy on integer codes; that check then runs only to describe a
    violation.
    """
    if df.height < 2:
        return False
    return _backwards_in(*_sorted_keys(df, ("episode_id", "agent_id"), "frame", "t"))


def _backwards_in(ep: np.ndarray, ag: np.ndarray, frame: np.ndarray, t: np.ndarray) -> bool:
    """``_any_backwards`` on keys already sorted by (episode, agent, frame)."""
    if len(ep) < 2:
        return False
    same = (ep[1:] == ep[:-1]) & (ag[1:] == ag[:-1])
    with np.errstate(invalid="ignore"):
        bad = same & (np.diff(t) <= 0) & (np.diff(frame) > 0)
    return bool(bad.any())


def validate_raw(
    raw: pl.DataFrame,
    source: str | None = None,
    on_invalid: OnInvalid = "raise",
) -> tuple[pl.DataFrame, DropReport]:
    """Check raw, asynchronous observations before resampling.

    Detects missing columns, NaN/inf positions or stamps, duplicate (agent, stamp) rows and time
    going backwards within an agent's rows (in the order given). With ``on_invalid="drop"`` the
    offending rows are removed and counted instead of raising.

    Args:
        raw: a table with at least ``episode_id, agent_id, t, x, y``.
        source: file name for error messages.
        on_invalid: ``"raise"`` (default) or ``"drop"``.

    Returns:
        The cleaned table (raw schema) and what was dropped.

    Raises:
        TracksError: on the first problem, when ``on_invalid="raise"``.
    """
    df, order, _ep, _ag, report = _validate_raw_coded(raw, source, on_invalid)
    return (df if order is None else df[pl.Series(order)]), report


def _validate_raw_coded(
    raw: pl.DataFrame, source: str | None, on_invalid: OnInvalid
) -> tuple[pl.DataFrame, np.ndarray | None, np.ndarray, np.ndarray, DropReport]:
    """``validate_raw`` without its last step, the gather into sorted order.

    Returns:
        ``(df, order, ep_codes, ag_codes, report)``: the cleaned rows in their order (or
        already sorted, when ``order`` is None), the permutation that sorts them by
        (episode, agent, t), and the episode and agent codes (``_lex_codes``) of the sorted
        rows, which ascend with them.
    """
    report = DropReport()
    missing = [c for c in ("episode_id", "agent_id", "t", "x", "y") if c not in raw.columns]
    if missing:
        raise TracksError(f"missing required column(s) {missing}", source=source, field=missing[0])
    df = _conform(raw, RAW_SCHEMA, source)
    if df.height == 0:
        raise TracksError("no observations (empty table)", source=source)
    df = _check_finite(df, ("t", "x", "y", "vx", "vy"), source, on_invalid, report)
    # The rows of each agent in the order given (a stable sort), on integer codes: polars is
    # slow on window functions and multi-key sorts over strings.
    ep_codes, ag_codes, ts = (
        _lex_codes(df["episode_id"]),
        _lex_codes(df["agent_id"]),
        df["t"].to_numpy(),
    )
    perm = _stable_order(ep_codes, ag_codes)
    e, a = ep_codes[perm], ag_codes[perm]
    if bool(((e[1:] == e[:-1]) & (a[1:] == a[:-1]) & (np.diff(ts[perm]) < 0)).any()):
        _report_backwards(df, source, on_invalid, report)
        # == sort("episode_id", "agent_id", "t", row)
        perm = np.lexsort((np.arange(df.height), ts, ag_codes, ep_codes))
    # else each agent's stamps already ascend: ``perm`` is that sort
    ep_codes, ag_codes, ts = ep_codes[perm], ag_codes[perm], ts[perm]
    order = None if len(perm) < 2 or bool((np.diff(perm) == 1).all()) else perm

    # sorted, equal (agent, time) rows are neighbours: a cheap test for the usual case (none)
    if _adjacent_equal(ep_codes, ag_codes, ts):
        if order is not None:
            df, order = df[pl.Series(order)], None
        dup_mask = df.select(pl.struct("episode_id", "agent_id", "t").is_duplicated()).to_series()
        dups = df.filter(dup_mask)
        first = dups.row(0, named=True)
        if on_invalid == "raise":
            raise TracksError(
                f"{dups.height} rows share an (agent, time) pair (first at t={first['t']})",
                source=source,
                episode_id=first["episode_id"],
                agent_id=first["agent_id"],
                field="t",
            )
        before = df.height
        df = df.unique(subset=["episode_id", "agent_id", "t"], keep="first", maintain_order=True)
        report.add("duplicate (agent, time) rows", before - df.height)
        ep_codes, ag_codes = _lex_codes(df["episode_id"]), _lex_codes(df["agent_id"])
    return df, order, ep_codes, ag_codes, report


def _stable_order(major: np.ndarray, minor: np.ndarray) -> np.ndarray:
    """``np.lexsort((minor, major))`` for non-negative-or--1 integer codes; by one radix sort
    of a packed 16-bit key when the codes are small enough (10× faster than ``lexsort``)."""
    if len(major) and major.min() >= -1 and minor.min() >= -1:
        span = int(minor.max()) + 2
        if (int(major.max()) + 2) * span <= 1 << 16:
            key = ((major + 1) * span + (minor + 1)).astype(np.uint16)
            return np.argsort(key, kind="stable")
    return np.lexsort((minor, major))


def _report_backwards(
    df: pl.DataFrame, source: str | None, on_invalid: OnInvalid, report: DropReport
) -> None:
    """Raise on (or count) the stamps that go back from the previous one of their agent."""
    backwards = (
        df.with_row_index("_row")
        .with_columns(_dt=pl.col("t").diff().over("episode_id", "agent_id"))
        .filter(pl.col("_dt") < 0)
    )
    first = backwards.row(0, named=True)
    if on_invalid == "raise":
        raise TracksError(
            f"time goes backwards at row {first['_row']} (t={first['t']}, "
            f"{-first['_dt']:.6g} s before the previous stamp of the same agent)",
            source=source,
            episode_id=first["episode_id"],
            agent_id=first["agent_id"],
            field="t",
        )
    # Keep the table usable: sort by time; the backwards stamps are reported.
    report.add("stamps out of order (re-sorted)", backwards.height)


def resample(
    raw: pl.DataFrame,
    rate: float = DEFAULT_RATE_HZ,
    max_gap: float = DEFAULT_MAX_GAP_S,
    source: str | None = None,
    on_invalid: OnInvalid = "raise",
    t0: Mapping[str, float] | None = None,
) -> tuple[pl.DataFrame, DropReport]:
    """Put asynchronous observations on each episode's fixed grid.

    Frame k of an episode is at ``t0 + k / rate`` where t0 is the episode's first stamp (or the
    value in ``t0``). Positions and velocities are interpolated linearly between the two
    bracketing stamps, only if they are at most ``max_gap`` apart (a stamp on the grid point
    needs no partner); nothing is extrapolated past an agent's first or last stamp.

    Args:
        raw: observations with ``episode_id, agent_id, t, x, y`` and optional ``vx, vy,
            agent_type, lane``.
        rate: grid rate [Hz].
        max_gap: longest gap [s] to interpolate across.
        source: file name for error messages.
        on_invalid: passed to ``validate_raw``.
        t0: optional per-episode origin [s]; default the episode's first stamp.

    Returns:
        The tracks table (sorted by episode, frame, agent) and what was dropped.

    Raises:
        TracksError: bad input (see ``validate_raw``) or a non-positive rate or gap.
    """
    if not (rate > 0 and math.isfinite(rate)):
        raise TracksError(f"rate must be a positive number of Hz, got {rate}", source=source)
    if not (max_gap > 0):
        raise TracksError(f"max_gap must be positive, got {max_gap}", source=source)
    df, order, ep_codes, ag_codes, report = _validate_raw_coded(raw, source, on_invalid)
    out, n_outside_grid = _resample_sorted(df, order, ep_codes, ag_codes, rate, max_gap, t0, source)
    report.add("observations between grid points with no grid point in reach", n_outside_grid)
    if out.height == 0:
        raise TracksError(
            "no observation falls on the grid (all tracks shorter than one frame)", source=source
        )
    out = out.with_columns(pl.col("vx").fill_nan(None), pl.col("vy").fill_nan(None))
    out = conform_tracks(out, source)  # rows come sorted by (episode, frame, agent)
    if (out["frame"] < 0).any():
        raise TracksError(
            "an episode origin t0 lies after an observation", source=source, field="t"
        )
    return out, report


def _resample_sorted(
    df: pl.DataFrame,
    order: np.ndarray | None,
    ep_codes: np.ndarray,
    ag_codes: np.ndarray,
    rate: float,
    max_gap: float,
    t0: Mapping[str, float] | None,
    source: str | None,
) -> tuple[pl.DataFrame, int]:
    """The grid rows of raw observations sorted by (episode, agent, t), all agents at once.

    For each grid point k of a track (from the first to the last stamp, no extrapolation)
    the bracketing stamps and the interpolated values come from one numba pass over all
    tracks (``stylepredict._tracks_kernels.grid_points``); its arithmetic is that of the
    per-track loop it replaces, element for element, so the results are identical.

    Args:
        df, order: rows and the permutation that sorts them by (episode, agent, t) (None:
            already sorted), as ``_validate_raw_coded`` returns them.
        ep_codes, ag_codes: the episode and agent codes of the sorted rows.
        rate, max_gap, t0, source: as for ``resample``.

    Returns:
        The grid rows sorted by (episode, frame, agent), not yet conformed, and the number of
        observations of tracks that span no grid point.
    """
    from stylepredict._tracks_kernels import grid_points

    eps = 1e-6  # [frames] stamps within this of a grid point count as on it
    n = df.height
    if n == 0:
        return empty_tracks(), 0

    rows = np.arange(n) if order is None else order  # sorted row i is row rows[i] of df
    ts = df["t"].to_numpy()[rows]
    # rows are sorted by (episode, agent): runs of one episode, and of one track, in them
    new_ep = np.r_[True, ep_codes[1:] != ep_codes[:-1]]
    first = np.flatnonzero(new_ep | np.r_[True, ag_codes[1:] != ag_codes[:-1]])
    last = np.r_[first[1:], n] - 1
    ep_first = np.flatnonzero(new_ep)
    episode = np.cumsum(new_ep) - 1
    ep_names = df["episode_id"].gather(pl.Series(rows[ep_first])).to_list()
    if t0 is not None:
        origins = dict(t0)
        missing = set(ep_names) - set(origins)
        if missing:
            raise TracksError(
                f"no origin t0 given for episode {sorted(missing)[0]!r}", source=source
            )
    else:
        origins = dict(zip(ep_names, np.minimum.reduceat(ts, ep_first).tolist(), strict=True))
    origin = np.array([origins[e] for e in ep_names], dtype=np.float64)[episode]
    pos = (ts - origin) * rate  # stamps in frames
    k_lo = np.ceil(pos[first] - eps).astype(np.int64)
    k_hi = np.floor(pos[last] + eps).astype(np.int64)
    count = np.maximum(k_hi - k_lo + 1, 0)
    n_outside_grid = int((last - first + 1)[count == 0].sum())
    total = int(count.sum())
    values = np.empty((4, n), dtype=np.float64)
    for i, c in enumerate(("x", "y", "vx", "vy")):
        values[i] = df[c].to_numpy(allow_copy=True)  # null -> nan
    # (episode, frame) buckets of the counting sort: each episode's frames from its first
    # grid point to its last
    has = count > 0
    ep_of_track = episode[first]
    n_ep = len(ep_first)
    k_min = np.full(n_ep, np.iinfo(np.int64).max)
    k_max = np.full(n_ep, np.iinfo(np.int64).min)
    np.minimum.at(k_min, ep_of_track[has], k_lo[has])
    np.maximum.at(k_max, ep_of_track[has], k_hi[has])
    span = np.where(k_max >= k_min, k_max - k_min + 1, 0)
    n_buckets = int(span.sum())
    dense = n_buckets <= 4 * total + 4096
    if dense:
        base = np.cumsum(span) - span
        bucket0 = (base - np.where(span > 0, k_min, 0))[ep_of_track]
    else:  # a few far-apart stamps: one bucket per grid point, then sort (below)
        n_buckets = total
        bucket0 = np.cumsum(count) - count - k_lo
    ks, right, nearer, out = grid_points(
        first, last, k_lo, count, pos, ts, values, rows, eps, max_gap, bucket0, n_buckets
    )
    if not dense:  # points come in track order: sort them by (episode, frame, track)
        sorted_row = np.empty(n, dtype=np.int64)
        sorted_row[rows] = np.arange(n)
        g = np.searchsorted(first, sorted_row[right], side="right") - 1
        by_key = np.lexsort((g, ks, ep_of_track[g]))
        ks, right, nearer, out = ks[by_key], right[by_key], nearer[by_key], out[by_key]
    at, near = pl.Series(right), pl.Series(nearer)
    cols: dict[str, Any] = {
        "episode_id": (
            pl.repeat(ep_names[0], len(ks), eager=True, dtype=pl.String)
            if len(ep_names) == 1
            else df["episode_id"].gather(at)
        ),
        "frame": ks.astype(np.int32),
        "t": ks / rate,
        "agent_id": df["agent_id"].gather(at),
    }
    for i, c in enumerate(("x", "y", "vx", "vy")):
        cols[c] = np.ascontiguousarray(out[:, i])
    cols["agent_type"] = df["agent_type"].gather(near)
    cols["lane"] = df["lane"].gather(near)
    return pl.DataFrame(cols), n_outside_grid


def _valid_in_order(df: pl.DataFrame, min_agents: int) -> bool:
    """A sufficient test, by one pass over neighbouring rows, that a table (finite values)
    passes the checks of ``validate_tracks`` as it stands: no nulls in the keys; rows strictly
    ascending in (episode, frame, agent), so no duplicates and already in output order; ``t``
    not falling along an episode's rows and rising wherever the frame does, so no agent's
    ``t`` goes back; and in every episode one frame with at least ``min_agents`` rows.

    What tracks come from ``resample`` and Parquet files of this project pass it. False only
    means "not shown here": ``validate_tracks`` then runs its full checks.
    """
    keys = ("episode_id", "frame", "agent_id", "t")
    if df.height == 0 or any(df[c].null_count() for c in keys):
        return False
    if df.height == 1:
        return min_agents <= 1
    ep, fr, ag, t = (pl.col(c) for c in keys)
    same_ep = ep == ep.shift(1)
    same_fr = same_ep & (fr == fr.shift(1))
    step = df.select(
        ordered=(
            (ep > ep.shift(1)) | (same_ep & (fr > fr.shift(1))) | (same_fr & (ag > ag.shift(1)))
        )
        .slice(1)
        .all(),
        rising=(~same_ep | (same_fr & (t >= t.shift(1))) | (~same_fr & (t > t.shift(1))))
        .slice(1)
        .all(),
        same_fr=same_fr.fill_null(False),
        same_ep=same_ep.fill_null(False),
    )
    if not (step["ordered"][0] and step["rising"][0]):
        return False
    # rows of one frame: runs of same_fr; the biggest frame of each episode must hold enough
    same_fr_a, same_ep_a = step["same_fr"].to_numpy(), step["same_ep"].to_numpy()
    frame_no = np.cumsum(~same_fr_a) - 1
    frame_rows = np.bincount(frame_no)
    episode_of_frame = (np.cumsum(~same_ep_a) - 1)[np.flatnonzero(~same_fr_a)]
    biggest = np.zeros(int(episode_of_frame[-1]) + 1, dtype=np.int64)
    np.maximum.at(biggest, episode_of_frame, frame_rows)
    return bool((biggest >= min_agents).all())


def validate_tracks(
    tracks: pl.DataFrame,
    source: str | None = None,
    min_agents: int = 2,
    on_invalid: OnInvalid = "raise",
) -> tuple[pl.DataFrame, DropReport]:
    """Check a tracks table (already on its grid) against the schema and the method's needs.

    Detects: missing columns, NaN/inf positions, duplicate (episode, frame, agent) rows,
    ``t`` inconsistent with ``frame`` (time going backwards), empty table, and episodes with
    fewer than ``min_agents`` agents (the graph needs two). With ``on_invalid="drop"``,
    offending rows/episodes are removed and counted.

    Returns:
        The table (tracks schema, sorted by episode, frame, agent) and what was dropped.

    Raises:
        TracksError: on the first problem when ``on_invalid="raise"``.
    """
    report = DropReport()
    df = conform_tracks(tracks, source)
    if df.height == 0:
        raise TracksError("the tracks table is empty", source=source)
    df = _check_finite(df, ("t", "x", "y", "vx", "vy"), source, on_invalid, report)
    if _valid_in_order(df, min_agents):
        return df, report
    keys = _sorted_keys(df, ("episode_id", "agent_id"), "frame", "t")
    if df["frame"].null_count() or _adjacent_equal(*keys[:3]):
        dup_mask = df.select(
            pl.struct("episode_id", "frame", "agent_id").is_duplicated()
        ).to_series()
    else:  # no two rows share (episode, agent, frame): the usual case, found without hashing
        dup_mask = pl.Series([False])
    if dup_mask.any():
        first = df.filter(dup_mask).row(0, named=True)
        if on_invalid == "raise":
            raise TracksError(
                f"{int(dup_mask.sum())} rows share an (episode, frame, agent) triple "
                f"(first at frame {first['frame']})",
                source=source,
                episode_id=first["episode_id"],
                agent_id=first["agent_id"],
                field="frame",
            )
        before = df.height
        df = df.unique(
            subset=["episode_id", "frame", "agent_id"], keep="first", maintain_order=True
        )
        report.add("duplicate (episode, frame, agent) rows", before - df.height)
        keys = _sorted_keys(df, ("episode_id", "agent_id"), "frame", "t")
    # t must increase with frame inside an episode: one rate per episode, t = frame / rate.
    backwards = (
        (df.head(0) if not _backwards_in(*keys) else df.sort("episode_id", "agent_id", "frame"))
        .with_columns(
            _dt=pl.col("t").diff().over("episode_id", "agent_id"),
            _df=pl.col("frame").diff().over("episode_id", "agent_id"),
        )
        .filter((pl.col("_dt") <= 0) & (pl.col("_df") > 0))
    )
    if backwards.height:
        first = backwards.row(0, named=True)
        raise TracksError(
            f"time goes backwards or stands still while the frame advances "
            f"(frame {first['frame']}, "
            f"t={first['t']})",
            source=source,
            episode_id=first["episode_id"],
            agent_id=first["agent_id"],
            field="t",
        )
    df = check_agent_counts(df, min_agents, source, on_invalid, report)
    return df.sort("episode_id", "frame", "agent_id"), report


def check_agent_counts(
    df: pl.DataFrame,
    min_agents: int,
    source: str | None = None,
    on_invalid: OnInvalid = "raise",
    report: DropReport | None = None,
) -> pl.DataFrame:
    """The last check of ``validate_tracks``: every episode has at least ``min_agents`` agents.

    On its own, for tables valid in every other respect (no two rows share an episode, frame
    and agent), such as those ``resample`` returns.

    Returns:
        The table; with ``on_invalid="drop"`` without the episodes that have too few agents
        (counted in ``report``).

    Raises:
        TracksError: an episode has too few agents (``on_invalid="raise"``), or none is left.
    """
    report = report if report is not None else DropReport()
    if df.height and df["episode_id"].null_count() == 0 and df["frame"].null_count() == 0:
        ep = df["episode_id"]
        if bool((ep == ep[0]).all()):  # one episode: a frame with enough rows settles it
            fr = df["frame"].to_numpy()
            if fr.min() >= 0 and fr.max() <= 4 * len(fr) and np.bincount(fr).max() >= min_agents:
                return df
    counts = (
        df.group_by("episode_id").agg(pl.col("agent_id").n_unique().alias("n")).sort("episode_id")
    )
    small = counts.filter(pl.col("n") < min_agents)
    if small.height:
        if on_invalid == "raise":
            ep, n = small.row(0)
            raise TracksError(
                f"episode has {n} agent(s); the traffic graph needs at least {min_agents}",
                source=source,
                episode_id=ep,
                field="agent_id",
            )
        dropped = df.filter(pl.col("episode_id").is_in(small["episode_id"].implode()))
        report.add(f"rows of episodes with fewer than {min_agents} agents", dropped.height)
        report.add(f"episodes with fewer than {min_agents} agents", small.height)
        df = df.filter(~pl.col("episode_id").is_in(small["episode_id"].implode()))
        if df.height == 0:
            raise TracksError(
                f"no episode has at least {min_agents} agents", source=source, field="agent_id"
            )
    return df


def episode_rates(tracks: pl.DataFrame) -> dict[str, float]:
    """The grid rate [Hz] of each episode, read off ``frame / t`` (t = frame / rate)."""
    out: dict[str, float] = {}
    stats = (
        tracks.filter(pl.col("frame") > 0)
        .group_by("episode_id")
        .agg((pl.col("frame").cast(pl.Float64) / pl.col("t")).median().alias("rate"))
    )
    for ep, rate in stats.iter_rows():
        out[ep] = float(rate) if rate is not None and math.isfinite(rate) else DEFAULT_RATE_HZ
    for ep in tracks["episode_id"].unique().to_list():
        out.setdefault(ep, DEFAULT_RATE_HZ)
    return out


def derive_velocities(tracks: pl.DataFrame) -> pl.DataFrame:
    """Fill null ``vx, vy`` by finite differences along each agent's track.

    Central differences inside a run of consecutive frames, one-sided at its ends (numpy's
    ``gradient``); an agent seen in a single isolated frame gets 0. Values the source gave are
    kept as they are.
    """
    if tracks.height == 0:
        return tracks
    rates = episode_rates(tracks)
    df = tracks.sort("episode_id", "agent_id", "frame")
    ep = df["episode_id"].to_numpy()
    ag = df["agent_id"].to_numpy()
    fr = df["frame"].to_numpy().astype(np.int64)
    x = df["x"].to_numpy()
    y = df["y"].to_numpy()
    # run boundaries: a new run where the agent changes or a frame is skipped
    new_run = np.ones(len(df), dtype=bool)
    new_run[1:] = (ep[1:] != ep[:-1]) | (ag[1:] != ag[:-1]) | (fr[1:] != fr[:-1] + 1)
    starts = np.flatnonzero(new_run)
    ends = np.append(starts[1:], len(df))
    dx = np.zeros(len(df))
    dy = np.zeros(len(df))
    for s, e in zip(starts, ends, strict=True):
        if e - s >= 2:
            dt = 1.0 / rates[ep[s]]
            dx[s:e] = np.gradient(x[s:e], dt)
            dy[s:e] = np.gradient(y[s:e], dt)
    df = df.with_columns(
        pl.when(pl.col("vx").is_null()).then(pl.Series(dx)).otherwise(pl.col("vx")).alias("vx"),
        pl.when(pl.col("vy").is_null()).then(pl.Series(dy)).otherwise(pl.col("vy")).alias("vy"),
    )
    return df.sort("episode_id", "frame", "agent_id")


def content_hash(data: bytes | Path | str) -> str:
    """sha256 of bytes, of a file's bytes (streamed), or of a folder (a ROS 2 bag): every file
    below it, by relative path and content, in sorted order."""
    h = hashlib.sha256()
    if isinstance(data, bytes):
        h.update(data)
        return h.hexdigest()
    if Path(data).is_dir():
        root = Path(data)
        for f in sorted(q for q in root.rglob("*") if q.is_file()):
            h.update(str(f.relative_to(root)).encode())
            h.update(bytes.fromhex(content_hash(f)))
        return h.hexdigest()
    with open(data, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def frame_hash(tracks: pl.DataFrame) -> str:
    """A stable content hash of a tracks table (schema order, sorted rows)."""
    df = conform_tracks(tracks).sort("episode_id", "frame", "agent_id")
    h = hashlib.sha256()
    for col in TRACK_COLUMNS:
        h.update(col.encode())
        h.update(df[col].hash(seed=0).to_numpy().tobytes())
    return h.hexdigest()


def write_tracks(
    tracks: pl.DataFrame,
    path: str | Path,
    episodes: Iterable[EpisodeMeta] | None = None,
    inputs: Iterable[str | Path] = (),
) -> Path:
    """Write a tracks table as Parquet with its episode metadata (JSON in the footer).

    The file is written through ``stylepredict.safeio`` (never over one of ``inputs``, never
    left half-written; OS errors raise ``OutputError``).
    """
    from stylepredict.safeio import write_parquet

    path = Path(path)
    meta = [asdict(e) for e in (episodes or [])]
    known = {m["episode_id"] for m in meta}
    rates = episode_rates(tracks) if tracks.height else {}
    for ep, rate in rates.items():
        if ep not in known:
            meta.append(asdict(EpisodeMeta(episode_id=ep, rate_hz=rate)))
    write_parquet(conform_tracks(tracks), path, inputs, metadata={METADATA_KEY: json.dumps(meta)})
    return path


def read_episode_metadata(path: str | Path) -> list[EpisodeMeta]:
    """The episode metadata stored by ``write_tracks`` ([] for Parquet written elsewhere)."""
    meta = pl.read_parquet_metadata(path)
    raw = meta.get(METADATA_KEY)
    if not raw:
        return []
    return [EpisodeMeta(**m) for m in json.loads(raw)]


#: Column aliases accepted by the generic CSV reader (first match wins), lower-cased.
CSV_ALIASES: dict[str, tuple[str, ...]] = {
    "episode_id": (
        "episode_id",
        "episode",
        "scene_id",
        "scene",
        "case_id",
        "sequence_id",
        "recording_id",
    ),
    "agent_id": ("agent_id", "track_id", "trackid", "id", "object_id", "vehicle_id", "actor_id"),
    "t": ("t", "time", "timestamp", "time_s", "timestamp_s"),
    "frame": ("frame", "frame_id", "frame_idx", "frameid"),
    "x": ("x", "pos_x", "position_x", "local_x"),
    "y": ("y", "pos_y", "position_y", "local_y"),
    "vx": ("vx", "v_x", "velocity_x", "xvelocity", "speed_x"),
    "vy": ("vy", "v_y", "velocity_y", "yvelocity", "speed_y"),
    "agent_type": ("agent_type", "type", "class", "object_type", "agent_class", "category"),
    "lane": ("lane", "lane_id", "lane_index", "laneid"),
}


def read_csv_raw(path: str | Path, rate: float = DEFAULT_RATE_HZ) -> pl.DataFrame:
    """Read the generic CSV into raw observations (columns renamed by ``CSV_ALIASES``).

    The CSV needs an agent id column, ``x``, ``y`` and ``t`` (seconds) and/or ``frame``; when
    only ``frame`` is given, ``t = frame / rate``. ``episode_id`` defaults to the file's stem.

    Raises:
        TracksError: unreadable file or missing columns.
    """
    path = Path(path)
    try:
        df = pl.read_csv(path, infer_schema_length=10000)
    except (pl.exceptions.PolarsError, OSError, UnicodeDecodeError) as exc:
        raise TracksError(f"cannot read CSV: {_first_line(exc)}", source=str(path)) from exc
    lower = {c.lower().strip(): c for c in df.columns}
    renames: dict[str, str] = {}
    for canon, aliases in CSV_ALIASES.items():
        for alias in aliases:
            if alias in lower and lower[alias] not in renames:
                renames[lower[alias]] = canon
                break
    df = df.rename(renames).select(sorted(set(renames.values())))
    if "agent_id" not in df.columns:
        raise TracksError(
            f"no agent id column (one of {list(CSV_ALIASES['agent_id'])})",
            source=str(path),
            field="agent_id",
        )
    for col in ("x", "y"):
        if col not in df.columns:
            raise TracksError(f"no {col!r} column", source=str(path), field=col)
    if "t" not in df.columns:
        if "frame" not in df.columns:
            raise TracksError(
                "needs a time column 't' (seconds) or a 'frame' column", source=str(path), field="t"
            )
        df = df.with_columns((pl.col("frame").cast(pl.Float64) / rate).alias("t"))
    if "episode_id" not in df.columns:
        df = df.with_columns(pl.lit(path.stem).alias("episode_id"))
    df = df.with_columns(pl.col("agent_id").cast(pl.String), pl.col("episode_id").cast(pl.String))
    from stylepredict.plausibility import check_time_unit

    check_time_unit(df, file=str(path))
    # a table's row order carries no meaning (unlike a log's message order): sort it, stably
    return df.sort("episode_id", "agent_id", "t", maintain_order=True, nulls_last=True)


def _t_is_frame_over_rate(raw: pl.DataFrame, rate: float) -> bool:
    t = raw.get_column("t").to_numpy()
    f = raw.get_column("frame").to_numpy().astype(float)
    return bool(np.allclose(t, f / rate, rtol=0, atol=1e-9))


def _plausible(df: pl.DataFrame, source: str, report: DropReport) -> pl.DataFrame:
    """Drop (and report) physically implausible samples; see ``stylepredict.plausibility``."""
    from stylepredict.plausibility import check_observations

    checked = check_observations(df, file=source)
    report.add("implausible samples", checked.dropped, checked.warning or None)
    return checked.frame


def read_tracks(
    path: str | Path,
    rate: float = DEFAULT_RATE_HZ,
    max_gap: float = DEFAULT_MAX_GAP_S,
    on_invalid: OnInvalid = "raise",
    min_agents: int = 2,
) -> tuple[pl.DataFrame, DropReport]:
    """Read tracks from Parquet (tracks schema) or the generic CSV (resampled onto the grid).

    Args:
        path: ``.parquet`` or ``.csv``.
        rate: grid rate for CSV input [Hz].
        max_gap: interpolation gap limit for CSV input [s].
        on_invalid: ``"raise"`` or ``"drop"`` (count and remove bad rows/episodes).
        min_agents: episodes with fewer agents are an error (or dropped).

    Returns:
        The validated tracks table and what was dropped.

    Raises:
        TracksError: unreadable, malformed or unusable input.
    """
    path = Path(path)
    if not path.exists():
        raise TracksError("no such file", source=str(path))
    from stylepredict.safeio import require_regular_file

    require_regular_file(path)
    suffix = path.suffix.lower()
    report = DropReport()
    implausible = DropReport()
    if suffix in (".parquet", ".pq"):
        try:
            df = pl.read_parquet(path)
        except (pl.exceptions.PolarsError, OSError) as exc:
            raise TracksError(f"cannot read Parquet: {_first_line(exc)}", source=str(path)) from exc
        if "t" not in df.columns and "frame" in df.columns:
            df = df.with_columns((pl.col("frame").cast(pl.Float64) / rate).alias("t"))
        df = _plausible(df, str(path), implausible)
        if "frame" not in df.columns:
            from stylepredict.plausibility import check_time_unit

            check_time_unit(df, file=str(path))  # raw stamps: seconds, not ms/µs/ns
            df, report = resample(
                df, rate=rate, max_gap=max_gap, source=str(path), on_invalid=on_invalid
            )
    elif suffix == ".csv":
        raw = _plausible(read_csv_raw(path, rate=rate), str(path), implausible)
        if (
            raw.get_column("t").dtype == pl.Float64
            and "frame" in raw.columns
            and raw.get_column("frame").dtype.is_integer()
            and _t_is_frame_over_rate(raw, rate)
        ):
            # only a frame column was given: keep the source grid, re-based to start at 0
            df = raw.with_columns(
                (pl.col("frame") - pl.col("frame").min().over("episode_id")).alias("frame")
            ).with_columns((pl.col("frame").cast(pl.Float64) / rate).alias("t"))
        else:
            df, report = resample(
                raw, rate=rate, max_gap=max_gap, source=str(path), on_invalid=on_invalid
            )
    else:
        raise TracksError(
            f"unknown tracks format {suffix!r} (expected .parquet or .csv)", source=str(path)
        )
    report.merge(implausible)
    df, more = validate_tracks(df, source=str(path), min_agents=min_agents, on_invalid=on_invalid)
    report.merge(more)
    return df, report
