"""numba kernel of ``tracks.resample`` (imported lazily: numba is slow to load).

One pass over every track at once. For grid point k of a track, the bracketing stamps are
found by a pointer that only moves forward along the track's sorted stamps (a merge of the
grid points and the stamps, O(stamps + grid points)), which is what ``searchsorted(side=
"left")`` over the track gives. The arithmetic is that of the per-track numpy loop this
replaced (kept as the reference in ``tests/ingest/test_fast_paths.py``), operation for
operation, so the results are identical to the last bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def grid_points(
    first: np.ndarray,
    last: np.ndarray,
    k_lo: np.ndarray,
    count: np.ndarray,
    pos: np.ndarray,
    ts: np.ndarray,
    values: np.ndarray,
    eps: float,
    max_gap: float,
    keep: np.ndarray,
    ks: np.ndarray,
    nearer: np.ndarray,
    right: np.ndarray,
    out: np.ndarray,
) -> None:
    """Every grid point of every track, with its interpolated values.

    Args:
        first, last: the first and last row of each track (rows sorted by track, then stamp).
        k_lo, count: each track's first grid point and number of grid points.
        pos: each row's stamp in frames from the episode origin.
        ts: each row's stamp [s] (the gap test uses seconds, as the reference does).
        values: (4, rows) x, y, vx, vy (NaN for null).
        eps: [frames] a stamp this close to a grid point is on it.
        max_gap: [s] longest gap to interpolate across.
        keep, ks, nearer, right, out: outputs, one entry (column of ``out``) per grid point:
            whether it is kept (on a stamp, or its bracketing stamps at most ``max_gap``
            apart), its frame, the row nearer to it (for lane and type), its right
            bracketing row, and the interpolated x, y, vx, vy.
    """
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
            r = idx
            left = max(idx - 1, lo)
            gap = ts[r] - ts[left]
            keep[p] = on or gap <= max_gap + 1e-9
            span = pos[r] - pos[left]
            w = 1.0 if on or span <= 0 else (k - pos[left]) / span
            if on:
                left = r
            nearer[p] = left if w <= 0.5 else r
            right[p] = r
            ks[p] = k
            for c in range(4):
                out[c, p] = (1 - w) * values[c, left] + w * values[c, r]
            p += 1
