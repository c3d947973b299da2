"""Traffic graphs (SPEC §2): per-frame radius graphs and the accumulated neighbour relation.

At frame t the graph G_t has one vertex per agent present; i and j are joined iff
``||p_i − p_j||² < μ`` with ``μ = r²`` (the public parameter is the radius r in metres); an edge
costs ``||p_i − p_j||``. The paper's Eq. 1 grows one dense N×N matrix per ego and resets it at N
vehicles; its meaning — an edge once formed is kept — is implemented here with sparse edge lists:
memory grows with the pairs actually met, not N². (The dense construction lives only in the
tests, as a reference.)

Nothing here builds a graph object per frame: rows are laid out frame by frame
(``FrameLayout``) and the numba kernels in ``stylepredict._kernels`` work on the flat arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import polars as pl

from stylepredict.errors import ConfigError
from stylepredict.tracks import conform_tracks, derive_velocities

DEFAULT_RADIUS_M = 20.0  # [m] SPEC §2: start at 20 m; the robustness study refines it


@dataclass(frozen=True)
class FrameLayout:
    """Tracks rows sorted by (episode, frame, agent) with frame boundaries and integer ids.

    Attributes:
        table: the sorted tracks (with velocities filled) and a ``_row`` column holding each
            row's index in the caller's table.
        offsets: ``offsets[f]:offsets[f+1]`` are the rows of frame group f (int64).
        agent_index: per row, a dense integer id of its (episode, agent) pair.
        n_agents: number of distinct (episode, agent) pairs.
        x, y, speed: per-row arrays [m], [m], [m/s].
    """

    table: pl.DataFrame
    offsets: np.ndarray
    agent_index: np.ndarray
    n_agents: int
    x: np.ndarray
    y: np.ndarray
    speed: np.ndarray


def check_radius(radius: float) -> float:
    """Validate the graph radius [m]."""
    if not (np.isfinite(radius) and radius > 0):
        raise ConfigError(f"radius must be a positive number of metres, got {radius}")
    return float(radius)


def frame_layout(tracks: pl.DataFrame) -> FrameLayout:
    """Sort tracks frame by frame and index the frames and agents.

    Velocities missing in the input are derived by finite differences
    (``stylepredict.tracks.derive_velocities``).
    """
    df = conform_tracks(tracks).with_row_index("_row")
    row = df["_row"]
    df = derive_velocities(df.drop("_row").with_columns(row)).sort(
        "episode_id", "frame", "agent_id"
    )
    ep_codes = df["episode_id"].cast(pl.Categorical).to_physical().to_numpy().astype(np.int64)
    frames = df["frame"].to_numpy().astype(np.int64)
    n = df.height
    if n:
        change = np.ones(n, dtype=bool)
        change[1:] = (ep_codes[1:] != ep_codes[:-1]) | (frames[1:] != frames[:-1])
        offsets = np.append(np.flatnonzero(change), n).astype(np.int64)
    else:
        offsets = np.zeros(1, dtype=np.int64)
    agent_index = (
        df.select(pl.struct("episode_id", "agent_id").rank("dense") - 1).to_series().to_numpy()
    ).astype(np.int64)
    vx = df["vx"].fill_null(0.0).to_numpy()
    vy = df["vy"].fill_null(0.0).to_numpy()
    return FrameLayout(
        table=df,
        offsets=offsets,
        agent_index=agent_index,
        n_agents=int(agent_index.max() + 1) if n else 0,
        x=np.ascontiguousarray(df["x"].to_numpy(), dtype=np.float64),
        y=np.ascontiguousarray(df["y"].to_numpy(), dtype=np.float64),
        speed=np.hypot(vx, vy),
    )


def frame_edges(
    layout: FrameLayout, radius: float, counts: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Row-index pairs (i < j) of every edge of every frame's graph, in frame order.

    Args:
        layout: the frame layout.
        radius: the graph radius r [m].
        counts: the edge count of every frame if already known (saves a pass).
    """
    from stylepredict import _kernels

    r2 = check_radius(radius) ** 2
    if counts is None:
        counts = _kernels.count_edges_frames(layout.offsets, layout.x, layout.y, r2)
    edge_offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return _kernels.edges_frames(layout.offsets, layout.x, layout.y, r2, edge_offsets)


def first_meetings(
    layout: FrameLayout, rows_i: np.ndarray, rows_j: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For every pair of agents ever joined, the rows (i, j) of the frame where they first met.

    Args:
        layout: the frame layout the rows index into.
        rows_i, rows_j: edges in frame order (``frame_edges``).

    Returns:
        Two row-index arrays, one entry per distinct pair, in order of first meeting.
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

    Returns:
        ``episode_id, agent_i, agent_j, first_frame`` with ``agent_i < agent_j`` (as strings),
        and ``distance`` [m] at the first meeting.
    """
    layout = frame_layout(tracks)
    rows_i, rows_j = frame_edges(layout, radius)
    fi, fj = first_meetings(layout, rows_i, rows_j)
    table = layout.table
    a = table["agent_id"].gather(fi)
    b = table["agent_id"].gather(fj)
    out = pl.DataFrame(
        {
            "episode_id": table["episode_id"].gather(fi),
            "agent_i": pl.select(pl.min_horizontal(a, b)).to_series(),
            "agent_j": pl.select(pl.max_horizontal(a, b)).to_series(),
            "first_frame": table["frame"].gather(fi),
            "distance": np.hypot(layout.x[fi] - layout.x[fj], layout.y[fi] - layout.y[fj]),
        }
    )
    return out.sort("episode_id", "first_frame", "agent_i", "agent_j")
