"""The Cheung et al. baseline: lasso logistic regression on hand-made trajectory features.

Cheung, Bera, Manocha et al. ("Identifying driver behaviors using trajectory features for
vehicle navigation", IROS 2018) classify drivers from speed, acceleration, jerk and lane-change
statistics of their trajectories. ``trajectory_features`` computes those from the tracks table
itself (not from the graph), one row per agent; ``make_cheung`` is the classifier, an
L1-regularised (lasso) logistic regression after standardisation.

Definitions (per agent, along its frames, t in seconds):

- speed ``v = ||(vx, vy)||`` (velocities derived by finite differences where the source has
  none, ``tracks.derive_velocities``), smoothed by a centred 5-frame moving mean before
  differencing, because differences of differences amplify position noise;
- acceleration ``a = dv/dt`` and jerk ``j = da/dt`` by first differences over ``t``;
- lane changes: where the ``lane`` column is known, the number of changes of lane index.
  **Decision:** where it is not (most real datasets), the lateral offset is the integral of the
  velocity component normal to the agent's heading, taken as the 10 s moving median of the
  velocity's direction (the median ignores a 2–4 s lane change and still follows road
  curvature); a lane change is counted each time the offset moves
  ``LANE_CHANGE_FRACTION · LANE_WIDTH_M`` (2.1 m) away from its last extreme. The fraction
  leaves room for narrower lanes and for changes that end off a lane's centre.
"""

from __future__ import annotations

import numpy as np
import polars as pl
from sklearn.pipeline import Pipeline

from stylepredict.models.base import ModelError
from stylepredict.models.linear import make_logistic_regression
from stylepredict.tracks import derive_velocities, episode_rates

LANE_WIDTH_M = 3.5  # [m] a typical highway lane (US interstate 3.66 m, EU 3.5 m)
SPEED_SMOOTHING_FRAMES = 5  # [frames] centred moving mean before differencing
HEADING_SMOOTHING_S = 10.0  # [s] window of the heading used for the lateral direction
LANE_CHANGE_FRACTION = 0.6  # share of a lane width of lateral offset that counts as a change

CHEUNG_FEATURES: tuple[str, ...] = (
    "speed_mean",
    "speed_std",
    "speed_max",
    "accel_abs_mean",
    "accel_std",
    "accel_max",
    "decel_max",
    "jerk_abs_mean",
    "jerk_std",
    "lane_changes",
    "lane_changes_per_min",
    "duration_s",
)


def _lateral_lane_changes(
    vx: np.ndarray, vy: np.ndarray, t: np.ndarray, window: int, lane_width: float
) -> int:
    if vx.size < 3:
        return 0
    from scipy.ndimage import median_filter

    window = max(1, min(window, vx.size))
    moving = np.hypot(vx, vy) > 0.5  # [m/s] a standing vehicle has no heading
    if not moving.any():
        return 0
    angle = np.unwrap(np.arctan2(vy, vx))
    angle = np.interp(np.arange(vx.size), np.flatnonzero(moving), angle[moving])
    # the median ignores the few seconds of a lane change inside a longer window
    heading = median_filter(angle, size=window, mode="nearest")
    v_lat = -vx * np.sin(heading) + vy * np.cos(heading)
    dt = np.diff(t, prepend=t[0])
    offset = np.cumsum(v_lat * dt)
    threshold = LANE_CHANGE_FRACTION * lane_width
    # Hysteresis: after a counted change the reference follows the offset while it keeps going
    # the same way, and the next change is counted on a move back (or on) of one threshold.
    count, ref, direction = 0, 0.0, 0.0
    for value in offset:
        if direction and (value - ref) * direction > 0:
            ref = value
        elif abs(value - ref) >= threshold:
            count += 1
            direction = float(np.sign(value - ref))
            ref = value
    return count


def trajectory_features(tracks: pl.DataFrame, lane_width: float = LANE_WIDTH_M) -> pl.DataFrame:
    """Per-agent speed, acceleration, jerk and lane-change statistics (``CHEUNG_FEATURES``).

    Args:
        tracks: the tracks table (``stylepredict.tracks.TRACKS_SCHEMA``).
        lane_width: lateral distance [m] that counts as one lane change when ``lane`` is null.

    Returns:
        One row per (episode_id, agent_id), sorted, with the float columns of
        ``CHEUNG_FEATURES``; agents with a single frame get zeros for the derivatives.

    Raises:
        ModelError: missing columns or an empty table.
    """
    need = ("episode_id", "agent_id", "frame", "t", "x", "y")
    missing = [c for c in need if c not in tracks.columns]
    if missing:
        raise ModelError(f"tracks lack column(s) {missing} for the trajectory features")
    if tracks.height == 0:
        raise ModelError("tracks are empty: no trajectory features")
    df = tracks
    for c in ("vx", "vy"):
        if c not in df.columns:
            df = df.with_columns(pl.lit(None, dtype=pl.Float64).alias(c))
    if "lane" not in df.columns:
        df = df.with_columns(pl.lit(None, dtype=pl.Int16).alias("lane"))
    df = derive_velocities(df).sort("episode_id", "agent_id", "frame")
    keys = ["episode_id", "agent_id"]
    dt = pl.col("t").diff().over(keys)
    df = (
        df.with_columns(
            (pl.col("vx") ** 2 + pl.col("vy") ** 2)
            .sqrt()
            .rolling_mean(SPEED_SMOOTHING_FRAMES, min_samples=1, center=True)
            .over(keys)
            .alias("_v")
        )
        .with_columns((pl.col("_v").diff().over(keys) / dt).alias("_a"))
        .with_columns((pl.col("_a").diff().over(keys) / dt).alias("_j"))
    )
    stats = (
        df.group_by(keys)
        .agg(
            pl.col("_v").mean().alias("speed_mean"),
            pl.col("_v").std().fill_null(0.0).alias("speed_std"),
            pl.col("_v").max().alias("speed_max"),
            pl.col("_a").abs().mean().fill_null(0.0).alias("accel_abs_mean"),
            pl.col("_a").std().fill_null(0.0).alias("accel_std"),
            pl.col("_a").max().fill_null(0.0).clip(lower_bound=0.0).alias("accel_max"),
            (-pl.col("_a").min()).fill_null(0.0).clip(lower_bound=0.0).alias("decel_max"),
            pl.col("_j").abs().mean().fill_null(0.0).alias("jerk_abs_mean"),
            pl.col("_j").std().fill_null(0.0).alias("jerk_std"),
            (pl.col("t").max() - pl.col("t").min()).alias("duration_s"),
            pl.col("lane").is_not_null().all().alias("_lane_known"),
            (pl.col("lane").diff().fill_null(0) != 0).sum().alias("_lane_changes"),
        )
        .sort(keys)
    )
    rates = episode_rates(tracks)
    lateral: dict[tuple[str, str], int] = {}
    unknown = stats.filter(~pl.col("_lane_known")).select(keys)
    if unknown.height:
        sub = df.join(unknown, on=keys, how="semi")
        for (ep, agent), g in sub.group_by(keys, maintain_order=True):
            window = max(1, round(HEADING_SMOOTHING_S * rates.get(str(ep), 10.0)))
            lateral[(str(ep), str(agent))] = _lateral_lane_changes(
                g["vx"].to_numpy(), g["vy"].to_numpy(), g["t"].to_numpy(), window, lane_width
            )
    lane_changes = [
        float(n) if known else float(lateral.get((ep, agent), 0))
        for ep, agent, known, n in stats.select(
            "episode_id", "agent_id", "_lane_known", "_lane_changes"
        ).iter_rows()
    ]
    stats = stats.with_columns(pl.Series("lane_changes", lane_changes, dtype=pl.Float64))
    minutes = pl.max_horizontal(pl.col("duration_s"), pl.lit(1e-9)) / 60.0
    stats = stats.with_columns((pl.col("lane_changes") / minutes).alias("lane_changes_per_min"))
    return stats.select(*keys, *[pl.col(c).cast(pl.Float64).fill_nan(0.0) for c in CHEUNG_FEATURES])


def make_cheung(C: float = 1.0, random_state: int = 0) -> Pipeline:
    """The Cheung et al. classifier: standardise, then lasso (L1) logistic regression.

    Args:
        C: inverse regularisation strength (smaller keeps fewer features).
        random_state: seed of the liblinear solver.

    Returns:
        An unfitted pipeline, to be fed ``trajectory_features`` columns.
    """
    return make_logistic_regression(C=C, l1_ratio=1.0, random_state=random_state)
