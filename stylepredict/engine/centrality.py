"""Degree and closeness centrality per agent and frame (SPEC §3), vectorised over frames.

- **Closeness** ζ_c on each frame's graph G_t alone: ``(n_i − 1) / Σ_j d_t(i, j)`` over the n_i
  agents of i's component, scaled by ``(n_i − 1) / (|V_t| − 1)`` (Wasserman–Faust, as networkx
  with ``wf_improved=True``); 0 for an isolated agent or a one-agent frame.
- **Degree** ζ_d: the number of distinct agents j that became i's neighbours up to t under the
  "new, slower neighbour" rule — j counts for i at the first frame i and j are joined, and only
  if ``||v_i|| > ||v_j||`` at that frame (a tie counts for neither; the pair is then met and
  never counts later). It never decreases.

networkx per frame is the reference the tests compare against and the benchmark beats; it is
never used here.
"""

from __future__ import annotations

import numpy as np
import polars as pl

from stylepredict.engine.graph import (
    DEFAULT_RADIUS_M,
    FrameLayout,
    check_radius,
    first_meetings,
    frame_layout,
    frame_pass,
)

CENTRALITY_SCHEMA = {
    "episode_id": pl.String(),
    "frame": pl.Int32(),
    "agent_id": pl.String(),
    "closeness": pl.Float64(),
    "degree": pl.Int32(),
}


def degree_increments(layout: FrameLayout, rows_i: np.ndarray, rows_j: np.ndarray) -> np.ndarray:
    """Per sorted row, how many new slower neighbours the row's agent gains at that frame.

    Args:
        layout: the frame layout.
        rows_i, rows_j: edges in frame order that include every first meeting
            (``graph.candidate_edges`` or ``graph.frame_edges``).
    """
    fi, fj = first_meetings(layout, rows_i, rows_j)
    inc = np.zeros(layout.x.shape[0], dtype=np.int64)
    si = layout.speed[fi]
    sj = layout.speed[fj]
    np.add.at(inc, fi[si > sj], 1)
    np.add.at(inc, fj[sj > si], 1)
    return inc


def centrality_arrays(layout: FrameLayout, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Closeness and degree for every row of ``layout.table`` (in the caller's row order).

    Raises:
        ConfigError: a non-positive radius.
    """
    from stylepredict.engine import _kernels

    check_radius(radius)
    n = layout.x.shape[0]
    if n == 0:
        return np.zeros(0), np.zeros(0, dtype=np.int32)
    closeness_sorted, rows_i, rows_j, candidate = frame_pass(layout, radius)
    inc = degree_increments(layout, rows_i[candidate], rows_j[candidate])
    # rows are in frame order inside an episode: a running sum per agent
    degree_sorted = _kernels.cumulative_per_agent(layout.agent_index, inc, layout.n_agents)
    closeness = np.empty(n)
    degree = np.empty(n, dtype=np.int32)
    closeness[layout.order] = closeness_sorted
    degree[layout.order] = degree_sorted
    return closeness, degree


def centrality(tracks: pl.DataFrame, radius: float = DEFAULT_RADIUS_M) -> pl.DataFrame:
    """Closeness and degree centrality of every agent at every frame.

    Args:
        tracks: a tracks table (``stylepredict.tracks`` schema); ``vx, vy`` are used where
            present, derived from positions where null.
        radius: the graph radius r [m] (μ = r²).

    Returns:
        ``episode_id, frame, agent_id, closeness, degree`` — one row per row of ``tracks``,
        in the same order.

    Raises:
        ConfigError: a non-positive radius.
        TracksError: a table that does not fit the tracks schema.
    """
    check_radius(radius)
    layout = frame_layout(tracks)
    closeness, degree = centrality_arrays(layout, radius)
    return layout.table.select("episode_id", "frame", "agent_id").with_columns(
        pl.Series("closeness", closeness, dtype=pl.Float64),
        pl.Series("degree", degree, dtype=pl.Int32),
    )
