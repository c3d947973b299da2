"""Topic selection in MCAP files where small object messages share chunks with big blobs.

mcap's writers (Python and C++) add a message to the open chunk and close the chunk once it
reaches the chunk size, so a big point cloud ends the chunk that holds the object arrays
written before it. The reader then takes only the chunk's prefix up to the last selected
record, located by the chunk's MessageIndex records. References: mcap's own reader (the
payloads), read with ``verify_crc=False``, and with the default ``verify_crc=True`` (every
chunk whole, CRC checked).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from polars.testing import assert_frame_equal

from stylepredict.ingest import ingest_file
from stylepredict.ingest.errors import CorruptLogError, CrcMismatchError
from stylepredict.ingest.mcap_container import McapFile
from stylepredict.ingest.mcap_records import PARTIAL_MIN_BYTES, ZSTD_BLOCK_MAX

TYPE = "stylepredict_msgs/msg/TrackedAgentArray"
BLOB_DEF = "uint32 height\nuint32 width\nuint8[] data\n"
BLOB_BYTES = 2 * PARTIAL_MIN_BYTES  # [bytes] bigger than the chunk size below


def write_mixed(path: Path, compression: str, n: int = 12) -> Path:
    """Objects (4 agents) and a blob per frame, object first, chunk size below the blob."""
    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer

    from stylepredict.ingest.writer import tracked_agent_array_schema

    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}
    rng = np.random.default_rng(0)
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=PARTIAL_MIN_BYTES, compression=comp[compression])
        s_obj = w.register_msgdef(TYPE, tracked_agent_array_schema())
        s_blob = w.register_msgdef("bench_msgs/msg/Blob", BLOB_DEF)
        for f in range(n):
            t = 10**18 + f * 10**8
            agents = [
                {
                    "id": f"v{k}",
                    "x": 10.0 * k + f,
                    "y": 3.5 * k,
                    "vx": 10.0,
                    "vy": 0.0,
                    "heading": 0.0,
                    "lane": k,
                    "agent_type": "car",
                    "label": "",
                }
                for k in range(4)
            ]
            msg = {
                "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "map"},
                "episode_id": "mixed",
                "agents": agents,
            }
            w.write_message("/objects", s_obj, msg, log_time=t, publish_time=t)
            blob = rng.integers(0, 255, BLOB_BYTES, dtype=np.uint8).tobytes()
            w.write_message(
                "/lidar", s_blob, {"height": 1, "width": BLOB_BYTES, "data": blob}, t + 1, t + 1
            )
        w.finish()
    return path


def mcap_payloads(path: Path, topic: str) -> list[bytes]:
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        return [m.data for _s, _c, m in make_reader(fh).iter_messages(topics=[topic])]


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_selected_payloads_equal_mcap_readers(tmp_path: Path, compression: str) -> None:
    path = write_mixed(tmp_path / "m.mcap", compression)
    with McapFile(path, verify_crcs=False) as f:
        got = [d for _c, _t, d in f.iter_messages({"/objects"})]
        assert f.chunks_read_in_part == 12 and f.chunks_read == 0
        # at most one zstd block (the unit zstd decodes) and headers per chunk, of 12 × 512 kB
        assert f.bytes_read <= 12 * (ZSTD_BLOCK_MAX + 4096)
    assert got == mcap_payloads(path, "/objects")
    with McapFile(path, verify_crcs=True) as f:
        assert [d for _c, _t, d in f.iter_messages({"/objects"})] == got
        assert f.chunks_read == 12 and f.chunks_read_in_part == 0
    with McapFile(path) as f:  # the big topic itself: whole chunks, CRC checked
        blobs = [d for _c, _t, d in f.iter_messages({"/lidar"})]
        assert f.chunks_read_in_part == 0
    assert blobs == mcap_payloads(path, "/lidar")


def test_ingest_reads_part_of_each_chunk_and_says_so(tmp_path: Path) -> None:
    path = write_mixed(tmp_path / "m.mcap", "zstd")
    fast = ingest_file(path, topic="/objects", verify_crc=False)
    full = ingest_file(path, topic="/objects")  # the default checks every CRC
    assert_frame_equal(fast.tracks, full.tracks)
    assert fast.tracks.height == 12 * 4
    assert fast.episodes[0].extra["chunks_read_in_part"] == 12
    assert full.episodes[0].extra["chunks_read_in_part"] == 0
    assert full.episodes[0].extra["chunks_read"] == 12


def _chunk_layout(path: Path) -> list[tuple[int, int, int]]:
    """(data start, compressed size, uncompressed CRC offset) per chunk, from mcap's summary."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    out = []
    for ci in summary.chunk_indexes:
        start = ci.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + len(ci.compression) + 8
        out.append((start, ci.compressed_size, ci.chunk_start_offset + 9 + 24))
    return out


def test_damage_in_the_unread_part_needs_verify_crc(tmp_path: Path) -> None:
    """A flipped byte in a blob: not read with verify_crc=False (tracks fine); the default
    (verify_crc=True) catches it."""
    path = write_mixed(tmp_path / "m.mcap", "")
    start, size, _crc = _chunk_layout(path)[0]
    data = bytearray(path.read_bytes())
    data[start + size - 1000] ^= 0x10
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    assert ingest_file(bad, topic="/objects", verify_crc=False).tracks.height == 48
    with pytest.raises(CrcMismatchError, match="chunk CRC mismatch"):
        ingest_file(bad, topic="/objects")


def test_damaged_prefix_of_a_zstd_chunk_is_an_ingest_error(tmp_path: Path) -> None:
    path = write_mixed(tmp_path / "m.mcap", "zstd")
    start, _size, _crc = _chunk_layout(path)[3]
    data = bytearray(path.read_bytes())
    data[start + 1 : start + 40] = b"\xff" * 39  # the zstd frame header and first block
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(CorruptLogError, match="read in part"):
        ingest_file(bad, topic="/objects", verify_crc=False)


def test_damaged_message_index_falls_back_to_the_whole_chunk(tmp_path: Path) -> None:
    """A MessageIndex record that does not parse: that chunk is read whole (CRC checked)."""
    from mcap.reader import make_reader

    path = write_mixed(tmp_path / "m.mcap", "zstd")
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    ci = summary.chunk_indexes[2]
    at = min(ci.message_index_offsets.values())
    data = bytearray(path.read_bytes())
    assert data[at] == 0x07
    data[at] = 0x55
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with McapFile(bad, verify_crcs=False) as f:
        got = [d for _c, _t, d in f.iter_messages({"/objects"})]
        assert (f.chunks_read, f.chunks_read_in_part) == (1, 11)
    assert got == mcap_payloads(path, "/objects")


def test_framing_hash_is_read_without_the_payloads(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The content hash of an indexed MCAP reads a small part of the file."""
    path = write_mixed(tmp_path / "m.mcap", "")
    read: list[int] = []
    real_read_at = McapFile._read_at

    def counting(self: McapFile, offset: int, n: int) -> bytes:
        read.append(n)
        return real_read_at(self, offset, n)

    with McapFile(path) as f:
        monkeypatch.setattr(McapFile, "_read_at", counting)
        digest = f.fingerprint()
    assert digest is not None
    assert 0 < sum(read) < 0.05 * path.stat().st_size


@pytest.mark.timeout(120)
@pytest.mark.parametrize("compression", ["zstd", ""])
def test_mutated_mixed_logs_give_tracks_or_an_ingest_error(
    tmp_path: Path, compression: str
) -> None:
    """Byte flips and cuts anywhere in a log read in part: valid tracks or an IngestError."""
    from stylepredict.errors import IngestError

    path = write_mixed(tmp_path / "m.mcap", compression, n=4)
    data = path.read_bytes()
    rng = np.random.default_rng(7)
    layout = _chunk_layout(path)
    # flips in the read prefixes (where partial reads look), anywhere else, and cuts
    spots = [int(start + rng.integers(0, 2000)) for start, _s, _c in layout for _ in range(4)]
    spots += [int(x) for x in rng.integers(8, len(data), 16)]
    outcomes = {"ok": 0, "error": 0}
    for k, at in enumerate(spots):
        bad = bytearray(data)
        bad[at] ^= 1 << int(rng.integers(0, 8))
        case = tmp_path / f"case{k}.mcap"
        case.write_bytes(bytes(bad) if k % 5 else bytes(bad[: at + 1]))
        try:
            res = ingest_file(case, topic="/objects", verify_crc=False)
            assert res.tracks.height > 0
            outcomes["ok"] += 1
        except IngestError:
            outcomes["error"] += 1
    assert outcomes["error"] > 0 and sum(outcomes.values()) == len(spots)


@pytest.mark.parametrize("verify", [False, True])
@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_prefetching_threads_change_nothing(
    tmp_path: Path, compression: str, verify: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Chunks (or their prefixes) read by a thread pool (two threads) or by the reader alone
    (one): the same messages in the same order, the same counters, and the same error for a
    damaged chunk in the middle (found by a prefetching thread): a damaged header, and with
    CRCs verified a flipped byte in the chunk's data."""
    path = write_mixed(tmp_path / "m.mcap", compression, n=12)
    start, _size, crc_at = _chunk_layout(path)[5]
    damaged = []
    for k, at in enumerate([crc_at - 8] + ([start + 1000] if verify else [])):
        data = bytearray(path.read_bytes())
        data[at] ^= 0x10  # the chunk's uncompressed size; a byte of its data
        damaged.append(tmp_path / f"bad{k}.mcap")
        damaged[-1].write_bytes(bytes(data))
    seen = []
    for threads in ("1", "2"):
        monkeypatch.setenv("STYLEPREDICT_THREADS", threads)
        with McapFile(path, verify_crcs=verify) as f:
            got = list(f.iter_messages({"/objects"}))
            counters = (f.chunks_read, f.chunks_read_in_part, f.bytes_read)
        errors = []
        for bad in damaged:
            before = []
            with McapFile(bad, verify_crcs=verify) as f, pytest.raises(CorruptLogError) as err:
                for m in f.iter_messages({"/objects"}):
                    before.append(m)
            errors.append((type(err.value).__name__, str(err.value), len(before)))
        seen.append((got, counters, errors))
    assert seen[0] == seen[1]
    got, counters, errors = seen[0]
    assert [d for _c, _t, d in got] == mcap_payloads(path, "/objects")
    assert counters[:2] == ((0, 12) if verify is False else (12, 0))
    assert all(n_before == 5 for _kind, _text, n_before in errors)  # chunks 0-4 came out
    if verify:
        assert errors[1][0] in ("CrcMismatchError", "CorruptLogError")


def _rewrite_summary(src: Path, dst: Path, opcode: int, which: int, at: int, value: int) -> None:
    """Copy ``src`` with a u64 at byte ``at`` of the ``which``-th summary record of ``opcode``
    set to ``value``, and the summary CRC recomputed (damage that the CRC cannot see)."""
    import struct
    import zlib

    from stylepredict.ingest.mcap_records import FOOTER_RECORD_SIZE, MAGIC

    data = bytearray(src.read_bytes())
    foot = len(data) - len(MAGIC) - FOOTER_RECORD_SIZE
    (start,) = struct.unpack_from("<Q", data, foot + 9)
    pos, k = start, 0
    while pos < foot:
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == opcode:
            if k == which:
                struct.pack_into("<Q", data, pos + 9 + at, value)
            k += 1
        pos += 9 + length
    crc = zlib.crc32(bytes(data[foot : foot + 25]), zlib.crc32(bytes(data[start:foot])))
    struct.pack_into("<I", data, foot + 25, crc)
    dst.write_bytes(bytes(data))


@pytest.mark.parametrize("threads", ["1", "2"])
def test_absurd_offsets_in_a_summary_that_passes_its_crc(
    tmp_path: Path, threads: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A MessageIndex offset of 2**64 - 1 in a ChunkIndex: that chunk is read whole instead;
    a MetadataIndex offset of 2**64 - 1: a CorruptLogError (never OverflowError)."""
    from mcap.writer import Writer

    monkeypatch.setenv("STYLEPREDICT_THREADS", threads)
    path = write_mixed(tmp_path / "m.mcap", "zstd", n=12)
    bad = tmp_path / "bad_index.mcap"
    # ChunkIndex (0x08): times, chunk start, chunk length (32 bytes), map length (4), then
    # the first (channel u16, offset u64) entry
    _rewrite_summary(path, bad, 0x08, 5, 32 + 4 + 2, 2**64 - 1)
    with McapFile(bad, verify_crcs=False) as f:
        got = [d for _c, _t, d in f.iter_messages({"/objects"})]
        assert (f.chunks_read, f.chunks_read_in_part) == (1, 11)
    assert got == mcap_payloads(path, "/objects")

    meta = tmp_path / "meta.mcap"
    with open(meta, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("s", "raw", b"")
        cid = w.register_channel("/a", "raw", sid)
        w.add_message(cid, log_time=1, data=b"x", publish_time=1)
        w.add_metadata("stylepredict", {"k": "v"})
        w.finish()
    bad_meta = tmp_path / "bad_meta.mcap"
    _rewrite_summary(meta, bad_meta, 0x0D, 0, 0, 2**64 - 1)  # MetadataIndex: offset first
    with pytest.raises(CorruptLogError, match="runs past the end"):
        McapFile(bad_meta)


def test_any_error_of_a_prefetching_thread_comes_in_file_order(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An unexpected exception in a worker (here a RuntimeError on chunk 5) is raised when the
    reader reaches chunk 5, after the messages of chunks 0-4, as in the serial loop."""
    path = write_mixed(tmp_path / "m.mcap", "zstd", n=12)
    real = McapFile._chunk_messages

    def failing(self: McapFile, ci: Any, *args: Any, **kw: Any) -> Any:
        assert self._summary is not None
        if ci.chunk_start_offset == self._summary.chunk_indexes[5].chunk_start_offset:
            raise RuntimeError("disk on fire")
        return real(self, ci, *args, **kw)

    monkeypatch.setattr(McapFile, "_chunk_messages", failing)
    for threads in ("1", "2"):
        monkeypatch.setenv("STYLEPREDICT_THREADS", threads)
        before = []
        with McapFile(path) as f, pytest.raises(RuntimeError, match="disk on fire"):
            for m in f.iter_messages({"/objects"}):
                before.append(m)
        assert len(before) == 5, threads
