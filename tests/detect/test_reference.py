"""Reference events from a lane-change CSV and from simulator ground truth (hand-built)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stylepredict.detection.reference import crossing_references, simulator_references
from stylepredict.errors import ConfigError


def test_crossing_references_split_confirmed_from_ambiguous(tmp_path: Path) -> None:
    csv = tmp_path / "lane_changes.csv"
    csv.write_text(
        "episode_id,agent_id,t_cross,t_start,t_end,from_lane,to_lane,direction,confirmed,flags\n"
        "e1,7,3.25,2.0,4.5,1,2,right,True,\n"
        "e1,8,1.0,0.5,1.5,2,1,left,False,marginal\n"
    )
    confirmed, ambiguous = crossing_references(csv)
    assert confirmed.select("agent_id", "t_ref").rows() == [("7", 3.25)]
    assert ambiguous.select("agent_id", "t_ref").rows() == [("8", 1.0)]
    assert set(confirmed["style"]) == {"lane_change"}


def test_crossing_references_name_the_missing_column(tmp_path: Path) -> None:
    csv = tmp_path / "bad.csv"
    csv.write_text("episode_id,agent_id,t_start\ne,1,0.0\n")
    with pytest.raises(ConfigError, match="t_cross"):
        crossing_references(csv)


def test_simulator_references_time_the_flip_and_the_pass() -> None:
    t = np.arange(30) / 10.0
    lane_a = np.where(np.arange(30) >= 12, 1, 0)  # flips between frames 11 and 12
    x_a = 20.0 * t  # passes b (x = 10 + 10 t) at t = 1.0
    rows = []
    for k in range(30):
        rows.append(("e", k, t[k], "a", x_a[k], 0.0, int(lane_a[k])))
        rows.append(("e", k, t[k], "b", 10.0 + 10.0 * t[k], 4.0, 1))
    tracks = pl.DataFrame(
        rows, schema=["episode_id", "frame", "t", "agent_id", "x", "y", "lane"], orient="row"
    ).with_columns(pl.col("lane").cast(pl.Int16))
    maneuvers = pl.DataFrame(
        {
            "episode_id": ["e", "e"],
            "agent_id": ["a", "a"],
            "style": ["sudden_lane_change", "overtaking"],
            "start_frame": [8, 5],
            "end_frame": [16, 15],
            "start_t": [0.8, 0.5],
            "end_t": [1.6, 1.5],
            "other_agent_id": [None, "b"],
        }
    )
    refs = simulator_references(tracks, maneuvers).sort("style")
    assert refs["style"].to_list() == ["lane_change", "overtaking"]
    assert refs["t_ref"].to_list() == pytest.approx([1.15, 1.0])
