"""numba kernel of ``tracks.resample`` (imported lazily: numba is slow to load).

One pass over every track at once. For grid point k of a track, the bracketing stamps are
found by a pointer that only moves forward along the track's sorted stamps (a merge of the
grid points and the stamps, O(stamps + grid points)), which is what ``searchsorted(side=
"left")`` over the track gives. The arithmetic is that of the per-track numpy loop this
replaced (kept as the reference in ``tests/ingest/test_fast_paths.py``), operation for
operation, so the results are identical to the last bit.

The kept grid points are written straight into the output order (episode, frame, agent) by
a counting sort over (episode, frame) buckets: tracks are numbered in (episode, agent)
order and visited in that order, so each bucket fills in agent order.
"""

from __future__ import annotations

import numpy as np

from stylepredict._numba import njit


@njit(cache=True, nogil=True)
def grid_points(
    first: np.ndarray,
    last: np.ndarray,
    k_lo: np.ndarray,
    count: np.ndarray,
    pos: np.ndarray,
    ts: np.ndarray,
    values: np.ndarray,
    rows: np.ndarray,
    eps: float,
    max_gap: float,
    bucket0: np.ndarray,
    n_buckets: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The kept grid points of every track, in (episode, frame, agent) order.

    Args:
        first, last: the first and last row of each track (rows sorted by track, then stamp).
        k_lo, count: each track's first grid point and number of grid points.
        pos: each row's stamp in frames from the episode origin.
        ts: each row's stamp [s] (the gap test uses seconds, as the reference does).
        values: (4, rows) x, y, vx, vy (NaN for null), of the rows in their original order.
        rows: the original row of each sorted row (what sorted row i is in ``values``).
        eps: [frames] a stamp this close to a grid point is on it.
        max_gap: [s] longest gap to interpolate across.
        bucket0: per track, the bucket of its grid point 0 (episode's bucket base minus the
            episode's first frame): grid point k of track g goes to bucket ``bucket0[g] + k``.
        n_buckets: number of (episode, frame) buckets.

    Returns:
        ``(frame, right, nearer, out)`` per kept grid point: its frame, its right bracketing
        row and the row nearer to it (for lane and type), both original rows, and (kept, 4)
        interpolated x, y, vx, vy.
        A grid point is kept when it is on a stamp or its bracketing stamps are at most
        ``max_gap`` apart.
    """
    total = 0
    for g in range(first.shape[0]):
        total += count[g]
    idx_of = np.empty(total, dtype=np.int64)
    keep = np.empty(total, dtype=np.bool_)
    fill = np.zeros(n_buckets + 1, dtype=np.int64)
    # pass 1: the right bracketing row of every grid point, which are kept, bucket sizes
    p = 0
    for g in range(first.shape[0]):
        j = first[g]
        lo = first[g]
        hi = last[g]
        for m in range(count[g]):
            k = k_lo[g] + m
            q = k - eps
            while j <= hi and pos[j] < q:
                j += 1
            idx = min(j, hi)
            on = abs(pos[idx] - k) <= eps
            left = max(idx - 1, lo)
            ok = on or ts[idx] - ts[left] <= max_gap + 1e-9
            idx_of[p] = idx
            keep[p] = ok
            if ok:
                fill[bucket0[g] + k + 1] += 1
            p += 1
    for b in range(n_buckets):
        fill[b + 1] += fill[b]
    n_kept = fill[n_buckets]
    frame = np.empty(n_kept, dtype=np.int64)
    right = np.empty(n_kept, dtype=np.int64)
    nearer = np.empty(n_kept, dtype=np.int64)
    out = np.empty((n_kept, 4), dtype=np.float64)
    # pass 2: interpolate, each kept point written at its place in the output order
    p = 0
    for g in range(first.shape[0]):
        lo = first[g]
        for m in range(count[g]):
            if keep[p]:
                k = k_lo[g] + m
                r = idx_of[p]
                on = abs(pos[r] - k) <= eps
                left = max(r - 1, lo)
                span = pos[r] - pos[left]
                w = 1.0 if on or span <= 0 else (k - pos[left]) / span
                if on:
                    left = r
                b = bucket0[g] + k
                o = fill[b]
                fill[b] = o + 1
                frame[o] = k
                lr = rows[left]
                rr = rows[r]
                right[o] = rr
                nearer[o] = lr if w <= 0.5 else rr
                for c in range(4):
                    out[o, c] = (1 - w) * values[c, lr] + w * values[c, rr]
            p += 1
    return frame, right, nearer, out
