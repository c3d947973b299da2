"""numba kernels of the per-frame traffic-graph computations (imported lazily: slow to load).

The rows of one frame are a contiguous slice ``offsets[f]:offsets[f + 1]`` of the position
arrays. Each frame's graph joins i and j iff ``||p_i - p_j||² < r²`` with edge cost
``||p_i - p_j||`` (SPEC §2). Frames are independent and run in parallel (``prange``).

Closeness (SPEC §3, Wasserman–Faust): shortest paths by Floyd–Warshall per connected component,
skipped for components that are cliques (with Euclidean costs the direct edge is a shortest path
— triangle inequality — so only pairs farther apart than r need multi-hop paths), and rows that
cannot reach the pivot are skipped.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

INF = np.inf


@njit(cache=True, nogil=True)
def _closeness_one_frame(x: np.ndarray, y: np.ndarray, r2: float, out: np.ndarray) -> int:
    """Closeness of the n agents of one frame into ``out``; returns the number of edges."""
    n = x.shape[0]
    if n <= 1:
        for i in range(n):
            out[i] = 0.0
        return 0
    dist = np.empty((n, n))
    parent = np.arange(n)
    n_edges = 0
    for i in range(n):
        dist[i, i] = 0.0
        for j in range(i + 1, n):
            dx = x[i] - x[j]
            dy = y[i] - y[j]
            d2 = dx * dx + dy * dy
            if d2 < r2:
                # below ~1e-154 m the squares underflow: hypot keeps such distances exact
                d = np.sqrt(d2) if d2 > 1e-300 else np.hypot(dx, dy)
                n_edges += 1
                # union by path halving
                a = i
                while parent[a] != a:
                    parent[a] = parent[parent[a]]
                    a = parent[a]
                b = j
                while parent[b] != b:
                    parent[b] = parent[parent[b]]
                    b = parent[b]
                if a != b:
                    if a < b:
                        parent[b] = a
                    else:
                        parent[a] = b
            else:
                d = INF
            dist[i, j] = d
            dist[j, i] = d
    # component label of every vertex
    label = np.empty(n, dtype=np.int64)
    for i in range(n):
        a = i
        while parent[a] != a:
            a = parent[a]
        label[i] = a
    # group vertices by component
    order = np.argsort(label, kind="mergesort")
    start = 0
    while start < n:
        comp = label[order[start]]
        stop = start
        while stop < n and label[order[stop]] == comp:
            stop += 1
        m = stop - start
        if m >= 3:
            # edges inside the component: is it a clique?
            direct = 0
            for a in range(start, stop):
                ia = order[a]
                for b in range(a + 1, stop):
                    if dist[ia, order[b]] < INF:
                        direct += 1
            if direct < m * (m - 1) // 2:
                sub = np.empty((m, m))
                for a in range(m):
                    for b in range(m):
                        sub[a, b] = dist[order[start + a], order[start + b]]
                for k in range(m):
                    for a in range(m):
                        dak = sub[a, k]
                        if dak == INF:
                            continue
                        for b in range(m):
                            v = dak + sub[k, b]
                            if v < sub[a, b]:
                                sub[a, b] = v
                for a in range(m):
                    for b in range(m):
                        dist[order[start + a], order[start + b]] = sub[a, b]
        start = stop
    for i in range(n):
        total = 0.0
        reach = 0
        for j in range(n):
            if j != i and dist[i, j] < INF:
                total += dist[i, j]
                reach += 1
        if total > 0.0:
            out[i] = (reach / total) * (reach / (n - 1.0))
        else:
            out[i] = 0.0
    return n_edges


@njit(parallel=True, cache=True)
def closeness_frames(
    offsets: np.ndarray, x: np.ndarray, y: np.ndarray, r2: float
) -> tuple[np.ndarray, np.ndarray]:
    """Closeness of every row and the edge count of every frame."""
    n_frames = offsets.shape[0] - 1
    closeness = np.zeros(x.shape[0])
    edge_counts = np.zeros(n_frames, dtype=np.int64)
    for f in prange(n_frames):
        s = offsets[f]
        e = offsets[f + 1]
        edge_counts[f] = _closeness_one_frame(x[s:e], y[s:e], r2, closeness[s:e])
    return closeness, edge_counts


@njit(parallel=True, cache=True)
def edges_frames(
    offsets: np.ndarray, x: np.ndarray, y: np.ndarray, r2: float, edge_offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Row indices (i < j) of every edge of every frame, frame by frame in order."""
    n_frames = offsets.shape[0] - 1
    total = edge_offsets[n_frames]
    rows_i = np.empty(total, dtype=np.int64)
    rows_j = np.empty(total, dtype=np.int64)
    for f in prange(n_frames):
        s = offsets[f]
        e = offsets[f + 1]
        k = edge_offsets[f]
        for i in range(s, e):
            for j in range(i + 1, e):
                dx = x[i] - x[j]
                dy = y[i] - y[j]
                if dx * dx + dy * dy < r2:
                    rows_i[k] = i
                    rows_j[k] = j
                    k += 1
    return rows_i, rows_j


@njit(parallel=True, cache=True)
def count_edges_frames(offsets: np.ndarray, x: np.ndarray, y: np.ndarray, r2: float) -> np.ndarray:
    """The number of edges of every frame's graph."""
    n_frames = offsets.shape[0] - 1
    counts = np.zeros(n_frames, dtype=np.int64)
    for f in prange(n_frames):
        s = offsets[f]
        e = offsets[f + 1]
        c = 0
        for i in range(s, e):
            for j in range(i + 1, e):
                dx = x[i] - x[j]
                dy = y[i] - y[j]
                if dx * dx + dy * dy < r2:
                    c += 1
        counts[f] = c
    return counts
