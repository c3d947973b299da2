"""numba kernel of the deviation test in ``tracks.plausibility`` (imported lazily: numba is
slow to load).

One pass over the sorted samples computes every sample's distance from the path its two
neighbours imply and the bound it is held to, a second pass each track's noise scale (the
median of its interior deviations) and a third the blame. The arithmetic is that of the
numpy version this replaced (kept as the reference in
``tests/reliability/test_plausibility_kernel.py``),
operation for operation, the noise scale's median included (polars' interpolation between
the two middle values of an even count). One input gives other results on purpose:
``noise_factor = inf``, where the reference's bound of a track too short for a noise scale
became ``inf · 0 = NaN`` and none of its samples could be blamed; here such a track keeps its
plain bound.
"""

from __future__ import annotations

import numpy as np

from stylepredict._numba import njit

#: The median of a 2-D isotropic Gaussian deviation's length, in standard deviations of the
#: deviation per coordinate: sqrt(2 ln 2) (the Rayleigh median).
_RAYLEIGH_MEDIAN = float(np.sqrt(2.0 * np.log(2.0)))
_BIG = float(np.finfo(np.float64).max)


@njit(cache=True, nogil=True)
def _finite(d: float) -> float:
    """``np.nan_to_num(d, nan=0, posinf=max)`` for one (non-negative) deviation."""
    if d != d:
        return 0.0
    if d > _BIG:
        return _BIG
    return d


@njit(cache=True, nogil=True)
def _median(values: np.ndarray) -> float:
    """The median as polars takes it: of an even count ``lo + (hi − lo) · 0.5`` of the two
    middle values (``(lo + hi) / 2`` differs in the last bit now and then, and overflows)."""
    m = values.size
    s = np.partition(values, m // 2)  # linear time: a sort of every track cost more than the rest
    if m % 2:
        return float(s[m // 2])
    lo, hi = s[: m // 2].max(), s[m // 2]
    if lo == hi:  # inf, inf included
        return float(lo)
    return float(lo + (hi - lo) * 0.5)


@njit(cache=True, nogil=True)
def deviation(
    t: np.ndarray,
    c0: np.ndarray,
    c1: np.ndarray,
    same: np.ndarray,
    accel: float,
    slack: float,
    velocity: bool,
    noise_factor: float,
    min_noise_samples: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Per sorted sample: distance from the neighbours' path, and whether to blame it.

    ``c0``, ``c1`` are the two coordinates (x, y or vx, vy), ``same[k]`` says samples k and
    k + 1 belong to one track; the rest is ``plausibility._deviation``'s.
    """
    n = t.size
    dev = np.zeros(n)
    blame = np.zeros(n, np.bool_)
    if n < 3:
        return dev, blame
    bound = np.full(n, np.inf)
    interior = np.zeros(n, np.bool_)
    edge = np.zeros(n, np.bool_)
    for k in range(n - 2):
        if not (same[k] and same[k + 1]):
            continue
        t0, t1, t2 = t[k], t[k + 1], t[k + 2]
        span = t2 - t0
        w = (t1 - t0) / span if span > 0 else 0.5
        d0 = c0[k + 1] - (c0[k] + (c0[k + 2] - c0[k]) * w)
        d1 = c1[k + 1] - (c1[k] + (c1[k + 2] - c1[k]) * w)
        dev[k + 1] = _finite(np.sqrt(d0 * d0 + d1 * d1))
        if velocity:
            bound[k + 1] = 2 * accel * (t1 - t0) * (t2 - t1) / (span if span > 0 else 1.0) + slack
        else:
            bound[k + 1] = accel * (t1 - t0) * (t2 - t1) / 2 + slack
        interior[k + 1] = True
        if k == 0 or not same[k - 1]:  # sample k starts its track: extrapolate back
            ext = (t1 - t0) / (t2 - t1 if t2 > t1 else 1.0) if t2 - t1 > 0 else 1.0
            d0 = c0[k] - (c0[k + 1] - (c0[k + 2] - c0[k + 1]) * ext)
            d1 = c1[k] - (c1[k + 1] - (c1[k + 2] - c1[k + 1]) * ext)
            dev[k] = _finite(np.sqrt(d0 * d0 + d1 * d1))
            bound[k] = accel * (t1 - t0) * (t2 - t0) / 2 + slack
            edge[k] = True
        if k + 2 == n - 1 or not same[k + 2]:  # sample k + 2 ends it: extrapolate forward
            ext = (t2 - t1) / (t1 - t0 if t1 > t0 else 1.0) if t1 - t0 > 0 else 1.0
            d0 = c0[k + 2] - (c0[k + 1] + (c0[k + 1] - c0[k]) * ext)
            d1 = c1[k + 2] - (c1[k + 1] + (c1[k + 1] - c1[k]) * ext)
            dev[k + 2] = _finite(np.sqrt(d0 * d0 + d1 * d1))
            bound[k + 2] = accel * (t2 - t1) * (t2 - t0) / 2 + slack
            edge[k + 2] = True
    if noise_factor > 0:
        buf = np.empty(n)
        start = 0
        while start < n:
            end = start + 1
            while end < n and same[end - 1]:
                end += 1
            m = 0
            for i in range(start, end):
                if interior[i]:
                    buf[m] = dev[i]
                    m += 1
            if m >= min_noise_samples:
                scale = _median(buf[:m]) / _RAYLEIGH_MEDIAN
                widen = max(noise_factor * scale - slack, 0.0)
                for i in range(start, end):
                    if edge[i] and not interior[i]:
                        bound[i] += 2.0 * widen
                    else:
                        bound[i] += widen
            start = end
    for k in range(n):
        if dev[k] > bound[k]:
            left = dev[k - 1] if k > 0 and same[k - 1] else 0.0
            right = dev[k + 1] if k < n - 1 and same[k] else 0.0
            blame[k] = dev[k] >= left and dev[k] >= right
    return dev, blame
