"""ROS 1 .bag files and ROS 2 bag folders (sqlite3 and mcap storage), written with rosbags."""

from __future__ import annotations

import json
import math
import re
import sqlite3
from pathlib import Path
from typing import Any

import polars as pl
import pytest
from polars.testing import assert_frame_equal

from stylepredict.cli import main
from stylepredict.ingest import (
    CorruptLogError,
    UnknownFormatError,
    UnknownSchemaError,
    ingest_file,
    inspect_log,
)
from stylepredict.ingest.writer import read_msg_definition
from stylepredict.tracks import read_tracks

from .ingest_helpers import synthetic_tracks

AGENT_DEF = read_msg_definition("TrackedAgent")
ARRAY_DEF = read_msg_definition("TrackedAgentArray")
T0 = 1_650_000_000_000_000_000
ARRAY = "stylepredict_msgs/msg/TrackedAgentArray"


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


def _ros1_bag(path: Path, tracks: pl.DataFrame) -> Path:
    """A ROS 1 bag with the tracks on /agents (TrackedAgentArray), rosbags' writer."""
    from rosbags.rosbag1 import Writer

    store = _store(ros1=True)
    with Writer(path) as w:
        conn = w.add_connection(
            "/agents", "stylepredict_msgs/msg/TrackedAgentArray", typestore=store
        )
        for t, msg in _messages(store, tracks, ros1=True):
            w.write(conn, t, store.serialize_ros1(msg, "stylepredict_msgs/msg/TrackedAgentArray"))
    return path


def test_ros1_bag(tmp_path: Path) -> None:
    tracks = synthetic_tracks(n_frames=25)
    path = _ros1_bag(tmp_path / "drive.bag", tracks)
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


MARKERS = "visualization_msgs/msg/MarkerArray"
EXTRA_FIELD = "uint8 extra\n"  # a field added to a definition after its hash was computed


def _definition(store: Any, ros1: bool, msgtype: str) -> tuple[str, str]:
    """(message definition, declared hash: md5sum or RIHS01) of a type, as a recorder writes."""
    if ros1:
        return store.generate_msgdef(msgtype)
    return store.generate_msgdef(msgtype, ros_version=2)[0], store.hash_rihs01(msgtype)


def _bag_writer(path: Path, ros1: bool, digest: str) -> tuple[Any, dict[str, str]]:
    """A rosbags writer for a ROS 1 bag or a sqlite3 ROS 2 bag, and the hash keyword its
    ``add_connection`` takes (``md5sum`` / ``rihs01``) with ``digest``."""
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        return Writer1(path), {"md5sum": digest}
    from rosbags.rosbag2 import StoragePlugin, Writer

    return Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3), {"rihs01": digest}


def _bag_with_markers(
    path: Path,
    storage: str,
    tracks: pl.DataFrame,
    *,
    markers_def_prefix: str = "",
    agents_def_prefix: str = "",
    markers_topic: str = "/markers",
) -> Path:
    """/agents (TrackedAgentArray) and /markers (empty MarkerArrays) at the same stamps, written
    with rosbags' writers: a ROS 1 bag (``storage="ros1"``) or a sqlite3 ROS 2 bag folder. With
    ``markers_def_prefix`` (e.g. ``EXTRA_FIELD``) the /markers connection's message definition
    starts with these lines, which its declared hash (md5sum, RIHS01) does not cover: a message
    edited without rebuilding; ``agents_def_prefix`` does that to /agents. ``markers_topic``:
    the markers' topic name."""
    ros1 = storage == "ros1"
    store = _store(ros1=ros1)
    msgdef, digest = _definition(store, ros1, MARKERS)
    msgdef = markers_def_prefix + msgdef
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    empty_markers = serialize(store.types[MARKERS](markers=[]), MARKERS)
    writer, hash_arg = _bag_writer(path, ros1, digest)
    with writer:
        if agents_def_prefix:
            adef, adigest = _definition(store, ros1, ARRAY)
            agents = writer.add_connection(
                "/agents",
                ARRAY,
                msgdef=agents_def_prefix + adef,
                **{"md5sum" if ros1 else "rihs01": adigest},
            )
        else:
            agents = writer.add_connection("/agents", ARRAY, typestore=store)
        markers = writer.add_connection(markers_topic, MARKERS, msgdef=msgdef, **hash_arg)
        for t, msg in _messages(store, tracks, ros1=ros1):
            writer.write(agents, t, serialize(msg, ARRAY))
            writer.write(markers, t, empty_markers)
    return path


def _failure_line(err: str, kind: str) -> str:
    """The one line the ingest command lists for a failed input of this error kind."""
    (line,) = [x for x in err.splitlines() if x.strip().startswith(f"{kind}:")]
    return line


@pytest.mark.parametrize("storage", ["ros1", "sqlite3"])
def test_bad_connection_on_an_unread_topic_leaves_the_bag_readable(
    tmp_path: Path, storage: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """One connection whose definition disagrees with its declared hash made rosbags'
    AnyReader refuse the whole bag (ingest and inspect alike), even with --topic on a good one.
    Now the good topics are read, and the bad connection is named (warning; inspect's list)."""
    tracks = synthetic_tracks(n_frames=25, seed=8)
    name = "mixed.bag" if storage == "ros1" else "mixed"
    path = _bag_with_markers(tmp_path / name, storage, tracks, markers_def_prefix=EXTRA_FIELD)
    kind = "md5sum mismatch" if storage == "ros1" else "type hash (RIHS01) mismatch"

    res = ingest_file(path, topic="/agents")
    expect = tracks.with_columns(pl.lit(path.stem).alias("episode_id")).sort(
        "episode_id", "frame", "agent_id"
    )
    assert_frame_equal(res.tracks, expect, check_exact=False, abs_tol=1e-9)
    (warning,) = [w for w in res.warnings if "/markers" in w]
    assert str(path) in warning and kind in warning and MARKERS in warning
    by_topic = {t.topic: t for t in inspect_log(path)}
    assert by_topic["/agents"].problem is None and by_topic["/agents"].message_count == 25
    assert kind in (by_topic["/markers"].problem or "")

    assert main(["inspect", str(path), "--json"]) == 0
    topics = {t["topic"]: t for t in json.loads(capsys.readouterr().out)["topics"]}
    assert topics["/agents"]["problem"] is None and kind in topics["/markers"]["problem"]
    assert main(["inspect", str(path)]) == 0
    assert kind in capsys.readouterr().out
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(path), "--topic", "/agents", "-o", str(out)]) == 0
    assert kind in capsys.readouterr().err
    assert read_tracks(out)[0].height == tracks.height


@pytest.mark.parametrize("storage", ["ros1", "sqlite3"])
def test_bad_connection_on_the_selected_topic_is_one_line(
    tmp_path: Path, storage: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Reading the bad connection's topic fails the file with the mismatch, file and topic
    named (before, AnyReader's text for the whole bag, with no topic)."""
    tracks = synthetic_tracks(n_frames=25, seed=9)
    name = "mixed.bag" if storage == "ros1" else "mixed"
    path = _bag_with_markers(tmp_path / name, storage, tracks, markers_def_prefix=EXTRA_FIELD)
    kind = "md5sum mismatch" if storage == "ros1" else "type hash (RIHS01) mismatch"
    with pytest.raises(UnknownSchemaError, match=re.escape(f"{path}: topic /markers: {kind}")):
        ingest_file(path, topic="/markers")

    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(path), "-o", str(out), "--topic", "/markers"]) == 2
    line = _failure_line(capsys.readouterr().err, "UnknownSchemaError")
    assert f"{path}: topic /markers: {kind}" in line and MARKERS in line


def test_unparsable_definition_on_an_unread_topic_is_named_on_one_line(tmp_path: Path) -> None:
    """A connection whose message definition does not parse: set aside like a hash mismatch,
    and rosbags' parse error (the whole definition, over many lines) is one short line naming
    the bad line, in the warning and in the error."""
    tracks = synthetic_tracks(n_frames=25, seed=12)
    path = _bag_with_markers(tmp_path / "x.bag", "ros1", tracks, markers_def_prefix="uint8[[ x\n")
    res = ingest_file(path, topic="/agents")
    assert res.tracks.height == tracks.height
    (warning,) = [w for w in res.warnings if "/markers" in w]
    assert "\n" not in warning and f"message definition of {MARKERS} does not parse" in warning
    assert "'uint8[[ x'" in warning and len(warning) < 400  # the bad line, not the whole text
    with pytest.raises(UnknownSchemaError, match="does not parse") as err:
        ingest_file(path, topic="/markers")
    assert "\n" not in str(err.value)


def _retype_in_storage(folder: Path, topic: str, msgtype: str, column: str = "type") -> Path:
    """Change a topic's column (its type) in a sqlite3 bag's ``topics`` table, not in
    metadata.yaml."""
    (db3,) = folder.glob("*.db3")
    con = sqlite3.connect(db3)
    try:
        con.execute(f"UPDATE topics SET {column} = ? WHERE name = ?", (msgtype, topic))
        con.commit()
    finally:
        con.close()
    return folder


def test_sqlite3_topic_type_disagreeing_with_metadata_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A sqlite3 bag whose ``topics.type`` disagrees with metadata.yaml: rosbags matches the
    two by type, so the topic read as empty and the file failed with "the selected topic(s)
    hold no observations". Now the disagreement is named, with both types: an error where the
    topic is read, a warning where it is not."""
    tracks = synthetic_tracks(n_frames=25, seed=10)
    other_array = "stylepredict_msgs/msg/TrackedAgentArrayV2"
    bad = _retype_in_storage(
        _bag_with_markers(tmp_path / "bad_agents", "sqlite3", tracks), "/agents", other_array
    )
    said = (
        f"{bad}: topic /agents: metadata.yaml and the bag's storage disagree: type {ARRAY} in "
        f"metadata.yaml, {other_array} in the storage file bad_agents.db3"
    )
    with pytest.raises(CorruptLogError, match=re.escape(said)):
        ingest_file(bad, topic="/agents")
    (agents,) = [t for t in inspect_log(bad) if t.topic == "/agents"]
    assert agents.problem is not None and ARRAY in agents.problem and other_array in agents.problem

    unread = _retype_in_storage(
        _bag_with_markers(tmp_path / "bad_markers", "sqlite3", tracks), "/markers", "x_msgs/msg/Y"
    )
    res = ingest_file(unread, topic="/agents")
    assert res.tracks.height == tracks.height
    (warning,) = [w for w in res.warnings if "/markers" in w]
    assert MARKERS in warning and "x_msgs/msg/Y" in warning and str(unread) in warning

    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(bad), str(unread), "--topic", "/agents", "-o", str(out)]) == 2
    assert said in _failure_line(capsys.readouterr().err, "CorruptLogError")
    assert set(read_tracks(out)[0]["episode_id"]) == {"bad_markers"}  # the other file is read
    assert main(["inspect", str(bad), "--json"]) == 0
    (listed,) = [
        t for t in json.loads(capsys.readouterr().out)["topics"] if t["topic"] == "/agents"
    ]
    assert other_array in listed["problem"]


@pytest.mark.parametrize(
    ("column", "value", "said"),
    [
        (
            "name",
            "/agents_renamed",
            "metadata.yaml lists 25 message(s) on the topic, the bag's storage has no such topic",
        ),
        (
            "type_description_hash",
            "RIHS01_" + "0" * 64,
            f"in metadata.yaml, RIHS01_{'0' * 64} in the storage file bag.db3",
        ),
        ("serialization_format", "ros1", "serialization format or offered QoS profiles differ"),
    ],
    ids=["name", "type_hash", "serialization_format"],
)
def test_sqlite3_storage_disagreeing_with_metadata_otherwise_is_named(
    tmp_path: Path, column: str, value: str, said: str
) -> None:
    """The other ways rosbags' reader finds no storage topic for a metadata.yaml topic (and
    reads none of its messages): the topic's name, type hash or serialization format differs."""
    tracks = synthetic_tracks(n_frames=25, seed=11)
    bag = _retype_in_storage(
        _bag_with_markers(tmp_path / "bag", "sqlite3", tracks), "/agents", value, column
    )
    with pytest.raises(CorruptLogError, match=re.escape(f"{bag}: topic /agents: ")) as err:
        ingest_file(bag, topic="/agents")
    assert said in str(err.value)


def test_a_topic_whose_connections_carry_different_definitions_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Two connections on /agents, each consistent with its own md5sum, one with x, y as
    float32 (a message edited and rebuilt between recordings). One topic is decoded with
    one type store, so before, the second connection's messages failed as "bytes do not
    fit … Invalid string length" at message 20: the cause went unsaid. The error names the
    first field that differs (the definitions are compared by their fields, not their text:
    test_connections_whose_definitions_differ_only_in_text_are_read)."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    tracks = synthetic_tracks(n_frames=10)
    narrow = get_typestore(Stores.ROS1_NOETIC)
    types = get_types_from_msg(
        AGENT_DEF.replace("float64 x", "float32 x").replace("float64 y", "float32 y"),
        "stylepredict_msgs/msg/TrackedAgent",
    )
    types.update(get_types_from_msg(ARRAY_DEF, ARRAY))
    narrow.register(types)
    stores = {"/old": _store(ros1=True), "/new": narrow}
    path = tmp_path / "twodefs.bag"
    with Writer(path) as w:
        conns = {}
        for caller, store in stores.items():
            msgdef, md5 = store.generate_msgdef(ARRAY)
            conns[caller] = w.add_connection(
                "/agents", ARRAY, msgdef=msgdef, md5sum=md5, callerid=caller
            )
        for caller, store in stores.items():
            frames = tracks.filter(
                pl.col("frame") < 5 if caller == "/old" else pl.col("frame") >= 5
            )
            for t, msg in _messages(store, frames, ros1=True):
                w.write(conns[caller], t, store.serialize_ros1(msg, ARRAY))
    with pytest.raises(UnknownSchemaError) as info:
        ingest_file(path)
    text = str(info.value)
    assert "topic /agents: its 2 connections carry different message definitions" in text
    assert f"({ARRAY}: field agents[].x is float64 in one, float32 in another)" in text
    assert "\n" not in text
    (agents,) = inspect_log(path)
    assert agents.problem is not None and "different message definitions" in agents.problem
    assert main(["ingest", str(path), "-o", str(tmp_path / "tracks.parquet")]) == 2
    line = _failure_line(capsys.readouterr().err, "UnknownSchemaError")
    assert f"{path}: topic /agents: its 2 connections" in line and "agents[].x" in line


def _reliable_qos() -> list[Any]:
    """An offered QoS profile (keep last 10, reliable): a second ROS 2 connection of the same
    topic and type needs other QoS than the first (rosbags' writer refuses a duplicate)."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    zero = QosTime(0, 0)
    return [
        Qos(
            QosHistory.KEEP_LAST,
            10,
            QosReliability.RELIABLE,
            QosDurability.VOLATILE,
            zero,
            zero,
            QosLiveliness.AUTOMATIC,
            zero,
            False,
        )
    ]


@pytest.mark.parametrize(
    ("storage", "edit"),
    [
        ("ros1", "comment"),
        ("ros1", "spacing"),
        ("ros1", "constant"),
        ("sqlite3", "comment"),
        ("mcap", "comment"),
    ],
)
def test_connections_whose_definitions_differ_only_in_text_are_read(
    tmp_path: Path, storage: str, edit: str
) -> None:
    """Two publishers on /agents, one type; the second's definition has a comment line more,
    other spacing and an inline comment, or a constant (a generator or a comment edited
    between builds): their fields are the same, so every message decodes alike. Before, the
    topic check compared the definitions' text, and the ROS 1 bag failed as "its 2
    connections carry different message definitions" (the md5sums of the first two are
    even equal). rosbags' ROS 2 readers give each connection the first stored definition of
    its type, so the ROS 2 bags read before too; they are here to keep it so."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from stylepredict.ingest.bags import RosBag

    tracks = synthetic_tracks(n_frames=10, seed=12)
    ros1 = storage == "ros1"
    store = _store(ros1=ros1)
    msgdef, digest = _definition(store, ros1, ARRAY)
    if edit == "comment":
        edited = "# tracked agents, republished by node B\n" + msgdef
    elif edit == "spacing":
        assert msgdef.count("float64 x\n") == 1
        edited = msgdef.replace("float64 x\n", "float64   x    # [m] east\n\n")
    else:
        edited = "uint8 VERSION=2\n" + msgdef
    own = get_typestore(Stores.EMPTY)
    own.register(get_types_from_msg(edited, ARRAY))
    edited_digest = own.generate_msgdef(ARRAY)[1] if ros1 else digest
    assert (edited_digest == digest) == (edit != "constant")  # a constant is in the md5sum

    name = "twopub.bag" if ros1 else f"twopub_{storage}"
    path = tmp_path / name
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    writer: Any
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        writer = Writer1(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
        writer = Writer(path, version=9, storage_plugin=plugin)
    with writer:
        if ros1:
            a = writer.add_connection("/agents", ARRAY, msgdef=msgdef, md5sum=digest, callerid="/a")
            b = writer.add_connection(
                "/agents", ARRAY, msgdef=edited, md5sum=edited_digest, callerid="/b"
            )
        else:
            a = writer.add_connection("/agents", ARRAY, msgdef=msgdef, rihs01=digest)
            b = writer.add_connection(
                "/agents", ARRAY, msgdef=edited, rihs01=digest, offered_qos_profiles=_reliable_qos()
            )
        for t, msg in _messages(store, tracks, ros1=ros1):
            writer.write(a if (t - T0) // 100_000_000 < 5 else b, t, serialize(msg, ARRAY))

    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(path), "-o", str(out)]) == 0
    expect = tracks.with_columns(pl.lit(path.stem).alias("episode_id")).sort(
        "episode_id", "frame", "agent_id"
    )
    got = read_tracks(out)[0].sort("episode_id", "frame", "agent_id")
    assert_frame_equal(got.select(expect.columns), expect, check_exact=False, abs_tol=1e-9)
    (agents,) = inspect_log(path)
    assert agents.problem is None and agents.message_count == tracks["frame"].n_unique()
    # the mcap bag's ingest goes through the project's MCAP reader: check rosbags' route too
    bag = RosBag(path, default_typestore=get_typestore(Stores.LATEST))
    try:
        assert len(bag.connections) == 2 and bag.problems == {} and bag.topic_problems() == {}
    finally:
        bag.close()


@pytest.mark.parametrize("given", ["folder", "bare_db3"])
def test_a_sqlite3_bag_with_an_unknown_definition_says_so_and_how_to_read_it(
    tmp_path: Path, given: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """rosbag2 writes ``encoding = 'unknown'`` (and no definition) where it could not find a
    type's definition while recording; rosbags' reader then fails on the whole bag with a
    bare ``KeyError: 'unknown'``, which was all the error said. Now it names the type and the
    workaround, and the workaround it gives reads the other topics. Given as the bag folder
    or as its bare ``.db3`` (which ``ingest`` reads too): the bare file still said only
    ``cannot open the bag: KeyError: 'unknown'`` until the file itself was looked into."""
    import shutil

    tracks = synthetic_tracks(n_frames=25, seed=10)
    bag = _bag_with_markers(tmp_path / "unknown", "sqlite3", tracks)
    (db3,) = bag.glob("*.db3")
    con = sqlite3.connect(db3)
    try:
        con.execute(
            "UPDATE message_definitions SET encoding = 'unknown', encoded_message_definition = '' "
            "WHERE topic_type = 'visualization_msgs/msg/MarkerArray'"
        )
        con.commit()
    finally:
        con.close()
    target = bag if given == "folder" else db3
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(target), "--topic", "/agents", "-o", str(out)]) == 2
    text = _failure_line(capsys.readouterr().err, "CorruptLogError")
    assert f"{target}: cannot open the bag: " in text
    assert "no message definition for visualization_msgs/msg/MarkerArray" in text
    assert "message_definitions.encoding 'unknown'" in text
    with pytest.raises(CorruptLogError, match="no message definition for"):
        ingest_file(target, topic="/agents")
    statement = text.split("on a copy, ", 1)[1].removesuffix(" lets the other topics be read")
    copy = shutil.copytree(bag, tmp_path / "copy")
    (db3,) = copy.glob("*.db3")
    con = sqlite3.connect(db3)
    try:
        con.execute(statement)
        con.commit()
    finally:
        con.close()
    fixed = copy if given == "folder" else db3
    assert main(["ingest", str(fixed), "--topic", "/agents", "-o", str(out)]) == 0
    assert read_tracks(out)[0].height == tracks.height


TF = "tf2_msgs/msg/TFMessage"
ODOM = "nav_msgs/msg/Odometry"
ODOM_IN_MAP = 100.0  # [m] along x: where /tf places frame "odom" in frame "map"


def _pose_store(ros1: bool) -> Any:
    """``_store`` with ``tf2_msgs/msg/TFMessage`` (rosbags' Noetic store lacks it)."""
    from rosbags.typesys import get_types_from_msg

    store = _store(ros1=ros1)
    if ros1:
        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF))
    return store


def _header(store: Any, ros1: bool, t: int, frame: str) -> Any:
    stamp = store.types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
    Header = store.types["std_msgs/msg/Header"]
    return (
        Header(seq=0, stamp=stamp, frame_id=frame) if ros1 else Header(stamp=stamp, frame_id=frame)
    )


def _tf_message(store: Any, ros1: bool, t: int) -> Any:
    """One transform: frame "odom" at (ODOM_IN_MAP, 0) in frame "map", not rotated."""
    T = store.types
    transform = T["geometry_msgs/msg/Transform"](
        translation=T["geometry_msgs/msg/Vector3"](x=ODOM_IN_MAP, y=0.0, z=0.0),
        rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
    )
    stamped = T["geometry_msgs/msg/TransformStamped"](
        header=_header(store, ros1, t, "map"), child_frame_id="odom", transform=transform
    )
    return T[TF](transforms=[stamped])


def _odometry_messages(store: Any, tracks: pl.DataFrame, ros1: bool) -> Any:
    """(topic, t, message): each agent's positions as ``nav_msgs/Odometry`` in frame "odom"
    on ``/car<id>/odom``."""
    import numpy as np

    T = store.types
    for r in tracks.sort("frame", "agent_id").iter_rows(named=True):
        t = T0 + int(r["frame"]) * 100_000_000
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=r["x"], y=r["y"], z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )
        twist = T["geometry_msgs/msg/Twist"](
            linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
            angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
        )
        msg = T[ODOM](
            header=_header(store, ros1, t, "odom"),
            child_frame_id=f"car{r['agent_id']}",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
        )
        yield f"/car{r['agent_id']}/odom", t, msg


def _bag_with_tf(
    path: Path,
    storage: str,
    tracks: pl.DataFrame,
    *,
    agents: str = "array",
    tf_def_prefix: str = "",
    tf_cut: bool = False,
) -> Path:
    """A bag (ROS 1, ``storage="ros1"``, or a sqlite3 ROS 2 folder, written with rosbags'
    writers) with the agents and a ``/tf`` that places frame "odom" in "map" at every stamp.

    ``agents="array"``: the agents on ``/agents`` (TrackedAgentArray: positions in a fixed
    frame by definition, no pose needed); ``"odometry"``: one ``nav_msgs/Odometry`` topic per
    agent, in frame "odom" (the /tf is needed to place them). ``tf_def_prefix``: lines the /tf
    connection's message definition starts with, which its declared hash does not cover;
    ``tf_cut``: every /tf message is cut to half its bytes (it does not decode)."""
    ros1 = storage == "ros1"
    store = _pose_store(ros1)
    if ros1:
        msgdef, digest = store.generate_msgdef(TF)
    else:
        msgdef, digest = store.generate_msgdef(TF, ros_version=2)[0], store.hash_rihs01(TF)
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    writer, hash_arg = _bag_writer(path, ros1, digest)
    with writer:
        tf = writer.add_connection("/tf", TF, msgdef=tf_def_prefix + msgdef, **hash_arg)
        stamps = sorted({T0 + int(f) * 100_000_000 for f in tracks["frame"]})
        for t in stamps:
            raw = serialize(_tf_message(store, ros1, t), TF)
            writer.write(tf, t, raw[: len(raw) // 2] if tf_cut else raw)
        if agents == "array":
            conn = writer.add_connection("/agents", ARRAY, typestore=store)
            for t, msg in _messages(store, tracks, ros1=ros1):
                writer.write(conn, t, serialize(msg, ARRAY))
        else:
            conns: dict[str, Any] = {}
            for topic, t, msg in _odometry_messages(store, tracks, ros1):
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, ODOM, typestore=store)
                writer.write(conns[topic], t, serialize(msg, ODOM))
    return path


BAD_TF = [
    pytest.param("ros1", {"tf_def_prefix": EXTRA_FIELD}, "md5sum mismatch", id="ros1-hash"),
    pytest.param(
        "sqlite3", {"tf_def_prefix": EXTRA_FIELD}, "type hash (RIHS01) mismatch", id="ros2-hash"
    ),
    pytest.param("ros1", {"tf_cut": True}, "message 0: message does not decode", id="ros1-cut"),
    pytest.param("sqlite3", {"tf_cut": True}, "message 0: message does not decode", id="ros2-cut"),
]


@pytest.mark.parametrize(("storage", "bad", "kind"), BAD_TF)
def test_a_bad_pose_topic_the_agents_do_not_need_is_a_warning(
    tmp_path: Path,
    storage: str,
    bad: dict[str, Any],
    kind: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """/tf is read as poses beside the agents, so a bad /tf (a connection whose definition
    disagrees with its hash, or messages that do not decode) failed the whole file, even
    with ``--topic /agents`` on a TrackedAgentArray, whose positions need no pose. Now it is
    a warning naming file and topic, and the agents are read, with ``--topic`` and without."""
    tracks = synthetic_tracks(n_frames=25, seed=13)
    name = "drive.bag" if storage == "ros1" else "drive"
    path = _bag_with_tf(tmp_path / name, storage, tracks, **bad)
    for topic_args in (["--topic", "/agents"], []):
        out = tmp_path / "tracks.parquet"
        assert main(["ingest", str(path), *topic_args, "-o", str(out)]) == 0
        err = capsys.readouterr().err
        (line,) = [x for x in err.splitlines() if "/tf" in x]
        assert line.startswith(f"WARNING {path}: topic /tf: {kind}")
        assert read_tracks(out)[0].height == tracks.height


@pytest.mark.parametrize(("storage", "bad", "kind"), BAD_TF)
def test_a_bad_pose_topic_the_agents_need_fails_naming_it(
    tmp_path: Path,
    storage: str,
    bad: dict[str, Any],
    kind: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Odometry agents in frame "odom", which only /tf places in "map": a bad /tf is needed,
    so the file fails, naming /tf, its problem and the agents' frame that needs it (before,
    a failed decode named only /tf's message; a skipped /tf would have left the agents in
    "odom", 100 m off, without a word). The good file of the batch is still read, with /tf
    applied."""
    tracks = synthetic_tracks(n_frames=25, seed=14)
    suffix = ".bag" if storage == "ros1" else ""
    good = _bag_with_tf(tmp_path / f"good{suffix}", storage, tracks, agents="odometry")
    bad_bag = _bag_with_tf(tmp_path / f"bad{suffix}", storage, tracks, agents="odometry", **bad)
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(good), str(bad_bag), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    (line,) = [x for x in err.splitlines() if str(bad_bag) in x and "Error:" in x]
    assert f"{bad_bag}: topic /tf: {kind}" in line
    assert "needed" in line and "frame 'odom'" in line and "/car10/odom" in line
    read, _ = read_tracks(out)
    assert read["episode_id"].unique().to_list() == ["good"]
    first = read.filter(pl.col("frame") == 0).sort("agent_id")
    expect = tracks.filter(pl.col("frame") == 0).sort("agent_id")
    assert (first["x"] - expect["x"]).to_list() == pytest.approx([ODOM_IN_MAP] * 4)


@pytest.mark.parametrize("storage", ["ros1", "sqlite3"])
def test_auto_selection_sets_a_bad_topic_aside_and_reads_the_one_left(
    tmp_path: Path, storage: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """/agents and a /markers whose connection is bad both fit an adapter: without --topic
    that was "several topics fit an adapter" (the bad one could not be read anyway). Now the
    bad one is set aside, named in a warning, and /agents is read; a log with no readable
    candidate fails naming every one; and a bad topic the rules choose (the drawing beside it
    is no candidate) still fails on its own problem, instead of the drawing being read."""
    tracks = synthetic_tracks(n_frames=25, seed=15)
    suffix = ".bag" if storage == "ros1" else ""
    kind = "md5sum mismatch" if storage == "ros1" else "type hash (RIHS01) mismatch"
    one_bad = _bag_with_markers(
        tmp_path / f"one_bad{suffix}", storage, tracks, markers_def_prefix=EXTRA_FIELD
    )
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(one_bad), "-o", str(out)]) == 0
    lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("WARNING")]
    assert f"WARNING {one_bad}: topic /markers: {kind}" in lines[0]
    assert lines[1] == (
        f"WARNING {one_bad}: topic /agents is read, the one readable topic of those an "
        "adapter fits; set aside as unreadable: /markers"
    )
    assert read_tracks(out)[0].height == tracks.height

    all_bad = _bag_with_markers(
        tmp_path / f"all_bad{suffix}",
        storage,
        tracks,
        markers_def_prefix=EXTRA_FIELD,
        agents_def_prefix=EXTRA_FIELD,
    )
    drawn = _bag_with_markers(
        tmp_path / f"drawn{suffix}",
        storage,
        tracks,
        agents_def_prefix=EXTRA_FIELD,
        markers_topic="/stylepredict/scene",
    )
    assert main(["ingest", str(all_bad), str(drawn), str(one_bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    (line,) = [x for x in err.splitlines() if str(all_bad) in x and "Error:" in x]
    assert f"UnknownSchemaError: {all_bad}: topic /agents: {kind}" in line
    assert f"no other topic an adapter fits can be read either: /markers: {kind}" in line
    (line,) = [x for x in err.splitlines() if str(drawn) in x and "Error:" in x]
    assert f"UnknownSchemaError: {drawn}: topic /agents: {kind}" in line
    assert "/stylepredict/scene" not in line
    assert read_tracks(out)[0]["episode_id"].unique().to_list() == ["one_bad"]


@pytest.mark.parametrize(
    ("kind", "name"),
    [
        ("ros1", "run.log"),
        ("ros1", "recording"),
        ("ros1", "drive.csv"),
        ("mcap", "export.csv"),
        ("mcap", "export.txt"),
    ],
)
def test_a_log_is_known_by_its_first_bytes_whatever_its_name(
    tmp_path: Path, kind: str, name: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """A ROS 1 bag not named .bag was taken for a ROS 2 bag (rosbags' rule by name) and failed
    with "cannot open the bag: … Unrecognized storage format '.log'"; one named .csv, like an
    MCAP named .csv or .txt, was read as a table and failed as one. They are now read as the
    logs their first bytes say they are: ingest, inspect, and the commands' read_input."""
    from stylepredict.ingest import read_input, write_tracks_mcap

    tracks = synthetic_tracks(n_frames=25, seed=16)
    written = tmp_path / ("written.bag" if kind == "ros1" else "written.mcap")
    if kind == "ros1":
        _ros1_bag(written, tracks)
    else:
        write_tracks_mcap(tracks, written)
    path = written.rename(tmp_path / name)
    out = tmp_path / "tracks.parquet"
    code = main(["ingest", str(path), "-o", str(out)])
    assert code == 0, capsys.readouterr().err
    capsys.readouterr()
    read, _ = read_tracks(out)
    assert read.height == tracks.height
    assert main(["inspect", str(path), "--json"]) == 0
    (topic,) = json.loads(capsys.readouterr().out)["topics"]
    assert topic["adapter"] == "tracked_agent_array" and topic["messages"] == 25
    assert read_input(path).tracks.height == tracks.height
