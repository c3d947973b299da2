"""Noise injection for robustness sweeps (SPEC §6), always seeded.

- ``add_centrality_noise``: ζ̃ = ζ + ε·n with n ~ N(0, 1) per agent-frame (the paper's Eq. 6,
  ε ∈ {1e-4, 1e-3, 1e-2, 1e-1} in its Table II).
- ``add_position_noise``: x, y + σ·n [m], what a lidar or GPS really adds (σ ≈ 0.05–1 m).
  Velocities the source gave are left as they are; null velocities are derived later from
  the noisy positions, as they would be from a real noisy sensor.
"""

from __future__ import annotations

import numpy as np
import polars as pl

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


def add_position_noise(tracks: pl.DataFrame, sigma: float, seed: int = 0) -> pl.DataFrame:
    """Add zero-mean Gaussian noise of ``sigma`` metres to x and y of every row."""
    s = _check_scale("sigma", sigma)
    if s == 0:
        return tracks
    rng = np.random.default_rng(seed)
    n = tracks.height
    return tracks.with_columns(
        (pl.col("x") + pl.Series(rng.normal(0.0, s, n))).alias("x"),
        (pl.col("y") + pl.Series(rng.normal(0.0, s, n))).alias("y"),
    )
