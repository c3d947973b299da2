"""An MCAP topic with several channels (publishers), each with its own schema.

Until 2026-12-25 a topic's messages were all decoded with its first channel's schema: a
second publisher whose ``TrackedAgentArray`` has ``y`` before ``x`` was read with x and y
swapped, without a word; one with float32 positions failed as "bad string length", one with
an extra field as implausible null agent ids, JSON messages as "unknown CDR encapsulation".
Each channel is now decoded with its own schema; a topic whose channels carry different
message types is refused, naming the channels and their types.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import polars as pl
import pytest

from stylepredict.cli import main
from stylepredict.ingest import UnknownSchemaError, ingest_file, inspect_log
from stylepredict.ingest.sources import open_log
from stylepredict.ingest.writer import tracked_agent_array_schema
from stylepredict.tracks import read_tracks

from . import msgdefs as md

T0 = 1_650_000_000_000_000_000
ARRAY = "stylepredict_msgs/msg/TrackedAgentArray"
OBJECTS = "derived_object_msgs/msg/ObjectArray"
SCHEMA = tracked_agent_array_schema()
N_FRAMES = 30

#: A second publisher's TrackedAgentArray, built from an edited message (x/y float32, y
#: before x, a field more); each decodes alike by field name, never by position.
EDITED = {
    "float32": SCHEMA.replace("float64 x\nfloat64 y\n", "float32 x\nfloat32 y\n"),
    "y_before_x": SCHEMA.replace("float64 x\nfloat64 y\n", "float64 y\nfloat64 x\n"),
    "extra_field": SCHEMA.replace("string label\n", "string label\nfloat64 z\n"),
}
#: Schemas that decode as SCHEMA does: the batch decoder reads every channel.
ALIKE = {
    "same_text": SCHEMA,
    "comments_and_spacing": SCHEMA.replace("float64 x\n", "float64   x   # [m]\n\n")
    + "\n# a trailing comment\n",
}


def _stamp(t: int) -> dict[str, int]:
    return {"sec": t // 10**9, "nanosec": t % 10**9}


def _t(frame: int) -> int:
    return T0 + frame * 100_000_000


def _array(frame: int, first_id: int, z: bool = False) -> dict[str, Any]:
    """Two agents, ids ``first_id`` and ``first_id + 1``: x = 10·k + frame (10 m/s), y = 3.5 + 4·k
    (values float32 holds exactly, and x ≠ y)."""
    agents = []
    for k in range(2):
        agent = {
            "id": str(first_id + k),
            "x": 10.0 * k + frame,
            "y": 3.5 + 4.0 * k,
            "vx": 10.0,
            "vy": 0.0,
            "heading": 0.0,
            "lane": -1,
            "agent_type": "car",
            "label": "",
        }
        if z:
            agent["z"] = 7.0
        agents.append(agent)
    return {
        "header": {"stamp": _stamp(_t(frame)), "frame_id": "map"},
        "episode_id": "",
        "agents": agents,
    }


def _cdr(name: str, text: str) -> Callable[[dict[str, Any]], bytes]:
    from mcap_ros2._dynamic import serialize_dynamic

    encode: Callable[[dict[str, Any]], bytes] = serialize_dynamic(name, text)[name]
    return encode


Channel = tuple[str, str, bytes, str, Callable[[int], bytes | None]]


def _write(
    path: Path,
    channels: list[Channel],
    *,
    topic: str = "/agents",
    shared_schema: bool = False,
    tell_channels: bool = True,
    more: Callable[[Any], None] | None = None,
) -> Path:
    """An MCAP (mcap's own writer) with ``channels`` on ``topic``: (schema name, schema
    encoding, schema data, message encoding, frame → payload or None), one message per
    frame and channel, the channels' messages 1 ns apart.

    ``shared_schema``: every channel uses the first channel's schema record.
    ``tell_channels``: False writes neither statistics nor message indexes (the summary
    then does not say which channels hold messages).
    """
    from mcap.writer import CompressionType, IndexType, Writer

    with open(path, "wb") as fh:
        w = Writer(
            fh,
            compression=CompressionType.NONE,
            use_statistics=tell_channels,
            index_types=IndexType.ALL if tell_channels else IndexType.CHUNK,
        )
        w.start(profile="ros2", library="test")
        cids = []
        first_sid = None
        for name, enc, data, menc, _payload in channels:
            sid = first_sid if shared_schema and first_sid else w.register_schema(name, enc, data)
            first_sid = first_sid or sid
            cids.append(w.register_channel(topic, menc, sid))
        if more is not None:
            more(w)
        for f in range(N_FRAMES):
            for k, (cid, channel) in enumerate(zip(cids, channels, strict=True)):
                data = channel[4](f)
                if data is not None:
                    w.add_message(cid, _t(f) + k, data, _t(f) + k)
        w.finish()
    return path


def _ros2(text: str, first_id: int, z: bool = False) -> Channel:
    encode = _cdr(ARRAY, text)
    return (ARRAY, "ros2msg", text.encode(), "cdr", lambda f: encode(_array(f, first_id, z)))


def _expected(*first_ids: int) -> pl.DataFrame:
    return pl.DataFrame(
        [
            {"frame": f, "agent_id": str(i + k), "x": 10.0 * k + f, "y": 3.5 + 4.0 * k}
            for i in first_ids
            for f in range(N_FRAMES)
            for k in range(2)
        ]
    ).sort("agent_id", "frame")


def _read(out: Path) -> pl.DataFrame:
    tracks = read_tracks(out)[0]
    return tracks.select("frame", "agent_id", "x", "y").sort("agent_id", "frame")


def _failure_line(err: str, kind: str) -> str:
    (line,) = [x for x in err.splitlines() if x.strip().startswith(f"{kind}:")]
    return line


@pytest.mark.parametrize("edited_first", [False, True], ids=["edited_second", "edited_first"])
@pytest.mark.parametrize("edit", sorted(EDITED))
def test_channels_with_different_fields_are_each_read_with_their_own_schema(
    tmp_path: Path, edit: str, edited_first: bool
) -> None:
    """Two publishers of TrackedAgentArray on /agents, one built from an edited message: each
    channel's messages are decoded with its own schema. Before, the second channel's bytes
    were read with the first's schema: y before x gave x and y swapped with exit status 0;
    float32 positions failed as 'bad string length'; a field more as implausible null ids."""
    channels = [_ros2(SCHEMA, 0), _ros2(EDITED[edit], 100, z=edit == "extra_field")]
    if edited_first:
        channels.reverse()
    path = _write(tmp_path / f"{edit}.mcap", channels)
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(path), "-o", str(out)]) == 0
    assert _read(out).equals(_expected(0, 100))
    (agents,) = inspect_log(path)
    assert agents.problem is None and agents.message_count == 2 * N_FRAMES


@pytest.mark.parametrize("how", ["one_schema_record", *sorted(ALIKE)])
def test_channels_with_schemas_that_decode_alike_keep_the_batch_decoder(
    tmp_path: Path, how: str
) -> None:
    """Two publishers of one message (one schema record, or two whose texts are equal or
    apart only in comments and spacing) are read as before: by the batch decoder, with no
    decoder per channel (a guard: the common case must neither change nor slow down)."""
    second = ALIKE.get(how, SCHEMA)
    path = _write(
        tmp_path / f"{how}.mcap",
        [_ros2(SCHEMA, 0), _ros2(second, 100)],
        shared_schema=how == "one_schema_record",
    )
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(path), "-o", str(out)]) == 0
    assert _read(out).equals(_expected(0, 100))
    log = open_log(path)
    try:
        dec = log.decoder("/agents")
        assert dec.fast and getattr(dec, "channels", None) is None
    finally:
        log.close()


def test_json_and_cdr_channels_of_one_topic_are_both_read(tmp_path: Path) -> None:
    """A JSON publisher beside a CDR one (the JSON Schema and ros2msg encodings of one
    type): before, the JSON bytes were read as CDR ('unknown CDR encapsulation 7b22')."""
    as_json = (
        ARRAY,
        "jsonschema",
        b"{}",
        "json",
        lambda f: json.dumps(_array(f, 100)).encode(),
    )
    for order, channels in {
        "cdr_first": [_ros2(SCHEMA, 0), as_json],
        "json_first": [as_json, _ros2(SCHEMA, 0)],
    }.items():
        path = _write(tmp_path / f"{order}.mcap", channels)
        out = tmp_path / f"{order}.parquet"
        assert main(["ingest", str(path), "-o", str(out)]) == 0, order
        assert _read(out).equals(_expected(0, 100)), order


def test_protobuf_and_json_channels_of_one_scene_topic_are_both_read(tmp_path: Path) -> None:
    """foxglove.SceneUpdate as protobuf (its FileDescriptorSet) and as JSON on one topic:
    before, the JSON payloads were parsed as protobuf."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcap_protobuf.schema import build_file_descriptor_set

    def entity(f: int, k: int) -> tuple[str, float, float]:
        return f"veh{k}", 10.0 * k + f, 3.5 + 4.0 * k

    def as_protobuf(f: int) -> bytes:
        msg = SceneUpdate()
        for k in range(2):
            eid, x, y = entity(f, k)
            e = msg.entities.add()
            e.timestamp.FromNanoseconds(_t(f))
            e.frame_id, e.id = "map", eid
            cube = e.cubes.add()
            cube.pose.position.x, cube.pose.position.y = x, y
        return bytes(msg.SerializeToString())

    def as_json(f: int) -> bytes:
        ents = []
        for k in range(2, 4):
            eid, x, y = entity(f, k)
            ents.append(
                {
                    "timestamp": {"sec": _t(f) // 10**9, "nsec": _t(f) % 10**9},
                    "frame_id": "map",
                    "id": eid,
                    "metadata": [],
                    "spheres": [{"pose": md.pose(x, y), "size": md.vec(1, 1)}],
                }
            )
        return json.dumps({"deletions": [], "entities": ents}).encode()

    fds = build_file_descriptor_set(SceneUpdate).SerializeToString()
    path = _write(
        tmp_path / "scene.mcap",
        [
            ("foxglove.SceneUpdate", "protobuf", fds, "protobuf", as_protobuf),
            ("foxglove.SceneUpdate", "jsonschema", b"{}", "json", as_json),
        ],
        topic="/scene",
    )
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(path), "-o", str(out)]) == 0
    got = _read(out)
    want = pl.DataFrame(
        [
            {"frame": f, "agent_id": entity(f, k)[0], "x": entity(f, k)[1], "y": entity(f, k)[2]}
            for f in range(N_FRAMES)
            for k in range(4)
        ]
    ).sort("agent_id", "frame")
    assert got.equals(want)


def test_a_channel_whose_protobuf_schema_is_of_another_message_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A second channel named foxglove.SceneUpdate whose FileDescriptorSet holds another
    message (PointCloud): the channel's schema gives no decoder, and the error says so,
    naming the channel. Before, its payloads were parsed with the first channel's
    SceneUpdate ('Wire format was corrupt', or garbage where the bytes happen to parse)."""
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcap_protobuf.schema import build_file_descriptor_set

    def scene(f: int) -> bytes:
        msg = SceneUpdate()
        e = msg.entities.add()
        e.timestamp.FromNanoseconds(_t(f))
        e.frame_id, e.id = "map", "veh0"
        e.cubes.add()
        return bytes(msg.SerializeToString())

    path = _write(
        tmp_path / "pb.mcap",
        [
            (
                "foxglove.SceneUpdate",
                "protobuf",
                build_file_descriptor_set(SceneUpdate).SerializeToString(),
                "protobuf",
                scene,
            ),
            (
                "foxglove.SceneUpdate",
                "protobuf",
                build_file_descriptor_set(PointCloud).SerializeToString(),
                "protobuf",
                lambda f: bytes(PointCloud(frame_id="lidar").SerializeToString()),
            ),
        ],
        topic="/scene",
    )
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(path), "-o", str(out)]) == 2
    line = _failure_line(capsys.readouterr().err, "UnknownSchemaError")
    assert line.strip().startswith(
        f"UnknownSchemaError: {path}: topic /scene: channel 2: cannot build a decoder for "
        "schema 'foxglove.SceneUpdate': KeyError: "
    )
    assert "find message foxglove.SceneUpdate" in line


def _objects(f: int) -> bytes:
    encode = _cdr(OBJECTS, md.OBJECT_ARRAY)
    return encode({"header": {"stamp": _stamp(_t(f)), "frame_id": "map"}, "objects": []})


OBJECTS_CHANNEL: Channel = (OBJECTS, "ros2msg", md.OBJECT_ARRAY.encode(), "cdr", _objects)
WHY = (
    f"its 2 channels carry different message types ({ARRAY} on channel 1; {OBJECTS} on "
    "channel 2); one topic is read with one adapter, so record them on separate topics"
)


def test_channels_of_different_types_on_one_topic_are_refused_naming_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A TrackedAgentArray and an ObjectArray publisher on one topic: one topic is read with
    one adapter, so the topic is refused, naming file, topic, channels and types; `inspect`
    lists the problem; another topic of the file is still read. Before, the ObjectArray
    bytes were decoded as TrackedAgentArray ('unpack_from requires a buffer …')."""

    def tracks_topic(w: Any) -> None:
        sid = w.register_schema(ARRAY, "ros2msg", SCHEMA.encode())
        cid = w.register_channel("/tracks", "cdr", sid)
        encode = _cdr(ARRAY, SCHEMA)
        for f in range(N_FRAMES):
            w.add_message(cid, _t(f) + 5, encode(_array(f, 0)), _t(f) + 5)

    path = _write(tmp_path / "types.mcap", [_ros2(SCHEMA, 0), OBJECTS_CHANNEL], more=tracks_topic)
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(path), "--topic", "/agents", "-o", str(out)]) == 2
    line = _failure_line(capsys.readouterr().err, "UnknownSchemaError")
    assert line.strip() == f"UnknownSchemaError: {path}: topic /agents: {WHY}"
    with pytest.raises(UnknownSchemaError, match=re.escape(WHY)):
        ingest_file(path, topic="/agents")

    by_topic = {t.topic: t for t in inspect_log(path)}
    assert by_topic["/agents"].problem == WHY and by_topic["/tracks"].problem is None
    assert main(["inspect", str(path), "--json"]) == 0
    topics = {t["topic"]: t for t in json.loads(capsys.readouterr().out)["topics"]}
    assert topics["/agents"]["problem"] == WHY

    # the one readable topic an adapter fits is read; the refused one is named
    assert main(["ingest", str(path), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"topic /agents: {WHY}; the topic is not read" in err
    assert "topic /tracks is read, the one readable topic" in err
    assert _read(out).equals(_expected(0))


@pytest.mark.parametrize("told", [True, False], ids=["told", "counted"])
@pytest.mark.parametrize("empty_first", [True, False], ids=["empty_first", "empty_second"])
def test_a_channel_of_another_type_that_holds_no_message_refuses_nothing(
    tmp_path: Path, empty_first: bool, told: bool
) -> None:
    """A channel declared on the topic with another type and never written is no reason to
    refuse the messages there are; the topic's type is that of the channels that hold
    messages. Where the file does not say which channels hold messages (no statistics, no
    message indexes), they are counted. Before, with the empty channel first, the topic was
    read as ObjectArray."""
    empty: Channel = (*OBJECTS_CHANNEL[:4], lambda f: None)
    channels = [empty, _ros2(SCHEMA, 0)] if empty_first else [_ros2(SCHEMA, 0), empty]
    path = _write(tmp_path / "empty.mcap", channels, tell_channels=told)
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(path), "-o", str(out)]) == 0
    assert _read(out).equals(_expected(0))
    (agents,) = inspect_log(path)
    assert agents.type == ARRAY and agents.problem is None


def test_channels_of_different_types_are_counted_where_the_file_does_not_tell(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Without statistics and message indexes the channels are counted: the channel of
    another type that holds messages refuses the topic as where the file tells."""
    path = _write(
        tmp_path / "untold.mcap", [_ros2(SCHEMA, 0), OBJECTS_CHANNEL], tell_channels=False
    )
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(path), "-o", str(out)]) == 2
    line = _failure_line(capsys.readouterr().err, "UnknownSchemaError")
    assert line.strip() == f"UnknownSchemaError: {path}: topic /agents: {WHY}"


@pytest.mark.parametrize("fast", [True, False], ids=["batch_decoder", "per_message"])
def test_a_channel_of_another_type_the_summary_calls_empty_is_refused_at_its_first_message(
    tmp_path: Path, fast: bool, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Statistics that leave out a channel that does hold messages (a writer's fault): the
    channel of another type is refused at its first message, named, on the batch path and
    on the per-message one (an edited TrackedAgentArray beside)."""
    from stylepredict.ingest.mcap_container import McapFile

    first = [_ros2(SCHEMA, 0)] if fast else [_ros2(SCHEMA, 0), _ros2(EDITED["float32"], 100)]
    path = _write(tmp_path / "lies.mcap", [*first, OBJECTS_CHANNEL])
    told = set(range(1, len(first) + 1))  # the ObjectArray channel left out
    monkeypatch.setattr(McapFile, "channels_with_messages", lambda self: told)
    log = open_log(path)
    try:
        assert log.decoder("/agents").fast == fast
    finally:
        log.close()
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(path), "-o", str(out)]) == 2
    line = _failure_line(capsys.readouterr().err, "UnknownSchemaError")
    cid = len(first) + 1
    assert line.strip() == (
        f"UnknownSchemaError: {path}: topic /agents: message {cid - 1}: channel {cid} carries "
        f"{OBJECTS}, the topic's type is {ARRAY} (channel 1); one topic is read with one "
        "adapter, so record them on separate topics"
    )
