"""Noise injection for robustness sweeps (SPEC §6), always seeded.

- ``add_centrality_noise``: ζ̃ = ζ + ε·n with n ~ N(0, 1) per agent-frame (the paper's Eq. 6,
  ε ∈ {1e-4, 1e-3, 1e-2, 1e-1} in its Table II).
- ``add_position_noise``: x, y + σ·n [m], what a lidar or GPS really adds (σ ≈ 0.05–1 m).
  Velocities the source gave are left as they are; null velocities are derived later from
  the noisy positions, as they would be from a real noisy sensor. With ``correlation_s`` > 0
  the noise of each track is a stationary AR(1) (Gauss–Markov) process in time instead of
  white: video tracking errors (NGSIM) and GNSS errors wander over seconds rather than jump
  from frame to frame, and a slow lateral error looks like a slow lateral move.
"""

from __future__ import annotations

import itertools

import numpy as np
import polars as pl
from scipy.signal import lfilter

from stylepredict.errors import ConfigError

PAPER_EPSILONS = (1e-4, 1e-3, 1e-2, 1e-1)  # the paper's Table II robustness column


def _check_scale(name: str, scale: float) -> float:
    if not (np.isfinite(scale) and scale >= 0):
        raise ConfigError(f"{name} must be a finite number ≥ 0, got {scale}")
    return float(scale)


def add_centrality_noise(
    centrality: pl.DataFrame,
    epsilon: float,
    seed: int = 0,
    columns: tuple[str, ...] = ("closeness", "degree"),
) -> pl.DataFrame:
    """Add zero-mean Gaussian noise of scale ``epsilon`` to centrality columns.

    Args:
        centrality: a table with the given columns (e.g. the output of ``centrality``).
        epsilon: the noise scale ε (standard deviation).
        seed: seed of numpy's default generator.
        columns: which columns get noise (each its own draw); integer columns become float.

    Returns:
        A copy with noisy columns.
    """
    eps = _check_scale("epsilon", epsilon)
    if eps == 0:
        return centrality
    rng = np.random.default_rng(seed)
    return centrality.with_columns(
        (pl.col(c).cast(pl.Float64) + pl.Series(rng.normal(0.0, eps, centrality.height))).alias(c)
        for c in columns
    )


def add_position_noise(
    tracks: pl.DataFrame, sigma: float, seed: int = 0, correlation_s: float = 0.0
) -> pl.DataFrame:
    """Add zero-mean Gaussian noise of ``sigma`` metres to x and y of every row.

    Args:
        tracks: a tracks table (x, y; for correlated noise also t, and episode_id/agent_id
            where present: each track gets its own process).
        sigma: the noise's standard deviation [m], per coordinate.
        seed: seed of numpy's default generator.
        correlation_s: 0 for white noise (each row its own draw); τ > 0 [s] for a stationary
            AR(1) process per track and coordinate, e_k = ρ_k e_{k−1} + σ √(1 − ρ_k²) n_k with
            ρ_k = exp(−Δt_k / τ) (Δt_k the step to the track's previous row in time), so
            corr(e(t), e(t + Δ)) = exp(−Δ / τ) and the standard deviation stays σ.

    Returns:
        A copy with noisy x, y, in the input's row order.

    Raises:
        ConfigError: a negative sigma or correlation_s; for correlated noise, a row without a
            finite t or without its track's keys.
    """
    s = _check_scale("sigma", sigma)
    tau = _check_scale("correlation_s", correlation_s)
    if s == 0:
        return tracks
    rng = np.random.default_rng(seed)
    n = tracks.height
    if tau == 0:
        return tracks.with_columns(
            (pl.col("x") + pl.Series(rng.normal(0.0, s, n))).alias("x"),
            (pl.col("y") + pl.Series(rng.normal(0.0, s, n))).alias("y"),
        )
    keys = [c for c in ("episode_id", "agent_id") if c in tracks.columns]
    if "t" not in tracks.columns:
        raise ConfigError("correlated position noise needs a t on every row")
    for c in (*keys, "t"):
        if tracks[c].null_count():
            raise ConfigError(f"correlated position noise needs a {c} on every row")
    if not np.all(np.isfinite(tracks["t"].cast(pl.Float64).to_numpy())):
        raise ConfigError("correlated position noise needs a finite t on every row")
    order = tracks.select(*keys, "t").with_row_index("_row").sort(*keys, "t")
    rows = order["_row"].to_numpy()
    t = order["t"].cast(pl.Float64).to_numpy()
    start = np.ones(n, dtype=bool)
    if keys:
        start[1:] = np.any(
            np.column_stack([(order[k][1:] != order[k][:-1]).to_numpy() for k in keys]), axis=1
        )
    start[0] = True
    bounds = np.append(np.flatnonzero(start), n)
    rho = np.zeros(n)
    rho[1:] = np.exp(-np.diff(t) / tau)  # sorted by time within a track: Δt ≥ 0
    rho[start] = 0.0  # a track's first row: a stationary draw, no memory of the previous track
    noise = {}
    for col in ("x", "y"):
        drive = s * np.sqrt(1.0 - rho**2) * rng.normal(0.0, 1.0, n)
        e = np.empty(n)
        for a, b in itertools.pairwise(bounds):
            r = rho[a + 1 : b]
            if b - a > 1 and np.ptp(r) < 1e-6:  # a regular time step: one linear filter
                e[a:b] = lfilter([1.0], [1.0, -r[0]], drive[a:b])
            else:
                acc = 0.0
                for k in range(a, b):
                    acc = rho[k] * acc + drive[k]
                    e[k] = acc
        out = np.empty(n)
        out[rows] = e
        noise[col] = out
    return tracks.with_columns(
        (pl.col("x") + pl.Series(noise["x"])).alias("x"),
        (pl.col("y") + pl.Series(noise["y"])).alias("y"),
    )
