"""numba kernels of the per-frame traffic-graph computations (imported lazily: slow to load).

Rows are sorted by (episode, frame, agent) and the rows of frame group f are the contiguous
slice ``offsets[f]:offsets[f + 1]``; inside a group the agents' dense ids ascend. Each
frame's graph joins i and j iff ``||p_i - p_j||² < r²`` with edge cost ``||p_i - p_j||``
(SPEC §2). Frames are independent and run in parallel (``prange``).

- **Edges** by a sweep over the frame's agents sorted by x: once ``(x_j − x_i)² ≥ r²`` no later
  agent can be joined to i (the squared distance is at least that), so a frame costs
  O(n log n + edges) instead of O(n²). The test ``dx² + dy² < r²`` is the same expression as
  the all-pairs one, bit for bit.
- **Closeness** (SPEC §3, Wasserman–Faust): components by union-find; in a component that is a
  clique every shortest path is the direct edge (triangle inequality, Euclidean costs), so the
  distance sums come straight from the edges; other components get Floyd–Warshall on their
  own dense m×m block, rows that cannot reach the pivot skipped, the inner loop branch-free
  (``min``) so LLVM vectorises it.
- **Degree** needs every pair's first meeting. An edge whose two agents were already joined in
  the episode's previous frame group cannot be a first meeting, so each edge is flagged as a
  *candidate* (new pairs and re-meetings) or not; ``stylepredict.engine.graph`` keeps the first
  occurrence of each pair among the candidates. A first cheap pass counts the edges of every
  frame so that the main pass writes them into one preallocated array.
- Rows of a frame are matched to the previous frame group by merging their ascending agent
  ids (no search per edge).
"""

from __future__ import annotations

import numpy as np
from numba import prange

from stylepredict._numba import njit

INF = np.inf


@njit(cache=True, nogil=True)
def _sweep_count(x: np.ndarray, y: np.ndarray, r2: float, order: np.ndarray) -> int:
    """Number of edges of one frame (``order`` sorts ``x``)."""
    n = x.shape[0]
    c = 0
    for a in range(n):
        i = order[a]
        xi = x[i]
        yi = y[i]
        for b in range(a + 1, n):
            j = order[b]
            dx = xi - x[j]
            dx2 = dx * dx
            if dx2 >= r2:
                break
            dy = yi - y[j]
            if dx2 + dy * dy < r2:
                c += 1
    return c


@njit(cache=True, nogil=True)
def _sweep_fill(
    x: np.ndarray,
    y: np.ndarray,
    r2: float,
    order: np.ndarray,
    ei: np.ndarray,
    ej: np.ndarray,
    ew: np.ndarray,
) -> None:
    """Write the edges (local i < j) and their costs of one frame."""
    n = x.shape[0]
    k = 0
    for a in range(n):
        i = order[a]
        xi = x[i]
        yi = y[i]
        for b in range(a + 1, n):
            j = order[b]
            dx = xi - x[j]
            dx2 = dx * dx
            if dx2 >= r2:
                break
            dy = yi - y[j]
            d2 = dx2 + dy * dy
            if d2 < r2:
                ei[k] = min(i, j)
                ej[k] = max(i, j)
                # below ~1e-154 m the squares underflow: hypot keeps such distances exact
                ew[k] = np.sqrt(d2) if d2 > 1e-300 else np.hypot(dx, dy)
                k += 1


@njit(cache=True, nogil=True)
def _frame_edges(
    x: np.ndarray, y: np.ndarray, r2: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    order = np.argsort(x)
    m = _sweep_count(x, y, r2, order)
    ei = np.empty(m, dtype=np.int64)
    ej = np.empty(m, dtype=np.int64)
    ew = np.empty(m)
    _sweep_fill(x, y, r2, order, ei, ej, ew)
    return ei, ej, ew


@njit(cache=True, nogil=True)
def _find(parent: np.ndarray, a: int) -> int:
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(cache=True, nogil=True)
def _closeness_from_edges(
    n: int, ei: np.ndarray, ej: np.ndarray, ew: np.ndarray, out: np.ndarray
) -> None:
    """Closeness of the n agents of one frame from its edge list."""
    if n <= 1:
        for i in range(n):
            out[i] = 0.0
        return
    parent = np.arange(n)
    for k in range(ei.shape[0]):
        a = _find(parent, ei[k])
        b = _find(parent, ej[k])
        if a != b:
            if a < b:
                parent[b] = a
            else:
                parent[a] = b
    label = np.empty(n, dtype=np.int64)
    size = np.zeros(n, dtype=np.int64)
    for i in range(n):
        label[i] = _find(parent, i)
        size[label[i]] += 1
    comp_edges = np.zeros(n, dtype=np.int64)
    total = np.zeros(n)
    for k in range(ei.shape[0]):
        comp_edges[label[ei[k]]] += 1
        total[ei[k]] += ew[k]
        total[ej[k]] += ew[k]
    # components that are not cliques need shortest paths
    for c in range(n):
        m = size[c]
        if m < 3 or comp_edges[c] == m * (m - 1) // 2:
            continue
        members = np.empty(m, dtype=np.int64)
        local = np.full(n, -1, dtype=np.int64)
        q = 0
        for i in range(n):
            if label[i] == c:
                members[q] = i
                local[i] = q
                q += 1
        dist = np.full((m, m), INF)
        for a in range(m):
            dist[a, a] = 0.0
        for k in range(ei.shape[0]):
            if label[ei[k]] == c:
                a = local[ei[k]]
                b = local[ej[k]]
                dist[a, b] = ew[k]
                dist[b, a] = ew[k]
        # Floyd–Warshall. Pass k leaves row k unchanged (d[k, k] = 0) and the matrix stays
        # symmetric, so a copy of row k serves as both d[k, ·] and d[·, k]; without aliasing
        # and with a select instead of a branch the inner loop vectorises (2× measured).
        krow = np.empty(m)
        for k in range(m):
            for b in range(m):
                krow[b] = dist[k, b]
            for a in range(m):
                dak = krow[a]
                if dak == INF:
                    continue
                row = dist[a]
                for b in range(m):
                    v = dak + krow[b]
                    row[b] = v if v < row[b] else row[b]
        for a in range(m):
            s = 0.0
            for b in range(m):
                if b != a:
                    s += dist[a, b]
            total[members[a]] = s
    for i in range(n):
        reach = size[label[i]] - 1
        if total[i] > 0.0:
            out[i] = (reach / total[i]) * (reach / (n - 1.0))
        else:
            out[i] = 0.0


@njit(cache=True, nogil=True)
def _prev_rows(agent: np.ndarray, s: int, e: int, ps: int, pe: int) -> np.ndarray:
    """For each row of ``s:e``, the row of the same agent in ``ps:pe`` or -1 (a merge: both
    slices hold ascending agent ids)."""
    out = np.full(e - s, -1, dtype=np.int64)
    if ps < 0:
        return out
    q = ps
    for r in range(s, e):
        a = agent[r]
        while q < pe and agent[q] < a:
            q += 1
        if q < pe and agent[q] == a:
            out[r - s] = q
    return out


@njit(cache=True, nogil=True)
def _is_candidate(
    li: int, lj: int, prev: np.ndarray, x: np.ndarray, y: np.ndarray, r2: float
) -> bool:
    """Were local rows li and lj's agents not joined in the previous frame group?"""
    pi = prev[li]
    pj = prev[lj]
    if pi < 0 or pj < 0:
        return True
    dx = x[pi] - x[pj]
    dy = y[pi] - y[pj]
    return not (dx * dx + dy * dy < r2)


@njit(cache=True, nogil=True)
def _main_one(
    f: int,
    offsets: np.ndarray,
    prev_group: np.ndarray,
    agent: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    r2: float,
    edge_offsets: np.ndarray,
    closeness: np.ndarray,
    rows_i: np.ndarray,
    rows_j: np.ndarray,
    cost: np.ndarray,
    candidate: np.ndarray,
    x_order: np.ndarray,
) -> None:
    """Frame group f of ``closeness_and_candidates``."""
    s = offsets[f]
    e = offsets[f + 1]
    k0 = edge_offsets[f]
    k1 = edge_offsets[f + 1]
    ei = rows_i[k0:k1]
    ej = rows_j[k0:k1]
    ew = cost[k0:k1]
    _sweep_fill(x[s:e], y[s:e], r2, x_order[s:e], ei, ej, ew)
    _closeness_from_edges(e - s, ei, ej, ew, closeness[s:e])
    pg = prev_group[f]
    ps = offsets[pg] if pg >= 0 else -1
    pe = offsets[pg + 1] if pg >= 0 else -1
    prev = _prev_rows(agent, s, e, ps, pe)
    for q in range(k1 - k0):
        candidate[k0 + q] = _is_candidate(ei[q], ej[q], prev, x, y, r2)
        ei[q] += s
        ej[q] += s


@njit(parallel=True, cache=True)
def closeness_and_candidates(
    offsets: np.ndarray,
    prev_group: np.ndarray,
    agent: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    r2: float,
    edge_offsets: np.ndarray,
    x_order: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Closeness of every row; every edge (rows i < j, frame group by group in order) and
    whether it is a candidate first meeting. Frame groups in parallel.

    ``edge_offsets`` is the cumulative edge count and ``x_order`` the per-frame x order, both
    from ``count_edges_frames``; ``prev_group[f]`` the previous frame group of the same
    episode, or -1.
    """
    n_frames = offsets.shape[0] - 1
    total = edge_offsets[n_frames]
    closeness = np.zeros(x.shape[0])
    rows_i = np.empty(total, dtype=np.int64)
    rows_j = np.empty(total, dtype=np.int64)
    cost = np.empty(total)
    candidate = np.zeros(total, dtype=np.bool_)
    for f in prange(n_frames):
        _main_one(
            f, offsets, prev_group, agent, x, y, r2, edge_offsets,
            closeness, rows_i, rows_j, cost, candidate, x_order,
        )  # fmt: skip
    return closeness, rows_i, rows_j, candidate


@njit(cache=True)
def closeness_and_candidates_serial(
    offsets: np.ndarray,
    prev_group: np.ndarray,
    agent: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    r2: float,
    edge_offsets: np.ndarray,
    x_order: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``closeness_and_candidates`` on the calling thread (no parallel launch: on a busy
    2-core machine the launch and its barrier cost more than a second thread gains)."""
    n_frames = offsets.shape[0] - 1
    total = edge_offsets[n_frames]
    closeness = np.zeros(x.shape[0])
    rows_i = np.empty(total, dtype=np.int64)
    rows_j = np.empty(total, dtype=np.int64)
    cost = np.empty(total)
    candidate = np.zeros(total, dtype=np.bool_)
    for f in range(n_frames):
        _main_one(
            f, offsets, prev_group, agent, x, y, r2, edge_offsets,
            closeness, rows_i, rows_j, cost, candidate, x_order,
        )  # fmt: skip
    return closeness, rows_i, rows_j, candidate


@njit(parallel=True, cache=True)
def count_edges_frames(
    offsets: np.ndarray, x: np.ndarray, y: np.ndarray, r2: float
) -> tuple[np.ndarray, np.ndarray]:
    """The number of edges of every frame group's graph, and per row its frame's x order
    (local indices), kept for the main pass. Frame groups in parallel."""
    n_frames = offsets.shape[0] - 1
    counts = np.zeros(n_frames, dtype=np.int64)
    x_order = np.empty(x.shape[0], dtype=np.int64)
    for f in prange(n_frames):
        s = offsets[f]
        e = offsets[f + 1]
        order = np.argsort(x[s:e])
        x_order[s:e] = order
        counts[f] = _sweep_count(x[s:e], y[s:e], r2, order)
    return counts, x_order


@njit(cache=True)
def count_edges_frames_serial(
    offsets: np.ndarray, x: np.ndarray, y: np.ndarray, r2: float
) -> tuple[np.ndarray, np.ndarray]:
    """``count_edges_frames`` on the calling thread."""
    n_frames = offsets.shape[0] - 1
    counts = np.zeros(n_frames, dtype=np.int64)
    x_order = np.empty(x.shape[0], dtype=np.int64)
    for f in range(n_frames):
        s = offsets[f]
        e = offsets[f + 1]
        order = np.argsort(x[s:e])
        x_order[s:e] = order
        counts[f] = _sweep_count(x[s:e], y[s:e], r2, order)
    return counts, x_order


@njit(parallel=True, cache=True)
def edges_frames(
    offsets: np.ndarray, x: np.ndarray, y: np.ndarray, r2: float, edge_offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Row indices (i < j) of every edge of every frame group, group by group in order."""
    n_frames = offsets.shape[0] - 1
    total = edge_offsets[n_frames]
    rows_i = np.empty(total, dtype=np.int64)
    rows_j = np.empty(total, dtype=np.int64)
    for f in prange(n_frames):
        s = offsets[f]
        e = offsets[f + 1]
        ei, ej, _ = _frame_edges(x[s:e], y[s:e], r2)
        k = edge_offsets[f]
        for q in range(ei.shape[0]):
            rows_i[k + q] = s + ei[q]
            rows_j[k + q] = s + ej[q]
    return rows_i, rows_j


@njit(cache=True)
def cumulative_per_agent(agent: np.ndarray, inc: np.ndarray, n_agents: int) -> np.ndarray:
    """Running sum of ``inc`` per agent along the rows (rows in frame order per episode)."""
    acc = np.zeros(n_agents, dtype=np.int64)
    out = np.empty(agent.shape[0], dtype=np.int32)
    for r in range(agent.shape[0]):
        acc[agent[r]] += inc[r]
        out[r] = acc[agent[r]]
    return out
