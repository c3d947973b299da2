"""Synthetic labelled traffic for the model tests: steady conservative vehicles and fast,
lane-changing aggressive ones on a straight multi-lane road (numpy only, no simulator)."""

from __future__ import annotations

import numpy as np
import polars as pl

from stylepredict.tracks import conform_tracks

LANE_WIDTH_M = 3.5  # [m]


def synthetic_traffic(
    n_episodes: int = 6,
    n_conservative: int = 10,
    n_aggressive: int = 4,
    duration_s: float = 20.0,
    rate: float = 10.0,
    n_lanes: int = 3,
    seed: int = 0,
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """Tracks and labels (episode_id, agent_id, behavior) of ``n_episodes`` episodes."""
    rng = np.random.default_rng(seed)
    frames = np.arange(round(duration_s * rate) + 1)
    t = frames / rate
    parts, labels = [], []
    for e in range(n_episodes):
        ep = f"ep{e}"
        for k in range(n_conservative + n_aggressive):
            aggressive = k >= n_conservative
            lane0 = int(rng.integers(n_lanes))
            if aggressive:
                speed = rng.uniform(33, 38)
                x0 = rng.uniform(0, 60)
            else:
                speed = rng.uniform(23, 27)
                x0 = rng.uniform(20, 300)
            y = np.full_like(t, lane0 * LANE_WIDTH_M)
            lane = lane0
            if aggressive:
                for start in np.sort(rng.uniform(2, duration_s - 3, size=2)):
                    target = lane + 1 if lane + 1 < n_lanes else lane - 1
                    s = np.clip((t - start) / 2.0, 0, 1)
                    y = np.where(
                        t >= start, (lane + (target - lane) * s * s * (3 - 2 * s)) * LANE_WIDTH_M, y
                    )
                    lane = target
            x = x0 + speed * t + rng.normal(0, 0.02, t.size)
            parts.append(
                pl.DataFrame(
                    {
                        "episode_id": ep,
                        "frame": frames,
                        "t": t,
                        "agent_id": f"a{k}",
                        "x": x,
                        "y": y,
                        "vx": np.gradient(x, 1 / rate),
                        "vy": np.gradient(y, 1 / rate),
                        "lane": np.rint(y / LANE_WIDTH_M).astype(np.int16),
                    }
                )
            )
            labels.append((ep, f"a{k}", "aggressive" if aggressive else "conservative"))
    tracks = conform_tracks(pl.concat(parts)).sort("episode_id", "frame", "agent_id")
    label_df = pl.DataFrame(labels, schema=["episode_id", "agent_id", "behavior"], orient="row")
    return tracks, label_df
