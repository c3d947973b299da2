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

from stylepredict._callable import make_callable
from stylepredict.graph import (
    DEFAULT_RADIUS_M,
    FrameLayout,
    check_radius,
    first_meetings,
    frame_edges,
    frame_layout,
)

CENTRALITY_SCHEMA = {
    "episode_id": pl.String(),
    "frame": pl.Int32(),
    "agent_id": pl.String(),
    "closeness": pl.Float64(),
    "degree": pl.Int32(),
}


def degree_increments(layout: FrameLayout, rows_i: np.ndarray, rows_j: np.ndarray) -> np.ndarray:
    """Per row, how many new slower neighbours the row's agent gains at that frame."""
    fi, fj = first_meetings(layout, rows_i, rows_j)
    inc = np.zeros(layout.table.height, dtype=np.int32)
    si = layout.speed[fi]
    sj = layout.speed[fj]
    np.add.at(inc, fi[si > sj], 1)
    np.add.at(inc, fj[sj > si], 1)
    return inc


def centrality_arrays(layout: FrameLayout, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Closeness and degree for every row of ``layout.table`` (in its order)."""
    from stylepredict import _kernels

    r2 = check_radius(radius) ** 2
    if layout.table.height == 0:
        return np.zeros(0), np.zeros(0, dtype=np.int32)
    closeness, counts = _kernels.closeness_frames(layout.offsets, layout.x, layout.y, r2)
    rows_i, rows_j = frame_edges(layout, radius, counts=counts)
    inc = degree_increments(layout, rows_i, rows_j)
    # cumulative per agent along its frames (rows are in frame order inside an episode)
    degree = (
        pl.DataFrame({"agent": layout.agent_index, "inc": inc})
        .select(pl.col("inc").cum_sum().over("agent"))
        .to_series()
        .to_numpy()
        .astype(np.int32)
    )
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
    layout = frame_layout(tracks)
    closeness, degree = centrality_arrays(layout, radius)
    out = layout.table.select("episode_id", "frame", "agent_id", "_row").with_columns(
        pl.Series("closeness", closeness, dtype=pl.Float64),
        pl.Series("degree", degree, dtype=pl.Int32),
    )
    return out.sort("_row").drop("_row")


make_callable(__name__, "centrality")
