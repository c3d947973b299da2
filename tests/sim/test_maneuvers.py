"""Maneuver definitions on hand-made arrays (independent of highway-env)."""

from __future__ import annotations

import numpy as np
import pytest

from stylepredict.sim.maneuvers import (
    MANEUVER_STYLES,
    STYLE_ABBREVIATIONS,
    Interval,
    ManeuverConfig,
    ManeuverError,
    lane_changes,
    maneuvers_table,
    overspeeding,
    overtakings,
    weaving,
)

CFG = ManeuverConfig()


def test_canonical_names() -> None:
    assert MANEUVER_STYLES == ("overspeeding", "overtaking", "sudden_lane_change", "weaving")
    assert [STYLE_ABBREVIATIONS[s] for s in MANEUVER_STYLES] == ["OS", "OT", "SLC", "W"]


def test_lane_change_from_decision_to_settling() -> None:
    # One agent, 12 frames: target switches to lane 1 at frame 3 (decision seen after frame 2's
    # state), the centre crosses at frame 6, lateral offset settles (< 0.2 m) at frame 9.
    n = 12
    lane = np.array([[0]] * 6 + [[1]] * 6)
    target = np.array([[0]] * 3 + [[1]] * 9)
    lateral = np.array([[0.0]] * 4 + [[1.0], [1.9], [-1.9], [-1.0], [-0.5], [-0.1], [0.0], [0.0]])
    heading_error = np.zeros((n, 1))
    (lc,) = lane_changes(lane, target, lateral, heading_error, CFG)
    assert (lc.start_frame, lc.end_frame) == (2, 9)
    assert (lc.lane_from, lc.lane_to) == (0, 1)
    # an aborted change (target flips back, lane never flips) is not a lane change
    target2 = np.array([[0]] * 3 + [[1]] * 2 + [[0]] * 7)
    assert lane_changes(np.zeros((n, 1), int), target2, lateral, heading_error, CFG) == []
    # not settled while the heading is still off
    heading_error[9:, 0] = [0.05, 0.01, 0.0]
    (lc,) = lane_changes(lane, target, lateral, heading_error, CFG)
    assert lc.end_frame == 10


def test_overspeeding_stretches_and_minimum_duration() -> None:
    speed = np.full((30, 2), 25.0)
    speed[5:15, 0] = 31.0  # 10 frames = 1.0 s above 30 m/s
    speed[20:24, 0] = 35.0  # 4 frames = 0.4 s: shorter than 0.5 s, dropped
    speed[25:, 1] = 40.0  # to the end of the track
    got = [(iv.agent, iv.start_frame, iv.end_frame) for iv in overspeeding(speed, 10.0, CFG)]
    assert got == [(0, 5, 14), (1, 25, 29)]


def test_overtaking_flip_in_adjacent_lanes_only() -> None:
    t = np.arange(40) / 10.0
    x = np.stack([-20 + 10 * t, np.zeros_like(t), -20 + 10 * t], axis=1)  # 0 and 2 pass 1
    lane = np.zeros((40, 3), int)
    lane[:, 0] = 1  # agent 0 adjacent to agent 1: overtakes it
    lane[:, 2] = 2  # agent 2 two lanes away: not an overtaking
    got = overtakings(x, lane, CFG)
    assert [(iv.agent, iv.other) for iv in got] == [(0, 1)]
    iv = got[0]
    gap = x[:, 0] - x[:, 1]
    # opens when the gap first exceeds -5 m, closes when it reaches +5 m
    assert iv.start_frame == int(np.flatnonzero(gap > -5)[0])
    assert iv.end_frame == int(np.flatnonzero(gap >= 5)[0])


def test_weaving_needs_alternating_directions_within_window() -> None:
    def lc(start: int, end: int, a: int, b: int) -> Interval:
        return Interval(0, "sudden_lane_change", start, end, lane_from=a, lane_to=b)

    alternating = [lc(0, 15, 1, 2), lc(30, 45, 2, 1), lc(60, 75, 1, 2)]
    (w,) = weaving(alternating, 10.0, CFG)  # starts 0, 30, 60 within 8 s = 80 frames
    assert (w.start_frame, w.end_frame) == (0, 75)
    same_direction = [lc(0, 15, 0, 1), lc(30, 45, 1, 2)]
    assert weaving(same_direction, 10.0, CFG) == []
    too_far = [lc(0, 15, 1, 2), lc(100, 115, 2, 1)]
    assert weaving(too_far, 10.0, CFG) == []


def test_table_and_config_validation() -> None:
    ivs = [Interval(1, "overtaking", 3, 9, other=0), Interval(0, "overspeeding", 0, 4)]
    table = maneuvers_table(ivs, "ep", ["a", "b"], 10.0)
    assert table["agent_id"].to_list() == ["a", "b"]
    assert table.filter(table["style"] == "overtaking")["other_agent_id"].to_list() == ["a"]
    assert table["end_t"].to_list() == [0.4, 0.9]
    with pytest.raises(ManeuverError, match="weave_min_changes"):
        ManeuverConfig(weave_min_changes=1).validate()
