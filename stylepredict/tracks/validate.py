"""Validation of raw observations and of gridded tracks: finite values, keys, order, counts."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import polars as pl

from stylepredict.errors import TracksError
from stylepredict.tracks.schema import RAW_SCHEMA, DropReport, OnInvalid, _conform, conform_tracks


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

    Ids repeat: the distinct values are numbered (``tracks._codes``, by hashing) and sorted
    (byte order, as polars sorts strings), and each row gets its value's rank; numpy then
    sorts integers instead of strings. A column of one value (an episode id) takes a shortcut.
    """
    from stylepredict.tracks._codes import lex_codes  # (numba: loaded lazily)

    n = s.len()
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    if s.null_count() == 0 and bool((s == s[0]).all()):
        return np.zeros(n, dtype=np.int64)
    return lex_codes(s)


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
