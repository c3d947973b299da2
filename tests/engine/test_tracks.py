"""The tracks table: resampling, validation, readers, metadata (SPEC §1)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from polars.testing import assert_frame_equal

from stylepredict.engine.graph import frame_layout
from stylepredict.errors import TracksError
from stylepredict.tracks import (
    EpisodeMeta,
    derive_velocities,
    read_episode_metadata,
    read_tracks,
    resample,
    validate_raw,
    validate_tracks,
    write_tracks,
)


def raw(rows: list[tuple[str, float, float, float]], episode: str = "e") -> pl.DataFrame:
    """Raw observations from (agent, t, x, y)."""
    agent, t, x, y = zip(*rows, strict=True)
    return pl.DataFrame(
        {"episode_id": [episode] * len(rows), "agent_id": agent, "t": t, "x": x, "y": y}
    )


def tracks(n_frames: int = 3, agents: tuple[str, ...] = ("a", "b")) -> pl.DataFrame:
    rows = [
        {"episode_id": "e", "frame": f, "t": f / 10.0, "agent_id": a, "x": float(f + k), "y": 0.0}
        for f in range(n_frames)
        for k, a in enumerate(agents)
    ]
    return pl.DataFrame(rows)


def test_resample_is_linear_interpolation_hand_computed() -> None:
    # stamps at 0, 0.25, 0.5 s with x = 0, 10, 0: a tent
    out, report = resample(
        raw([("a", 0.0, 0.0, 1.0), ("a", 0.25, 10.0, 1.0), ("a", 0.5, 0.0, 1.0)])
    )
    assert out["frame"].to_list() == [0, 1, 2, 3, 4, 5]
    np.testing.assert_allclose(out["t"].to_numpy(), [0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    np.testing.assert_allclose(out["x"].to_numpy(), [0.0, 4.0, 8.0, 8.0, 4.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(out["y"].to_numpy(), 1.0)
    assert report.total == 0


@settings(max_examples=40, deadline=None)
@given(
    gaps=st.lists(st.floats(0.01, 0.3), min_size=2, max_size=30),
    seed=st.integers(0, 1000),
    start=st.floats(0.0, 5.0),
)
def test_resample_matches_numpy_interp(gaps: list[float], seed: int, start: float) -> None:
    """Every gap ≤ max_gap: the grid values are np.interp of the stamps, only inside the span."""
    t = start + np.concatenate([[0.0], np.cumsum(gaps)])
    x = np.random.default_rng(seed).normal(size=len(t))
    out, _ = resample(raw([("a", float(ti), float(xi), 0.0) for ti, xi in zip(t, x, strict=True)]))
    grid_t = t[0] + out["frame"].to_numpy() / 10.0
    assert grid_t.min() >= t[0] - 1e-9 and grid_t.max() <= t[-1] + 1e-9  # no extrapolation
    want_frames = np.arange(0, int(np.floor((t[-1] - t[0]) * 10 + 1e-6)) + 1)
    assert out["frame"].to_list() == want_frames.tolist()
    np.testing.assert_allclose(out["x"].to_numpy(), np.interp(grid_t, t, x), atol=1e-9)


def test_resample_never_crosses_a_long_gap_nor_extrapolates() -> None:
    rows = [("a", 0.0, 0.0, 0.0), ("a", 0.1, 1.0, 0.0), ("a", 0.9, 9.0, 0.0), ("a", 1.0, 10.0, 0.0)]
    rows += [("b", 0.35, 3.5, 0.0), ("b", 0.62, 6.2, 0.0)]
    out, _ = resample(raw(rows), max_gap=0.5)
    a = out.filter(pl.col("agent_id") == "a")
    assert a["frame"].to_list() == [0, 1, 9, 10]  # 0.1 → 0.9 is 0.8 s > 0.5 s
    np.testing.assert_allclose(a["x"].to_numpy(), [0.0, 1.0, 9.0, 10.0], atol=1e-12)
    b = out.filter(pl.col("agent_id") == "b")
    assert b["frame"].to_list() == [4, 5, 6]  # 0.4, 0.5, 0.6 s: inside 0.35..0.62 only
    np.testing.assert_allclose(b["x"].to_numpy(), [4.0, 5.0, 6.0], atol=1e-9)
    # with a longer allowed gap agent a is filled in
    out2, _ = resample(raw(rows), max_gap=1.0)
    assert out2.filter(pl.col("agent_id") == "a")["frame"].to_list() == list(range(11))


@pytest.mark.parametrize(
    ("column", "value"), [("x", float("nan")), ("y", float("inf")), ("x", float("-inf"))]
)
def test_non_finite_positions_raise_naming_the_field(column: str, value: float) -> None:
    df = tracks().with_columns(
        pl.when((pl.col("frame") == 1) & (pl.col("agent_id") == "b"))
        .then(value)
        .otherwise(pl.col(column))
        .alias(column)
    )
    with pytest.raises(TracksError, match=f"field '{column}'") as info:
        validate_tracks(df, source="f.parquet")
    assert info.value.field == column and info.value.agent_id == "b"
    assert "f.parquet" in str(info.value) and "\n" not in str(info.value)
    cleaned, report = validate_tracks(df, on_invalid="drop")
    assert cleaned.height == df.height - 1
    assert report.total == 1


def test_duplicate_rows_raise_and_are_counted_when_dropped() -> None:
    df = tracks()
    dup = pl.concat([df, df.head(2)])
    with pytest.raises(TracksError, match="field 'frame'"):
        validate_tracks(dup)
    cleaned, report = validate_tracks(dup, on_invalid="drop")
    assert cleaned.height == df.height
    assert report.total == 2


def test_time_going_backwards_raises() -> None:
    df = tracks(4).with_columns(
        pl.when(pl.col("frame") == 2).then(0.05).otherwise(pl.col("t")).alias("t")
    )
    with pytest.raises(TracksError, match="field 't'"):
        validate_tracks(df)
    # raw stamps out of order: an error, or re-sorted and counted with on_invalid="drop"
    r = raw([("a", 0.0, 0.0, 0.0), ("a", 0.2, 2.0, 0.0), ("a", 0.1, 1.0, 0.0), ("b", 0.0, 5, 0)])
    with pytest.raises(TracksError, match="field 't'"):
        validate_raw(r)
    cleaned, report = validate_raw(r, on_invalid="drop")
    assert cleaned.filter(pl.col("agent_id") == "a")["t"].to_list() == [0.0, 0.1, 0.2]
    assert report.total == 1


def test_empty_table_and_single_agent_episode() -> None:
    with pytest.raises(TracksError, match="empty"):
        validate_tracks(tracks().clear())
    two_episodes = pl.concat(
        [tracks(), tracks(agents=("solo",)).with_columns(pl.lit("lonely").alias("episode_id"))]
    )
    with pytest.raises(TracksError, match="field 'agent_id'") as info:
        validate_tracks(two_episodes)
    assert info.value.episode_id == "lonely"
    cleaned, report = validate_tracks(two_episodes, on_invalid="drop")
    assert cleaned["episode_id"].unique().to_list() == ["e"]
    assert report.counts["rows of episodes with fewer than 2 agents"] == 3
    assert report.counts["episodes with fewer than 2 agents"] == 1


def test_missing_column_names_it() -> None:
    with pytest.raises(TracksError, match="field 'x'"):
        validate_tracks(tracks().drop("x"))


def test_csv_reader_with_aliases_time_column(tmp_path: Path) -> None:
    path = tmp_path / "drive7.csv"
    pl.DataFrame(
        {
            "Track_ID": [1, 2, 1, 2, 1, 2],
            "time": [0.0, 0.0, 0.1, 0.1, 0.2, 0.2],
            "pos_x": [0.0, 5.0, 1.0, 6.0, 2.0, 7.0],
            "pos_y": [0.0] * 6,
            "type": ["car", "truck"] * 3,
        }
    ).write_csv(path)
    df, report = read_tracks(path)
    assert df["episode_id"].unique().to_list() == ["drive7"]  # the file's stem
    assert sorted(df["agent_id"].unique().to_list()) == ["1", "2"]
    assert df.filter(pl.col("agent_id") == "1")["x"].to_list() == pytest.approx([0.0, 1.0, 2.0])
    assert df["frame"].to_list() == [0, 0, 1, 1, 2, 2]
    assert set(df["agent_type"].to_list()) == {"car", "truck"}
    assert report.total == 0


def test_csv_reader_frame_only_input(tmp_path: Path) -> None:
    path = tmp_path / "frames.csv"
    pl.DataFrame(
        {
            "frame_id": [100, 100, 102, 102],
            "vehicle_id": ["x", "y", "x", "y"],
            "x": [0.0, 3.0, 2.0, 5.0],
            "y": [0.0, 0.0, 0.0, 0.0],
        }
    ).write_csv(path)
    df, _ = read_tracks(path, rate=25.0)
    assert df["frame"].to_list() == [0, 0, 2, 2]  # re-based, source spacing kept
    np.testing.assert_allclose(df["t"].to_numpy(), [0.0, 0.0, 2 / 25.0, 2 / 25.0])


def test_csv_without_an_id_column_names_the_field(tmp_path: Path) -> None:
    path = tmp_path / "noid.csv"
    pl.DataFrame({"t": [0.0], "x": [0.0], "y": [0.0]}).write_csv(path)
    with pytest.raises(TracksError, match="field 'agent_id'") as info:
        read_tracks(path)
    assert str(path) in str(info.value)


def test_parquet_round_trip_with_metadata(tmp_path: Path) -> None:
    df = tracks(5, ("a", "b", "c"))
    meta = [EpisodeMeta("e", rate_hz=10.0, source_file="log.mcap", topic="/objs", extra={"k": 1})]
    path = write_tracks(df, tmp_path / "t.parquet", meta)
    assert read_episode_metadata(path) == meta
    back, _ = read_tracks(path)
    assert_frame_equal(
        back.select("episode_id", "frame", "agent_id", "x", "y"),
        df.sort("episode_id", "frame", "agent_id").select(
            "episode_id", "frame", "agent_id", "x", "y"
        ),
        check_dtypes=False,  # the input's frame is Int64; the file holds the schema's Int32
    )
    # metadata for an episode nobody described is filled in with its rate
    path2 = write_tracks(df, tmp_path / "u.parquet")
    (only,) = read_episode_metadata(path2)
    assert only.episode_id == "e" and only.rate_hz == pytest.approx(10.0)


def test_read_tracks_missing_file_and_unknown_format(tmp_path: Path) -> None:
    with pytest.raises(TracksError, match="no such file"):
        read_tracks(tmp_path / "absent.parquet")
    bad = tmp_path / "t.json"
    bad.write_text("{}")
    with pytest.raises(TracksError, match="unknown tracks format"):
        read_tracks(bad)


def test_derived_velocities_are_finite_differences() -> None:
    t = np.arange(6) / 10.0
    xs = t**2 * 5.0
    df = pl.DataFrame(
        {
            "episode_id": "e",
            "frame": np.arange(6, dtype=np.int32),
            "t": t,
            "agent_id": "a",
            "x": xs,
            "y": 0.0,
        }
    )
    out = derive_velocities(
        df.with_columns(pl.lit(None, pl.Float64).alias("vx"), pl.lit(None, pl.Float64).alias("vy"))
    )
    np.testing.assert_allclose(out["vx"].to_numpy(), np.gradient(xs, 0.1), atol=1e-12)
    np.testing.assert_allclose(out["vy"].to_numpy(), 0.0)


def test_layout_speeds_use_derived_velocities_only_where_null() -> None:
    df = tracks(4).with_columns(
        pl.when(pl.col("agent_id") == "a").then(3.0).otherwise(None).alias("vx"),
        pl.when(pl.col("agent_id") == "a").then(4.0).otherwise(None).alias("vy"),
    )
    layout = frame_layout(df)
    by_agent = dict(zip(layout.agent_index.tolist(), layout.speed.tolist(), strict=True))
    speeds = sorted(set(np.round(list(by_agent.values()), 9)))
    assert speeds == [5.0, 10.0]  # a: |(3, 4)|; b: 1 m per frame at 10 Hz


def test_origins_map_the_table_back_to_the_input_time_axis(tmp_path: Path) -> None:
    from stylepredict.tracks import read_tracks_with_origins

    # two episodes of the generic CSV, one starting at 350.2 s, one at 0; stamps off the grid
    rows = [
        ("late", a, 350.2 + k * 0.1 + 0.03 * (a == "b"), float(k), float(a == "b") * 4)
        for k in range(30)
        for a in ("a", "b")
    ] + [("zero", a, k * 0.1, float(k), float(a == "b") * 4) for k in range(30) for a in ("a", "b")]
    csv = tmp_path / "two.csv"
    pl.DataFrame(rows, schema=["episode_id", "agent_id", "t", "x", "y"], orient="row").write_csv(
        csv
    )
    df, _, origins = read_tracks_with_origins(csv)
    assert origins == {"late": pytest.approx(350.2)}
    late = df.filter(pl.col("episode_id") == "late")
    assert late["t"].min() == 0.0  # the table counts from the episode's first stamp (SPEC §1)
    # agent a's stamps 350.2 + 0.1 k (x = k) are the grid points: frame k, t = 0.1 k
    a = late.filter(pl.col("agent_id") == "a")
    np.testing.assert_allclose(a["x"].to_numpy(), 10 * a["t"].to_numpy(), atol=1e-9)
    # a frame-only CSV keeps its grid, re-based: origin = first frame / rate
    frames = tmp_path / "frames.csv"
    pl.DataFrame(
        {"agent_id": ["a", "b"] * 5, "frame": [f for f in range(120, 125) for _ in "ab"]}
    ).with_columns(pl.col("frame").cast(pl.Float64).alias("x"), pl.lit(0.0).alias("y")).write_csv(
        frames
    )
    df, _, origins = read_tracks_with_origins(frames)
    assert origins == {"frames": pytest.approx(12.0)} and df["frame"].min() == 0
    # a tracks Parquet is on its own axis already
    _, _, origins = read_tracks_with_origins(write_tracks(tracks(), tmp_path / "t.parquet"))
    assert origins == {}


def test_csv_ids_stay_as_written_and_a_wrong_separator_is_named(tmp_path: Path) -> None:
    csv = tmp_path / "ids.csv"
    rows = [
        f"{a},s{e},{k / 10},{k},{4 * (a == '007')}"
        for e in (1, 2)
        for a in ("007", "12")
        for k in range(3)
    ]
    csv.write_text("track_id,scene,t,x,y\n" + "\n".join(rows) + "\n")
    df, _ = read_tracks(csv)
    # "007" read as an integer would come back as "7" and miss a reference that writes "007"
    assert sorted(set(df["agent_id"])) == ["007", "12"]
    assert sorted(set(df["episode_id"])) == ["s1", "s2"]
    semi = tmp_path / "semi.csv"
    semi.write_text(csv.read_text().replace(",", ";"))
    with pytest.raises(TracksError, match=r"semi\.csv.*separated by ';'"):
        read_tracks(semi)


def test_origins_are_the_first_valid_stamps_and_travel_in_a_tracks_parquet(tmp_path: Path) -> None:
    from stylepredict.ingest import ingest_file
    from stylepredict.tracks import read_tracks_with_origins

    # the first stamp's rows are bad (x empty): dropped, the episode starts at the next stamp,
    # which is frame 0 (SPEC §1) and the origin
    rows = ["agent_id,t,x,y"] + [
        f"{a},{5.0 + k / 10},{'' if k == 0 else k},{4 * (a == 'b')}"
        for k in range(10)
        for a in "ab"
    ]
    csv = tmp_path / "late.csv"
    csv.write_text("\n".join(rows) + "\n")
    df, report, origins = read_tracks_with_origins(csv, on_invalid="drop")
    assert report.total == 2 and df["frame"].min() == 0
    assert origins == {"late": pytest.approx(5.1)}
    # a dataset's origin (highD frames from 1000 at 25 Hz: t = frame / 25) is written with the
    # ingested tracks and read back with them
    hd = tmp_path / "07_tracks.csv"
    hd.write_text(
        "frame,id,x,y,width,height,laneId\n"
        + "\n".join(
            f"{f},{i},{f * 0.8},{4.0 * i},4,2,{i}" for f in range(1000, 1050) for i in (1, 2)
        )
        + "\n"
    )
    ingested = ingest_file(hd)
    path = write_tracks(ingested.tracks, tmp_path / "hd.parquet", episodes=ingested.episodes)
    _, _, origins = read_tracks_with_origins(path)
    assert origins == {"highD_07": pytest.approx(40.0)}


def test_a_csv_column_that_is_not_numeric_is_named_with_its_row(tmp_path: Path) -> None:
    csv = tmp_path / "bad.csv"  # the line as an editor numbers it, as the dataset readers do
    csv.write_text("agent_id,t,x,y\na,0,0,0\n\na,0.1,1,0\nb,zero,0,3\nb,0.1,1,3\n")
    with pytest.raises(
        TracksError, match=r"bad\.csv.*column 't' is not numeric: line 5 holds 'zero'"
    ):
        read_tracks(csv)


def test_a_csv_row_short_or_long_of_fields_is_named_with_its_line(tmp_path: Path) -> None:
    """The commands that read a generic CSV themselves (``read_tracks``: detect, features,
    ...): a row without its last field read as an agent of type unknown (polars pads it
    with nulls), a row with one field too many failed as "found more fields than defined in
    'Schema'"; each is named by file, line and field."""
    rows = [f"{a},{f / 10:.1f},{f + 10 * (a == 'b')}.0,3.5,car" for f in range(20) for a in "ab"]
    csv = tmp_path / "short.csv"
    lines = ["agent_id,t,x,y,agent_type", *rows]
    lines[6] = lines[6].removesuffix(",car")
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(
        TracksError,
        match=r"short\.csv, field 'agent_type': line 7: the row has 4 of the header's 5 fields",
    ):
        read_tracks(csv)
    lines[6] += ",car,car"
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(
        TracksError, match=r"short\.csv: line 7: the row has 6 fields and the header 5: field 6"
    ):
        read_tracks(csv)


def test_blank_lines_in_a_csv_are_no_samples(tmp_path: Path) -> None:
    """A blank line (at the end, between blocks) was a row of nulls: "dropped 1 implausible
    sample(s) of 5 (20 %) … null agent id", a warning for nothing."""
    from stylepredict.tracks import read_tracks_with_origins

    rows = "a,0,0,0\na,0.1,1,0\nb,0,5,3\nb,0.1,6,3\n"
    (tmp_path / "blank").mkdir()
    plain, blank = tmp_path / "t.csv", tmp_path / "blank" / "t.csv"  # one stem: one episode id
    plain.write_text("agent_id,t,x,y\n" + rows)
    blank.write_text("agent_id,t,x,y\n\n" + rows.replace("b,0,", "\nb,0,") + "\n\n")
    want, report, _ = read_tracks_with_origins(plain)
    got, blank_report, _ = read_tracks_with_origins(blank)
    assert got.equals(want) and blank_report.counts == report.counts == {}


def test_a_rate_far_above_the_observations_is_refused_before_the_grid_is_built() -> None:
    # 10 Hz tracks read at 1 MHz: 20 million grid rows for 200 observations (the machine's
    # memory went before); 100 Hz, ten points per observation, is an upsampling and is kept
    from stylepredict.errors import TracksError
    from stylepredict.tracks.resample import resample

    t = np.arange(100) / 10.0
    raw = pl.DataFrame(
        {
            "episode_id": ["e"] * 200,
            "agent_id": ["a"] * 100 + ["b"] * 100,
            "t": np.r_[t, t],
            "x": np.r_[10 * t, 10 * t],
            "y": np.r_[0 * t, 0 * t + 3.5],
        }
    )
    with pytest.raises(TracksError, match="is --rate right"):
        resample(raw, rate=1e6)
    tracks, _ = resample(raw, rate=100.0)
    assert tracks.height == 2 * 991
