"""Small hand-built inputs for the CLI tests (no simulator, no real data)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl

from stylepredict.ingest import write_tracks_mcap
from stylepredict.tracks import conform_tracks

RATE_HZ = 10.0  # [Hz] grid rate of the hand-built tracks
LANE_WIDTH_M = 4.0  # [m] lateral distance between the hand-built lanes


def highway_tracks(
    n_agents: int = 6, n_frames: int = 40, episode_id: str = "ep0", seed: int = 0
) -> pl.DataFrame:
    """Straight-line traffic on lanes y = 0, 4, 8 m at constant speeds, with a lane column."""
    rng = np.random.default_rng(seed)
    speeds = rng.uniform(15.0, 30.0, n_agents)  # [m/s]
    rows = []
    for f in range(n_frames):
        for a in range(n_agents):
            lane = a % 3
            rows.append(
                {
                    "episode_id": episode_id,
                    "frame": f,
                    "t": f / RATE_HZ,
                    "agent_id": f"car{a}",
                    "x": float(speeds[a] * f / RATE_HZ + 12.0 * a),
                    "y": LANE_WIDTH_M * lane,
                    "vx": float(speeds[a]),
                    "vy": 0.0,
                    "lane": lane,
                }
            )
    return conform_tracks(pl.DataFrame(rows))


def write_log(path: Path, **kwargs: int | str) -> Path:
    """``highway_tracks`` written as an MCAP log (the project's TrackedAgentArray)."""
    return write_tracks_mcap(highway_tracks(**kwargs), path)  # type: ignore[arg-type]


def write_labels(path: Path, agents: list[str], episode_id: str = "ep0") -> Path:
    """A labels CSV: every other agent aggressive."""
    pl.DataFrame(
        {
            "episode_id": [episode_id] * len(agents),
            "agent_id": agents,
            "behavior": ["aggressive" if i % 2 else "conservative" for i in range(len(agents))],
        }
    ).write_csv(path)
    return path
