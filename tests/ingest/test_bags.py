"""ROS 1 .bag files and ROS 2 bag folders (sqlite3 and mcap storage), written with rosbags."""

from __future__ import annotations

import math
from pathlib import Path

import polars as pl
import pytest
from polars.testing import assert_frame_equal

from stylepredict.ingest import CorruptLogError, UnknownFormatError, ingest_file, inspect_log
from stylepredict.ingest.writer import read_msg_definition

from .ingest_helpers import synthetic_tracks

AGENT_DEF = read_msg_definition("TrackedAgent")
ARRAY_DEF = read_msg_definition("TrackedAgentArray")
T0 = 1_650_000_000_000_000_000


def _store(ros1: bool):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types = {}
    types.update(get_types_from_msg(AGENT_DEF, "stylepredict_msgs/msg/TrackedAgent"))
    types.update(get_types_from_msg(ARRAY_DEF, "stylepredict_msgs/msg/TrackedAgentArray"))
    store.register(types)
    return store


def _messages(store, tracks: pl.DataFrame, ros1: bool):
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    Agent = store.types["stylepredict_msgs/msg/TrackedAgent"]
    Array = store.types["stylepredict_msgs/msg/TrackedAgentArray"]
    for (frame,), g in tracks.sort("frame", "agent_id").group_by(["frame"], maintain_order=True):
        t = T0 + int(frame) * 100_000_000  # type: ignore[call-overload]
        stamp = Time(sec=t // 10**9, nanosec=t % 10**9)
        header = (
            Header(seq=int(frame), stamp=stamp, frame_id="map")
            if ros1
            else Header(stamp=stamp, frame_id="map")
        )  # type: ignore[call-overload]
        agents = [
            Agent(
                id=r["agent_id"],
                x=r["x"],
                y=r["y"],
                vx=math.nan if r["vx"] is None else r["vx"],
                vy=math.nan if r["vy"] is None else r["vy"],
                heading=0.0,
                lane=-1 if r["lane"] is None else r["lane"],
                agent_type=r["agent_type"],
                label="",
            )
            for r in g.iter_rows(named=True)
        ]
        yield t, Array(header=header, episode_id="", agents=agents)


def test_ros1_bag(tmp_path: Path) -> None:
    from rosbags.rosbag1 import Writer

    tracks = synthetic_tracks(n_frames=25)
    store = _store(ros1=True)
    path = tmp_path / "drive.bag"
    with Writer(path) as w:
        conn = w.add_connection(
            "/agents", "stylepredict_msgs/msg/TrackedAgentArray", typestore=store
        )
        for t, msg in _messages(store, tracks, ros1=True):
            w.write(conn, t, store.serialize_ros1(msg, "stylepredict_msgs/msg/TrackedAgentArray"))
    res = ingest_file(path)
    expect = tracks.with_columns(pl.lit("drive").alias("episode_id")).sort(
        "episode_id", "frame", "agent_id"
    )
    assert_frame_equal(res.tracks, expect, check_exact=False, abs_tol=1e-9)
    (info,) = inspect_log(path)
    assert info.message_count == 25 and info.adapter == "tracked_agent_array"


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bag_folder(tmp_path: Path, storage: str) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    tracks = synthetic_tracks(n_frames=25, seed=5)
    store = _store(ros1=False)
    path = tmp_path / f"bag_{storage}"
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conn = w.add_connection(
            "/agents", "stylepredict_msgs/msg/TrackedAgentArray", typestore=store
        )
        for t, msg in _messages(store, tracks, ros1=False):
            w.write(conn, t, store.serialize_cdr(msg, "stylepredict_msgs/msg/TrackedAgentArray"))
    res = ingest_file(path)
    expect = tracks.with_columns(pl.lit(path.name).alias("episode_id")).sort(
        "episode_id", "frame", "agent_id"
    )
    assert_frame_equal(res.tracks, expect, check_exact=False, abs_tol=1e-9)
    assert res.episodes[0].episode_id == path.name


def test_damaged_bag_is_an_ingest_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + b"\x07" * 200)
    with pytest.raises(CorruptLogError):
        ingest_file(bad)
    empty_dir = tmp_path / "not_a_bag"
    empty_dir.mkdir()
    # no metadata.yaml: not a damaged bag but no bag at all (UnknownFormatError since
    # 2026-12-25; rosbags' own error was a CorruptLogError)
    with pytest.raises(UnknownFormatError, match=r"no metadata\.yaml"):
        ingest_file(empty_dir)


def test_ros2_mcap_bag_is_read_with_crc_checks(tmp_path: Path) -> None:
    """A ROS 2 bag with mcap storage goes through the project's MCAP reader, so chunk CRCs
    are checked (rosbags' own reader does not): a flipped byte in a compressed chunk is a CRC
    error, not silently wrong values. (rosbags' writer leaves chunk CRCs at 0, so the bag's
    MCAP here is written by mcap's writer, as rosbag2's mcap plugin does.)"""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from stylepredict.ingest import CrcMismatchError
    from stylepredict.ingest.sources import McapLog, open_log
    from stylepredict.ingest.writer import write_tracks_mcap

    tracks = synthetic_tracks(n_frames=25, seed=6)
    store = _store(ros1=False)
    path = tmp_path / "bag_mcap"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection(
            "/agents", "stylepredict_msgs/msg/TrackedAgentArray", typestore=store
        )
        for t, msg in _messages(store, tracks, ros1=False):
            w.write(conn, t, store.serialize_cdr(msg, "stylepredict_msgs/msg/TrackedAgentArray"))
    (inner,) = path.glob("*.mcap")
    write_tracks_mcap(tracks.with_columns(pl.lit(path.name).alias("episode_id")), inner)
    log = open_log(path)
    try:
        assert isinstance(log, McapLog)
    finally:
        log.close()
    good = ingest_file(path)
    assert good.episodes[0].episode_id == path.name
    assert good.tracks.height == tracks.height

    from mcap.reader import make_reader

    with open(inner, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.chunk_indexes
    chunk = summary.chunk_indexes[0]
    data = bytearray(inner.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0x01
    inner.write_bytes(bytes(data))
    with pytest.raises(CrcMismatchError):
        ingest_file(path)
