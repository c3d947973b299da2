"""Bad input: each failure is an IngestError subclass naming file, topic, message and field."""

from __future__ import annotations

import json
import math
from pathlib import Path

import polars as pl
import pytest
from polars.testing import assert_frame_equal

from stylepredict.errors import IngestError
from stylepredict.ingest import (
    AmbiguousTopicError,
    CorruptLogError,
    CrcMismatchError,
    IdTypeChangedError,
    MissingFieldError,
    NoTopicError,
    TruncatedLogError,
    UnknownFormatError,
    UnknownSchemaError,
    ingest_file,
    ingest_files,
    write_tracks_mcap,
)
from stylepredict.ingest.writer import tracked_agent_array_schema, write_tracks_mcap_json

from .ingest_helpers import synthetic_tracks


def _mcap(tmp_path: Path, name: str = "ep.mcap", n_frames: int = 40, **kw: object) -> Path:
    return write_tracks_mcap(synthetic_tracks(n_frames=n_frames), tmp_path / name, **kw)  # type: ignore[arg-type]


def _small_chunks(tmp_path: Path, name: str = "chunks.mcap", n_frames: int = 60) -> Path:
    """TrackedAgentArray MCAP with many small zstd chunks (so a cut leaves complete chunks)."""
    from mcap_ros2.writer import Writer

    tracks = synthetic_tracks(n_frames=n_frames)
    path = tmp_path / name
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=2048)
        s = w.register_msgdef(
            "stylepredict_msgs/msg/TrackedAgentArray", tracked_agent_array_schema()
        )
        for (frame,), g in tracks.group_by(["frame"], maintain_order=True):
            t = 1_000_000_000 + int(frame) * 100_000_000  # type: ignore[call-overload]
            agents = [
                {
                    "id": r["agent_id"],
                    "x": r["x"],
                    "y": r["y"],
                    "vx": math.nan,
                    "vy": math.nan,
                    "heading": 0.0,
                    "lane": -1,
                    "agent_type": "car",
                    "label": "",
                }
                for r in g.iter_rows(named=True)
            ]
            msg = {
                "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "map"},
                "episode_id": "cut",
                "agents": agents,
            }
            w.write_message("/agents", s, msg, log_time=t, publish_time=t)
        w.finish()
    return path


def test_truncated_file_fails_loudly_and_recovers_with_accept_partial(tmp_path: Path) -> None:
    path = _small_chunks(tmp_path)
    full = ingest_file(path).tracks
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with pytest.raises(TruncatedLogError) as info:
        ingest_file(cut)
    assert info.value.recovered_messages > 0
    assert str(cut) in str(info.value) and "accept-partial" in str(info.value)
    res = ingest_file(cut, accept_partial=True)
    assert any("truncated" in w for w in res.warnings)
    # what was recovered is exactly the beginning of the full episode (every complete chunk)
    n = res.tracks["frame"].max()
    assert 0 < n < full["frame"].max()  # type: ignore[operator]
    head = full.filter(pl.col("frame") <= n)
    assert_frame_equal(res.tracks, head)


def test_crc_mismatch_in_compressed_chunk(tmp_path: Path) -> None:
    """A flipped byte inside a zstd chunk: caught by the chunk CRC (or the decompressor)."""
    path = _mcap(tmp_path)
    data = bytearray(path.read_bytes())
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    ci = summary.chunk_indexes[0]
    pos = ci.chunk_start_offset + ci.chunk_length - 40  # inside the compressed records
    data[pos] ^= 0x5A
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(CorruptLogError) as info:
        ingest_file(bad)
    assert str(bad) in str(info.value)


def test_crc_mismatch_in_uncompressed_chunk(tmp_path: Path) -> None:
    """Uncompressed chunk: only the CRC can tell a flipped float byte from real data."""
    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer

    path = tmp_path / "plain.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.NONE)
        s = w.register_msgdef(
            "stylepredict_msgs/msg/TrackedAgentArray", tracked_agent_array_schema()
        )
        for f in range(5):
            agents = [
                {
                    "id": str(a),
                    "x": 1000.0 + a,
                    "y": 2.0,
                    "vx": 0.0,
                    "vy": 0.0,
                    "heading": 0.0,
                    "lane": 1,
                    "agent_type": "car",
                    "label": "",
                }
                for a in range(3)
            ]
            t = 10**9 + f * 10**8
            msg = {
                "header": {"stamp": {"sec": 1, "nanosec": f * 10**8}, "frame_id": "map"},
                "episode_id": "e",
                "agents": agents,
            }
            w.write_message("/a", s, msg, log_time=t, publish_time=t)
        w.finish()
    data = bytearray(path.read_bytes())
    import struct

    needle = struct.pack("<d", 1001.0)
    pos = bytes(data).index(needle)
    data[pos + 6] ^= 0x01  # 1001.0 → another finite float: decodes fine without the CRC
    bad = tmp_path / "flip.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(CrcMismatchError, match="CRC mismatch"):
        ingest_file(bad)


def test_garbage_and_unknown_format(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all" * 10)
    with pytest.raises(CorruptLogError, match="bad magic"):
        ingest_file(junk)
    other = tmp_path / "x.xyz"
    other.write_bytes(b"hello")
    with pytest.raises(UnknownFormatError):
        ingest_file(other)
    with pytest.raises(UnknownFormatError):
        ingest_file(tmp_path / "missing.mcap")


def _json_mcap(
    path: Path,
    msgs: list[dict],
    schema_name: str = "stylepredict_msgs/msg/TrackedAgentArray",
    topics: tuple[str, ...] = ("/agents",),
    empty_topics: tuple[str, ...] = (),
) -> Path:
    """A JSON MCAP: every message on each of ``topics``, and ``empty_topics`` declared only."""
    from mcap.writer import Writer

    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema(name=schema_name, encoding="jsonschema", data=b"{}")
        ids = [
            w.register_channel(topic=t, message_encoding="json", schema_id=sid)
            for t in (*topics, *empty_topics)
        ][: len(topics)]
        for i, m in enumerate(msgs):
            t = 10**9 + i * 10**8
            for cid in ids:
                w.add_message(cid, log_time=t, publish_time=t, data=json.dumps(m).encode())
        w.finish()
    return path


def _agent_msg(i: int, ids: list, drop: str | None = None) -> dict:
    agents = []
    for k, a in enumerate(ids):
        ag = {
            "id": a,
            "x": float(k + i),
            "y": 0.0,
            "vx": None,
            "vy": None,
            "lane": -1,
            "agent_type": "car",
        }
        if drop and k == 1:
            del ag[drop]
        agents.append(ag)
    return {
        "header": {"stamp": {"sec": 1, "nanosec": i * 10**8}, "frame_id": "map"},
        "episode_id": "",
        "agents": agents,
    }


def test_json_round_trip(tmp_path: Path) -> None:
    tracks = synthetic_tracks()
    path = write_tracks_mcap_json(tracks, tmp_path / "j.mcap")
    got = ingest_file(path).tracks
    assert_frame_equal(
        got, tracks.sort("episode_id", "frame", "agent_id"), check_exact=False, abs_tol=1e-9
    )


def test_missing_field_names_topic_message_and_field(tmp_path: Path) -> None:
    msgs = [_agent_msg(i, ["a", "b"]) for i in range(4)] + [_agent_msg(4, ["a", "b"], drop="x")]
    path = _json_mcap(tmp_path / "m.mcap", msgs)
    with pytest.raises(MissingFieldError) as info:
        ingest_file(path)
    e = info.value
    assert (e.topic, e.message_index, e.field) == ("/agents", 4, "agents[1].x")
    assert str(path) in str(e) and "message 4" in str(e)


def test_a_stamp_beyond_64_bits_names_its_field(tmp_path: Path) -> None:
    # milliseconds in header.stamp.sec: 1.65e12 s does not fit an int64 of nanoseconds, and
    # building the stamps raised OverflowError (a traceback, the batch lost)
    msgs = [_agent_msg(i, ["a", "b"]) for i in range(4)]
    msgs[2]["header"]["stamp"] = {"sec": 1_650_000_000_000, "nanosec": 0}
    path = _json_mcap(tmp_path / "ms.mcap", msgs)
    with pytest.raises(MissingFieldError, match="milliseconds or nanoseconds") as info:
        ingest_file(path)
    e = info.value
    assert (e.topic, e.message_index, e.field) == ("/agents", 2, "header.stamp.sec")
    # a fraction in the integer seconds field was dropped by int(): 1.5 s read as 1 s
    msgs[2]["header"]["stamp"] = {"sec": 1.5, "nanosec": 0}
    path = _json_mcap(tmp_path / "frac.mcap", msgs)
    with pytest.raises(MissingFieldError, match=r"expected an integer, got 1\.5") as info:
        ingest_file(path)
    assert info.value.field == "header.stamp.sec"


def test_id_type_change(tmp_path: Path) -> None:
    msgs = [_agent_msg(i, ["a", "b"]) for i in range(3)] + [_agent_msg(3, [7, "b"])]
    path = _json_mcap(tmp_path / "ids.mcap", msgs)
    with pytest.raises(IdTypeChangedError) as info:
        ingest_file(path)
    assert info.value.message_index == 3 and info.value.field == "id"


def test_integer_ids_become_strings(tmp_path: Path) -> None:
    msgs = [_agent_msg(i, [17, 4]) for i in range(3)]
    path = _json_mcap(tmp_path / "ints.mcap", msgs)
    assert set(ingest_file(path).tracks["agent_id"]) == {"17", "4"}


def test_garbage_json_message(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "g.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema(
            name="stylepredict_msgs/msg/TrackedAgentArray", encoding="jsonschema", data=b"{}"
        )
        cid = w.register_channel(topic="/agents", message_encoding="json", schema_id=sid)
        w.add_message(
            cid, log_time=1, publish_time=1, data=json.dumps(_agent_msg(0, ["a", "b"])).encode()
        )
        w.add_message(cid, log_time=2, publish_time=2, data=b"\x00\xffnot json")
        w.finish()
    with pytest.raises(CorruptLogError) as info:
        ingest_file(path)
    assert info.value.message_index == 1 and info.value.topic == "/agents"


def test_unknown_schema_and_topic_errors(tmp_path: Path) -> None:
    path = _json_mcap(tmp_path / "u.mcap", [{"foo": 1}], schema_name="acme/msg/Thing")
    with pytest.raises(NoTopicError):
        ingest_file(path)
    with pytest.raises(UnknownSchemaError, match="no adapter"):
        ingest_file(path, topic="/agents")
    with pytest.raises(NoTopicError, match="not in the log"):
        ingest_file(path, topic="/nope")


def test_ambiguous_topics(tmp_path: Path) -> None:
    msgs = [_agent_msg(i, ["p", "q"]) for i in range(3)]
    path = _json_mcap(tmp_path / "two.mcap", msgs, topics=("/a", "/b"))
    with pytest.raises(AmbiguousTopicError, match="--topic"):
        ingest_file(path)
    assert ingest_file(path, topic="/b").episodes[0].topic == "/b"


def test_a_topic_declared_but_never_written_leaves_one_to_read(tmp_path: Path) -> None:
    msgs = [_agent_msg(i, ["p", "q"]) for i in range(3)]
    path = _json_mcap(tmp_path / "one_empty.mcap", msgs, empty_topics=("/agents_unused",))
    assert ingest_file(path).episodes[0].topic == "/agents"


def test_batch_keeps_going_and_lists_failures(tmp_path: Path) -> None:
    good1 = _mcap(tmp_path, "one.mcap")
    good2 = write_tracks_mcap(synthetic_tracks(episode_id="ep2"), tmp_path / "two.mcap")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + b"\x01" * 50)
    res = ingest_files([good1, junk, good2])
    assert [p for p, _ in res.failures] == [junk]
    assert isinstance(res.failures[0][1], IngestError)
    assert set(res.tracks["episode_id"]) == {"ep_test", "ep2"}
    assert [e.episode_id for e in res.episodes] == ["ep_test", "ep2"]


def test_duplicate_episode_ids_in_a_batch(tmp_path: Path) -> None:
    a = _mcap(tmp_path, "a.mcap")
    b = _mcap(tmp_path, "b.mcap")  # same episode id in its metadata
    res = ingest_files([a, b])
    assert len(res.failures) == 1 and "already read" in str(res.failures[0][1])


def test_single_agent_episode_is_reported(tmp_path: Path) -> None:
    tracks = synthetic_tracks(n_agents=1)
    path = write_tracks_mcap(tracks, tmp_path / "solo.mcap")
    with pytest.raises(IngestError, match="at least 2"):
        ingest_file(path)


def test_nan_position_is_an_error_or_dropped(tmp_path: Path) -> None:
    tracks = synthetic_tracks(n_agents=3).with_columns(
        pl.when((pl.col("frame") == 5) & (pl.col("agent_id") == "10"))
        .then(float("nan"))
        .otherwise(pl.col("x"))
        .alias("x")
    )
    path = write_tracks_mcap(tracks, tmp_path / "nan.mcap")
    with pytest.raises(IngestError, match="NaN"):
        ingest_file(path)
    res = ingest_file(path, on_invalid="drop")
    assert res.report.counts == {"rows with non-finite x": 1}
