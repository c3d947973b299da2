"""Lane changes on hand-built scenes: orientations, a curve, a drift, rotation invariance."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from detect.scenes import LANE, lane_change_scene, scene, smooth_step
from stylepredict.detection import detect
from stylepredict.detection.lane_change import _crossing_time


def _lane_changes(events: pl.DataFrame) -> pl.DataFrame:
    return events.filter(pl.col("style") == "lane_change")


@pytest.mark.parametrize("angle_deg", [0.0, 37.0, 90.0, 180.0, 251.0])
def test_one_lane_change_at_the_crossing_at_any_orientation(angle_deg: float) -> None:
    tracks, t_cross = lane_change_scene(angle=math.radians(angle_deg), shift=(500.0, -300.0))
    lc = _lane_changes(detect(tracks))
    assert lc.height == 1
    row = lc.row(0, named=True)
    assert row["agent_id"] == "lc"
    assert abs(row["t"] - t_cross) <= 0.1
    assert row["direction"] == "left"
    assert row["t_start"] < t_cross < row["t_end"]


def test_right_lane_change_is_right() -> None:
    tracks, t_cross = lane_change_scene(lateral=-LANE)
    lc = _lane_changes(detect(tracks))
    assert lc.height == 1
    assert lc["direction"][0] == "right"
    assert abs(lc["t"][0] - t_cross) <= 0.1


# Curves of radius ≥ 1.5 km (highway geometry); tighter ones are a documented limitation.
@pytest.mark.parametrize("radius", [1500.0, 3000.0])
def test_lane_change_on_a_curve(radius: float) -> None:
    tracks, t_cross = lane_change_scene(curve_radius=radius)
    lc = _lane_changes(detect(tracks))
    assert lc.height == 1
    assert lc["agent_id"][0] == "lc"
    assert abs(lc["t"][0] - t_cross) <= 0.1


def test_lane_keepers_on_a_curve_give_nothing() -> None:
    vehicles = {
        k: (s0, 15.0, d0, None) for k, s0, d0 in [("a", 0, 0), ("b", 20, 0), ("c", 5, LANE)]
    }
    events = detect(scene(vehicles, curve_radius=1500.0))
    assert _lane_changes(events).height == 0


def test_drift_of_half_a_metre_is_no_lane_change() -> None:
    tracks, _ = lane_change_scene(lateral=0.5)
    assert _lane_changes(detect(tracks)).height == 0


def test_a_turn_is_no_lane_change() -> None:
    # "turn" leaves the road (heading through 90°) while the others drive straight on
    t = np.arange(121) / 10.0
    keep = {
        "a": (18.0, 12.0, 0.0, None),
        "b": (-16.0, 12.0, 0.0, None),
        "c": (-5.0, 12.0, 3.5, None),
        "d": (8.0, 12.0, 3.5, None),
    }
    base = scene(keep)
    phi = np.clip((t - 4.0) / 4.0, 0.0, 1.0) * (np.pi / 2)
    # arc of radius 15 m starting at s = 48 m
    s = 12.0 * t
    x = np.where(t < 4.0, s, 48.0 + 15.0 * np.sin(phi))
    y = np.where(t < 4.0, 0.0, -15.0 * (1 - np.cos(phi)))
    after = t >= 8.0
    y = np.where(after, -15.0 - 12.0 * (t - 8.0), y)
    x = np.where(after, 63.0, x)
    turner = base.filter(pl.col("agent_id") == "a").with_columns(
        pl.lit("turn").alias("agent_id"), pl.Series("x", x), pl.Series("y", y - LANE)
    )
    events = detect(pl.concat([base, turner]))
    assert _lane_changes(events).height == 0


def _slow_queue() -> dict[str, tuple[float, float, float, np.ndarray | None]]:
    """Three lanes of 3.5 m at 4 m/s, three vehicles each."""
    return {
        f"k{k}{j}": (-12.0 + 9.0 * j + 3.0 * k, 4.0, k * 3.5 + off, None)
        for k in range(3)
        for j, off in enumerate((-0.2, 0.0, 0.2))
    }


def test_a_steep_lane_change_of_slow_traffic_is_one_where_the_span_shows_the_return() -> None:
    # at 4 m/s, a lane change in 1.5 s runs 42° off the flow at its steepest; the ± 3 s span
    # shows the heading come back to the flow's, so it is no turn (before, a heading more than
    # 30° off the flow at t was a turn whatever the span showed: 0.58 of the highway check's
    # slow lane changes found, 0.89 after). A crossing at the half-cosine's middle, 4.75 s
    t = np.arange(121) / 10.0
    vehicles = _slow_queue()
    vehicles["lc"] = (4.5, 4.0, 0.0, 3.5 * smooth_step(t, 4.0, 1.5))
    tracks = scene(vehicles, angle=0.7)
    lc = _lane_changes(detect(tracks, detector="kinematic")).filter(pl.col("agent_id") == "lc")
    assert lc["t"].to_list() == pytest.approx([4.75], abs=0.1)
    # the track cut 1.75 s after the crossing: the span cannot show the return, and a heading
    # 42° off the flow stays a turn
    cut = tracks.filter((pl.col("agent_id") != "lc") | (pl.col("t") <= 6.5))
    events = _lane_changes(detect(cut, detector="kinematic"))
    assert events.filter(pl.col("agent_id") == "lc").is_empty()
    # a vehicle that leaves the road at 40° and keeps that heading (a driveway, a ramp): the
    # span shows no return, and its heading change over it makes it a turn
    x = np.where(t < 4.0, 4.0 * t, 16.0 + 4.0 * np.cos(np.radians(40)) * (t - 4.0))
    y = np.where(t < 4.0, 0.0, 4.0 * np.sin(np.radians(40)) * (t - 4.0))
    base = scene(_slow_queue(), angle=0.7)
    leaver = base.filter(pl.col("agent_id") == "k00").with_columns(
        pl.lit("leave").alias("agent_id"),
        pl.Series("x", np.cos(0.7) * x - np.sin(0.7) * y),
        pl.Series("y", np.sin(0.7) * x + np.cos(0.7) * y),
    )
    events = _lane_changes(detect(pl.concat([base, leaver]), detector="kinematic"))
    assert events.filter(pl.col("agent_id") == "leave").is_empty()


@settings(max_examples=15, deadline=None)
@given(
    angle=st.floats(0.0, 2 * math.pi),
    dx=st.floats(-1e4, 1e4),
    dy=st.floats(-1e4, 1e4),
)
def test_rotation_and_translation_give_the_same_events(angle: float, dx: float, dy: float) -> None:
    tracks, _ = lane_change_scene(t0=3.0, duration=2.5)
    ref = detect(tracks)
    moved = detect(lane_change_scene(t0=3.0, duration=2.5, angle=angle, shift=(dx, dy))[0])
    assert ref.height == moved.height
    cols = ["agent_id", "style", "direction"]
    assert ref.select(cols).rows() == moved.select(cols).rows()
    assert np.allclose(ref["t"].to_numpy(), moved["t"].to_numpy(), atol=1e-6)


def test_smooth_step_crosses_half_at_the_middle() -> None:
    # the scenes' crossing time is the step's middle: check the helper independently
    t = np.array([4.5, 6.0, 7.5])
    assert np.allclose(smooth_step(t, 4.5, 3.0), [0.0, 0.5, 1.0])


# the learned detector times less sharply on such hand-built moves (see test_learned.py)
@pytest.mark.parametrize(("detector", "tol"), [("kinematic", 0.1), ("learned", 0.5)])
def test_two_lane_changes_back_to_back_are_two(detector: str, tol: float) -> None:
    # left at 3.0–5.5 s, again left at 6.0–8.5 s: crossings half-way, at 4.25 s and 7.25 s
    t = np.arange(121) / 10.0
    move = LANE * (smooth_step(t, 3.0, 2.5) + smooth_step(t, 6.0, 2.5))
    tracks = scene(
        {
            "lc": (0.0, 15.0, 0.0, move),
            "a": (18.0, 15.0, 0.0, None),
            "b": (-16.0, 15.0, LANE, None),
            "c": (25.0, 15.0, 2 * LANE, None),
        }
    )
    lc = _lane_changes(detect(tracks, detector=detector)).filter(pl.col("agent_id") == "lc")
    assert lc["direction"].to_list() == ["left", "left"]
    assert np.allclose(lc["t"].to_numpy(), [4.25, 7.25], atol=tol)


def test_move_cut_by_the_track_end_is_found() -> None:
    # the track ends 0.4 s after the crossing (t = 6.0 s): 2.2 m of the 3.5 m move are visible
    tracks, t_cross = lane_change_scene(t0=4.5, duration=3.0)
    cut = tracks.filter((pl.col("agent_id") != "lc") | (pl.col("t") <= t_cross + 0.4))
    lc = _lane_changes(detect(cut)).filter(pl.col("agent_id") == "lc")
    assert lc.height == 1
    assert abs(lc["t"][0] - t_cross) <= 1.0
    assert lc["t_end"][0] == pytest.approx(t_cross + 0.4)


def test_a_crossing_is_interpolated_across_undefined_rows() -> None:
    # d from -1 to 1 with two undefined rows between -0.5 (t = 0.1 s) and 0.5 (t = 0.4 s): the
    # crossing of 0 lies half way between them, at 0.25 s (a NaN's sign bit once made it NaN)
    t = np.arange(6) / 10.0
    d = np.array([-1.0, -0.5, np.nan, np.nan, 0.5, 1.0])
    assert _crossing_time(t, d, 0, 5, 0.0, 2) == pytest.approx(0.25)
    assert _crossing_time(t, d, 0, 5, 0.0, 2, toward=1.0) == pytest.approx(0.25)
    # without a finite crossing the centre's time stands, as without NaNs
    assert _crossing_time(t, d, 0, 5, 2.0, 3) == pytest.approx(0.3)
    assert _crossing_time(t, np.full(6, np.nan), 0, 5, 0.0, 1) == pytest.approx(0.1)
