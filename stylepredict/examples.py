"""A small hand-built example episode: steady highway traffic and one aggressive driver.

Useful with no simulator and no data at hand (the demo's fallback, docs, notebooks): ``n_lanes``
lanes of vehicles at one steady speed, plus a vehicle ``"aggressive"`` that drives faster, so it
keeps meeting slower vehicles (degree centrality climbs), and changes lanes back and forth
(closeness centrality jumps: weaving, sudden lane changes).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import polars as pl

LANE_WIDTH_M = 3.5  # [m] a common highway lane width


def example_episode(
    duration_s: float = 30.0,
    rate: float = 10.0,
    n_lanes: int = 3,
    vehicles_per_lane: int = 5,
    spacing_m: float = 30.0,
    steady_speed: float = 25.0,
    aggressive_speed: float = 36.0,
    lane_change_times_s: tuple[float, ...] = (8.0, 13.0, 18.0, 23.0),
    lane_change_duration_s: float = 2.0,
    seed: int = 0,
    episode_id: str = "example",
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """Build the example episode.

    Args:
        duration_s: length [s].
        rate: frame rate [Hz].
        n_lanes: number of lanes (≥ 2).
        vehicles_per_lane: steady vehicles per lane.
        spacing_m: gap between steady vehicles of one lane [m].
        steady_speed: their speed [m/s].
        aggressive_speed: the aggressive vehicle's speed [m/s].
        lane_change_times_s: when the aggressive vehicle starts each lane change [s]; it
            alternates between lane 1 and lane 0 (weaving).
        lane_change_duration_s: how long a lane change takes [s].
        seed: jitter of the steady vehicles' start positions.
        episode_id: the episode id.

    Returns:
        The tracks table and a labels table (``episode_id, agent_id, behavior``).
    """
    rng = np.random.default_rng(seed)
    frames = np.arange(round(duration_s * rate) + 1)
    t = frames / rate
    rows: dict[str, list[Any]] = {
        k: [] for k in ("frame", "agent_id", "x", "y", "vx", "vy", "lane")
    }
    labels: dict[str, list[str]] = {"agent_id": [], "behavior": []}

    def add(agent: str, x: np.ndarray, y: np.ndarray, lane: np.ndarray, behavior: str) -> None:
        vx = np.gradient(x, 1 / rate)
        vy = np.gradient(y, 1 / rate)
        rows["frame"] += frames.tolist()
        rows["agent_id"] += [agent] * len(frames)
        rows["x"] += x.tolist()
        rows["y"] += y.tolist()
        rows["vx"] += vx.tolist()
        rows["vy"] += vy.tolist()
        rows["lane"] += lane.tolist()
        labels["agent_id"].append(agent)
        labels["behavior"].append(behavior)

    for lane in range(n_lanes):
        for k in range(vehicles_per_lane):
            x0 = 40.0 + k * spacing_m + rng.uniform(-3, 3) + lane * spacing_m / n_lanes
            add(
                f"v{lane}{k}",
                x0 + steady_speed * t,
                np.full_like(t, lane * LANE_WIDTH_M),
                np.full(len(t), lane),
                "conservative",
            )
    # aggressive: starts behind the pack in lane 1 and weaves between lanes 1 and 0
    y = np.full_like(t, LANE_WIDTH_M)
    lane_now = 1
    for start in lane_change_times_s:
        target = 0 if lane_now == 1 else 1
        s = np.clip((t - start) / lane_change_duration_s, 0.0, 1.0)
        smooth = s * s * (3 - 2 * s)
        y = np.where(
            t >= start, lane_now * LANE_WIDTH_M + (target - lane_now) * LANE_WIDTH_M * smooth, y
        )
        lane_now = target
    lane_idx = np.rint(y / LANE_WIDTH_M).astype(int)
    add("aggressive", aggressive_speed * t, y, lane_idx, "aggressive")
    tracks = pl.DataFrame(rows).with_columns(
        pl.lit(episode_id).alias("episode_id"),
        (pl.col("frame") / rate).alias("t"),
        pl.lit("car").alias("agent_type"),
    )
    from stylepredict.tracks import conform_tracks

    tracks = conform_tracks(tracks).sort("episode_id", "frame", "agent_id")
    label_df = pl.DataFrame(labels).with_columns(pl.lit(episode_id).alias("episode_id"))
    return tracks, label_df.select("episode_id", "agent_id", "behavior")
