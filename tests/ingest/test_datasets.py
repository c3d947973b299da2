"""Dataset readers on small fixtures written here, in each dataset's own column layout."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stylepredict.ingest import DatasetFormatError, InvalidTracksError, ingest_file


def _track(df: pl.DataFrame, aid: str) -> pl.DataFrame:
    return df.filter(pl.col("agent_id") == aid).sort("frame")


def test_argoverse1_forecasting(tmp_path: Path) -> None:
    rows = ["TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME"]
    t0 = 315968386.1
    for f in range(20):
        t = t0 + f * 0.1
        rows.append(f"{t:.6f},00000000-0000-0000-0000-000000000001,AV,{100 + 2 * f},{50},PIT")
        rows.append(f"{t:.6f},00000000-0000-0000-0000-000000000002,AGENT,{90 + 3 * f},{53.5},PIT")
        if f % 2 == 0:
            rows.append(f"{t:.6f},00000000-0000-0000-0000-000000000003,OTHERS,{80.0},{47.0},PIT")
    path = tmp_path / "12345.csv"
    path.write_text("\n".join(rows) + "\n")
    res = ingest_file(path)
    tr = res.tracks
    assert set(tr["episode_id"]) == {"12345"}
    a = _track(tr, "00000000-0000-0000-0000-000000000002")
    np.testing.assert_allclose(a["x"].to_numpy(), 90 + 3 * a["frame"].to_numpy(), atol=1e-6)
    types = dict(tr.select("agent_id", "agent_type").unique().iter_rows())
    assert types["00000000-0000-0000-0000-000000000003"] == "unknown"
    assert types["00000000-0000-0000-0000-000000000001"] == "car"
    assert res.episodes[0].extra["dataset"] == "argoverse1_forecasting"


def test_argoverse1_tracking_csv(tmp_path: Path) -> None:
    rows = ["TIMESTAMP,TRACK_UUID,LABEL_CLASS,X,Y"]
    for f in range(10):
        ns = 315968386000000000 + f * 100_000_000
        rows.append(f"{ns},u1,VEHICLE,{f * 1.5},0.0")
        rows.append(f"{ns},u2,PEDESTRIAN,3.0,{f * 0.5}")
    path = tmp_path / "log_a.csv"
    path.write_text("\n".join(rows) + "\n")
    tr = ingest_file(path).tracks
    np.testing.assert_allclose(_track(tr, "u1")["x"].to_numpy(), np.arange(10) * 1.5, atol=1e-9)
    assert dict(tr.select("agent_id", "agent_type").unique().iter_rows()) == {
        "u1": "car",
        "u2": "pedestrian",
    }


def test_interaction(tmp_path: Path) -> None:
    folder = tmp_path / "DR_USA_Roundabout_FT"
    folder.mkdir()
    rows = ["track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width"]
    for f in range(1, 21):
        ms = f * 100
        rows.append(f"1,{f},{ms},car,{1000 + 0.8 * f},{980.0},8.0,0.0,0.0,4.5,1.8")
        rows.append(f"2,{f},{ms},truck,{1010 + 0.5 * f},{985.0},5.0,0.0,0.0,9,2.5")
    path = folder / "vehicle_tracks_000.csv"
    path.write_text("\n".join(rows) + "\n")
    tr = ingest_file(path).tracks
    assert set(tr["episode_id"]) == {"DR_USA_Roundabout_FT_vehicle_tracks_000"}
    one = _track(tr, "1")
    # t starts at the first stamp (100 ms): frame k ↔ source frame k + 1
    np.testing.assert_allclose(
        one["x"].to_numpy(), 1000 + 0.8 * (one["frame"].to_numpy() + 1), atol=1e-9
    )
    np.testing.assert_allclose(one["vx"].to_numpy(), 8.0)
    assert dict(tr.select("agent_id", "agent_type").unique().iter_rows()) == {
        "1": "car",
        "2": "truck",
    }


def _highd(tmp_path: Path, with_meta: bool = True) -> Path:
    rows = ["frame,id,x,y,width,height,xVelocity,yVelocity,xAcceleration,yAcceleration,laneId"]
    for fr in range(1, 51):  # 25 Hz, 2 s
        rows.append(f"{fr},1,{10 + 1.2 * fr},{20.0},4.0,2.0,30.0,0.0,0,0,2")
        rows.append(f"{fr},2,{5 + 1.0 * fr},{23.5},12.0,2.5,25.0,0.0,0,0,3")
    path = tmp_path / "01_tracks.csv"
    path.write_text("\n".join(rows) + "\n")
    if with_meta:
        (tmp_path / "01_recordingMeta.csv").write_text(
            "id,frameRate,locationId,speedLimit,numVehicles\n1,25,2,-1,2\n"
        )
        (tmp_path / "01_tracksMeta.csv").write_text(
            "id,width,height,initialFrame,finalFrame,numFrames,class,drivingDirection\n"
            "1,4.0,2.0,1,50,50,Car,2\n2,12.0,2.5,1,50,50,Truck,2\n"
        )
    return path


def test_highd_box_centre_lane_and_rate(tmp_path: Path) -> None:
    path = _highd(tmp_path)
    res = ingest_file(path)
    tr = res.tracks
    assert set(tr["episode_id"]) == {"highD_01"}
    one = _track(tr, "1")
    # source frame fr at t = fr / 25; grid frame k at t = 1/25 + k / 10 → fr = 1 + 2.5 k
    fr = 1 + 2.5 * one["frame"].to_numpy()
    np.testing.assert_allclose(one["x"].to_numpy(), 10 + 1.2 * fr + 4.0 / 2, atol=1e-9)
    # the box centre, mirrored out of the image frame (y downward) into a right-handed one
    np.testing.assert_allclose(one["y"].to_numpy(), -(20.0 + 2.0 / 2), atol=1e-9)
    assert set(one["lane"]) == {2}
    assert dict(tr.select("agent_id", "agent_type").unique().iter_rows()) == {
        "1": "car",
        "2": "truck",
    }


def test_highd_meta_file_given_by_mistake(tmp_path: Path) -> None:
    _highd(tmp_path)
    with pytest.raises(DatasetFormatError, match="meta"):
        ingest_file(tmp_path / "01_recordingMeta.csv")


def test_highd_without_meta_warns(tmp_path: Path) -> None:
    res = ingest_file(_highd(tmp_path, with_meta=False))
    assert any("25.0 Hz" in w for w in res.warnings)


def _ngsim_rows() -> list[list[float]]:
    rows = []
    for f in range(1, 21):
        gt = 1113433135300 + f * 100
        rows.append([5, f, 20, gt, 6.0, 100 + 4.0 * f, 0, 0, 14.5, 6.0, 2, 40.0, 0, 1, 0, 0, 0, 0])
        rows.append([7, f, 20, gt, 18.0, 80 + 5.0 * f, 0, 0, 30.0, 8.0, 3, 50.0, 0, 2, 0, 0, 0, 0])
    return rows


def _check_ngsim(tr: pl.DataFrame) -> None:
    a = _track(tr, "5")
    ft = 0.3048
    np.testing.assert_allclose(a["x"].to_numpy(), 6.0 * ft, atol=1e-9)
    np.testing.assert_allclose(
        a["y"].to_numpy(), (100 + 4.0 * (a["frame"].to_numpy() + 1)) * ft, atol=1e-9
    )
    assert set(a["lane"]) == {1}
    assert dict(tr.select("agent_id", "agent_type").unique().iter_rows()) == {
        "5": "car",
        "7": "truck",
    }


def test_ngsim_csv_with_header(tmp_path: Path) -> None:
    from stylepredict.ingest.datasets import NGSIM_COLUMNS

    path = tmp_path / "us101.csv"
    path.write_text(
        ",".join(NGSIM_COLUMNS)
        + "\n"
        + "\n".join(",".join(str(v) for v in r) for r in _ngsim_rows())
        + "\n"
    )
    _check_ngsim(ingest_file(path).tracks)


def test_ngsim_api_export_in_lower_case(tmp_path: Path) -> None:
    # data.transportation.gov's API writes the table with its field names in lower case, all
    # locations in one file; read as the generic CSV it would pass in feet
    from stylepredict.ingest.datasets import NGSIM_COLUMNS

    header = ",".join(c.lower() for c in (*NGSIM_COLUMNS, "location"))
    lines = [header] + [
        ",".join(str(v) for v in [*r, loc]) for loc in ("i-80", "us-101") for r in _ngsim_rows()
    ]
    path = tmp_path / "ngsim_api.csv"
    path.write_text("\n".join(lines) + "\n")
    res = ingest_file(path)
    assert res.episodes[0].extra["dataset"] == "ngsim"
    tr = res.tracks
    assert set(tr["episode_id"]) == {"ngsim_api_i-80", "ngsim_api_us-101"}
    for _episode, part in tr.partition_by("episode_id", as_dict=True).items():
        _check_ngsim(part)


def test_ngsim_export_with_several_periods_of_one_location(tmp_path: Path) -> None:
    # data.transportation.gov's export holds US-101's three 15-minute periods under one
    # location, each numbering its frames and its vehicles from 1 again: vehicle 5 of the
    # second period is another vehicle than vehicle 5 of the first. Each period is an episode
    from stylepredict.ingest.datasets import NGSIM_COLUMNS

    header = ",".join(c.lower() for c in (*NGSIM_COLUMNS, "location"))
    lines = [header]
    for period in range(2):
        for r in _ngsim_rows():
            row = list(r)
            row[3] += period * 900_000  # Global_Time: the next period, 15 min later
            if period:
                row[4] += 3.0  # another vehicle 5, elsewhere on the road
            lines.append(",".join(str(v) for v in [*row, "us-101"]))
    path = tmp_path / "ngsim_api.csv"
    path.write_text("\n".join(lines) + "\n")
    res = ingest_file(path)
    tr = res.tracks
    assert set(tr["episode_id"]) == {"ngsim_api_us-101_p1", "ngsim_api_us-101_p2"}
    first = tr.filter(pl.col("episode_id") == "ngsim_api_us-101_p1")
    second = tr.filter(pl.col("episode_id") == "ngsim_api_us-101_p2")
    _check_ngsim(first)
    ft = 0.3048
    np.testing.assert_allclose(_track(second, "5")["x"].to_numpy(), 9.0 * ft, atol=1e-9)
    # each on the file's clock: the second period's origin 900 s after the first's
    t0 = {ep.episode_id: ep.extra["t0_s"] for ep in res.episodes}
    assert t0["ngsim_api_us-101_p2"] - t0["ngsim_api_us-101_p1"] == pytest.approx(900.0)


def test_an_ngsim_row_without_a_frame_belongs_to_the_only_period_or_is_named(
    tmp_path: Path,
) -> None:
    from stylepredict.ingest.datasets import NGSIM_COLUMNS

    header = ",".join(NGSIM_COLUMNS)

    def write(name: str, periods: int) -> Path:
        lines = [header]
        for period in range(periods):
            for r in _ngsim_rows():
                row = [str(v) for v in r]
                row[3] = str(r[3] + period * 900_000)
                lines.append(",".join(row))
        extra = [str(v) for v in _ngsim_rows()[0]]
        extra[1] = ""  # no Frame_ID
        lines.insert(3, ",".join(extra))
        path = tmp_path / name
        path.write_text("\n".join(lines) + "\n")
        return path

    one = ingest_file(write("one.csv", 1))  # one period: the row is in it, as before
    assert {ep.episode_id for ep in one.episodes} == {"one"}
    with pytest.raises(DatasetFormatError, match="several recording periods") as info:
        ingest_file(write("two.csv", 2))
    assert info.value.field == "Frame_ID" and info.value.message_index == 2


def test_ngsim_header_quoted_or_in_mixed_case(tmp_path: Path) -> None:
    from stylepredict.ingest.datasets import NGSIM_COLUMNS

    body = "\n".join(",".join(str(v) for v in r) for r in _ngsim_rows()) + "\n"
    quoted = tmp_path / "quoted.csv"  # as R's write.csv writes it
    quoted.write_text(",".join(f'"{c}"' for c in NGSIM_COLUMNS) + "\n" + body)
    _check_ngsim(ingest_file(quoted).tracks)
    mixed = tmp_path / "mixed.csv"
    mixed.write_text(",".join(c.upper() for c in NGSIM_COLUMNS) + "\n" + body)
    _check_ngsim(ingest_file(mixed).tracks)


def test_ngsim_header_with_blanks_after_the_commas(tmp_path: Path) -> None:
    from stylepredict.ingest.datasets import NGSIM_COLUMNS

    path = tmp_path / "spaced.csv"  # "Vehicle_ID, Frame_ID, ..."
    body = "\n".join(", ".join(str(v) for v in r) for r in _ngsim_rows()) + "\n"
    path.write_text(", ".join(NGSIM_COLUMNS) + "\n" + body)
    _check_ngsim(ingest_file(path).tracks)


def test_a_row_of_units_under_the_header_is_named_as_such(tmp_path: Path) -> None:
    from stylepredict.ingest.datasets import NGSIM_COLUMNS

    units = ["", "", "", "ms", "ft", "ft", "ft", "ft", "ft", "ft", "", "ft/s", "ft/s2"]
    path = tmp_path / "units.csv"
    body = "\n".join(",".join(str(v) for v in r) for r in _ngsim_rows()) + "\n"
    path.write_text(",".join(NGSIM_COLUMNS) + "\n" + ",".join(units + [""] * 5) + "\n" + body)
    with pytest.raises(DatasetFormatError, match=r"'ms' is not an integer \(a row of units"):
        ingest_file(path)


def test_one_column_twice_with_blanks_around_its_name_is_named(tmp_path: Path) -> None:
    from stylepredict.ingest.datasets import NGSIM_COLUMNS

    names = [*NGSIM_COLUMNS[:-1], " Time_Headway", "Time_Headway "]
    path = tmp_path / "twice.csv"
    body = "\n".join(",".join(str(v) for v in [*r, 0]) for r in _ngsim_rows()) + "\n"
    path.write_text(",".join(names) + "\n" + body)
    with pytest.raises(DatasetFormatError, match="'Time_Headway' is in the header twice"):
        ingest_file(path)


def test_a_column_written_as_whole_numbers_at_first_still_reads(tmp_path: Path) -> None:
    # Space_Headway (a column the reader does not use) written 0 for its first 10,000 rows and
    # with decimals after them, as exports that drop ".00" write it: a type guessed from the
    # first rows made the whole file unreadable
    from stylepredict.ingest.datasets import NGSIM_COLUMNS

    rows = []
    for f in range(1, 5102):
        gt = 1113433135300 + f * 100
        for vid, x, y0, lane in ((5, 6.0, 100.0, 1), (7, 18.0, 80.0, 2)):
            headway = "0" if f <= 5000 else "45.27"
            rows.append(
                f"{vid},{f},5101,{gt},{x},{y0 + 4.0 * f},0,0,14.5,6.0,2,40.0,0,{lane},0,0,"
                f"{headway},0"
            )
    path = tmp_path / "late_decimals.csv"
    path.write_text(",".join(NGSIM_COLUMNS) + "\n" + "\n".join(rows) + "\n")
    tr = ingest_file(path).tracks
    assert tr.select("agent_id").n_unique() == 2 and tr.height == 2 * 5101


def test_ngsim_field_twice_in_different_case_is_refused(tmp_path: Path) -> None:
    from stylepredict.ingest.datasets import NGSIM_COLUMNS

    path = tmp_path / "twice.csv"
    path.write_text(
        ",".join([c.lower() for c in NGSIM_COLUMNS] + ["VEHICLE_ID"])
        + "\n"
        + "\n".join(",".join(str(v) for v in [*r, r[0]]) for r in _ngsim_rows())
        + "\n"
    )
    with pytest.raises(DatasetFormatError, match=r"twice\.csv.*'vehicle_id', 'VEHICLE_ID'"):
        ingest_file(path)


def test_a_generic_csv_with_a_global_time_column_stays_generic(tmp_path: Path) -> None:
    # NGSIM's names in lower case count as NGSIM only with its positions (local_x, local_y)
    path = tmp_path / "mine.csv"
    path.write_text(
        "vehicle_id,frame_id,global_time,x,y,t\n"
        + "\n".join(
            f"{a},{f},{1000 + 100 * f},{2.0 * f},{3.5 * a},{f / 10}"
            for f in range(20)
            for a in (1, 2)
        )
        + "\n"
    )
    res = ingest_file(path)
    assert res.episodes[0].extra["dataset"] == "generic"
    a = _track(res.tracks, "2")
    np.testing.assert_allclose(a["y"].to_numpy(), 7.0)  # metres as written, not feet


def test_part_of_a_datasets_layout_is_refused_not_read_in_the_wrong_units(
    tmp_path: Path,
) -> None:
    # NGSIM without Global_Time: its feet would pass as metres; highD without width/height:
    # its 25 Hz frames and image axes as the grid's. Each is refused, naming what it lacks
    from stylepredict.errors import StylePredictError

    ngsim = tmp_path / "cut_ngsim.csv"
    ngsim.write_text(
        "Vehicle_ID,Frame_ID,Local_X,Local_Y,v_Vel,Lane_ID\n"
        + "\n".join(
            f"{a},{f},{6.0 + 12 * a},{100 + 4.0 * f},40.0,{a}" for f in range(20) for a in (1, 2)
        )
        + "\n"
    )
    with pytest.raises(StylePredictError, match=r"NGSIM's v_Vel but lacks Global_Time"):
        ingest_file(ngsim)
    highd = tmp_path / "cut_highd.csv"
    highd.write_text(
        "frame,id,x,y,xVelocity,xAcceleration,laneId\n"
        + "\n".join(f"{f},{a},{1.2 * f},{3.5 * a},30,0,{a}" for f in range(1, 30) for a in (1, 2))
        + "\n"
    )
    with pytest.raises(StylePredictError, match=r"highD's xAcceleration but lacks width, height"):
        ingest_file(highd)
    # with a time column in seconds (neither dataset has one), such names are the generic CSV's
    for k, header in enumerate(("id,frame,t,x,y,ttc", "agent_id,frame,t,local_x,local_y,v_vel")):
        mine = tmp_path / f"mine{k}.csv"
        mine.write_text(
            header
            + "\n"
            + "\n".join(
                f"{a},{f},{f / 10},{2.0 * f},{3.5 * a},9" for f in range(20) for a in (1, 2)
            )
            + "\n"
        )
        res = ingest_file(mine)
        assert res.episodes[0].extra["dataset"] == "generic", header
        np.testing.assert_allclose(_track(res.tracks, "2")["y"].to_numpy(), 7.0)  # metres


def test_ngsim_original_txt(tmp_path: Path) -> None:
    path = tmp_path / "trajectories-0750am-0805am.txt"
    path.write_text("\n".join("   ".join(str(v) for v in r) for r in _ngsim_rows()) + "\n")
    _check_ngsim(ingest_file(path).tracks)


# field widths of right-aligned columns: the blanks between two fields vary with the digits
_WIDTHS = (5, 6, 6, 14, 9, 9, 12, 12, 6, 6, 3, 6, 6, 3, 6, 6, 8, 8)


@pytest.mark.parametrize("layout", ["fixed_width", "tabs", "crlf_and_blank_lines"])
def test_ngsim_txt_fields_separated_by_any_run_of_blanks(tmp_path: Path, layout: str) -> None:
    # before, the .txt was split at every single space: where the padding between two fields
    # differs from row to row (6.0 and 18.0 right-aligned in one column), the columns shifted
    # and Global_Time was read as Local_X; a tab-separated file was one column
    rows = _ngsim_rows()
    if layout == "tabs":
        text = "\n".join("\t".join(str(v) for v in r) for r in rows) + "\n"
    else:
        lines = ["".join(f" {v}".rjust(w) for v, w in zip(r, _WIDTHS, strict=True)) for r in rows]
        assert len({ln.index("1113") for ln in lines}) == 1  # aligned columns ...
        assert len({ln.split(" ").index("1") for ln in lines if " 1 " in ln}) > 1  # ... ragged
        text = "\n".join(lines) + "\n"
        if layout == "crlf_and_blank_lines":
            text = "\r\n \t\r\n" + text.replace("\n", "\r\n") + "\r\n   \n"
    path = tmp_path / "trajectories-0400-0415.txt"
    path.write_text(text, newline="")
    _check_ngsim(ingest_file(path).tracks)


def test_ngsim_txt_line_with_too_few_fields_is_named(tmp_path: Path) -> None:
    rows = _ngsim_rows()
    lines = ["  ".join(str(v) for v in r) for r in rows]
    lines[6] = "  ".join(str(v) for v in rows[6][:12])  # cut after v_Vel (a truncated copy)
    path = tmp_path / "trajectories-0500-0515.txt"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetFormatError, match=r"0500-0515\.txt.*line 7 has 12 fields; .* 18"):
        ingest_file(path)
    lines[6] = "  ".join(str(v) if i != 5 else "1l6.0" for i, v in enumerate(rows[6]))  # Local_Y
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(
        DatasetFormatError, match=r"field Local_Y: line 7: value '1l6\.0' is not a number"
    ):
        ingest_file(path)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("Vehicle_ID", "5.7"),
        ("Global_Time", "1113433135300.5"),
        ("Vehicle_ID", "1e20"),
        ("Global_Time", "inf"),
        ("Lane_ID", "nan"),
    ],
)
def test_ngsim_txt_integer_field_that_is_not_one_is_named(
    tmp_path: Path, field: str, value: str
) -> None:
    # before, the fields were read as numbers and cast to integers afterwards: 5.7 was truncated
    # to vehicle 5 (two vehicles merged), and 1e20 or inf failed the cast with the row's index
    # among the non-blank lines ("message 1") instead of the file's line
    from stylepredict.ingest.datasets import NGSIM_COLUMNS

    rows = _ngsim_rows()
    i = NGSIM_COLUMNS.index(field)
    lines = ["  ".join(str(v) for v in r) for r in rows]
    lines[3] = "  ".join(value if j == i else str(v) for j, v in enumerate(rows[3]))
    path = tmp_path / "trajectories-0515-0530.txt"
    path.write_text("\n\n" + "\n".join(lines) + "\n")  # two blank lines first: line 6
    with pytest.raises(
        DatasetFormatError, match=rf"field {field}: line 6: value '{value}' is not an integer"
    ):
        ingest_file(path)


def test_ngsim_csv_fractional_id_is_refused_not_truncated(tmp_path: Path) -> None:
    rows = _ngsim_rows()
    rows[3][0] = 5.7  # vehicle 5.7 beside vehicle 5 at the same time
    with pytest.raises(DatasetFormatError) as info:
        ingest_file(_write_ngsim_csv(tmp_path / "frac.csv", rows))
    assert info.value.field == "Vehicle_ID" and info.value.message_index == 3
    assert "5.7" in str(info.value) and "not an integer" in str(info.value)
    rows[3][0] = 5.0  # an id written as 5.0 is still vehicle 5
    _check_ngsim(ingest_file(_write_ngsim_csv(tmp_path / "whole.csv", rows)).tracks)
    # one cell that is no number makes the column text: the error still names that cell, and
    # the ids written 5.0 before it still read (before: row 0's '5.0' was "not a number")
    text = [[f"{v}.0" if i == 0 else v for i, v in enumerate(r)] for r in _ngsim_rows()]
    text[7][0] = "v7"
    with pytest.raises(DatasetFormatError) as info:
        ingest_file(_write_ngsim_csv(tmp_path / "text.csv", text))  # type: ignore[arg-type]
    assert info.value.message_index == 7 and "'v7'" in str(info.value)


def test_ngsim_txt_header_line_after_blank_lines_and_a_bom(tmp_path: Path) -> None:
    rows = _ngsim_rows()
    body = "\n".join("  ".join(str(v) for v in r) for r in rows) + "\n"
    path = tmp_path / "trajectories-0530-0545.txt"
    path.write_bytes(b"\xef\xbb\xbf\n" + b"\n" * 150 + body.encode())  # a BOM on its own line
    _check_ngsim(ingest_file(path).tracks)
    path.write_bytes(b"\n\n" + b"5 1 20 \xff" + body.encode())
    with pytest.raises(DatasetFormatError, match=r"bad UTF-8 in line 3"):
        ingest_file(path)
    path.write_bytes(body.encode() + b"5 21 20 \xff\n")  # further on: polars' error, one line
    with pytest.raises(DatasetFormatError) as info:
        ingest_file(path)
    lines = str(info.value).splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{path}: cannot read the NGSIM table: ")


def _write_ngsim_csv(path: Path, rows: list[list[float]]) -> Path:
    from stylepredict.ingest.datasets import NGSIM_COLUMNS

    lines = [",".join(NGSIM_COLUMNS), *(",".join(str(v) for v in r) for r in rows)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_dataset_rows_in_any_order_and_rows_repeated_whole(tmp_path: Path) -> None:
    # a table's rows carry their own time stamps: shuffled, they are the same table (as for
    # the generic CSV); a row repeated whole is dropped and counted, not an error
    rows = _ngsim_rows()
    want = ingest_file(_write_ngsim_csv(tmp_path / "a.csv", rows)).tracks
    shuffled = [*rows, rows[10], rows[3]]
    np.random.default_rng(0).shuffle(shuffled)
    got = ingest_file(_write_ngsim_csv(tmp_path / "b.csv", shuffled))
    assert got.tracks.drop("episode_id").equals(want.drop("episode_id"))
    assert got.report.counts == {"rows repeated whole": 2}
    assert any("2 row(s) repeated whole" in w for w in got.warnings)
    # two rows of one vehicle and time that disagree are still an error, naming it
    other = list(rows[10])
    other[5] += 1.0  # Local_Y
    with pytest.raises(InvalidTracksError, match=r"c\.csv.*agent '5'.*field 't'"):
        ingest_file(_write_ngsim_csv(tmp_path / "c.csv", [*rows, other]))


def test_generic_csv(tmp_path: Path) -> None:
    path = tmp_path / "generic.csv"
    rows = ["track_id,t,x,y"] + [
        f"{a},{f / 10},{a * 10 + f},{a}" for f in range(10) for a in (1, 2)
    ]
    path.write_text("\n".join(rows) + "\n")
    tr = ingest_file(path).tracks
    np.testing.assert_allclose(_track(tr, "2")["x"].to_numpy(), 20 + np.arange(10), atol=1e-9)


def test_dataset_bad_value_names_row_and_column(tmp_path: Path) -> None:
    path = tmp_path / "vehicle_tracks_001.csv"
    path.write_text(
        "track_id,frame_id,timestamp_ms,agent_type,x,y\n1,1,100,car,1.0,2.0\n1,2,200,car,oops,2.0\n"
    )
    with pytest.raises(DatasetFormatError) as info:
        ingest_file(path)
    assert info.value.field == "x" and info.value.message_index == 1
    # the message names the file's line (the header is line 1; before: "message 1"), also
    # after a blank line, which polars reads as a row of nulls
    assert str(info.value).endswith("001.csv: line 3: field x: value 'oops' is not a number")
    path.write_text(
        "track_id,frame_id,timestamp_ms,agent_type,x,y\n1,1,100,car,1.0,2.0\n\n"
        "1,2,200,car,oops,2.0\n"
    )
    with pytest.raises(DatasetFormatError, match=r"csv: line 4: field x: value 'oops'"):
        ingest_file(path)


def test_interaction_cases_of_one_file_are_episodes(tmp_path: Path) -> None:
    # INTERACTION's prediction files (``<scenario>_train.csv``) hold many cases, each with
    # track ids from 1 and its clock from 100 ms again: one case is one episode
    folder = tmp_path / "train"
    folder.mkdir()
    rows = ["case_id,track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width"]
    for case in (1, 2):
        for f in range(1, 21):
            x = 1000 + 0.8 * f + 40 * case
            rows.append(f"{case}.0,1,{f},{f * 100},car,{x},980.0,8.0,0.0,0.0,4.5,1.8")
            rows.append(f"{case}.0,2,{f},{f * 100},car,{x + 10},985.0,8.0,0.0,0.0,4.5,1.8")
    path = folder / "DR_USA_Roundabout_FT_train.csv"
    path.write_text("\n".join(rows) + "\n")
    res = ingest_file(path)
    tr = res.tracks
    assert sorted(set(tr["episode_id"])) == [
        "train_DR_USA_Roundabout_FT_train_case1",
        "train_DR_USA_Roundabout_FT_train_case2",
    ]
    two = tr.filter(pl.col("episode_id").str.ends_with("case2"))
    np.testing.assert_allclose(
        _track(two, "1")["x"].to_numpy(), 1080 + 0.8 * (np.arange(20) + 1), atol=1e-9
    )
    assert {ep.extra["t0_s"] for ep in res.episodes} == {0.1}


def test_interaction_case_id_that_is_not_an_integer_is_named(tmp_path: Path) -> None:
    path = tmp_path / "DR_X_val.csv"
    path.write_text(
        "case_id,track_id,frame_id,timestamp_ms,agent_type,x,y\n"
        "1.0,1,1,100,car,1.0,2.0\n1.5,1,2,200,car,1.1,2.0\n"
    )
    with pytest.raises(
        DatasetFormatError, match=r"csv: line 3: field case_id: value 1\.5 is not an integer"
    ):
        ingest_file(path)
    path.write_text(  # blank lines are no rows without a case; an empty case_id is named
        "case_id,track_id,frame_id,timestamp_ms,agent_type,x,y\n"
        "1.0,1,1,100,car,1.0,2.0\n\n1.0,2,1,100,car,5.0,2.0\n,1,2,200,car,1.1,2.0\n\n"
    )
    with pytest.raises(DatasetFormatError, match=r"csv: line 5: field case_id: case_id is empty"):
        ingest_file(path)


@pytest.mark.parametrize("layout", ["argoverse", "interaction", "generic"])
def test_a_file_cut_in_its_last_row_is_named_not_padded(tmp_path: Path, layout: str) -> None:
    # a copy or download that ended early leaves a last row with fewer fields than the
    # header; read padded with nulls it failed as a NaN of a made-up agent (Argoverse's id cut
    # to '00000000-0000') or, in the generic CSV, passed with y = 3 for 3.5
    if layout == "argoverse":
        head = "TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME"
        row = "{t},{a}-0000-0000,AV,{x},3.5,PIT"
        cut = "315968389.1,b-0000"
    elif layout == "interaction":
        head = "track_id,frame_id,timestamp_ms,agent_type,x,y"
        row = "{a},{f},{ms},car,{x},3.5"
        cut = "b,30,3000,car,2"
    else:
        head = "episode_id,agent_id,t,x,y,agent_type"
        row = "e1,{a},{t},{x},3.5,car"
        cut = "e1,b,2.9,34.8,3"
    rows = [head] + [
        row.format(t=round(0.1 * f, 1), a=a, f=f, ms=100 * f, x=f + 10 * (a == "b"))
        for f in range(1, 30)
        for a in "ab"
    ]
    path = tmp_path / "vehicle_tracks_000.csv"
    path.write_text("\n".join([*rows, cut]))
    with pytest.raises((DatasetFormatError, InvalidTracksError)) as info:
        ingest_file(path)
    assert "line 60: the last row has " in str(info.value)
    assert "the file looks cut short" in str(info.value)
    path.write_text("\n".join(rows))  # without the cut row (and without a final line break)
    assert ingest_file(path).tracks["agent_id"].n_unique() == 2


@pytest.mark.parametrize(
    "head", ["episode_id,agent_id,t,x,y,", "episode_id,agent_id,t,x,y,lane"], ids=["comma", "lane"]
)
def test_a_ragged_table_is_not_taken_for_a_cut_one(tmp_path: Path, head: str) -> None:
    """Every row one field short of the header (a trailing comma on the header, an optional
    last column every row leaves out) is a ragged table that read before; the cut check
    took its last row for a cut (a review's reproducer)."""
    rows = [f"e1,{a},{f / 10:.1f},{f + 10 * (a == 'b')}.0,3.5" for f in range(30) for a in "ab"]
    path = tmp_path / "ragged.csv"
    path.write_text("\n".join([head, *rows]) + "\n")
    assert ingest_file(path).tracks.height == 60


def _table(layout: str) -> tuple[str, list[str]]:
    """A small valid table in ``layout``'s own columns: its file name and lines (header
    first, every row with every field)."""
    if layout == "argoverse":
        head, row = "TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME", "{t},{a}-0000,AV,{x},3.5,PIT"
        name = "12345.csv"
    elif layout == "interaction":
        head, row = "track_id,frame_id,timestamp_ms,agent_type,x,y", "{a},{f},{ms},car,{x},3.5"
        name = "vehicle_tracks_000.csv"
    elif layout == "highd":
        head = "frame,id,x,y,width,height,xVelocity,yVelocity,xAcceleration,yAcceleration,laneId"
        row, name = "{f},{n},{x},20.0,4.0,2.0,30.0,0.0,0,0,{n}", "01_tracks.csv"
    elif layout == "ngsim":
        from stylepredict.ingest.datasets import NGSIM_COLUMNS

        head = ",".join(NGSIM_COLUMNS)
        row = "{n},{f},20,{gt},6.0,{x},0,0,14.5,6.0,2,40.0,0,{n},0,0,1.5,0.5"
        name = "trajectories-0750am.csv"
    else:
        head, row, name = "episode_id,agent_id,t,x,y,agent_type", "e1,{a},{t},{x},3.5,car", "t.csv"
    rows = [
        row.format(
            t=round(0.1 * f, 1),
            a=a,
            n=1 + (a == "b"),
            f=f,
            ms=100 * f,
            gt=1113433135300 + 100 * f,
            x=f + 10 * (a == "b"),
        )
        for f in range(1, 30)
        for a in "ab"
    ]
    return name, [head, *rows]


_LAYOUTS = ["argoverse", "interaction", "highd", "ngsim", "generic"]


@pytest.mark.parametrize("dropped", [1, 3])
@pytest.mark.parametrize("layout", _LAYOUTS)
def test_a_short_row_inside_a_table_is_named_not_padded(
    tmp_path: Path, layout: str, dropped: int
) -> None:
    """A row with fewer fields than the header in the middle of a table (a field left out, a
    row broken over two lines) was padded with nulls by polars: without its last field it
    passed silently (Argoverse's CITY_NAME, NGSIM's Time_Headway, the generic agent_type
    read as unknown), without more it failed as a missing value of an agent, naming no line.
    Now it is named: file, line, the fields it lacks."""
    name, lines = _table(layout)
    header = lines[0].split(",")
    lines[7] = ",".join(lines[7].split(",")[:-dropped])  # line 8
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises((DatasetFormatError, InvalidTracksError)) as info:
        ingest_file(path)
    text = str(info.value)
    first = header[-dropped]
    assert str(path) in text and "line 8: " in text, text
    assert f"field {first}: " in text or f"field {first!r}" in text, text
    assert f"the row has {len(header) - dropped} of the header's {len(header)} fields" in text
    assert f"without {', '.join(header[-dropped:])} " in text, text
    assert "\n" not in text


@pytest.mark.parametrize("layout", _LAYOUTS)
def test_a_row_with_more_fields_than_the_header_is_named(tmp_path: Path, layout: str) -> None:
    """polars refuses a row longer than the header with "found more fields than defined in
    'Schema'", which names neither line nor counts; a separator too many is found and named."""
    name, lines = _table(layout)
    n = len(lines[0].split(","))
    lines[11] += ",9"  # line 12
    lines[20] += ",,"  # line 21: a later, longer one (only the first is named)
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises((DatasetFormatError, InvalidTracksError)) as info:
        ingest_file(path)
    text = str(info.value)
    assert str(path) in text and "Schema" not in text, text
    assert (
        f"line 12: the row has {n + 1} fields and the header {n}: field {n + 1} has no column ("
        in text
    ), text


@pytest.mark.parametrize(("layout", "optional"), [("argoverse", 1), ("generic", 1), ("ngsim", 2)])
def test_empty_cells_at_a_rows_end_are_no_short_row(
    tmp_path: Path, layout: str, optional: int
) -> None:
    """Rows whose last cells are empty but written (``,,``; a quoted ``""`` is an empty
    string to polars) have every field: the check reads those lines (the last column has
    empty cells) and lets them be, CRLF line ends included. The rows of a ragged table all
    leave the same columns out (optional ones no row writes): read as before."""
    name, lines = _table(layout)
    for i in range(3, len(lines), 4):
        cells = lines[i].split(",")
        lines[i] = ",".join([*cells[:-optional], *([""] * (optional - 1)), '""' * (i % 8 == 3)])
    path = tmp_path / name
    path.write_text("\r\n".join(lines) + "\r\n")
    assert ingest_file(path).tracks["agent_id"].n_unique() == 2
    ragged = [lines[0], *(",".join(r.split(",")[:-optional]) for r in lines[1:])]
    path.write_text("\n".join(ragged) + "\n")
    assert ingest_file(path).tracks["agent_id"].n_unique() == 2


def test_a_row_shorter_than_a_ragged_tables_other_rows_is_named(tmp_path: Path) -> None:
    # the rows of a ragged table (header with a trailing comma) have 5 fields; one with 4
    # lacks y, which the others fill
    rows = [f"e1,{a},{f / 10:.1f},{f + 10 * (a == 'b')}.0,3.5" for f in range(30) for a in "ab"]
    rows[9] = "e1,b,0.4,14.0"  # line 11
    path = tmp_path / "ragged.csv"
    path.write_text("\n".join(["episode_id,agent_id,t,x,y,", *rows]) + "\n")
    with pytest.raises(InvalidTracksError, match=r"ragged\.csv, field 'y': line 11: the row has 4"):
        ingest_file(path)


@pytest.mark.parametrize("name", ["12345.csv.gz", "12345.csv"])
def test_a_gzip_compressed_table_is_named_as_such(tmp_path: Path, name: str) -> None:
    # not read (decompress it first); before: "unknown input format '.gz'" and, for a
    # compressed file named .csv, "not a text table (bad UTF-8 in line 1)"
    import gzip

    path = tmp_path / name
    text = "TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME\n315968386.1,1,AV,1.0,2.0,PIT\n"
    path.write_bytes(gzip.compress(text.encode()))
    how = (
        r"gunzip -k 12345\.csv\.gz" if name.endswith(".gz") else r"gzip -dc 12345\.csv > 12345_text"
    )
    with pytest.raises(DatasetFormatError, match=rf"gzip-compressed.*decompress it first \({how}"):
        ingest_file(path)
