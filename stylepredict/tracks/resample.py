"""Resampling asynchronous observations onto each episode's fixed grid; velocities."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import polars as pl

from stylepredict.errors import TracksError
from stylepredict.tracks.schema import (
    DEFAULT_MAX_GAP_S,
    DEFAULT_RATE_HZ,
    DropReport,
    OnInvalid,
    conform_tracks,
    empty_tracks,
)
from stylepredict.tracks.validate import _validate_raw_coded


def resample(
    raw: pl.DataFrame,
    rate: float = DEFAULT_RATE_HZ,
    max_gap: float = DEFAULT_MAX_GAP_S,
    source: str | None = None,
    on_invalid: OnInvalid = "raise",
    t0: Mapping[str, float] | None = None,
) -> tuple[pl.DataFrame, DropReport]:
    """Put asynchronous observations on each episode's fixed grid (``resample_with_origins``
    without the origins)."""
    out, report, _ = resample_with_origins(raw, rate, max_gap, source, on_invalid, t0)
    return out, report


#: a grid this much denser than the observations is a wrong rate, not an upsampling anyone
#: wants (10 Hz tracks read at 1 MHz filled 23 GB before the machine killed the process)
MAX_GRID_POINTS_PER_OBSERVATION = 100


def resample_with_origins(
    raw: pl.DataFrame,
    rate: float = DEFAULT_RATE_HZ,
    max_gap: float = DEFAULT_MAX_GAP_S,
    source: str | None = None,
    on_invalid: OnInvalid = "raise",
    t0: Mapping[str, float] | None = None,
) -> tuple[pl.DataFrame, DropReport, dict[str, float]]:
    """Put asynchronous observations on each episode's fixed grid, and say where frame 0 is.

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
        The tracks table (sorted by episode, frame, agent), what was dropped, and each
        episode's origin [s] on the input's clock (its first valid stamp, or ``t0``'s).

    Raises:
        TracksError: bad input (see ``validate_raw``) or a non-positive rate or gap.
    """
    if not (rate > 0 and math.isfinite(rate)):
        raise TracksError(f"rate must be a positive number of Hz, got {rate}", source=source)
    if not (max_gap > 0):
        raise TracksError(f"max_gap must be positive, got {max_gap}", source=source)
    df, order, ep_codes, ag_codes, report = _validate_raw_coded(raw, source, on_invalid)
    out, n_outside_grid, origins = _resample_sorted(
        df, order, ep_codes, ag_codes, rate, max_gap, t0, source
    )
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
    return out, report, origins


def _resample_sorted(
    df: pl.DataFrame,
    order: np.ndarray | None,
    ep_codes: np.ndarray,
    ag_codes: np.ndarray,
    rate: float,
    max_gap: float,
    t0: Mapping[str, float] | None,
    source: str | None,
) -> tuple[pl.DataFrame, int, dict[str, float]]:
    """The grid rows of raw observations sorted by (episode, agent, t), all agents at once.

    For each grid point k of a track (from the first to the last stamp, no extrapolation)
    the bracketing stamps and the interpolated values come from one numba pass over all
    tracks (``stylepredict.tracks._kernels.grid_points``); its arithmetic is that of the
    per-track loop it replaces, element for element, so the results are identical.

    Args:
        df, order: rows and the permutation that sorts them by (episode, agent, t) (None:
            already sorted), as ``_validate_raw_coded`` returns them.
        ep_codes, ag_codes: the episode and agent codes of the sorted rows.
        rate, max_gap, t0, source: as for ``resample``.

    Returns:
        The grid rows sorted by (episode, frame, agent), not yet conformed, the number of
        observations of tracks that span no grid point, and each episode's origin [s].
    """
    from stylepredict.tracks._kernels import grid_points

    eps = 1e-6  # [frames] stamps within this of a grid point count as on it
    n = df.height
    if n == 0:
        return empty_tracks(), 0, {}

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
    if total > MAX_GRID_POINTS_PER_OBSERVATION * n + 1_000_000:  # before any grid is built
        raise TracksError(
            f"the grid at {rate:g} Hz would hold {total:,} rows for {n:,} observations (more "
            f"than {MAX_GRID_POINTS_PER_OBSERVATION} grid points per observation): the "
            "observations are far sparser than the grid; is --rate right?",
            source=source,
        )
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
    return pl.DataFrame(cols), n_outside_grid, {str(e): float(origins[e]) for e in ep_names}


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
