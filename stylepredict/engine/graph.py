"""Traffic graphs (SPEC §2): per-frame radius graphs and the accumulated neighbour relation.

At frame t the graph G_t has one vertex per agent present; i and j are joined iff
``||p_i − p_j||² < μ`` with ``μ = r²`` (the public parameter is the radius r in metres); an edge
costs ``||p_i − p_j||``. The paper's Eq. 1 grows one dense N×N matrix per ego and resets it at N
vehicles; its meaning — an edge once formed is kept — is implemented here with sparse edge lists:
memory grows with the pairs actually met, not N². (The dense construction lives only in the
tests, as a reference.)

Nothing here builds a graph object per frame: rows are laid out frame by frame
(``FrameLayout``) and the numba kernels in ``stylepredict.engine._kernels`` work on the flat arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import polars as pl

from stylepredict.errors import ConfigError
from stylepredict.threads import kernel_threading, kernel_threads
from stylepredict.tracks import DEFAULT_RATE_HZ, conform_tracks

DEFAULT_RADIUS_M = 20.0  # [m] SPEC §2: start at 20 m; the robustness study refines it


@dataclass(frozen=True)
class FrameLayout:
    """Tracks rows sorted by (episode, frame, agent) with frame boundaries and integer ids.

    Attributes:
        table: the caller's tracks, conformed to the schema, in the caller's row order.
        order: ``order[k]`` is the caller's row at sorted position k (int64).
        offsets: ``offsets[f]:offsets[f+1]`` are the sorted rows of frame group f (int64).
        prev_group: the previous frame group of the same episode, -1 for an episode's first.
        agent_index: per sorted row, a dense integer id of its (episode, agent) pair; it
            ascends inside every frame group.
        n_agents: number of distinct (episode, agent) pairs.
        x, y, speed: per sorted row [m], [m], [m/s].
    """

    table: pl.DataFrame
    order: np.ndarray
    offsets: np.ndarray
    prev_group: np.ndarray
    agent_index: np.ndarray
    n_agents: int
    x: np.ndarray
    y: np.ndarray
    speed: np.ndarray


def check_radius(radius: float) -> float:
    """Validate the graph radius [m].

    Raises:
        ConfigError: not a finite positive number.
    """
    if not (np.isfinite(radius) and radius > 0):
        raise ConfigError(f"radius must be a positive number of metres, got {radius}")
    return float(radius)


def _agent_codes(df: pl.DataFrame) -> tuple[np.ndarray, np.ndarray, int]:
    """Per row: a dense id of its (episode, agent) pair, numbered in order of first appearance
    (so deterministic for a given table), a dense id of its episode (string order), and the
    number of pairs.

    The strings are hashed once (a categorical cast); no string sort, no Python loop.
    """
    n = df.height
    ag = df["agent_id"].cast(pl.Categorical).to_physical().to_numpy().astype(np.int64)
    if df["episode_id"].n_unique() == 1:
        ep = np.zeros(n, dtype=np.int64)
        pair = ag
    else:
        ep = df["episode_id"].rank("dense").to_numpy().astype(np.int64) - 1
        pair = ep * (int(ag.max()) + 1) + ag
    top = int(pair.max()) + 1
    rows = np.arange(n, dtype=np.int64)
    if top <= 4 * n + (1 << 20):  # a lookup table is small enough
        first = np.full(top, n, dtype=np.int64)
        np.minimum.at(first, pair, rows)
        used = np.flatnonzero(first < n)
        dense = np.empty(top, dtype=np.int64)
        dense[used[np.argsort(first[used], kind="stable")]] = np.arange(len(used))
        return dense[pair], ep, len(used)
    _, first_row, inverse = np.unique(pair, return_index=True, return_inverse=True)
    rank = np.empty(len(first_row), dtype=np.int64)
    rank[np.argsort(first_row, kind="stable")] = np.arange(len(first_row))
    return rank[inverse.ravel()], ep, len(first_row)


def _frame_order(episode: np.ndarray, frames: np.ndarray, agent: np.ndarray) -> np.ndarray:
    """The permutation sorting rows by (episode, frame, agent).

    One stable argsort of a combined integer key (timsort: near O(n) on tables already in
    frame order, the usual case) when the key fits in 62 bits, else ``np.lexsort``.
    """
    if len(frames) == 0:
        return np.zeros(0, dtype=np.int64)
    f = frames - frames.min()
    n_frames = int(f.max()) + 1
    n_agents = int(agent.max()) + 1
    n_episodes = int(episode.max()) + 1
    if n_episodes * n_frames * n_agents < (1 << 62):
        key = (episode * n_frames + f) * n_agents + agent
        return np.argsort(key, kind="stable").astype(np.int64)
    return np.lexsort((agent, frames, episode)).astype(np.int64)


def _episode_rates(episode: np.ndarray, frames: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Per row, its episode's grid rate [Hz] — ``tracks.episode_rates`` on integer codes:
    the median of frame / t over rows with frame > 0, the default rate where that is missing
    or not finite."""
    keep = frames > 0
    stats = (
        pl.DataFrame({"e": episode[keep], "r": frames[keep] / t[keep]})
        .group_by("e")
        .agg(pl.col("r").median())
    )
    per_episode = np.full(int(episode.max()) + 1, DEFAULT_RATE_HZ)
    e = stats["e"].to_numpy()
    r = stats["r"].to_numpy()
    ok = np.isfinite(r)
    per_episode[e[ok]] = r[ok]
    return np.asarray(per_episode[episode])


def _speeds(df: pl.DataFrame, agent: np.ndarray, episode: np.ndarray) -> np.ndarray:
    """||v|| per row of ``df`` (in its order).

    Null ``vx, vy`` are filled exactly as ``stylepredict.tracks.derive_velocities`` fills them
    (numpy ``gradient`` along each run of consecutive frames of an agent: central inside,
    one-sided at the ends, 0 for an isolated frame), vectorised over integer codes.
    """
    vx = df["vx"].to_numpy()
    vy = df["vy"].to_numpy()
    null_x = df["vx"].is_null().to_numpy()
    null_y = df["vy"].is_null().to_numpy()
    if not (null_x.any() or null_y.any()):
        return np.asarray(np.hypot(vx, vy))
    frames = df["frame"].to_numpy().astype(np.int64)
    dt = 1.0 / _episode_rates(episode, frames, df["t"].to_numpy())
    order = np.lexsort((frames, agent))
    a, f, step = agent[order], frames[order], dt[order]
    n = len(order)
    has_prev = np.zeros(n, dtype=bool)
    has_prev[1:] = (a[1:] == a[:-1]) & (f[1:] == f[:-1] + 1)
    has_next = np.zeros(n, dtype=bool)
    has_next[:-1] = has_prev[1:]
    both, only_next, only_prev = has_prev & has_next, has_next & ~has_prev, has_prev & ~has_next
    out = []
    for column, given, null in (("x", vx, null_x), ("y", vy, null_y)):
        p = df[column].to_numpy()[order]
        d = np.zeros(n)
        nxt = np.append(p[1:], 0.0)
        prv = np.insert(p[:-1], 0, 0.0)
        d[both] = (nxt[both] - prv[both]) / (2.0 * step[both])
        d[only_next] = (nxt[only_next] - p[only_next]) / step[only_next]
        d[only_prev] = (p[only_prev] - prv[only_prev]) / step[only_prev]
        derived = np.empty(n)
        derived[order] = d
        out.append(np.where(null, derived, given))
    return np.hypot(out[0], out[1])


def frame_layout(tracks: pl.DataFrame) -> FrameLayout:
    """Sort tracks frame by frame and index the frames and agents.

    Velocities missing in the input are derived by finite differences, as
    ``stylepredict.tracks.derive_velocities`` derives them. Sorting uses integer codes of the string
    columns, so the agents inside a frame are in order of first appearance, not string order
    (no result depends on that order beyond the last bit of a floating-point sum).

    Raises:
        TracksError: a table that does not fit the tracks schema.
    """
    df = conform_tracks(tracks)
    n = df.height
    frames = df["frame"].to_numpy().astype(np.int64)
    if n:
        agent_of_row, ep, n_agents = _agent_codes(df)
    else:
        agent_of_row = ep = np.zeros(0, dtype=np.int64)
        n_agents = 0
    order = _frame_order(ep, frames, agent_of_row)
    ep_s, fr_s = ep[order], frames[order]
    if n:
        change = np.ones(n, dtype=bool)
        change[1:] = (ep_s[1:] != ep_s[:-1]) | (fr_s[1:] != fr_s[:-1])
        starts = np.flatnonzero(change)
        offsets = np.append(starts, n).astype(np.int64)
        prev_group = np.arange(len(starts), dtype=np.int64) - 1
        first_of_episode = np.ones(len(starts), dtype=bool)
        first_of_episode[1:] = ep_s[starts[1:]] != ep_s[starts[:-1]]
        prev_group[first_of_episode] = -1
    else:
        offsets = np.zeros(1, dtype=np.int64)
        prev_group = np.zeros(0, dtype=np.int64)
    return FrameLayout(
        table=df,
        order=order,
        offsets=offsets,
        prev_group=prev_group,
        agent_index=np.ascontiguousarray(agent_of_row[order], dtype=np.int64),
        n_agents=n_agents,
        x=np.ascontiguousarray(df["x"].to_numpy()[order], dtype=np.float64),
        y=np.ascontiguousarray(df["y"].to_numpy()[order], dtype=np.float64),
        speed=_speeds(df, agent_of_row, ep)[order] if n else np.zeros(0),
    )


def frame_edges(
    layout: FrameLayout, radius: float, counts: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Sorted-row pairs (i < j) of every edge of every frame's graph, in frame order.

    Args:
        layout: the frame layout.
        radius: the graph radius r [m].
        counts: the edge count of every frame if already known (saves a pass).

    Returns:
        Two int64 arrays of row positions in the layout's sorted order.

    Raises:
        ConfigError: a non-positive radius.
    """
    from stylepredict.engine import _kernels

    r2 = check_radius(radius) ** 2
    with kernel_threading():
        if counts is None:
            counts, _ = _kernels.count_edges_frames(layout.offsets, layout.x, layout.y, r2)
        edge_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        return _kernels.edges_frames(layout.offsets, layout.x, layout.y, r2, edge_offsets)


def frame_pass(
    layout: FrameLayout, radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One pass of the kernels over every frame: closeness, edges and candidate first meetings.

    Args:
        layout: the frame layout.
        radius: the graph radius r [m].

    Returns:
        Closeness per sorted row; the edges as sorted-row pairs (i < j) in frame order; and a
        boolean per edge, False where the two agents were already joined in the episode's
        previous frame group (then it cannot be their first meeting).

    Raises:
        ConfigError: a non-positive radius.
    """
    from stylepredict.engine import _kernels

    r2 = check_radius(radius) ** 2
    args = (layout.offsets, layout.prev_group, layout.agent_index, layout.x, layout.y, r2)
    if kernel_threads() == 1:
        counts, order = _kernels.count_edges_frames_serial(layout.offsets, layout.x, layout.y, r2)
        edge_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        return _kernels.closeness_and_candidates_serial(*args, edge_offsets, order)
    with kernel_threading():
        counts, order = _kernels.count_edges_frames(layout.offsets, layout.x, layout.y, r2)
        edge_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        return _kernels.closeness_and_candidates(*args, edge_offsets, order)


def candidate_edges(layout: FrameLayout, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """The edges that may be first meetings, in frame order (a superset of first meetings).

    An edge whose agents were joined in the episode's previous frame group is left out: it
    cannot be their first meeting. What remains (new pairs and re-meetings) is usually a small
    fraction of all edges.

    Raises:
        ConfigError: a non-positive radius.
    """
    _, rows_i, rows_j, candidate = frame_pass(layout, radius)
    return rows_i[candidate], rows_j[candidate]


def first_meetings(
    layout: FrameLayout, rows_i: np.ndarray, rows_j: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For every pair of agents ever joined, the rows (i, j) of the frame where they first met.

    Args:
        layout: the frame layout the rows index into.
        rows_i, rows_j: edges in frame order (``frame_edges`` or ``candidate_edges``).

    Returns:
        Two sorted-row arrays, one entry per distinct pair, in order of first meeting.
    """
    if len(rows_i) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    ai = layout.agent_index[rows_i]
    aj = layout.agent_index[rows_j]
    lo = np.minimum(ai, aj)
    hi = np.maximum(ai, aj)
    key = lo * np.int64(max(layout.n_agents, 1)) + hi
    # np.unique's index is the first occurrence; edges are in frame order, so: the first frame
    _, first = np.unique(key, return_index=True)
    first.sort()
    return rows_i[first], rows_j[first]


def accumulated_edges(tracks: pl.DataFrame, radius: float = DEFAULT_RADIUS_M) -> pl.DataFrame:
    """The accumulated neighbour relation: every pair ever joined and the frame it first was.

    Edges once formed are kept (the meaning of the paper's Eq. 1, SPEC §2); memory grows with
    the pairs actually met.

    Args:
        tracks: a tracks table.
        radius: the graph radius r [m].

    Returns:
        ``episode_id, agent_i, agent_j, first_frame`` with ``agent_i < agent_j`` (as strings),
        and ``distance`` [m] at the first meeting, sorted by episode, first frame and pair.

    Raises:
        ConfigError: a non-positive radius.
        TracksError: a table that does not fit the tracks schema.
    """
    layout = frame_layout(tracks)
    rows_i, rows_j = candidate_edges(layout, radius)
    fi, fj = first_meetings(layout, rows_i, rows_j)
    table = layout.table
    ti, tj = layout.order[fi], layout.order[fj]
    a = table["agent_id"].gather(ti)
    b = table["agent_id"].gather(tj)
    out = pl.DataFrame(
        {
            "episode_id": table["episode_id"].gather(ti),
            "agent_i": pl.select(pl.min_horizontal(a, b)).to_series(),
            "agent_j": pl.select(pl.max_horizontal(a, b)).to_series(),
            "first_frame": table["frame"].gather(ti),
            "distance": np.hypot(layout.x[fi] - layout.x[fj], layout.y[fi] - layout.y[fj]),
        }
    )
    return out.sort("episode_id", "first_frame", "agent_i", "agent_j")
