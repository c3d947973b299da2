"""SLE/SIE on hand-built scenes, and the weaving detector on hand-computed cases (SPEC §5)."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from engine.strategies import RATE_HZ, moving_scene
from stylepredict.engine.features import style_series
from stylepredict.engine.styles import WeavingParams, critical_points, sharpness, style_summary
from stylepredict.errors import ConfigError

LANE_M = 3.5  # [m] lane width
SPEED = 20.0  # [m/s] everyone's speed in the steady scenes


def steady_traffic(n_frames: int, extra: dict[str, tuple[np.ndarray, np.ndarray]]) -> pl.DataFrame:
    """Three lanes of vehicles 15 m apart, all at SPEED, plus the ``extra`` agents."""
    t = np.arange(n_frames) / RATE_HZ
    agents: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for lane in range(3):
        for k in range(4):
            x0 = 15.0 * k + 7.5 * (lane % 2)
            agents[f"L{lane}_{k}"] = (x0 + SPEED * t, np.full(n_frames, lane * LANE_M))
    agents.update(extra)
    return moving_scene(agents)


def smoothstep(t: np.ndarray, start: float, stop: float) -> np.ndarray:
    """0 before ``start``, 1 after ``stop``, a cosine ramp between."""
    u = np.clip((t - start) / (stop - start), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * u)


def summary_of(tracks: pl.DataFrame, agent: str, style: str) -> dict[str, object]:
    summary = style_summary(style_series(tracks))
    rows = summary.filter((pl.col("agent_id") == agent) & (pl.col("style") == style))
    assert rows.height == 1
    return rows.row(0, named=True)


def test_sle_argmax_lands_on_a_lane_change() -> None:
    """Everyone drives the same speed, so only the lane change alters the geometry."""
    n = 100  # 10 s
    t = np.arange(n) / RATE_HZ
    start, stop = 4.0, 6.0
    y = -LANE_M + LANE_M * smoothstep(t, start, stop)  # from a lane below the block into lane 0
    tracks = steady_traffic(n, {"changer": (22.0 + SPEED * t, y)})
    row = summary_of(tracks, "changer", "sudden_lane_change")
    assert start <= row["t_sle_s"] <= stop
    assert row["sle_max"] > 0
    # the closeness series really is flat outside the interval (the premise of the scene)
    series = style_series(tracks).filter(pl.col("agent_id") == "changer")
    outside = series.filter((pl.col("t") < start - 1.0) | (pl.col("t") > stop + 1.0))
    assert outside["sle_sudden_lane_change"].max() < 1e-9


def test_overspeeding_vehicle_degree_climbs_and_its_sle_exceeds_steady_ones() -> None:
    n = 150
    t = np.arange(n) / RATE_HZ
    fast = (-40.0 + 30.0 * t, np.full(n, 3 * LANE_M))  # lane 3, 10 m/s faster than the rest
    tracks = steady_traffic(n, {"fast": fast})
    result = style_series(tracks)
    summary = style_summary(result).filter(pl.col("style") == "overspeeding")
    sle = dict(zip(summary["agent_id"], summary["sle_max"], strict=True))
    steady = [v for k, v in sle.items() if k != "fast"]
    assert sle["fast"] > 0
    assert sle["fast"] > max(steady)
    from stylepredict.engine.centrality import centrality

    cent = centrality(tracks).sort("agent_id", "frame")
    fast_degree = cent.filter(pl.col("agent_id") == "fast")["degree"].to_numpy()
    assert np.all(np.diff(fast_degree) >= 0) and fast_degree[-1] >= 4
    # steady vehicles never gain: equal speeds among themselves, slower than the fast one
    assert cent.filter(pl.col("agent_id") != "fast")["degree"].max() == 0


def test_critical_points_hand_computed() -> None:
    # + + | - - | 0 0 | +  → a crossing between index 1 and 2 (2 is nearer zero), and a zero
    # run at 4..5 between a negative and a positive side (its middle, 4)
    d1 = np.array([1.0, 2.0, -1.0, -2.0, 0.0, 0.0, 3.0])
    assert critical_points(d1).tolist() == [2, 4]
    # a zero run with the same sign on both sides is no extremum
    assert critical_points(np.array([1.0, 0.0, 0.0, 2.0, 1.0])).tolist() == []
    # leading zeros: nothing before them to cross from
    assert critical_points(np.array([0.0, 0.0, 1.0, -1.0, -3.0])).tolist() == [2]
    # equal magnitudes either side: the earlier frame
    assert critical_points(np.array([2.0, 1.0, -1.0, -2.0])).tolist() == [1]
    assert critical_points(np.array([1.0, -1.0])).tolist() == []  # too short
    # a sine's derivative: extrema of sin at π/2 + kπ
    s = np.linspace(0, 4 * np.pi, 401)
    pts = critical_points(np.cos(s))
    np.testing.assert_allclose(
        s[pts], [np.pi / 2, 3 * np.pi / 2, 5 * np.pi / 2, 7 * np.pi / 2], atol=0.04
    )


def test_sharpness_hand_computed() -> None:
    values = np.array([0.0, 1.0, 3.0, 1.0, 0.0])
    # at index 2 with ±1 frame: max |v - 3| = 2 over (1+3)
    np.testing.assert_allclose(sharpness(values, np.array([2]), 1), [2.0 / 4.0])
    np.testing.assert_allclose(sharpness(values, np.array([2]), 2), [3.0 / 4.0])
    # at the edge the window is clipped: index 0, ±2 frames → max |v - 0| = 3 over (1+0)
    np.testing.assert_allclose(sharpness(values, np.array([0]), 2), [3.0])
    # a flat stretch has zero sharpness
    np.testing.assert_allclose(sharpness(np.full(6, 0.4), np.array([1, 3]), 2), [0.0, 0.0])


def _weaving_counts(tracks: pl.DataFrame, **params: float) -> dict[str, int]:
    summary = style_summary(style_series(tracks, **params)).filter(pl.col("style") == "weaving")
    return dict(zip(summary["agent_id"], summary["count"], strict=True))


def test_zigzag_vehicle_has_more_weaving_points_than_a_straight_one() -> None:
    """Default detector; r = 8 m so that each swerve joins and leaves the car beside it."""
    n = 200  # 20 s
    t = np.arange(n) / RATE_HZ
    agents = {f"c{k}": (15.0 * k + SPEED * t, np.full(n, LANE_M)) for k in range(3)}
    agents["zig"] = (7.5 + SPEED * t, LANE_M * (1.0 + np.sin(2 * np.pi * t / 4.0)))
    agents["straight"] = (22.5 + SPEED * t, np.zeros(n))
    counts = _weaving_counts(moving_scene(agents), radius=8.0)
    assert counts["zig"] >= 4
    assert counts["zig"] > counts["straight"]


def test_zigzag_in_steady_traffic_with_a_fine_tolerance() -> None:
    """At r = 20 m a lane-wide zig-zag moves ζ_c by ~3 %: sharpness ~1e-3, under the default
    tolerance (0.005), so the detector needs a finer one here; the straight car stays at 0."""
    n = 200
    t = np.arange(n) / RATE_HZ
    zig = (11.0 + SPEED * t, LANE_M * (1.0 + np.sin(2 * np.pi * t / 4.0)))  # 4 s period
    # the straight car drives with its own platoon 300 m ahead, out of the zig-zag's reach
    ahead = {f"p{k}": (300.0 + 15.0 * k + SPEED * t, np.zeros(n)) for k in range(3)}
    ahead["straight"] = (307.5 + SPEED * t, np.full(n, LANE_M))
    tracks = steady_traffic(n, {"zig": zig, **ahead})
    counts = _weaving_counts(tracks, sharpness_tol=1e-4)
    assert counts["zig"] >= 8  # two extrema per 4 s period over 20 s
    assert counts["straight"] == 0


def test_weaving_params_validation() -> None:
    for kwargs in ({"epsilon_s": 0.0}, {"tol": -1.0}, {"window_s": 0.0}):
        with pytest.raises(ConfigError):
            WeavingParams(**kwargs)  # type: ignore[arg-type]
