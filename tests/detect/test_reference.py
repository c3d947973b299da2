"""Reference events from a lane-change CSV and from simulator ground truth (hand-built)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stylepredict.detection.reference import (
    crossing_references,
    read_references,
    simulator_references,
)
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


def test_read_references_take_aliases_and_default_to_confirmed_lane_changes(
    tmp_path: Path,
) -> None:
    csv = tmp_path / "refs.csv"
    csv.write_text("Scene,Track_ID,T\ns1,007,3.5\ns1,12,8.0\n")
    confirmed, ambiguous = read_references(csv)
    assert ambiguous.height == 0
    assert confirmed.rows() == [
        ("s1", "007", "lane_change", 3.5, 3.5, 3.5, None),  # the id as written, the span its t
        ("s1", "12", "lane_change", 8.0, 8.0, 8.0, None),
    ]


def test_read_references_split_by_confirmed_and_keep_styles_from_parquet(tmp_path: Path) -> None:
    path = tmp_path / "refs.parquet"
    pl.DataFrame(
        {
            "episode_id": ["e", "e", "e"],
            "agent_id": [1, 2, 3],  # integers in the file: ids as text
            "t_ref": [1.0, 2.0, 3.0],
            "t_start": [0.5, 1.5, 2.5],
            "t_end": [1.5, 2.5, 3.5],
            "style": ["Overtaking", "lane_change", ""],
            "confirmed": ["yes", "0", "True"],
        }
    ).write_parquet(path)
    confirmed, ambiguous = read_references(path)
    assert confirmed.select("agent_id", "style", "t_start").rows() == [
        ("1", "overtaking", 0.5),
        ("3", "lane_change", 2.5),  # an empty style is a lane change
    ]
    assert ambiguous.select("agent_id", "style", "t_end").rows() == [("2", "lane_change", 2.5)]


def test_read_references_without_an_episode_column_take_the_default(tmp_path: Path) -> None:
    csv = tmp_path / "refs.csv"
    csv.write_text("agent_id,t_cross\na,1.25\n")
    with pytest.raises(ConfigError, match="lack an episode_id column"):
        read_references(csv)
    confirmed, _ = read_references(csv, default_episode="only")
    assert confirmed.select("episode_id", "t_ref").rows() == [("only", 1.25)]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("episode_id,agent_id,t_start\ne,1,0.0\n", r"lack a column t_ref \(one of t_cross"),
        ("episode_id,t_cross\ne,1.0\n", "lack a column agent_id"),
        ("episode_id,agent_id,t_cross\ne,1,1.0\ne,2,nan\n", r"row 2: field 't_cross'"),
        ("episode_id,agent_id,t_cross\ne,1,\n", r"row 1: field 't_cross'.*got ''"),
        ("episode_id,agent_id,t_cross\ne,,1.0\n", r"row 1: field 'agent_id' is empty"),
        ("episode_id,agent_id,t,t_start,t_end\ne,1,2,3,1\n", "row 1: t_start 3 s lies after"),
        ("episode_id,agent_id,t,style\ne,1,2,swerve\n", r"row 1: field 'style'.*'swerve'"),
        ("episode_id,agent_id,t,confirmed\ne,1,2,maybe\n", r"row 1: field 'confirmed'.*maybe"),
    ],
)
def test_read_references_name_the_row_and_the_field(
    tmp_path: Path, text: str, message: str
) -> None:
    csv = tmp_path / "refs.csv"
    csv.write_text(text)
    with pytest.raises(ConfigError, match=rf"refs\.csv: .*{message}"):
        read_references(csv)


def test_read_references_refuse_an_unreadable_file(tmp_path: Path) -> None:
    bad = tmp_path / "refs.parquet"
    bad.write_bytes(b"not parquet")
    with pytest.raises(ConfigError, match=r"refs\.parquet: cannot read reference events"):
        read_references(bad)


def test_read_references_prefer_the_fields_own_name_and_refuse_a_guess(tmp_path: Path) -> None:
    csv = tmp_path / "refs.csv"
    csv.write_text("episode_id,id,agent_id,t,t_cross\ne,99,5,1.0,2.0\n")
    confirmed, _ = read_references(csv)  # agent_id over id, t_cross over t
    assert confirmed.select("agent_id", "t_ref").rows() == [("5", 2.0)]
    csv.write_text("episode_id,id,vehicle_id,t\ne,99,5,1.0\n")
    with pytest.raises(ConfigError, match=r"columns 'id' and 'vehicle_id' could each be"):
        read_references(csv)
    csv.write_text("episode_id,agent_id,T,t\ne,5,1.0,2.0\n")
    with pytest.raises(ConfigError, match=r"columns 'T' and 't' differ only in case"):
        read_references(csv)


def test_read_references_skip_blank_rows_and_default_empty_cells(tmp_path: Path) -> None:
    csv = tmp_path / "refs.csv"
    csv.write_text(
        "episode_id,agent_id,t_cross,t_start,t_end,style,confirmed\n"
        "e,1,2.0,,2.5,,\n"
        ",,,,,,\n"
        "e,2,4.0,3.0,,overtaking,false\n"
        "\n"
    )
    confirmed, ambiguous = read_references(csv, with_rows=True)
    assert confirmed.rows() == [("e", "1", "lane_change", 2.0, 2.0, 2.5, None, 1)]
    assert ambiguous.rows() == [("e", "2", "overtaking", 4.0, 3.0, 4.0, None, 3)]


def test_read_references_ignore_columns_they_do_not_read(tmp_path: Path) -> None:
    path = tmp_path / "refs.parquet"
    pl.DataFrame(
        {"episode_id": ["e"], "agent_id": ["1"], "t_cross": [2.0], "flags": [["marginal"]]}
    ).write_parquet(path)
    confirmed, _ = read_references(path)
    assert confirmed.select("agent_id", "t_ref").rows() == [("1", 2.0)]


def test_read_references_take_a_direction(tmp_path: Path) -> None:
    csv = tmp_path / "refs.csv"
    csv.write_text("episode_id,agent_id,t_cross,Side\ne,1,2.0,Left\ne,2,3.0,\n")
    confirmed, _ = read_references(csv)
    assert confirmed["direction"].to_list() == ["left", None]
    csv.write_text("episode_id,agent_id,t_cross,direction\ne,1,2.0,up\n")
    with pytest.raises(ConfigError, match=r"row 1: field 'direction' must be left or right"):
        read_references(csv)


@pytest.mark.parametrize(("vx", "dy", "side"), [(20.0, 4.0, "left"), (-20.0, 4.0, "right")])
def test_simulator_references_take_the_side_of_a_lane_change(
    vx: float, dy: float, side: str
) -> None:
    t = np.arange(40) / 10.0
    lane = np.where(np.arange(40) >= 20, 1, 0)
    y = dy * np.clip((t - 1.5) / 1.0, 0.0, 1.0)  # across between 1.5 and 2.5 s
    tracks = pl.DataFrame(
        {
            "episode_id": "e",
            "frame": np.arange(40),
            "t": t,
            "agent_id": "a",
            "x": vx * t,
            "y": y,
            "lane": lane,
        }
    ).with_columns(pl.col("lane").cast(pl.Int16))
    maneuvers = pl.DataFrame(
        {
            "episode_id": ["e"],
            "agent_id": ["a"],
            "style": ["sudden_lane_change"],
            "start_frame": [12],
            "end_frame": [28],
            "start_t": [1.2],
            "end_t": [2.8],
            "other_agent_id": [None],
        },
        schema_overrides={"other_agent_id": pl.String},
    )
    refs = simulator_references(tracks, maneuvers)
    assert refs.select("style", "direction").rows() == [("lane_change", side)]
