"""Causal counterparts of the batch engine's non-causal steps (``EngineParams(causal=True)``).

The batch engine looks into the future in three places; in causal mode each is replaced by a
rule that uses frames up to the current one only, so that ``stylepredict.live`` (one frame at a
time) and the batch engine give the same numbers:

- **Velocities** the source does not give: a backward difference ``(p[t] − p[t−1]) · rate``
  inside a run of consecutive frames, 0 at a run's first frame (batch: central differences).
- **Polynomials**: the window ends at the current frame (``PolynomialFilter(causal=True)``).
- **Weaving**: a critical point (zero crossing of the fitted ζ_c′, chosen exactly as
  ``styles.critical_points`` chooses it) is *emitted* at the first frame that shows the
  crossing; its ε-sharpness uses the fitted ζ_c over ``[c − ε, c]`` only. ``sie_weaving`` is
  the sharpness of a kept point at its emission frame (0 elsewhere) and ``sle_weaving`` the
  number of kept points emitted within the last ``2·round(weave_window·rate/2) + 1`` frames.
"""

from __future__ import annotations

import numpy as np
import polars as pl

from stylepredict.engine.styles import WeavingParams


def weaving_half_frames(params: WeavingParams, rate: float) -> tuple[int, int]:
    """(ε in frames, half the weaving window in frames) at ``rate`` [Hz]."""
    return max(1, round(params.epsilon_s * rate)), max(1, round(params.window_s * rate / 2))


def weaving_history_frames(eps_frames: int, half_frames: int) -> int:
    """Frames of fitted ζ_c the causal weaving detector keeps: ε plus the weaving window.

    A critical point in the middle of a long run of exact zeros of ζ_c′ lies further back; it
    is placed at the oldest kept frame, so memory stays bounded.
    """
    return eps_frames + 2 * half_frames + 1


def causal_crossings(d1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Critical points of one contiguous series of ζ′ and the frame each becomes known.

    Returns:
        ``(points, emitted)``: index of each critical point (as ``styles.critical_points``
        places it) and the index of the first frame at which it is known.
    """
    sign = np.sign(d1)
    nz = np.flatnonzero(sign != 0)
    if len(nz) < 2:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    p, q = nz[:-1], nz[1:]
    flip = sign[p] == -sign[q]
    p, q = p[flip], q[flip]
    adjacent = q == p + 1
    nearer = np.where(np.abs(d1[q]) < np.abs(d1[p]), q, p)
    points = np.where(adjacent, nearer, (p + q) // 2)
    return points.astype(np.int64), q.astype(np.int64)


def causal_sharpness(
    fit: np.ndarray, points: np.ndarray, emitted: np.ndarray, eps_frames: int, history: int
) -> np.ndarray:
    """ε-sharpness at each point over ``[c − ε, c]`` (past frames only, and none older than
    ``history`` frames before the point's emission frame)."""
    out = np.zeros(len(points))
    for k, (c0, q) in enumerate(zip(points, emitted, strict=True)):
        oldest = max(0, q - history + 1)
        c = max(c0, oldest)
        lo = max(oldest, c - eps_frames)
        out[k] = np.max(np.abs(fit[lo : c + 1] - fit[c])) / (1.0 + abs(fit[c]))
    return out


def causal_weaving_series(
    closeness_fit: np.ndarray, closeness_d1: np.ndarray, rate: float, params: WeavingParams
) -> tuple[np.ndarray, np.ndarray, int]:
    """Per-frame causal SLE and SIE of weaving for one contiguous series, and its kept count."""
    n = len(closeness_fit)
    sle = np.zeros(n)
    sie = np.zeros(n)
    eps, half = weaving_half_frames(params, rate)
    points, emitted = causal_crossings(closeness_d1)
    if len(points) == 0:
        return sle, sie, 0
    sharp = causal_sharpness(closeness_fit, points, emitted, eps, weaving_history_frames(eps, half))
    keep = sharp > params.tol
    em, kept_sharp = emitted[keep], sharp[keep]
    # two crossings never share an emission frame (each needs its own nonzero frame)
    sie[em] = kept_sharp
    marks = np.zeros(n)
    marks[em] = 1.0
    csum = np.concatenate([[0.0], np.cumsum(marks)])
    idx = np.arange(n)
    sle = csum[idx + 1] - csum[np.maximum(0, idx - 2 * half)]
    return sle, sie, int(keep.sum())


def fill_velocities_causal(tracks: pl.DataFrame, rates: dict[str, float]) -> pl.DataFrame:
    """Fill null ``vx, vy`` by backward differences along each agent's run of frames.

    Args:
        tracks: a conformed tracks table.
        rates: frame rate [Hz] per episode.

    Returns:
        The table in its original row order; values the source gave are kept.
    """
    if tracks.height == 0 or not (tracks["vx"].is_null().any() or tracks["vy"].is_null().any()):
        return tracks
    keys = ["episode_id", "agent_id"]
    df = tracks.with_row_index("_row").sort(*keys, "frame")
    rate = pl.col("episode_id").replace_strict(rates, return_dtype=pl.Float64)
    cont = (pl.col("frame").diff().over(keys) == 1).fill_null(False)
    out = []
    for axis in ("x", "y"):
        back = (pl.col(axis).diff().over(keys) * rate).fill_null(0.0)
        derived = pl.when(cont).then(back).otherwise(0.0)
        v = f"v{axis}"
        out.append(pl.when(pl.col(v).is_null()).then(derived).otherwise(pl.col(v)).alias(v))
    return df.with_columns(out).sort("_row").drop("_row")


def causal_weaving_columns(
    poly: pl.DataFrame, rates: dict[str, float], params: WeavingParams
) -> tuple[np.ndarray, np.ndarray]:
    """``sle_weaving, sie_weaving`` for a polynomials table (sorted by episode, agent, frame,
    with a ``segment`` column) in causal form."""
    n = poly.height
    sle = np.zeros(n)
    sie = np.zeros(n)
    if n == 0:
        return sle, sie
    fit = poly["closeness_fit"].to_numpy()
    d1 = poly["closeness_d1"].to_numpy()
    seg = poly["segment"].to_numpy()
    eps = poly["episode_id"].to_numpy()
    bounds = np.flatnonzero(np.diff(seg)) + 1
    starts = np.concatenate([[0], bounds])
    ends = np.concatenate([bounds, [n]])
    for s, e in zip(starts, ends, strict=True):
        a, b, _ = causal_weaving_series(fit[s:e], d1[s:e], rates[eps[s]], params)
        sle[s:e], sie[s:e] = a, b
    return sle, sie
