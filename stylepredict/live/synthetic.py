"""Random ring-road traffic for tests and benchmarks (no simulator, no data files).

Vehicles drive at their own steady speeds on concentric circular lanes (a ring road, so the
traffic never leaves the scene and the density stays fixed), change lanes along smooth cosine
ramps at random times, and may enter late or leave early; some report no velocity (to be
derived), and one may miss a few frames (a dropout).
"""

from __future__ import annotations

import numpy as np
import polars as pl

LANE_WIDTH_M = 3.5  # [m] a common highway lane width
LANE_CHANGE_S = 3.0  # [s] duration of one lane change
SPACING_M = 20.0  # [m] mean gap between vehicles of one lane (at least; see MIN_RADIUS_M)
#: Smallest ring radius [m]: a scene of few vehicles would otherwise circle a few metres
#: (hundreds of m/s² at 32 m/s) and fail ingest's plausibility checks; at 75 m the centripetal
#: acceleration stays under 14 m/s², and a scene of 100 vehicles (79.6 m) is unchanged.
MIN_RADIUS_M = 75.0


def ring_traffic(
    n_agents: int = 20,
    duration_s: float = 30.0,
    rate: float = 10.0,
    n_lanes: int = 4,
    lane_changes_per_min: float = 2.0,
    churn: float = 0.2,
    unknown_velocity: float = 0.2,
    dropout: bool = True,
    seed: int = 0,
    episode_id: str = "ring",
) -> pl.DataFrame:
    """A tracks table of ring-road traffic.

    Args:
        n_agents: vehicles (all in view of the scene).
        duration_s: length [s].
        rate: frame rate [Hz].
        n_lanes: lanes.
        lane_changes_per_min: mean lane changes per vehicle and minute.
        churn: share of vehicles that enter late or leave early.
        unknown_velocity: share of vehicles whose ``vx, vy`` are null.
        dropout: one vehicle misses five frames in the middle.
        seed: the random seed.
        episode_id: the episode id.

    Returns:
        Rows sorted by frame, then agent (``stylepredict.tracks`` schema).
    """
    rng = np.random.default_rng(seed)
    frames = np.arange(round(duration_s * rate) + 1)
    t = frames / rate
    per_lane = max(1, int(np.ceil(n_agents / n_lanes)))
    radius = max(per_lane * SPACING_M / (2 * np.pi), MIN_RADIUS_M)
    parts = []
    for a in range(n_agents):
        lane0 = a % n_lanes
        theta0 = 2 * np.pi * (a // n_lanes) / per_lane + rng.uniform(-0.1, 0.1)
        speed = rng.uniform(18.0, 32.0)
        offset = np.full(len(t), float(lane0))
        n_lc = rng.poisson(lane_changes_per_min * duration_s / 60.0)
        lane = lane0
        for start in np.sort(rng.uniform(0, duration_s, n_lc)):
            step = 1 if lane == 0 else -1 if lane == n_lanes - 1 else int(rng.choice([-1, 1]))
            ramp = np.clip((t - start) / LANE_CHANGE_S, 0.0, 1.0)
            offset = offset + step * 0.5 * (1 - np.cos(np.pi * ramp))
            lane += step
        r = radius + LANE_WIDTH_M * offset
        theta = theta0 + speed * t / radius
        x = r * np.cos(theta)
        y = r * np.sin(theta)
        vx = np.gradient(x, 1 / rate)
        vy = np.gradient(y, 1 / rate)
        keep = np.ones(len(t), dtype=bool)
        if rng.uniform() < churn:
            lo, hi = sorted(rng.integers(0, len(t), 2))
            keep[:] = False
            keep[lo : max(hi, lo + 5)] = True
        if dropout and a == 0 and len(t) > 20:
            keep[len(t) // 2 : len(t) // 2 + 5] = False
        no_v = rng.uniform() < unknown_velocity
        parts.append(
            pl.DataFrame(
                {
                    "episode_id": episode_id,
                    "frame": frames[keep].astype(np.int32),
                    "t": t[keep],
                    "agent_id": f"v{a:03d}",
                    "x": x[keep],
                    "y": y[keep],
                    "vx": None if no_v else vx[keep],
                    "vy": None if no_v else vy[keep],
                    "agent_type": "car",
                    "lane": np.round(offset[keep]).astype(np.int16),
                },
                schema_overrides={"vx": pl.Float64, "vy": pl.Float64},
            )
        )
    return pl.concat(parts).sort("frame", "agent_id")


HIGHWAY_SPACING_M = 25.0  # [m] mean gap between vehicles of one lane at the start
SHORTEST_LANE_CHANGE_S = 1.2  # [s] quickest lane change of ``highway_traffic`` (a swerve)
LONGEST_LANE_CHANGE_S = 5.0  # [s] slowest one


def highway_traffic(
    n_agents: int = 20,
    duration_s: float = 30.0,
    rate: float = 10.0,
    n_lanes: int = 3,
    lane_changes_per_min: float = 3.0,
    heading_deg: float = 0.0,
    churn: float = 0.2,
    dropout: bool = True,
    seed: int = 0,
    episode_id: str = "highway",
) -> pl.DataFrame:
    """A tracks table of traffic on a straight multi-lane road (no velocities given).

    Vehicles keep their own speeds (18–28 m/s, a few at 34–38 m/s: they overtake and
    overspeed), change lanes along cosine ramps of 1.2–5 s (the quick ones are sudden, two in a
    row weave), may enter late or leave early, and one misses five frames.

    Args:
        n_agents: vehicles.
        duration_s: length [s].
        rate: frame rate [Hz].
        n_lanes: lanes.
        lane_changes_per_min: mean lane changes per vehicle and minute.
        heading_deg: the road's direction (the scene is rotated by it) [deg].
        churn: share of vehicles that enter late or leave early.
        dropout: one vehicle misses five frames in the middle.
        seed: the random seed.
        episode_id: the episode id.

    Returns:
        Rows sorted by frame, then agent (``stylepredict.tracks`` schema); ``lane`` is the
        lane the vehicle's centre is nearest.
    """
    rng = np.random.default_rng(seed)
    frames = np.arange(round(duration_s * rate) + 1)
    t = frames / rate
    per_lane = max(1, int(np.ceil(n_agents / n_lanes)))
    c, s = np.cos(np.radians(heading_deg)), np.sin(np.radians(heading_deg))
    parts = []
    for a in range(n_agents):
        lane0 = a % n_lanes
        fast = rng.uniform() < 0.15
        speed = rng.uniform(34.0, 38.0) if fast else rng.uniform(18.0, 28.0)
        start = (
            HIGHWAY_SPACING_M * (a // n_lanes)
            + rng.uniform(-3.0, 3.0)
            - (per_lane * HIGHWAY_SPACING_M if fast else 0.0)
        )  # the fast ones start behind, so they pass the others
        offset = np.full(len(t), float(lane0))
        lane = lane0
        n_lc = rng.poisson(lane_changes_per_min * duration_s / 60.0)
        for when in np.sort(rng.uniform(0, duration_s, n_lc)):
            step = 1 if lane == 0 else -1 if lane == n_lanes - 1 else int(rng.choice([-1, 1]))
            length = rng.uniform(SHORTEST_LANE_CHANGE_S, LONGEST_LANE_CHANGE_S)
            ramp = np.clip((t - when) / length, 0.0, 1.0)
            offset = offset + step * 0.5 * (1 - np.cos(np.pi * ramp))
            lane += step
        along = start + speed * t
        across = LANE_WIDTH_M * offset
        keep = np.ones(len(t), dtype=bool)
        if rng.uniform() < churn:
            lo, hi = sorted(rng.integers(0, len(t), 2))
            keep[:] = False
            keep[lo : max(hi, lo + 5)] = True
        if dropout and a == 0 and len(t) > 20:
            keep[len(t) // 2 : len(t) // 2 + 5] = False
        parts.append(
            pl.DataFrame(
                {
                    "episode_id": episode_id,
                    "frame": frames[keep].astype(np.int32),
                    "t": t[keep],
                    "agent_id": f"h{a:03d}",
                    "x": (c * along - s * across)[keep],
                    "y": (s * along + c * across)[keep],
                    "vx": None,
                    "vy": None,
                    "agent_type": "car",
                    "lane": np.round(offset[keep]).astype(np.int16),
                },
                schema_overrides={"vx": pl.Float64, "vy": pl.Float64},
            )
        )
    return pl.concat(parts).sort("frame", "agent_id")
