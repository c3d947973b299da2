"""Traffic statistics of the vector simulator and highway-env over many episodes, per class.

With numpy's own SIMD kernels the two simulators round differently in the last bits, so this
compares what the paper's tables are built from — lane changes per minute, the speed and
headway distributions per driver class, collisions — on the same seeds, with the tolerances
below. The 100-episode version is ``slow``; the default run has a 4-episode one.
"""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
from scipy.stats import ks_2samp

from stylepredict.sim.maneuvers import SUDDEN_LANE_CHANGE
from stylepredict.sim.recorder import ScenarioConfig, SimEpisode, simulate_episode

LANE_CHANGE_RATE_TOLERANCE = 0.05  # relative difference of lane changes per vehicle-minute
MEAN_SPEED_TOLERANCE = 0.05  # [m/s] difference of the per-class mean speed
KS_TOLERANCE = 0.02  # two-sample Kolmogorov-Smirnov statistic, speeds and headways per class
MEDIAN_HEADWAY_TOLERANCE = 0.1  # [m] difference of the per-class median headway
CRASH_TOLERANCE = 0.05  # relative difference of crashed vehicles (absolute slack of 1)


def headways(tracks: pl.DataFrame) -> np.ndarray:
    """Per (frame, vehicle): the centre gap to the nearest vehicle ahead in its lane [m], or NaN.

    Rows are ordered like ``tracks.sort("frame", "agent_id")``.
    """
    df = tracks.sort("frame", "agent_id")
    n_frames = df["frame"].n_unique()
    x = df["x"].to_numpy().reshape(n_frames, -1)
    lane = df["lane"].to_numpy().reshape(n_frames, -1)
    gap = x[:, None, :] - x[:, :, None]  # [f, i, j] = x_j - x_i
    ahead = (gap > 0) & (lane[:, None, :] == lane[:, :, None])
    nearest = np.where(ahead, gap, np.inf).min(axis=2)
    return np.where(np.isfinite(nearest), nearest, np.nan).ravel()


def statistics(episodes: list[SimEpisode]) -> dict[str, dict[str, object]]:
    """Per class: lane changes per vehicle-minute, speeds, headways, crashed vehicles."""
    out: dict[str, dict[str, object]] = {}
    for behavior in ("aggressive", "conservative"):
        speeds, gaps = [], []
        changes = crashed = 0
        vehicle_minutes = 0.0
        for ep in episodes:
            agents = set(ep.labels.filter(pl.col("behavior") == behavior)["agent_id"])
            if not agents:
                continue
            df = ep.tracks.sort("frame", "agent_id")
            mask = df["agent_id"].is_in(list(agents)).to_numpy()
            speed = np.hypot(df["vx"].to_numpy(), df["vy"].to_numpy())
            speeds.append(speed[mask])
            h = headways(ep.tracks)[mask]
            gaps.append(h[np.isfinite(h)])
            changes += ep.maneuvers.filter(
                (pl.col("style") == SUDDEN_LANE_CHANGE) & pl.col("agent_id").is_in(list(agents))
            ).height
            crashed += int(
                ep.labels.filter(pl.col("agent_id").is_in(list(agents)))["crashed"].sum()
            )
            vehicle_minutes += len(agents) * ep.config.duration / 60.0
        out[behavior] = {
            "lane_changes_per_min": changes / vehicle_minutes,
            "speeds": np.concatenate(speeds),
            "headways": np.concatenate(gaps),
            "crashed": crashed,
        }
    return out


def _compare(config: ScenarioConfig, seeds: range, *, fast_road: bool) -> None:
    vector = [simulate_episode(config, s, engine="vector") for s in seeds]
    reference = [simulate_episode(config, s, fast_road=fast_road) for s in seeds]
    ours, theirs = statistics(vector), statistics(reference)
    for behavior in ("aggressive", "conservative"):
        a, b = ours[behavior], theirs[behavior]
        rate_a, rate_b = float(a["lane_changes_per_min"]), float(b["lane_changes_per_min"])  # type: ignore[arg-type]
        assert rate_b > 0, behavior  # the statistic is not vacuous
        assert abs(rate_a - rate_b) <= LANE_CHANGE_RATE_TOLERANCE * rate_b, (
            behavior,
            rate_a,
            rate_b,
        )
        for name in ("speeds", "headways"):
            xa, xb = np.asarray(a[name]), np.asarray(b[name])
            assert ks_2samp(xa, xb, method="asymp").statistic <= KS_TOLERANCE, (behavior, name)
        assert abs(np.mean(a["speeds"]) - np.mean(b["speeds"])) <= MEAN_SPEED_TOLERANCE
        median_gap = abs(np.median(a["headways"]) - np.median(b["headways"]))
        assert median_gap <= MEDIAN_HEADWAY_TOLERANCE, behavior
        crashes_a, crashes_b = int(a["crashed"]), int(b["crashed"])  # type: ignore[call-overload]
        assert abs(crashes_a - crashes_b) <= max(1.0, CRASH_TOLERANCE * crashes_b), behavior


def test_headways_by_hand() -> None:
    tracks = pl.DataFrame(
        {
            "frame": [0, 0, 0],
            "agent_id": ["0", "1", "2"],
            "x": [10.0, 30.0, 18.0],
            "lane": [0, 0, 1],
        }
    )
    got = headways(tracks)
    assert got[0] == 20.0 and np.isnan(got[1]) and np.isnan(got[2])


def test_statistics_equivalent_small() -> None:
    config = ScenarioConfig(vehicles=12, lanes=3, aggressive_share=0.5, duration=15.0)
    _compare(config, range(4), fast_road=False)


@pytest.mark.slow
@pytest.mark.timeout(3600)  # 100 highway-env episodes: ~4 min idle, far more on a loaded machine
def test_statistics_equivalent_100_episodes() -> None:
    # The paper's default cell at its episode count; the reference is highway-env on FastRoad,
    # which is bit-identical to the stock Road (tests/sim/test_fast_road.py).
    config = ScenarioConfig(vehicles=20, lanes=4, aggressive_share=0.3, duration=40.0)
    _compare(config, range(100), fast_road=True)
