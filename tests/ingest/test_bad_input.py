"""Bad input: each failure is an IngestError subclass naming file, topic, message and field."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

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
    RepeatedIdError,
    StampClockError,
    TruncatedLogError,
    UnknownFormatError,
    UnknownSchemaError,
    ingest_file,
    ingest_files,
    inspect_report,
    write_tracks_mcap,
)
from stylepredict.ingest.writer import tracked_agent_array_schema, write_tracks_mcap_json
from stylepredict.tracks import read_tracks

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


def test_inspect_of_a_truncated_file_lists_what_is_complete_and_fails(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before, ``inspect`` printed the complete records' counts (or an empty table) and exit
    status 0, with no word of the cut."""
    from stylepredict.cli import main

    path = _small_chunks(tmp_path)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.6)])
    recovered = len(ingest_file(cut, accept_partial=True).tracks["frame"].unique())
    report = inspect_report(cut)
    assert report.truncated_at is not None and 0 < report.truncated_at < cut.stat().st_size
    (agents,) = [t for t in report.topics if t.topic == "/agents"]
    assert agents.message_count == recovered  # one message per frame
    for args in ([], ["--json"]):
        assert main(["inspect", str(cut), *args]) == 2
        out, err = capsys.readouterr()
        assert err.count("\n") == 1 and err.startswith(f"error: {cut}: file is truncated at")
        assert f"only the {recovered} complete message(s) before it are counted" in err
        if args:
            assert json.loads(out)["truncated_at"] == report.truncated_at
        else:
            assert "/agents" in out and f"| {recovered} |" in out
    whole = inspect_report(path)
    assert whole.truncated_at is None and main(["inspect", str(path)]) == 0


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


def _stamped(stamps: list[dict], ids: tuple[str, ...] = ("a", "b")) -> list[dict]:
    """``_agent_msg`` messages (logged every 0.1 s by ``_json_mcap``) with these header stamps."""
    msgs = [_agent_msg(i, list(ids)) for i in range(len(stamps))]
    for m, s in zip(msgs, stamps, strict=True):
        m["header"]["stamp"] = s
    return msgs


def _ok_stamp(i: int, jump_s: int = 0) -> dict:
    return {"sec": 1 + i // 10 + jump_s, "nanosec": (i % 10) * 10**8}


@pytest.mark.parametrize(
    ("name", "stamps", "index", "says"),
    [
        # one stamp on every message: before, "rows share an (agent, time) pair"
        ("stuck", [{"sec": 5, "nanosec": 0}] * 40, 1, "the stamps do not advance: all 40"),
        # microseconds in nanosec: before, 40 messages resampled into one frame, no word
        (
            "micros",
            [{"sec": 1 + i // 10, "nanosec": (i % 10) * 10**5} for i in range(40)],
            1,
            "every stamp's nanosec is below 1,000,000 (largest 900,000) while messages "
            "within one second differ: microseconds written in nanosec?",
        ),
        # an hour forward from message 20 on: before, passed without a word
        (
            "jump",
            [_ok_stamp(i, 3600 if i >= 20 else 0) for i in range(40)],
            20,
            "jump 3600.1 s forward from message 19 while the log time advances 0.1 s",
        ),
        # milliseconds written as seconds (0.1 s steps read as 100 s): before, no word
        (
            "coarse",
            [{"sec": 1 + 100 * i, "nanosec": 0} for i in range(40)],
            1,
            "median step between messages is 100 s; it looks like ms written as seconds",
        ),
    ],
)
def test_header_stamps_that_do_not_follow_the_log_times_name_the_stamp(
    tmp_path: Path, name: str, stamps: list[dict], index: int, says: str
) -> None:
    path = _json_mcap(tmp_path / f"{name}.mcap", _stamped(stamps))
    with pytest.raises(StampClockError, match=re.escape(says)) as info:
        ingest_file(path)
    e = info.value
    assert (e.file, e.topic, e.message_index, e.field) == (
        str(path),
        "/agents",
        index,
        "header.stamp",
    )
    assert "\n" not in str(e)
    # the other files of a batch are still read
    good = _json_mcap(tmp_path / "good.mcap", _stamped([_ok_stamp(i) for i in range(40)]))
    res = ingest_files([path, good])
    assert [p for p, _ in res.failures] == [path] and res.episodes[0].episode_id == "good"


def _cdr_log(path: Path, times: list[tuple[int, int]], ids: list[tuple[str, ...]]) -> Path:
    """A TrackedAgentArray log through mcap_ros2's writer: (log time, header stamp) [ns] and
    the agent ids of each message."""
    from .ingest_helpers import stamp, write_ros2_mcap

    msgs = [
        (t, {**_agent_msg(i, list(a)), "header": {"stamp": stamp(s), "frame_id": "map"}})
        for i, ((t, s), a) in enumerate(zip(times, ids, strict=True))
    ]
    for _t, m in msgs:
        for ag in m["agents"]:
            ag.update(vx=math.nan, vy=math.nan, heading=0.0, label="")
    typ = "stylepredict_msgs/msg/TrackedAgentArray"
    return write_ros2_mcap(path, {"/agents": (typ, tracked_agent_array_schema(), msgs)})


def test_log_times_that_cannot_be_compared_or_differ_within_the_tolerances_pass(
    tmp_path: Path,
) -> None:
    stamps = [10**9 + i * 10**8 for i in range(60)]
    ids = [("a", "b")] * 60
    cases = {
        "zero": [0] * 60,  # no log times
        "origin": [stamps[0]] * 60,  # every log time the first stamp
        # recorded in bursts: each second's 10 messages arrive together, up to 1 s late
        "bursty": [2 * 10**9 + (i // 10) * 10**9 + i * 1000 for i in range(60)],
        # a simulator at a quarter of real time: the stamps advance 4× slower
        "slow_sim": [5 * 10**9 + 4 * (s - stamps[0]) for s in stamps],
        # a simulator 30× slower and one 200× faster than real time, each stamp a step of its
        # clock: beyond the 10× the warning names, read as they are
        "slower_sim": [5 * 10**9 + 30 * (s - stamps[0]) for s in stamps],
        "faster_sim": [5 * 10**9 + (s - stamps[0]) // 200 for s in stamps],
        # 300 ppm of clock drift and 0 to 90 ms of latency (the log order kept)
        "drift": [s + s * 3 // 10_000 + (i % 4) * 3 * 10**7 for i, s in enumerate(stamps)],
    }
    for name, log_times in cases.items():
        path = _cdr_log(tmp_path / f"{name}.mcap", list(zip(log_times, stamps, strict=True)), ids)
        res = ingest_file(path)
        assert res.tracks["frame"].max() == 59, name
        said = [w for w in res.warnings if "than the log's record times" in w]
        if name in ("slower_sim", "faster_sim"):
            factor, word = ("30×", "slower") if name == "slower_sim" else ("200×", "faster")
            assert len(said) == 1 and f"advance {factor} {word}" in said[0], res.warnings
            assert "topic /agents, field header.stamp" in said[0]
        else:
            assert said == [], (name, res.warnings)


def test_several_publishers_and_a_changing_simulator_rate_pass(tmp_path: Path) -> None:
    """Valid logs a first form of the check refused as 'microseconds in nanosec' (a review's
    reproducers): three trackers on one topic, 30, 400 and 200 ms late, recorded in log-time
    order (so the stamps step back and forth); a simulator at real time that then runs at
    a real-time factor of 0.08 for 60 % of the log."""
    t0, lat = 10**9, [3 * 10**7, 4 * 10**8, 2 * 10**8]
    rows = sorted(
        ((t0 + (i // 3) * 10**8 + lat[i % 3], t0 + (i // 3) * 10**8), (f"t{i % 3}a", f"t{i % 3}b"))
        for i in range(90)
    )
    trackers = _cdr_log(tmp_path / "three.mcap", [t for t, _ in rows], [a for _, a in rows])
    assert ingest_file(trackers).tracks.height == 180
    n_slow = 36  # of 60 steps at a real-time factor of 0.08: each 0.1 s of stamps 1.25 s logged
    log_steps = [10**8] * (59 - n_slow) + [int(10**8 / 0.08)] * n_slow
    log_times = [t0 + sum(log_steps[:i]) for i in range(60)]
    stamps = [t0 + i * 10**8 for i in range(60)]
    rtf = _cdr_log(
        tmp_path / "rtf.mcap", list(zip(log_times, stamps, strict=True)), [("a", "b")] * 60
    )
    assert ingest_file(rtf).tracks["frame"].max() == 59


def test_sensors_triggered_on_whole_seconds_pass(tmp_path: Path) -> None:
    """Two PPS-triggered 1 Hz sensors on one topic, stamped 120 µs and 480 µs after each
    whole second and logged 30 ms later: every nanosec is below 10⁶ and the two differ
    within each second, but the stamps step as much as the log times do (a review's
    reproducer: refused as 'microseconds written in nanosec')."""
    t0 = 1_700_000_000 * 10**9
    times, ids = [], []
    for sec in range(30):
        for lat_us, name in ((120, "a"), (480, "b")):
            stamp = t0 + sec * 10**9 + lat_us * 1000
            times.append((stamp + 30_000_000, stamp))
            ids.append((f"{name}1", f"{name}2"))
    path = _cdr_log(tmp_path / "pps.mcap", times, ids)
    assert ingest_file(path, rate=1.0, max_gap=2.0).tracks["agent_id"].n_unique() == 4
    # the same stamps, each second's two logged 100 ms apart as the fault would be (stamps
    # 360 µs apart for 100 ms of log time): refused as before
    fault = [(t0 + 10**8 * i, s) for i, (_l, s) in enumerate(times)]
    with pytest.raises(StampClockError, match="microseconds written in nanosec"):
        ingest_file(_cdr_log(tmp_path / "fault.mcap", fault, ids))


def test_a_cdr_log_whose_stamps_jump_an_hour_names_the_message(tmp_path: Path) -> None:
    log_times = [10**9 + i * 10**8 for i in range(60)]
    stamps = [t + (3600 * 10**9 if i >= 45 else 0) for i, t in enumerate(log_times)]
    path = _cdr_log(
        tmp_path / "jump.mcap", list(zip(log_times, stamps, strict=True)), [("a", "b")] * 60
    )
    with pytest.raises(StampClockError, match=r"jump 3600\.1 s forward from message 44") as info:
        ingest_file(path)
    assert (info.value.message_index, info.value.field) == (45, "header.stamp")
    # --drop-invalid keeps every message and names the jump
    kept = ingest_file(path, on_invalid="drop")
    assert kept.tracks.height == 120
    (said,) = [w for w in kept.warnings if "jump 3600.1 s forward" in w]
    assert "message 45, field header.stamp" in said and said.endswith("kept")


def test_an_agent_id_twice_in_one_message_is_named(tmp_path: Path) -> None:
    """The same id twice in message 7, in JSON (per-message path) and CDR (batch decoder):
    before, 'off its neighbours' path' drops or '(agent, time) pair' errors."""
    ids = [("a", "b", "a") if i == 7 else ("a", "b", "c") for i in range(30)]
    times = [(10**9 + i * 10**8,) * 2 for i in range(30)]
    json_path = _json_mcap(
        tmp_path / "dup.mcap", [_agent_msg(i, list(a)) for i, a in enumerate(ids)]
    )
    cdr_path = _cdr_log(tmp_path / "dup_cdr.mcap", times, ids)  # type: ignore[arg-type]
    texts = []
    for path in (json_path, cdr_path):
        with pytest.raises(RepeatedIdError) as info:
            ingest_file(path)
        e = info.value
        assert (e.file, e.topic, e.message_index, e.field) == (
            str(path),
            "/agents",
            7,
            "agents[2].id",
        )
        assert "agent id 'a' is repeated in this message (agents[0].id holds it" in str(e)
        texts.append(e.reason)
    assert texts[0] == texts[1]
    # the same id in two messages is two samples of one agent, as before
    assert ingest_file(_cdr_log(tmp_path / "ok.mcap", times, [("a", "b")] * 30)).tracks.height == 60  # type: ignore[arg-type]


def test_a_repeated_object_id_names_the_adapters_id_field(tmp_path: Path) -> None:
    """An ObjectArray (per-message path) names ``objects[k].id``, not the agents' field."""

    def obj(k: int, oid: int, i: int) -> dict:
        return {
            "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""},
            "id": oid,
            "pose": {"position": {"x": 10.0 * k + i, "y": 0.0}},
            "twist": {"linear": {"x": 10.0, "y": 0.0}},
            "classification": 6,
        }

    msgs = [
        {
            "header": {"stamp": _ok_stamp(i), "frame_id": "map"},
            "objects": [obj(k, o, i) for k, o in enumerate([4, 5, 4] if i == 3 else [4, 5, 6])],
        }
        for i in range(20)
    ]
    path = _json_mcap(
        tmp_path / "obj.mcap", msgs, schema_name="derived_object_msgs/msg/ObjectArray"
    )
    with pytest.raises(RepeatedIdError, match=re.escape("agent id 4 is repeated")) as info:
        ingest_file(path)
    assert (info.value.message_index, info.value.field) == (3, "objects[2].id")


@pytest.mark.parametrize("name", ["tracks.csv", "tracks.parquet"])
def test_inspect_of_a_table_points_to_ingest(tmp_path: Path, name: str) -> None:
    """It said "not an MCAP file (bad magic at byte 0)" of a CSV or a Parquet file."""
    path = tmp_path / name
    path.write_text("episode_id,agent_id,t,x,y\n")
    with pytest.raises(UnknownFormatError, match=r"a table, not a log") as info:
        inspect_report(path)
    assert f"stylepredict ingest {name} -o tracks.parquet" in str(info.value)


def test_an_mcap_pose_topic_whose_schema_does_not_parse_is_a_warning_where_not_needed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A /tf channel whose schema does not parse beside a TrackedAgentArray topic (positions
    fixed by definition, no pose needed): before, the file failed on /tf ("cannot build a
    decoder"); now that is one warning line naming file and topic, and the agents are read."""
    from stylepredict.cli import main

    from .ingest_helpers import copy_mcap

    src = _mcap(tmp_path, "src.mcap", n_frames=25)

    def add_tf(writer: Any, _sids: Any, _summary: Any) -> Any:
        sid = writer.register_schema(
            "tf2_msgs/msg/TFMessage", "ros2msg", b"geometry_msgs/TransformStamped[[ transforms\n"
        )
        cid = writer.register_channel("/tf", "cdr", sid)
        return lambda m: writer.add_message(cid, m.log_time, b"\x00\x01\x00\x00", m.publish_time)

    path = copy_mcap(src, tmp_path / "tf.mcap", add_tf)
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(path), "-o", str(out)]) == 0
    (line,) = [x for x in capsys.readouterr().err.splitlines() if "/tf" in x]
    assert line.startswith(f"WARNING {path}: topic /tf: cannot build a decoder for schema")
    assert line.endswith(
        "; the topic is not read (the selected topic(s) need no pose: their "
        "positions carry no frame id)"
    )
    assert read_tracks(out)[0].height == 25 * 4


def _with_bad_objects(src: Path, dst: Path, copy_agents_to: str | None = None) -> Path:
    """``src`` (TrackedAgentArray on /stylepredict/agents) plus /objects, an ObjectArray
    channel whose schema does not parse, and optionally a copy of the agents on another
    topic."""
    from .ingest_helpers import copy_mcap

    def add(writer: Any, sids: Any, _summary: Any) -> Any:
        sid = writer.register_schema(
            "derived_object_msgs/msg/ObjectArray", "ros2msg", b"derived_object_msgs/Object[[ o\n"
        )
        bad = writer.register_channel("/objects", "cdr", sid)
        again = (
            writer.register_channel(copy_agents_to, "cdr", next(iter(sids.values())))
            if copy_agents_to
            else None
        )

        def after(m: Any) -> None:
            writer.add_message(bad, m.log_time, b"\x00\x01\x00\x00", m.publish_time)
            if again is not None:
                writer.add_message(again, m.log_time, m.data, m.publish_time)

        return after

    return copy_mcap(src, dst, add)


def test_auto_selection_sets_aside_an_mcap_topic_whose_schema_does_not_parse(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Agents and an /objects whose schema does not parse: "several topics fit an adapter"
    before; now /objects is set aside with its reason on one warning line and the agents
    are read. With two readable candidates left the choice stays the user's, and the error says
    which one was set aside."""
    from stylepredict.cli import main

    src = _mcap(tmp_path, "src.mcap", n_frames=25)
    one = _with_bad_objects(src, tmp_path / "one.mcap")
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(one), "-o", str(out)]) == 0
    (line,) = [x for x in capsys.readouterr().err.splitlines() if "/objects" in x]
    assert line.startswith(
        f"WARNING {one}: topic /stylepredict/agents is read, the one readable topic of those "
        "an adapter fits; set aside as unreadable: /objects (cannot build a decoder for schema "
        "'derived_object_msgs/msg/ObjectArray'"
    )
    assert read_tracks(out)[0]["episode_id"].unique().to_list() == ["ep_test"]

    two = _with_bad_objects(src, tmp_path / "two.mcap", copy_agents_to="/agents2")
    with pytest.raises(AmbiguousTopicError) as err:
        ingest_file(two)
    assert str(err.value) == (
        f"{two}: several topics fit an adapter: ['/agents2', '/stylepredict/agents'] (set "
        "aside as unreadable: /objects); choose one with --topic"
    )
