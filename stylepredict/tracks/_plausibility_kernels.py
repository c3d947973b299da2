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
def _nan_to_num(v: float) -> float:
    """``np.nan_to_num`` for one value."""
    if v != v:
        return 0.0
    if v > _BIG:
        return _BIG
    if v < -_BIG:
        return -_BIG
    return v


@njit(cache=True, nogil=True)
def _select(a: np.ndarray, k: int) -> float:
    """The k-th smallest of ``a`` (no NaN), found in place (quickselect, median-of-three
    pivots): afterwards ``a[:k]`` holds the k values at or below it. 2–3× faster than numba's
    ``np.partition``, which copies and sorts NaNs aside."""
    lo, hi = 0, a.size - 1
    while hi > lo:
        mid = (lo + hi) >> 1
        if a[mid] < a[lo]:
            a[mid], a[lo] = a[lo], a[mid]
        if a[hi] < a[lo]:
            a[hi], a[lo] = a[lo], a[hi]
        if a[hi] < a[mid]:
            a[hi], a[mid] = a[mid], a[hi]
        p = a[mid]
        i, j = lo, hi
        while i <= j:
            while a[i] < p:
                i += 1
            while a[j] > p:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return float(a[k])


@njit(cache=True, nogil=True)
def _median(values: np.ndarray) -> float:
    """The median as polars takes it: of an even count ``lo + (hi − lo) · 0.5`` of the two
    middle values (``(lo + hi) / 2`` differs in the last bit now and then, and overflows).
    Reorders ``values`` (a scratch copy); no NaN in them (deviations are made finite)."""
    m = values.size
    hi = _select(values, m // 2)
    if m % 2:
        return hi
    lo = values[: m // 2].max()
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

    ``c0``, ``c1`` are the two coordinates (x, y or vx, vy) in sorted order; ``same[k]`` says
    samples k and k + 1 belong to one track. The bound is what an acceleration of at most
    ``accel`` allows: for positions ``accel (t1 − t0)(t2 − t1) / 2`` off the chord, for
    velocities (``velocity``) ``2 accel (t1 − t0)(t2 − t1) / (t2 − t0)`` (a velocity is
    Lipschitz, not smooth: a vehicle may start braking or steering between two samples), plus
    ``slack``, or, where larger, ``noise_factor`` times the track's noise scale (the median
    interior deviation from the neighbours' path as a Gaussian standard deviation,
    ``/ sqrt(2 ln 2)``; robust to a few spikes; none for a track with fewer than
    ``min_noise_samples`` interior samples; twice that at a track's ends, whose extrapolated
    deviation has twice the spread). A sample over its bound is blamed where its deviation is
    the largest among its neighbours'.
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
        dev[k + 1] = _nan_to_num(np.sqrt(d0 * d0 + d1 * d1))
        if velocity:
            bound[k + 1] = 2 * accel * (t1 - t0) * (t2 - t1) / (span if span > 0 else 1.0) + slack
        else:
            bound[k + 1] = accel * (t1 - t0) * (t2 - t1) / 2 + slack
        interior[k + 1] = True
        if k == 0 or not same[k - 1]:  # sample k starts its track: extrapolate back
            ext = (t1 - t0) / (t2 - t1 if t2 > t1 else 1.0) if t2 - t1 > 0 else 1.0
            d0 = c0[k] - (c0[k + 1] - (c0[k + 2] - c0[k + 1]) * ext)
            d1 = c1[k] - (c1[k + 1] - (c1[k + 2] - c1[k + 1]) * ext)
            dev[k] = _nan_to_num(np.sqrt(d0 * d0 + d1 * d1))
            bound[k] = accel * (t1 - t0) * (t2 - t0) / 2 + slack
            edge[k] = True
        if k + 2 == n - 1 or not same[k + 2]:  # sample k + 2 ends it: extrapolate forward
            ext = (t2 - t1) / (t1 - t0 if t1 > t0 else 1.0) if t1 - t0 > 0 else 1.0
            d0 = c0[k + 2] - (c0[k + 1] + (c0[k + 1] - c0[k]) * ext)
            d1 = c1[k + 2] - (c1[k + 1] + (c1[k + 1] - c1[k]) * ext)
            dev[k + 2] = _nan_to_num(np.sqrt(d0 * d0 + d1 * d1))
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


#: What ``check_pass`` blames a sample for (0: nothing); the four are exclusive.
OFF_PATH, VELOCITY_OFF, JUMP, VELOCITY_STEP = 1, 2, 3, 4


@njit(cache=True, nogil=True)
def _spikes(bad_pair: np.ndarray, same: np.ndarray) -> np.ndarray:
    """Samples to blame for the bad pairs (``plausibility``'s rule: pair k joins samples k
    and k + 1 of one track; a spike, a track's odd first sample, else the sample after a
    lone step)."""
    n = bad_pair.size + 1
    d_in = np.zeros(n, np.bool_)
    d_out = np.zeros(n, np.bool_)
    for k in range(n - 1):
        b = bad_pair[k] and same[k]
        d_in[k + 1] = b
        d_out[k] = b
    out = np.zeros(n, np.bool_)
    before = False  # spike or start at k − 1
    for k in range(n):
        first = k == 0 or not same[k - 1]
        next_ok = k == n - 1 or not d_out[k + 1]
        spike = d_in[k] and d_out[k]
        start = first and d_out[k] and next_ok
        step = d_in[k] and not d_out[k] and not before
        out[k] = spike or start or step
        before = spike or start
    return out


@njit(cache=True, nogil=True)
def _length(dx: float, dy: float) -> float:
    """``hypot(dx, dy)``: ``sqrt(dx² + dy²)`` where the squares neither overflow nor
    underflow (libm's ``hypot`` costs 8–20 ns a call, most of a pass; the two can differ in
    the last bit), else ``hypot`` itself (raised limits let values of 1e200 through; a
    missing component with an infinite one is ``inf`` in ``hypot``, NaN in the sum)."""
    s = dx * dx + dy * dy
    if s == 0.0 or 1e-290 < s <= _BIG:
        return float(np.sqrt(s))
    return float(np.hypot(dx, dy))


@njit(cache=True, nogil=True)
def check_pass(
    order: np.ndarray,
    codes: np.ndarray,
    t: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    vx: np.ndarray,
    vy: np.ndarray,
    speed_max: float,
    jump_slack: float,
    accel_max: float,
    velocity_slack: float,
    position_slack: float,
    noise_factor: float,
    min_noise_samples: int,
) -> tuple[np.ndarray, np.ndarray]:
    """One pass of ``plausibility.check_observations`` over the samples ``order`` (at least
    two, sorted by track and time; ``codes`` names each row's track): per sample of
    ``order``, what it is blamed for (``OFF_PATH`` … ``VELOCITY_STEP``, 0: nothing) and the
    value the warning names. The numpy pass this replaced is the reference in
    ``tests/reliability/test_plausibility_kernel.py``; its arithmetic is the same but for
    one thing: a jump's length and a velocity step's are ``_length``'s, which can differ
    from ``hypot`` in the last bit."""
    m = order.size
    ts = np.empty(m)
    xo = np.empty(m)
    yo = np.empty(m)
    vxo = np.empty(m)
    vyo = np.empty(m)
    has_v = np.empty(m, np.bool_)
    for k in range(m):
        r = order[k]
        ts[k], xo[k], yo[k] = t[r], x[r], y[r]
        has_v[k] = np.isfinite(vx[r]) and np.isfinite(vy[r])
        vxo[k], vyo[k] = _nan_to_num(vx[r]), _nan_to_num(vy[r])
    same = np.empty(m - 1, np.bool_)
    vel_same = np.empty(m - 1, np.bool_)
    jump = np.empty(m - 1)
    dv = np.empty(m - 1)
    bad_jump = np.empty(m - 1, np.bool_)
    bad_dv = np.empty(m - 1, np.bool_)
    for k in range(m - 1):
        r0, r1 = order[k], order[k + 1]
        same[k] = codes[r1] == codes[r0]
        vel_same[k] = same[k] and has_v[k] and has_v[k + 1]
        dt = abs(ts[k + 1] - ts[k])
        jump[k] = _length(xo[k + 1] - xo[k], yo[k + 1] - yo[k])
        bad_jump[k] = jump[k] > speed_max * dt + jump_slack
        # the velocities as given (NaN where missing: no step), not the NaN-free copies
        dv[k] = _length(vx[r1] - vx[r0], vy[r1] - vy[r0])
        bad_dv[k] = dv[k] > accel_max * dt + velocity_slack
    blamed_jump = _spikes(bad_jump, same)
    blamed_dv = _spikes(bad_dv, same)
    dev_p, off_p = deviation(
        ts, xo, yo, same, accel_max, position_slack, False, noise_factor, min_noise_samples
    )
    dev_v, off_v = deviation(
        ts, vxo, vyo, vel_same, accel_max, velocity_slack, True, noise_factor, min_noise_samples
    )
    what = np.zeros(m, np.int8)
    value = np.zeros(m)
    for k in range(m):
        # a track's first and last velocity are judged by the steps alone (see the caller)
        edge = k == 0 or k == m - 1 or not same[k - 1] or not same[k]
        if blamed_jump[k]:
            what[k] = JUMP
            left = jump[k - 1] if k > 0 and same[k - 1] else 0.0
            right = jump[k] if k < m - 1 and same[k] else 0.0
            value[k] = max(left, right)
        elif blamed_dv[k]:
            what[k] = VELOCITY_STEP
            left = _nan_to_num(dv[k - 1]) if k > 0 and same[k - 1] else 0.0
            right = _nan_to_num(dv[k]) if k < m - 1 and same[k] else 0.0
            value[k] = max(left, right)
        elif off_p[k]:
            what[k] = OFF_PATH
            value[k] = dev_p[k]
        elif off_v[k] and has_v[k] and not edge:
            what[k] = VELOCITY_OFF
            value[k] = dev_v[k]
    return what, value
