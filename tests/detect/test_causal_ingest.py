"""Causal signals depend on the past only; detection reads MCAP logs through ingest."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from detect.scenes import as_highd_csv, as_ngsim_csv, lane_change_scene
from stylepredict.cli import main
from stylepredict.detection.flow import FlowParams
from stylepredict.detection.signals import compute_signals

SIGNAL_COLUMNS = ["flow_x", "flow_y", "lateral", "v_lat", "rel_heading", "speed"]


def _at(tracks: pl.DataFrame, frame: int, causal: bool) -> pl.DataFrame:
    sig = compute_signals(tracks, FlowParams(causal=causal)).to_frame()
    return sig.filter(pl.col("frame") == frame).sort("agent_id").select(SIGNAL_COLUMNS)


def test_causal_signals_ignore_the_future() -> None:
    tracks, _ = lane_change_scene()
    for frame in (40, 60, 75):
        whole = _at(tracks, frame, causal=True)
        cut = _at(tracks.filter(pl.col("frame") <= frame), frame, causal=True)
        assert np.allclose(whole.to_numpy(), cut.to_numpy(), equal_nan=True)


def test_centred_signals_do_read_the_future() -> None:
    # the check above can fail: without causal=True the cut changes the signals mid-move
    tracks, _ = lane_change_scene()
    whole = _at(tracks, 52, causal=False)
    cut = _at(tracks.filter(pl.col("frame") <= 52), 52, causal=False)
    assert not np.allclose(whole.to_numpy(), cut.to_numpy(), equal_nan=True)


def test_detect_reads_an_mcap_log(tmp_path: Path) -> None:
    from stylepredict.ingest.writer import write_tracks_mcap

    tracks, t_cross = lane_change_scene()
    log = write_tracks_mcap(tracks, tmp_path / "scene.mcap")
    out = tmp_path / "events.parquet"
    assert main(["detect", str(log), "-o", str(out), "--style", "lane_change"]) == 0
    ev = pl.read_parquet(out)
    assert ev["style"].to_list() == ["lane_change"]
    assert ev["agent_id"][0] == "lc"
    assert abs(ev["t"][0] - t_cross) <= 0.1


def test_markers_mcap_holds_one_scene_update_per_event(tmp_path: Path) -> None:
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcap.reader import make_reader

    from stylepredict.ingest.writer import write_tracks_mcap

    tracks, t_cross = lane_change_scene()
    t0 = 1_700_000_000_000_000_000
    log = write_tracks_mcap(tracks, tmp_path / "scene.mcap", start_time_ns=t0)
    markers = tmp_path / "events.mcap"
    out = tmp_path / "events.parquet"
    assert main(["detect", str(log), "-o", str(out), "--markers", str(markers)]) == 0
    events = pl.read_parquet(out)
    with open(markers, "rb") as fh:
        messages = list(make_reader(fh).iter_messages())
    assert len(messages) == events.height
    texts = []
    for schema, channel, message in messages:
        assert channel.topic == "/stylepredict/events" and schema.encoding == "protobuf"
        update = SceneUpdate.FromString(message.data)
        texts.append(update.entities[0].texts[0].text)
        if "lane_change" in texts[-1]:
            assert abs(message.log_time - (t0 + t_cross * 1e9)) <= 0.1e9
    assert "lc lane_change left" in texts


def test_markers_of_a_csv_are_stamped_on_its_own_clock(tmp_path: Path) -> None:
    # the events file gives times on the input's clock (a CSV starting at 350 s); its markers
    # must carry the same times (before: on the tracks table's clock, 350 s early)
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcap.reader import make_reader

    tracks, t_cross = lane_change_scene()
    src = tmp_path / "scene.csv"
    tracks.select("episode_id", "agent_id", pl.col("t") + 350.0, "x", "y").write_csv(src)
    markers, out = tmp_path / "events.mcap", tmp_path / "events.parquet"
    args = ["detect", str(src), "-o", str(out), "--style", "lane_change", "--markers"]
    assert main([*args, str(markers)]) == 0
    events = pl.read_parquet(out)
    assert events.height == 1 and abs(events["t"][0] - (350.0 + t_cross)) <= 0.1
    with open(markers, "rb") as fh:
        (_, _, message), *rest = list(make_reader(fh).iter_messages())
    assert not rest
    assert message.log_time == round(events["t"][0] * 1e9)
    update = SceneUpdate.FromString(message.data)
    assert update.entities[0].timestamp.ToNanoseconds() == message.log_time


def test_detect_reads_ngsim_and_highd_tables_in_their_own_units(tmp_path: Path) -> None:
    # `detect` on a dataset's own CSV converts it as `ingest` does: read as the generic CSV,
    # NGSIM would be taken in feet (a 3.5 m move scored 11.5 m) and highD's 25 Hz frames at
    # the 10 Hz grid (the crossing 2.5 × too late)
    # (data.transportation.gov's lower-case export of NGSIM too: it passed as the generic CSV)
    tracks, t_cross = lane_change_scene()
    for name, write in (
        ("us101.csv", as_ngsim_csv),
        ("i80_api.csv", functools.partial(as_ngsim_csv, api_export=True)),
        ("01_tracks.csv", as_highd_csv),
    ):
        src = write(tracks, tmp_path / name)
        out = tmp_path / f"{name}.events.parquet"
        assert main(["detect", str(src), "-o", str(out), "--style", "lane_change"]) == 0
        ev = pl.read_parquet(out)
        assert ev["style"].to_list() == ["lane_change"], name
        assert abs(ev["t"][0] - t_cross) <= 0.15, name
        assert abs(ev["score"][0] - 3.5) <= 0.5, name  # the move's lateral displacement [m]
        # the scene's move is to the left: highD's image frame (y down) is mirrored back
        assert ev["direction"][0] == "left", name


def test_read_tracks_refuses_a_dataset_layout(tmp_path: Path) -> None:

    from stylepredict.errors import TracksError
    from stylepredict.tracks import read_tracks

    tracks, _ = lane_change_scene()
    src = as_ngsim_csv(tracks, tmp_path / "us101.csv")
    with pytest.raises(TracksError, match=r"us101\.csv.*NGSIM layout.*stylepredict ingest"):
        read_tracks(src)
    # the generic CSV may still use the NGSIM names it shares (Local_X, Vehicle_ID) in metres
    generic = tmp_path / "generic.csv"
    generic.write_text(
        "Vehicle_ID,t,Local_X,Local_Y\n"
        + "\n".join(f"{a},{f / 10},{f},{a}" for f in range(5) for a in (1, 2))
    )
    df, _ = read_tracks(generic)
    assert df.filter(pl.col("agent_id") == "2")["y"].to_list() == [2.0] * 5


def test_detect_times_events_on_the_input_clock(tmp_path: Path) -> None:
    # the tracks table counts each episode from its first frame; the events file is on the
    # CSV's own t (an episode cut from a recording at 350 s, another at 0, a third at epoch s)
    tracks, t_cross = lane_change_scene()
    parts = [
        tracks.with_columns(pl.lit(name).alias("episode_id"), pl.col("t") + offset)
        for name, offset in (("late", 350.0), ("zero", 0.0), ("epoch", 1.7e9))
    ]
    src = tmp_path / "clock.csv"
    pl.concat(parts).select("episode_id", "agent_id", "t", "x", "y").write_csv(src)
    out = tmp_path / "events.parquet"
    assert main(["detect", str(src), "-o", str(out), "--style", "lane_change"]) == 0
    ev = pl.read_parquet(out).sort("episode_id")
    assert ev["episode_id"].to_list() == ["epoch", "late", "zero"]
    for (ep, t, t0, t1), offset in zip(
        ev.select("episode_id", "t", "t_start", "t_end").iter_rows(),
        (1.7e9, 350.0, 0.0),
        strict=True,
    ):
        assert abs(t - (t_cross + offset)) <= 0.1, ep
        assert t0 - offset >= 0 and t1 - offset <= 12.0 and t0 <= t <= t1, ep
    # a dataset's reader clock too: highD frames from 1000 at 25 Hz (t = frame / 25)
    highd = as_highd_csv(tracks, tmp_path / "02_tracks.csv")
    shifted = tmp_path / "03_tracks.csv"
    rows = highd.read_text().splitlines()
    shifted.write_text(
        "\n".join(
            [rows[0]] + [f"{int(r.split(',', 1)[0]) + 999},{r.split(',', 1)[1]}" for r in rows[1:]]
        )
        + "\n"
    )
    assert main(["detect", str(shifted), "-o", str(out), "--style", "lane_change"]) == 0
    assert abs(pl.read_parquet(out)["t"][0] - (t_cross + 1000 / 25)) <= 0.15


def test_detect_takes_a_lone_vehicle_a_repeated_row_and_drops_bad_rows_on_request(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tracks, t_cross = lane_change_scene()
    lone = tracks.filter(pl.col("agent_id") == "lc").with_columns(
        pl.lit("solo").alias("episode_id")
    )
    table = pl.concat([tracks, lone]).select("episode_id", "agent_id", "t", "x", "y")
    src = tmp_path / "scenes.csv"
    pl.concat([table, table.slice(7, 1)]).write_csv(src)  # one row twice, as exports do
    out = tmp_path / "events.parquet"
    assert main(["detect", str(src), "-o", str(out), "--style", "lane_change"]) == 0
    ev = pl.read_parquet(out).sort("episode_id")
    # the lone vehicle's lane change is found from its own kinematics, as in company
    assert ev["episode_id"].to_list() == ["ep", "solo"]
    assert all(abs(t - t_cross) <= 0.1 for t in ev["t"])
    assert "1 row(s) repeated whole" in capsys.readouterr().err
    # a NaN position fails the file with the row named, or is dropped and counted on request
    bad = table.with_columns(
        pl.when((pl.col("agent_id") == "a") & (pl.col("t") == 2.0))
        .then(None)
        .otherwise(pl.col("x"))
        .alias("x")
    )
    bad.write_csv(src)
    assert main(["detect", str(src), "-o", str(out)]) == 2
    assert "agent 'a'" in capsys.readouterr().err
    assert main(["detect", str(src), "-o", str(out), "--drop-invalid"]) == 0
    assert "dropped" in capsys.readouterr().err
    assert pl.read_parquet(out).filter(pl.col("style") == "lane_change").height == 2


def test_detect_takes_a_lone_vehicle_in_a_log_or_dataset(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from stylepredict.ingest.writer import write_tracks_mcap

    tracks, t_cross = lane_change_scene()
    lone = tracks.filter(pl.col("agent_id") == "lc")
    for src in (
        write_tracks_mcap(lone, tmp_path / "lone.mcap"),
        as_highd_csv(lone, tmp_path / "09_tracks.csv"),
    ):
        out = tmp_path / f"{src.name}.events.parquet"
        assert main(["detect", str(src), "-o", str(out), "--style", "lane_change"]) == 0, src
        ev = pl.read_parquet(out)
        assert ev.height == 1 and abs(ev["t"][0] - t_cross) <= 0.15, src
    # what the highD reader assumed (no recording meta file: 25 Hz) is said, as ingest says it
    err = " ".join(capsys.readouterr().err.split())
    assert "no 09_recordingMeta.csv beside it; assuming 25.0 Hz" in err
