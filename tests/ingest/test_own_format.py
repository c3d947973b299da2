"""Reading the project's own TrackedAgentArray MCAP files (what the simulator writes)."""

from __future__ import annotations

import math
from pathlib import Path

import polars as pl
import pytest
from polars.testing import assert_frame_equal

from stylepredict.ingest import ingest_file, inspect_log, write_tracks_mcap
from stylepredict.ingest.cdr import FastTrackedAgentArray
from stylepredict.tracks import read_episode_metadata, write_tracks

from .ingest_helpers import copy_mcap, synthetic_tracks


def _sorted(df: pl.DataFrame) -> pl.DataFrame:
    return df.sort("episode_id", "frame", "agent_id")


def test_round_trip_equals_written_tracks(tmp_path: Path) -> None:
    tracks = synthetic_tracks()
    path = write_tracks_mcap(tracks, tmp_path / "ep.mcap")
    res = ingest_file(path)
    assert_frame_equal(_sorted(res.tracks), _sorted(tracks), check_exact=False, abs_tol=1e-9)
    assert res.report.total == 0
    (ep,) = res.episodes
    assert ep.episode_id == "ep_test"  # from the MCAP metadata record
    assert ep.topic == "/stylepredict/agents"
    assert ep.rate_hz == 10.0
    assert ep.extra["content_hash_kind"] == "mcap-framing-sha256"
    assert ep.content_hash == framing_hash_reference(path)


def framing_hash_reference(path: Path) -> str:
    """The framing hash computed independently: chunk layout from the ``mcap`` library's own
    summary reader; sha256 over every byte except each chunk's compressed records."""
    import hashlib

    from mcap.reader import make_reader

    data = path.read_bytes()
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.chunk_indexes
    h = hashlib.sha256(b"stylepredict mcap framing v1\0")
    h.update(len(data).to_bytes(8, "little"))
    pos = 0
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        # chunk record: opcode, length, start, end, uncompressed size, crc, compression, size
        start = ci.chunk_start_offset + 1 + 8 + 8 + 8 + 8 + 4 + 4 + len(ci.compression) + 8
        h.update(data[pos:start])
        pos = start + ci.compressed_size
    h.update(data[pos:])
    return h.hexdigest()


def test_framing_hash_sees_a_changed_payload_byte(tmp_path: Path) -> None:
    """The chunk CRC stands for the payload in the hash: a changed CRC changes the hash.
    (A changed payload byte with the old CRC is a corrupt file: reading it fails on the CRC.)"""
    import struct as st

    from mcap.reader import make_reader

    tracks = synthetic_tracks()
    path = write_tracks_mcap(tracks, tmp_path / "ep.mcap")
    base = ingest_file(path).episodes[0].content_hash
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    ci = summary.chunk_indexes[0]
    data = bytearray(path.read_bytes())
    crc_at = ci.chunk_start_offset + 9 + 24
    assert st.unpack_from("<I", data, crc_at)[0] != 0  # the writer stored a CRC
    data[crc_at] ^= 0x01
    other = tmp_path / "other.mcap"
    other.write_bytes(bytes(data))
    from stylepredict.ingest.mcap_container import McapFile

    with McapFile(other) as f:
        changed = f.fingerprint()
    assert changed is not None and changed != base


def test_episode_id_falls_back_to_stem(tmp_path: Path) -> None:
    """Without the metadata record and with an empty episode_id field: the file stem."""
    from mcap_ros2.writer import Writer

    from stylepredict.ingest.writer import tracked_agent_array_schema

    path = tmp_path / "my_drive.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        s = w.register_msgdef(
            "stylepredict_msgs/msg/TrackedAgentArray", tracked_agent_array_schema()
        )
        for f in range(3):
            agents = [
                {
                    "id": str(a),
                    "x": float(a + f),
                    "y": 0.0,
                    "vx": math.nan,
                    "vy": math.nan,
                    "heading": 0.0,
                    "lane": -1,
                    "agent_type": "car",
                    "label": "",
                }
                for a in range(2)
            ]
            t = 5_000_000_000 + f * 100_000_000
            msg = {
                "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "map"},
                "episode_id": "",
                "agents": agents,
            }
            w.write_message("/agents", s, msg, log_time=t, publish_time=t)
        w.finish()
    res = ingest_file(path)
    assert set(res.tracks["episode_id"]) == {"my_drive"}
    assert res.tracks["t"].to_list() == pytest.approx([0.0, 0.0, 0.1, 0.1, 0.2, 0.2])
    assert res.tracks["vx"].null_count() == res.tracks.height  # NaN → null
    assert res.tracks["lane"].null_count() == res.tracks.height  # -1 → null


def test_fast_decoder_agrees_with_mcap_ros2(tmp_path: Path) -> None:
    """Independent reference: mcap_ros2's own decoder on the same file."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from stylepredict.ingest.observations import Observations

    tracks = synthetic_tracks(n_frames=5, n_agents=3)
    path = write_tracks_mcap(tracks, tmp_path / "ep.mcap")
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for i, (_s, _c, m, dec) in enumerate(reader.iter_decoded_messages()):
            out = Observations()
            stamp, frame, ep = FastTrackedAgentArray.decode_into(m.data, out, i)
            assert stamp == dec.header.stamp.sec * 10**9 + dec.header.stamp.nanosec
            assert frame == dec.header.frame_id
            assert ep == dec.episode_id
            assert out.agent_id == [a.id for a in dec.agents]
            assert out.x == [a.x for a in dec.agents]
            assert out.y == [a.y for a in dec.agents]
            assert out.lane == [a.lane for a in dec.agents]
            assert out.agent_type == [a.agent_type for a in dec.agents]
            for got, a in zip(out.vx, dec.agents, strict=True):
                assert (math.isnan(got) and math.isnan(a.vx)) or got == a.vx


def test_generic_path_gives_the_same_tracks(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """rosbags' typesys path (what every other type uses) == the fixed-layout fast path."""
    tracks = synthetic_tracks(seed=3)
    path = write_tracks_mcap(tracks, tmp_path / "ep.mcap")
    fast = ingest_file(path).tracks
    monkeypatch.setattr(FastTrackedAgentArray, "matches", classmethod(lambda cls, text: False))
    slow = ingest_file(path).tracks
    assert_frame_equal(fast, slow)


def test_asynchronous_stamps_are_resampled(tmp_path: Path) -> None:
    """Stamps off the grid: linear interpolation onto 10 Hz, checked against numpy.interp."""
    import numpy as np

    tracks = synthetic_tracks(n_frames=20, n_agents=2)
    # move stamps by +37 ms (a constant offset keeps the first stamp the origin)
    jitter = tracks.with_columns((pl.col("t") + 0.037 * (pl.col("frame") > 0)).alias("t"))
    path = write_tracks_mcap(jitter, tmp_path / "j.mcap")
    res = ingest_file(path)
    a = jitter.filter(pl.col("agent_id") == "10").sort("t")
    got = res.tracks.filter(pl.col("agent_id") == "10").sort("frame")
    expect = np.interp(got["t"].to_numpy(), a["t"].to_numpy(), a["x"].to_numpy())
    np.testing.assert_allclose(got["x"].to_numpy(), expect, atol=1e-9)


def test_inspect_reports_topic_and_adapter(tmp_path: Path) -> None:
    path = write_tracks_mcap(synthetic_tracks(n_frames=7), tmp_path / "ep.mcap")
    (info,) = inspect_log(path)
    assert info.topic == "/stylepredict/agents"
    assert info.type == "stylepredict_msgs/msg/TrackedAgentArray"
    assert info.message_count == 7
    assert info.adapter == "tracked_agent_array"


def test_written_parquet_keeps_episode_metadata(tmp_path: Path) -> None:
    path = write_tracks_mcap(synthetic_tracks(), tmp_path / "ep.mcap")
    res = ingest_file(path)
    out = write_tracks(res.tracks, tmp_path / "t.parquet", res.episodes)
    (meta,) = read_episode_metadata(out)
    assert meta.source_file == str(path)
    assert meta.content_hash == res.episodes[0].content_hash


@pytest.mark.parametrize(("channels", "schemas"), [(False, False), (True, False), (False, True)])
def test_a_summary_without_its_channels_or_schemas_is_read(
    tmp_path: Path, channels: bool, schemas: bool
) -> None:
    """The spec makes repeating the Schema and the Channel records in the summary optional,
    each on its own (``mcap.writer.Writer(repeat_channels=..., repeat_schemas=...)``). The
    reader took the summary's (empty) channels for the file's: no topic, "no topic fits an
    adapter (types: )"; with the channels but not their schemas, "(types: <no schema>)" (a
    review's reproducer)."""
    from mcap.reader import make_reader

    src = write_tracks_mcap(synthetic_tracks(n_frames=20), tmp_path / "src.mcap")
    dst = copy_mcap(
        src, tmp_path / "norepeat.mcap", repeat_channels=channels, repeat_schemas=schemas
    )
    with open(dst, "rb") as fh:  # the file is what the test says: a summary without them
        written = make_reader(fh).get_summary()
    assert written is not None and written.chunk_indexes
    assert bool(written.channels) == channels and bool(written.schemas) == schemas
    assert [t.topic for t in inspect_log(dst)] == [t.topic for t in inspect_log(src)]
    assert ingest_file(dst).tracks.equals(ingest_file(src).tracks)
