"""numba kernel of the flow frame, shared by the batch (``detection.flow``) and the live flow.

``group_medians`` replaces ``np.lexsort((values, group))`` and a read of the middle of each
group: it buckets the values by group in one pass and sorts each group's few values on their
own, so its cost grows with the edges, not with ``E log E`` of a sort of every edge (at highway
scale the lexsort was a third of the flow frame's time). Each group's median is taken from the
same sorted values at the same positions, so the result is the same for finite values (a
median of zeros of both signs may come out as ``-0.0`` where the stable lexsort gave ``0.0``:
numba's sort is not stable). Values must be finite: a NaN sorts last, as in the lexsort, so the
result is not numpy's NaN median (the flow frame's angles come from ``arctan2`` of finite
vectors).
"""

from __future__ import annotations

import numpy as np

from stylepredict._numba import njit


@njit(cache=True, nogil=True)
def group_medians(group: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Per group ``0 … n − 1``, the median of its ``values`` (the mean of the two middle ones
    for an even count); 0 for a group without values.

    Args:
        group: each value's group, in ``0 … n − 1`` (int64).
        values: the values (float64), as many as ``group``.
        n: the number of groups.

    Raises:
        ValueError: a group outside ``0 … n − 1`` (unchecked, it would index out of bounds).
    """
    count = np.zeros(n, dtype=np.int64)
    for k in range(group.size):
        g = group[k]
        if g < 0 or g >= n:
            raise ValueError("group_medians: a group id outside 0 ... n - 1")
        count[g] += 1
    start = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        start[i + 1] = start[i] + count[i]
    fill = start[:n].copy()
    bucket = np.empty(group.size, dtype=np.float64)
    for k in range(group.size):
        g = group[k]
        bucket[fill[g]] = values[k]
        fill[g] += 1
    med = np.zeros(n, dtype=np.float64)
    for i in range(n):
        c = count[i]
        if c > 0:
            seg = np.sort(bucket[start[i] : start[i + 1]])
            med[i] = 0.5 * (seg[(c - 1) // 2] + seg[c // 2])
    return med
