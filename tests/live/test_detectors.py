"""The live detectors on hand-built scenes: one lane change, a drifting lane keeper, rotation."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest

from stylepredict.detection.lane_change import DEFAULT_PEAK_WEIGHT, DEFAULT_SMOOTH_S
from stylepredict.detection.signals import DEFAULT_LATERAL_SPAN_S
from stylepredict.live import Session
from stylepredict.live.detectors import PaperPeaks
from stylepredict.live.kinematic import Kinematic
from stylepredict.live.replay import tracks_frames

RATE = 10.0  # [Hz]
LANE = 3.5  # [m]


def scene(angle: float = 0.0, change_at: float | None = 10.0, drift_m: float = 0.0) -> pl.DataFrame:
    """Two lanes of traffic at 25 m/s; car ``ego`` (lane 0, 27 m/s) changes to lane 1 at
    ``change_at`` over 3 s (boundary crossed 1.5 s later) or drifts ``drift_m`` sideways."""
    t = np.arange(0, 25.0 + 1e-9, 1 / RATE)
    rows = []

    def add(agent: str, x: np.ndarray, y: np.ndarray) -> None:
        c, s = math.cos(angle), math.sin(angle)
        xr, yr = c * x - s * y + 100.0, s * x + c * y - 50.0
        vx, vy = np.gradient(xr, 1 / RATE), np.gradient(yr, 1 / RATE)
        for k in range(len(t)):
            rows.append((k, t[k], agent, xr[k], yr[k], vx[k], vy[k]))

    for lane in (0, 1):
        for q in range(6):
            add(
                f"l{lane}q{q}", -40.0 + 25.0 * q + 25.0 * t + 6 * lane, np.full(len(t), lane * LANE)
            )
    y = np.zeros(len(t))
    if change_at is not None:
        ramp = np.clip((t - change_at) / 3.0, 0, 1)
        y = LANE * 0.5 * (1 - np.cos(np.pi * ramp))
    y = y + drift_m * np.sin(2 * np.pi * t / 8.0)
    add("ego", 27.0 * t - 20.0, y)
    df = pl.DataFrame(rows, schema=["frame", "t", "agent_id", "x", "y", "vx", "vy"], orient="row")
    return df.with_columns(pl.lit("s").alias("episode_id"), pl.col("frame").cast(pl.Int32))


def lane_changes(tracks: pl.DataFrame) -> list:
    s = Session(detectors=[Kinematic()])
    events = [e for f in tracks_frames(tracks) for b in s.push(f) for e in b.events]
    return [e for e in events + s.finish() if e.style == "lane_change"]


@pytest.mark.parametrize("angle", [0.0, 0.7, math.pi / 2, 2.5, -2.0])
def test_one_lane_change_at_the_crossing_any_orientation(angle: float) -> None:
    events = lane_changes(scene(angle))
    assert len(events) == 1
    e = events[0]
    assert e.agent_id == "ego" and e.style == "lane_change" and e.direction == "left"
    # the boundary crossing (11.5 s), late by the one-sided spans' centre offsets: the smoothed
    # lateral position's half-way point by smooth_s, the peak of the smoothed lateral speed by
    # smooth_s + lateral_span_s, blended with the peak weight
    lag = DEFAULT_SMOOTH_S + DEFAULT_PEAK_WEIGHT * DEFAULT_LATERAL_SPAN_S
    assert abs(e.t - (11.5 + lag)) <= 0.1
    assert e.t_start < e.t < e.t_end <= e.t_fired <= e.t + 4.0  # decided after the move


def test_right_lane_change_is_right() -> None:
    df = scene().with_columns(pl.col("y") * -1.0, pl.col("vy") * -1.0)
    events = lane_changes(df)
    assert [e.direction for e in events] == ["right"]


def test_lane_keeper_drifting_half_a_metre_fires_nothing() -> None:
    assert lane_changes(scene(change_at=None, drift_m=0.5)) == []


def test_paper_peaks_fire_after_the_peak_only() -> None:
    s = Session(detectors=[PaperPeaks(min_sle=0.0)])
    seen = []
    for f in tracks_frames(scene()):
        for b in s.push(f):
            seen += [(e, b.t) for e in b.events if e.agent_id == "ego"]
    assert seen
    for e, t in seen:
        assert e.t < e.t_fired == t  # placed at the peak, one frame before it is known
