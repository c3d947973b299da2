"""Hypothesis strategies and small scene builders for the engine tests."""

from __future__ import annotations

import numpy as np
import polars as pl
from hypothesis import strategies as st

from stylepredict.tracks import TRACKS_SCHEMA

RATE_HZ = 10.0


@st.composite
def episodes(
    draw: st.DrawFn,
    max_episodes: int = 3,
    max_agents: int = 8,
    max_frames: int = 10,
    velocities: str = "mixed",
) -> pl.DataFrame:
    """A random tracks table: several episodes, random presence per frame, shuffled rows.

    Positions are either continuous in a 70 m box (connected and disconnected graphs at r = 20
    m) or snapped to a coarse grid (coincident positions, exact ties of speed, distances exactly
    r). ``velocities``: ``"null"`` (derived from positions), ``"given"`` or ``"mixed"``.
    """
    n_episodes = draw(st.integers(1, max_episodes))
    rows: list[dict[str, object]] = []
    for e in range(n_episodes):
        n_agents = draw(st.integers(1, max_agents))
        n_frames = draw(st.integers(1, max_frames))
        present = draw(
            st.lists(
                st.lists(st.booleans(), min_size=n_agents, max_size=n_agents),
                min_size=n_frames,
                max_size=n_frames,
            )
        )
        snapped = draw(st.booleans())
        coord = (
            st.integers(0, 7).map(lambda k: 10.0 * k)
            if snapped
            else st.floats(0.0, 70.0, allow_nan=False, allow_infinity=False)
        )
        vmode = velocities if velocities != "mixed" else draw(st.sampled_from(["null", "given"]))
        speed = (
            st.integers(-3, 3).map(float)
            if snapped
            else st.floats(-30.0, 30.0, allow_nan=False, allow_infinity=False)
        )
        for f in range(n_frames):
            for a in range(n_agents):
                if not present[f][a]:
                    continue
                rows.append(
                    {
                        "episode_id": f"ep{e}",
                        "frame": f,
                        "t": f / RATE_HZ,
                        # agent ids repeat across episodes on purpose
                        "agent_id": f"a{a}",
                        "x": draw(coord),
                        "y": draw(coord),
                        "vx": draw(speed) if vmode == "given" else None,
                        "vy": draw(speed) if vmode == "given" else None,
                    }
                )
    df = pl.DataFrame(rows, schema={k: TRACKS_SCHEMA[k] for k in rows[0]}) if rows else None
    if df is None:
        return pl.DataFrame(schema=TRACKS_SCHEMA)
    perm = draw(st.permutations(range(df.height)))
    return df[list(perm)]


def moving_scene(
    agents: dict[str, tuple[np.ndarray, np.ndarray]],
    rate: float = RATE_HZ,
    episode_id: str = "scene",
) -> pl.DataFrame:
    """A tracks table from per-agent position arrays (all on frames 0..len-1, no velocities)."""
    rows = []
    for agent, (xs, ys) in agents.items():
        n = len(xs)
        rows.append(
            pl.DataFrame(
                {
                    "episode_id": [episode_id] * n,
                    "frame": np.arange(n, dtype=np.int32),
                    "t": np.arange(n) / rate,
                    "agent_id": [agent] * n,
                    "x": np.asarray(xs, dtype=np.float64),
                    "y": np.asarray(ys, dtype=np.float64),
                }
            )
        )
    return pl.concat(rows).sort("frame", "agent_id")
