"""A small, strict MCAP container reader: CRCs always checked, topic selection by chunk index,
truncated files recovered by a linear scan.

Why not ``mcap.reader``: its seeking reader falls back to an unvalidated linear scan when a file
has no summary, parses every record of a chunk in Python (large image records included) even
when one topic is wanted, and raises assorted exceptions on damaged files (``struct.error``,
``ValueError``, ``zstandard.ZstdError``). This reader parses the records itself (the format is
small: https://mcap.dev/spec), so that

* every chunk it opens has its ``uncompressed_crc`` checked, the summary its ``summary_crc`` and,
  in a linear scan, the data section its ``data_section_crc`` (when the writer stored them);
* with a summary, chunks whose message index lists none of the selected channels are never read
  from disk, and inside an opened chunk only the selected message records are sliced out
  (a record header costs one ``struct`` call, the big payloads none);
* any damage becomes a ``CorruptLogError``/``CrcMismatchError``; a file that ends early (no
  closing magic) is scanned linearly, every complete record is kept, and ``truncated_at`` says
  where the cut is (the caller decides whether that is fatal).

The ``mcap`` package stays the writer and the independent reference in the tests.
"""

from __future__ import annotations

import os
import struct
import threading
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from stylepredict.ingest.errors import CorruptLogError, CrcMismatchError

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_DATA_END = 0x0F
FOOTER_RECORD_SIZE = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, crc
MAX_RECORD_BYTES = 4 << 30  # [bytes] refuse records claiming more (a flipped length byte)
PARTIAL_MIN_BYTES = 256 << 10  # [bytes] smaller chunks are always read whole (CRC checked)
PARTIAL_MAX_FRACTION = 0.5  # read in part only if the selected records end in this prefix
PARTIAL_STEP = 64 << 10  # [bytes] default first read of a compressed chunk prefix
ZSTD_BLOCK_MAX = 128 << 10  # [bytes] zstd's largest block (ZSTD_BLOCKSIZE_MAX)
PREFETCH_GROUP = 16  # chunks per task of the prefetching threads (at most)

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_OPLEN = struct.Struct("<BQ")
_MSG_HEAD = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time
_CHUNK_HEAD = struct.Struct("<BQQQQII")  # opcode, length, times, size, CRC, name length
_MSG_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, length, channel_id, byte length of entries


@dataclass(frozen=True)
class SchemaRecord:
    """An MCAP Schema record."""

    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class ChannelRecord:
    """An MCAP Channel record."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass(frozen=True)
class ChunkIndexRecord:
    """The parts of an MCAP ChunkIndex record this reader uses.

    ``message_index_offsets`` maps a channel id to the file offset of that channel's
    MessageIndex record for the chunk (the records follow the chunk, ``message_index_length``
    bytes in all).
    """

    chunk_start_offset: int
    chunk_length: int
    channel_ids: frozenset[int]
    compression: str
    uncompressed_size: int
    message_index_offsets: dict[int, int] = field(default_factory=dict, compare=False)
    message_index_length: int = 0
    compressed_size: int = 0


@dataclass
class _Summary:
    chunk_indexes: list[ChunkIndexRecord] = field(default_factory=list)
    metadata_offsets: list[tuple[int, int]] = field(default_factory=list)
    channel_message_counts: dict[int, int] | None = None


class _Cursor:
    """Bounds-checked little-endian reads over one record body."""

    __slots__ = ("buf", "end", "pos")

    def __init__(self, buf: bytes | memoryview, pos: int = 0, end: int | None = None) -> None:
        self.buf = buf
        self.pos = pos
        self.end = len(buf) if end is None else end

    def _need(self, n: int) -> None:
        if n < 0 or self.pos + n > self.end:
            raise ValueError(f"field runs past the end of its record ({n} bytes wanted)")

    def u16(self) -> int:
        self._need(2)
        (v,) = _U16.unpack_from(self.buf, self.pos)
        self.pos += 2
        return int(v)

    def u32(self) -> int:
        self._need(4)
        (v,) = _U32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return int(v)

    def u64(self) -> int:
        self._need(8)
        (v,) = _U64.unpack_from(self.buf, self.pos)
        self.pos += 8
        return int(v)

    def raw(self, n: int) -> bytes:
        self._need(n)
        out = bytes(self.buf[self.pos : self.pos + n])
        self.pos += n
        return out

    def view(self, n: int) -> memoryview:
        """The next ``n`` bytes, not copied."""
        self._need(n)
        out = memoryview(self.buf)[self.pos : self.pos + n]
        self.pos += n
        return out

    def string(self) -> str:
        return self.raw(self.u32()).decode("utf-8")

    def str_map(self) -> dict[str, str]:
        n = self.u32()
        self._need(n)
        stop = self.pos + n
        out: dict[str, str] = {}
        while self.pos < stop:
            key = self.string()
            out[key] = self.string()
        if self.pos != stop:
            raise ValueError("map overruns its declared length")
        return out


class _NeedsReader(Exception):
    """A prefetching thread met a chunk that the reader must read itself, in file order."""


# what a prefetching task hands over per chunk: its selected messages, the error it raised
# (any exception: raised when the reader reaches that chunk), or None when the reader must
# read it itself
_Prefetched = list[tuple[int, int, bytes]] | Exception | None


class _Buffers:
    """Two growable byte buffers reused from chunk to chunk by one reader loop (one iterator,
    or one prefetching task): reading a 2 MB chunk into fresh memory costs ~7× as much as into
    memory already touched (page faults; measured on the benchmark's lidar log). What is
    handed out from them is a view, valid until the next read; messages leave as copies."""

    __slots__ = ("_zstd", "fd", "inp", "out")

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.inp = bytearray()
        self.out = bytearray()
        self._zstd: Any = None

    def zstd(self) -> Any:
        """A zstd decompression context of this loop's own (contexts are not thread-safe)."""
        if self._zstd is None:
            import zstandard

            self._zstd = zstandard.ZstdDecompressor()
        return self._zstd

    @staticmethod
    def _grown(buf: bytearray, n: int) -> bytearray:
        # a new buffer, not resized in place: views of the old one may still be alive
        return buf if len(buf) >= n else bytearray(max(n, 2 * len(buf)))

    def read(self, offset: int, n: int) -> memoryview:
        """``n`` bytes of the file at ``offset`` (fewer at its end)."""
        self.inp = self._grown(self.inp, n)
        view = memoryview(self.inp)[:n]
        got = 0
        while got < n:  # one call returns at most ~2 GiB (Linux)
            k = os.preadv(self.fd, [view[got:]], offset + got)
            if k == 0:
                break
            got += k
        return view[:got]

    def output(self, n: int) -> memoryview:
        self.out = self._grown(self.out, n)
        return memoryview(self.out)[:n]


def _parse_schema(c: _Cursor) -> SchemaRecord:
    sid = c.u16()
    name = c.string()
    encoding = c.string()
    data = c.raw(c.u32())
    return SchemaRecord(sid, name, encoding, data)


def _parse_channel(c: _Cursor) -> ChannelRecord:
    cid = c.u16()
    schema_id = c.u16()
    topic = c.string()
    encoding = c.string()
    return ChannelRecord(cid, schema_id, topic, encoding, c.str_map())


_CHUNK_INDEX_HEAD = struct.Struct("<QQQQI")  # start/end time, chunk offset, length, map size
_CHANNEL_OFFSET = struct.Struct("<HQ")


def _parse_chunk_index(c: _Cursor) -> ChunkIndexRecord:
    c._need(_CHUNK_INDEX_HEAD.size)
    _t0, _t1, start, length, n = _CHUNK_INDEX_HEAD.unpack_from(c.buf, c.pos)
    c.pos += _CHUNK_INDEX_HEAD.size
    c._need(n)
    if n % _CHANNEL_OFFSET.size:
        raise ValueError("chunk index offsets map is not a whole number of entries")
    offsets = dict(_CHANNEL_OFFSET.iter_unpack(memoryview(c.buf)[c.pos : c.pos + n]))
    c.pos += n
    index_length = c.u64()
    compression = c.string()
    compressed = c.u64()
    uncompressed = c.u64()
    return ChunkIndexRecord(
        start,
        length,
        frozenset(offsets),
        compression,
        uncompressed,
        offsets,
        index_length,
        compressed,
    )


def _parse_statistics(c: _Cursor) -> dict[int, int]:
    c.u64()  # message_count
    c.u16()  # schema_count
    c.u32()  # channel_count
    c.u32()  # attachment_count
    c.u32()  # metadata_count
    c.u32()  # chunk_count
    c.u64()  # message_start_time
    c.u64()  # message_end_time
    n = c.u32()
    c._need(n)
    stop = c.pos + n
    counts: dict[int, int] = {}
    while c.pos < stop:
        cid = c.u16()
        counts[cid] = c.u64()
    return counts


def _decompress(
    compression: str, data: bytes | memoryview, size: int, bufs: _Buffers | None = None
) -> bytes | memoryview:
    """A chunk's records: ``size`` bytes, into ``bufs``' output buffer where given (zstd)."""
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        if bufs is None or zstandard.frame_content_size(data) != size:
            # (a frame that does not state its size, or states another: zstandard's own
            # checks and messages)
            return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        out = bufs.output(size)
        reader = bufs.zstd().stream_reader(data, read_across_frames=False)
        n = 0
        while n < size:
            k = reader.readinto(out[n:])
            if not k:
                break
            n += k
        return out[:n]  # (what follows the frame is ignored, as by zstandard's decompress)
    if compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    raise ValueError(f"unsupported chunk compression {compression!r}")


class McapFile:
    """One MCAP file opened for reading (see the module docstring).

    Attributes:
        path: the file.
        size: its length in bytes.
        indexed: True when a valid summary with chunk indexes was found (chunks can be skipped).
        schemas, channels: the records by id (complete after ``scan_all`` or with a summary).
        metadata: Metadata records by name.
        truncated_at: byte offset of the incomplete record after a scan of a truncated file.
        warnings: what the reader noticed but did not treat as fatal.

    Raises (from the constructor and the iterators):
        CorruptLogError: not an MCAP file, or damaged records.
        CrcMismatchError: a CRC stored in the file does not match.
    """

    def __init__(self, path: str | Path, verify_crcs: bool = True) -> None:
        self.path = Path(path)
        self.verify_crcs = verify_crcs
        self.chunks_read = 0  # chunks decompressed whole, their CRC checked
        self.chunks_read_in_part = 0  # chunks of which only a prefix/ranges were read
        self.bytes_read = 0  # [bytes] chunk bytes taken from the file
        # (the counters count what was read: with prefetching threads, an iterator stopped
        # early may have read a few chunks more than it handed out)
        self._count_lock = threading.Lock()  # the counters above, from prefetching threads
        self._pools: set[Any] = set()  # thread pools of iterators still running
        self._fh: BinaryIO = open(self.path, "rb")  # noqa: SIM115 - closed in close()
        self.size = self.path.stat().st_size
        self.schemas: dict[int, SchemaRecord] = {}
        self.channels: dict[int, ChannelRecord] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.truncated_at: int | None = None
        self.warnings: list[str] = []
        head = self._fh.read(len(MAGIC))
        if head != MAGIC:
            raise CorruptLogError("not an MCAP file (bad magic at byte 0)", file=str(self.path))
        self._summary = self._read_summary()
        self.indexed = self._summary is not None and bool(self._summary.chunk_indexes)
        if self._summary is not None:
            for off, length in self._summary.metadata_offsets:
                self._read_metadata_at(off, length)

    # -- plumbing ---------------------------------------------------------------------------

    def close(self) -> None:
        """Close the file (after stopping the prefetching threads of unfinished iterators)."""
        for pool in list(self._pools):
            pool.shutdown(wait=True, cancel_futures=True)
        self._fh.close()

    def __enter__(self) -> McapFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _corrupt(self, what: str, offset: int) -> CorruptLogError:
        return CorruptLogError(f"{what} (record at byte {offset})", file=str(self.path))

    def _read_at(self, offset: int, n: int) -> bytes:
        if offset < 0 or n < 0 or offset + n > self.size:
            raise self._corrupt("record runs past the end of the file", max(offset, 0))
        fd = self._fh.fileno()
        data = os.pread(fd, n, offset)  # positioned: no seek
        while len(data) < n:  # one call returns at most ~2 GiB (Linux)
            more = os.pread(fd, n - len(data), offset + len(data))
            if not more:
                raise self._corrupt("record runs past the end of the file", offset)
            data += more
        return data

    @property
    def complete(self) -> bool:
        """True when the file ends with the closing magic (it was not cut short)."""
        if self.size < 2 * len(MAGIC) + FOOTER_RECORD_SIZE:
            return False
        return self._read_at(self.size - len(MAGIC), len(MAGIC)) == MAGIC

    def _read_summary(self) -> _Summary | None:
        if not self.complete:
            return None
        foot_off = self.size - len(MAGIC) - FOOTER_RECORD_SIZE
        foot = self._read_at(foot_off, FOOTER_RECORD_SIZE)
        op, length = _OPLEN.unpack_from(foot, 0)
        if op != OP_FOOTER or length != 20:
            raise self._corrupt("no footer record before the closing magic", foot_off)
        summary_start, _offset_start, summary_crc = struct.unpack_from("<QQI", foot, 9)
        if summary_start == 0:
            return None
        if not (len(MAGIC) <= summary_start <= foot_off):
            raise self._corrupt(f"footer points to a summary at byte {summary_start}", foot_off)
        body = self._read_at(summary_start, foot_off - summary_start)
        if summary_crc != 0:
            actual = zlib.crc32(foot[: 1 + 8 + 16], zlib.crc32(body))
            if actual != summary_crc:
                raise CrcMismatchError(
                    f"summary CRC mismatch (stored {summary_crc:#010x}, computed {actual:#010x})",
                    file=str(self.path),
                )
        summary = _Summary()
        pos = 0
        try:
            while pos < len(body):
                op, length = _OPLEN.unpack_from(body, pos)
                start = pos + 9
                end = start + length
                if end > len(body):
                    raise ValueError("summary record overruns the summary section")
                c = _Cursor(body, start, end)
                if op == OP_SCHEMA:
                    s = _parse_schema(c)
                    self.schemas[s.id] = s
                elif op == OP_CHANNEL:
                    ch = _parse_channel(c)
                    self.channels[ch.id] = ch
                elif op == OP_CHUNK_INDEX:
                    summary.chunk_indexes.append(_parse_chunk_index(c))
                elif op == OP_METADATA_INDEX:
                    off, mlen = c.u64(), c.u64()
                    summary.metadata_offsets.append((off, mlen))
                elif op == OP_STATISTICS:
                    summary.channel_message_counts = _parse_statistics(c)
                pos = end
        except (ValueError, struct.error, UnicodeDecodeError) as exc:
            raise self._corrupt(f"damaged summary: {exc}", summary_start + pos) from exc
        summary.chunk_indexes.sort(key=lambda ci: ci.chunk_start_offset)
        return summary

    def _read_metadata_at(self, offset: int, length: int) -> None:
        try:
            rec = self._read_at(offset, length)
            op, body_len = _OPLEN.unpack_from(rec, 0)
            if op != OP_METADATA:
                raise ValueError(f"metadata index points to opcode {op:#04x}")
            c = _Cursor(rec, 9, min(len(rec), 9 + body_len))
            name = c.string()
            self.metadata[name] = c.str_map()
        except (ValueError, struct.error, UnicodeDecodeError) as exc:
            raise self._corrupt(f"damaged metadata record: {exc}", offset) from exc

    # -- chunks -----------------------------------------------------------------------------

    def _chunk_records(
        self,
        body: bytes | memoryview,
        offset: int,
        wanted: Callable[[int], bool],
        bufs: _Buffers | None = None,
        worker: bool = False,
    ) -> Iterator[tuple[int, int, bytes]]:
        """Check a chunk's CRC and yield (channel_id, log_time, data) of the wanted messages
        (``worker``: see ``_iter_records``)."""
        try:
            c = _Cursor(body)
            c.u64()  # message_start_time
            c.u64()  # message_end_time
            size = c.u64()
            crc = c.u32()
            compression = c.string()
            n = c.u64()
            compressed = c.view(n)
            if size > MAX_RECORD_BYTES:
                raise ValueError(f"chunk claims {size} uncompressed bytes")
            records = _decompress(compression, compressed, size, bufs)
        except CorruptLogError:
            raise
        except Exception as exc:  # zstd/lz4 raise their own classes; all mean damage here
            raise self._corrupt(f"damaged chunk: {type(exc).__name__}: {exc}", offset) from exc
        if len(records) != size:
            raise self._corrupt(
                f"chunk decompresses to {len(records)} bytes, header says {size}", offset
            )
        if crc != 0:
            actual = zlib.crc32(records)
            if actual != crc:
                raise CrcMismatchError(
                    f"chunk CRC mismatch at byte {offset} (stored {crc:#010x}, "
                    f"computed {actual:#010x})",
                    file=str(self.path),
                )
        yield from self._iter_records(records, offset, wanted, worker)

    def _iter_records(
        self,
        records: bytes | memoryview,
        chunk_offset: int,
        wanted: Callable[[int], bool],
        worker: bool = False,
    ) -> Iterator[tuple[int, int, bytes]]:
        """The wanted messages of a chunk's records; Schema and Channel records are noted.

        ``worker``: run ahead of the reader by a prefetching thread, which must not note
        records out of file order nor judge a channel unknown that an earlier chunk defines:
        a Schema or Channel record, or a message on a channel not known yet, raises
        ``_NeedsReader`` and the reader reads that chunk itself, in order.
        """
        pos = 0
        end_all = len(records)
        try:
            while pos < end_all:
                op, length = _OPLEN.unpack_from(records, pos)
                start = pos + 9
                end = start + length
                if end > end_all:
                    raise ValueError(f"record of {length} bytes overruns the chunk")
                if op == OP_MESSAGE:
                    if length < _MSG_HEAD.size:
                        raise ValueError("message record shorter than its header")
                    cid, _seq, log_time, _pub = _MSG_HEAD.unpack_from(records, start)
                    if wanted(cid):
                        if cid not in self.channels:
                            if worker:
                                raise _NeedsReader
                            raise ValueError(f"message on unknown channel {cid}")
                        yield cid, log_time, bytes(records[start + _MSG_HEAD.size : end])
                elif worker and op in (OP_SCHEMA, OP_CHANNEL):
                    raise _NeedsReader
                elif op == OP_SCHEMA:
                    s = _parse_schema(_Cursor(records, start, end))
                    self.schemas.setdefault(s.id, s)
                elif op == OP_CHANNEL:
                    ch = _parse_channel(_Cursor(records, start, end))
                    self.channels.setdefault(ch.id, ch)
                pos = end
        except (ValueError, struct.error, UnicodeDecodeError) as exc:
            raise self._corrupt(
                f"damaged record inside chunk (offset {pos} of the chunk): {exc}", chunk_offset
            ) from exc

    # -- public iteration -------------------------------------------------------------------

    def channel_ids(self, topics: set[str] | None) -> set[int] | None:
        """Ids of the channels with the given topics (None = all)."""
        if topics is None:
            return None
        return {cid for cid, ch in self.channels.items() if ch.topic in topics}

    def iter_messages(self, topics: set[str] | None = None) -> Iterator[tuple[int, int, bytes]]:
        """Yield ``(channel_id, log_time_ns, data)`` of the selected topics, in file order.

        With a summary, only chunks that hold a selected channel are read. Without one (or when
        the file is truncated) the whole file is scanned; after a truncated scan,
        ``truncated_at`` is set and iteration ends at the last complete record.
        """
        if self.indexed and self._summary is not None:
            ids = self.channel_ids(topics)
            chunks = [
                ci
                for ci in self._summary.chunk_indexes
                if ids is None or not ci.channel_ids or ci.channel_ids & ids
            ]
            yield from self._iter_chunks(chunks, ids)
            return
        yield from self._linear(topics)

    def _whole_chunk(
        self, ci: ChunkIndexRecord, ids: set[int] | None, bufs: _Buffers, worker: bool = False
    ) -> list[tuple[int, int, bytes]]:
        """The selected messages of a chunk read whole (decompressed, its CRC checked)."""
        offset = self._chunk_offset(ci)
        head = self._read_at(offset, 9)
        op, length = _OPLEN.unpack_from(head, 0)
        if op != OP_CHUNK or length > self.size - offset - 9 or length > MAX_RECORD_BYTES:
            raise self._corrupt(f"chunk index points to opcode {op:#04x}", offset)
        body = bufs.read(offset + 9, length)
        if len(body) != length:
            raise self._corrupt("record runs past the end of the file", offset)
        wanted = (lambda cid: True) if ids is None else ids.__contains__
        out = list(self._chunk_records(body, offset, wanted, bufs, worker))
        with self._count_lock:
            self.chunks_read += 1
            self.bytes_read += 9 + length
        return out

    def _chunk_messages(
        self, ci: ChunkIndexRecord, ids: set[int] | None, bufs: _Buffers, worker: bool = False
    ) -> list[tuple[int, int, bytes]]:
        """The selected messages of one chunk: read only as far as they go when CRCs are not
        verified and that pays (``_selected_offsets``), else whole."""
        if ids is not None and not self.verify_crcs:
            plan = self._selected_offsets(ci, ids)
            if plan is not None:
                records = self._chunk_prefix(ci, plan[1], bufs)
                return list(self._prefix_records(ci, records, plan[0], ids))
        return self._whole_chunk(ci, ids, bufs, worker)

    def _chunk_offset(self, ci: ChunkIndexRecord) -> int:
        offset = ci.chunk_start_offset
        if not (len(MAGIC) <= offset < self.size):
            raise self._corrupt("chunk index points outside the file", offset)
        return offset

    # -- reading part of a chunk -----------------------------------------------------------

    def _selected_offsets(
        self, ci: ChunkIndexRecord, ids: set[int]
    ) -> tuple[list[int], int] | None:
        """Offsets (in the uncompressed chunk) of the selected messages, when reading only
        those pays: the chunk is big and its selected records end early. Returns the sorted
        offsets and where the last selected record ends at the latest; None → read it whole.

        The offsets come from the chunk's MessageIndex records (located by the chunk index).
        Anything that does not look right returns None, and the whole chunk is read and
        CRC-checked instead.
        """
        if ci.uncompressed_size < PARTIAL_MIN_BYTES or not ci.message_index_offsets:
            return None
        if ci.compression not in ("", "zstd", "lz4"):
            return None
        index_start = ci.chunk_start_offset + ci.chunk_length
        if ci.message_index_length <= 0 or index_start + ci.message_index_length > self.size:
            return None
        region = self._read_at(index_start, ci.message_index_length)
        offsets: list[int] = []
        others: list[int] = []
        try:
            for cid, at in ci.message_index_offsets.items():
                rel = at - index_start
                if not (0 <= rel <= len(region) - _MSG_INDEX_HEAD.size):
                    return None  # (unpack_from would count a negative offset from the end)
                op, length, cid_stored, n = _MSG_INDEX_HEAD.unpack_from(region, rel)
                if (
                    op != OP_MESSAGE_INDEX
                    or cid_stored != cid
                    or n % 16
                    or rel + _MSG_INDEX_HEAD.size + n > min(len(region), rel + 9 + length)
                ):
                    return None
                # (log_time, offset) pairs of uint64
                pairs = struct.unpack_from(f"<{n // 8}Q", region, rel + _MSG_INDEX_HEAD.size)
                (offsets if cid in ids else others).extend(pairs[1::2])
        except struct.error:  # a record that runs past the region
            return None
        if not offsets:
            return None
        offsets.sort()
        # the last selected record ends where the next indexed record starts (or the chunk)
        after = [o for o in others if o > offsets[-1]]
        needed = min(after) if after else ci.uncompressed_size
        if needed > PARTIAL_MAX_FRACTION * ci.uncompressed_size:
            return None
        return offsets, needed

    def _iter_chunks(
        self, chunks: list[ChunkIndexRecord], ids: set[int] | None
    ) -> Iterator[tuple[int, int, bytes]]:
        """The selected messages of ``chunks``, chunk by chunk in file order
        (``_chunk_messages``).

        Reading, decompressing and checking the CRC of a chunk is the bulk of the work. With
        more than one kernel thread (``stylepredict.engine.graph.kernel_threads``), a selection of
        topics and at least 8 big chunks to decompress or check whole, a small thread pool
        does that for the next chunks while this thread hands out the current one's messages.
        Order, errors and results are those of the serial loop: a worker's error is raised
        when the reader reaches its chunk, and a chunk that defines channels or schemas is
        left to the reader (``_NeedsReader``).
        """
        bufs = _Buffers(self._fh.fileno())
        workers = 1
        # worth a thread: big chunks to decompress or to check whole (an uncompressed prefix
        # is mostly Python, which threads would only slow down)
        heavy = sum(
            1
            for ci in chunks
            if ci.uncompressed_size >= PARTIAL_MIN_BYTES and (self.verify_crcs or ci.compression)
        )
        if ids is not None and heavy >= 8:
            from stylepredict.engine.graph import kernel_threads

            workers = min(kernel_threads(), 4)
        if workers <= 1:
            for ci in chunks:
                yield from self._chunk_messages(ci, ids, bufs)
            return
        from collections import deque
        from concurrent.futures import Future, ThreadPoolExecutor

        # groups of consecutive chunks per task: little Python per chunk in the workers,
        # which would compete for the GIL with this thread; about 64 MB of chunks at most
        mean = sum(ci.uncompressed_size for ci in chunks) / len(chunks)
        size = max(1, min(PREFETCH_GROUP, len(chunks) // (2 * workers), int(64e6 // mean)))
        groups = iter([chunks[i : i + size] for i in range(0, len(chunks), size)])
        ahead: deque[Future[list[_Prefetched]]] = deque()
        with ThreadPoolExecutor(workers, thread_name_prefix="mcap-prefetch") as pool:
            self._pools.add(pool)  # close() stops it before closing the file

            def submit() -> None:
                group = next(groups, None)
                if group is not None:
                    ahead.append(pool.submit(self._prefetch, group, ids))

            try:
                for _ in range(2 * workers):
                    submit()
                done: deque[_Prefetched] = deque()
                for ci in chunks:
                    if not done:
                        fut = ahead.popleft()
                        if fut.cancelled():  # close() stopped the pool
                            raise ValueError(f"{self.path}: the file was closed while being read")
                        done.extend(fut.result())
                        submit()
                    got = done.popleft()
                    if isinstance(got, Exception):
                        raise got
                    if got is None:  # the reader's own: in order, with its buffers
                        got = self._chunk_messages(ci, ids, bufs)
                    yield from got
            finally:
                for fut in ahead:
                    fut.cancel()
                self._pools.discard(pool)

    def _prefetch(self, group: list[ChunkIndexRecord], ids: set[int] | None) -> list[_Prefetched]:
        """``_chunk_messages`` of each chunk of a group, run by a prefetching thread with its
        own buffers (the messages leave as copies): up to the first chunk that fails, its error
        in its place; None for a chunk left to the reader."""
        import traceback

        bufs = _Buffers(self._fh.fileno())
        out: list[_Prefetched] = []
        for ci in group:
            try:
                out.append(self._chunk_messages(ci, ids, bufs, worker=True))
            except _NeedsReader:
                out.append(None)
            except Exception as exc:  # any: handed to the reader, raised in file order
                traceback.clear_frames(exc.__traceback__)
                out.append(exc)
                break
        del bufs  # the error's traceback keeps this frame: not its buffers
        return out

    def _chunk_prefix(
        self, ci: ChunkIndexRecord, needed: int, bufs: _Buffers
    ) -> bytes | memoryview:
        """The first ``needed`` bytes of a chunk's records, read and decompressed from a
        prefix of its data (thread-safe given a ``bufs`` of the calling loop's own: positioned
        reads and its decompressor; an uncompressed prefix is a view into ``bufs``, valid until
        its next read).

        One read takes the chunk header and the first bytes of its records: for an
        uncompressed chunk exactly the records up to ``needed``; for zstd and lz4 a compressed
        prefix, decompressed only as far as ``needed`` (if that prefix proves too short, a
        prefix twice as long is read). The chunk's CRC covers all of its bytes, so it cannot
        be checked here; the records read are bounds-checked, and ``chunks_read_in_part``
        counts such chunks.
        """
        offset = self._chunk_offset(ci)
        comp = ci.compression.encode()
        head_len = _CHUNK_HEAD.size + len(comp) + 8
        n_comp = ci.compressed_size
        if ci.compression == "":
            k = needed
        elif ci.compression == "zstd":
            k = max(needed + 1024, ZSTD_BLOCK_MAX + 1024)
        else:
            k = needed + 1024
        with self._count_lock:
            self.chunks_read_in_part += 1
        try:
            while True:
                k = min(k, n_comp)
                data = bufs.read(offset, head_len + k)
                if len(data) != head_len + k:
                    raise self._corrupt("record runs past the end of the file", offset)
                with self._count_lock:
                    self.bytes_read += head_len + k
                # opcode, length, start/end time, size, CRC (not checkable without every byte)
                op, length, _t0, _t1, size, _crc, n_name = _CHUNK_HEAD.unpack_from(data, 0)
                (n_stored,) = _U64.unpack_from(data, head_len - 8)
                if (
                    op != OP_CHUNK
                    or data[_CHUNK_HEAD.size : head_len - 8] != comp
                    or n_name != len(comp)
                    or size != ci.uncompressed_size
                    or n_stored != n_comp
                    or head_len + n_comp > 9 + length
                    or offset + 9 + length > self.size
                ):
                    raise CorruptLogError(
                        f"damaged chunk: header disagrees with its chunk index (record at byte "
                        f"{offset})",
                        file=str(self.path),
                    )
                records = self._inflate_prefix(ci.compression, data[head_len:], needed, bufs)
                if records is not None:
                    return records
                if k >= n_comp:
                    raise ValueError("compressed chunk ends before its indexed records")
                k *= 2
        except CorruptLogError:
            raise
        except Exception as exc:  # zstd/lz4 raise their own classes; all mean damage here
            raise self._corrupt(
                f"damaged chunk (read in part): {type(exc).__name__}: {exc}", offset
            ) from exc

    def _prefix_records(
        self, ci: ChunkIndexRecord, records: bytes | memoryview, offsets: list[int], ids: set[int]
    ) -> Iterator[tuple[int, int, bytes]]:
        """Yield the selected messages at ``offsets`` of a chunk's records prefix."""
        try:
            for rel in offsets:
                op, length = _OPLEN.unpack_from(records, rel)
                end = rel + 9 + length
                if op != OP_MESSAGE or length < _MSG_HEAD.size or end > len(records):
                    raise ValueError(f"message index points to opcode {op:#04x} at {rel}")
                cid, _seq, log_time, _pub = _MSG_HEAD.unpack_from(records, rel + 9)
                if cid not in ids or cid not in self.channels:
                    raise ValueError(f"message index lists channel {cid} at offset {rel}")
                yield cid, log_time, bytes(records[rel + 9 + _MSG_HEAD.size : end])
        except (ValueError, struct.error) as exc:
            raise self._corrupt(
                f"damaged chunk (read in part): {type(exc).__name__}: {exc}",
                ci.chunk_start_offset,
            ) from exc

    def _inflate_prefix(
        self, compression: str, data: memoryview, needed: int, bufs: _Buffers
    ) -> bytes | memoryview | None:
        """The first ``needed`` bytes of a chunk's records from a prefix of its data, or None
        when the prefix is too short to hold them."""
        if compression == "":
            return data if len(data) >= needed else None
        if compression == "zstd":
            reader = bufs.zstd().stream_reader(data, read_across_frames=False)
            out = bytearray()
            while len(out) < needed:
                got = reader.read(needed - len(out))
                if not got:
                    return None
                out += got
            return bytes(out)
        import lz4.frame

        got = lz4.frame.LZ4FrameDecompressor().decompress(bytes(data), max_length=needed)
        return bytes(got) if len(got) >= needed else None

    def _linear(self, topics: set[str] | None) -> Iterator[tuple[int, int, bytes]]:
        """Scan the file record by record, checking the data-section CRC when it is stored."""

        def wanted(cid: int) -> bool:
            if topics is None:
                return True
            ch = self.channels.get(cid)
            return ch is not None and ch.topic in topics

        fh = self._fh
        pos = len(MAGIC)
        crc = zlib.crc32(MAGIC)
        while True:
            fh.seek(pos)
            head = fh.read(9)
            if len(head) < 9:
                self._mark_truncated(pos)
                return
            op, length = _OPLEN.unpack_from(head, 0)
            if length > self.size - pos - 9 or length > MAX_RECORD_BYTES:
                if self.complete:
                    raise self._corrupt(f"record length {length} runs past the end", pos)
                self._mark_truncated(pos)
                return
            body = fh.read(length)
            if op == OP_DATA_END:
                stored = _U32.unpack_from(body, 0)[0] if length >= 4 else 0
                if stored != 0 and stored != crc:
                    raise CrcMismatchError(
                        f"data section CRC mismatch (stored {stored:#010x}, computed {crc:#010x})",
                        file=str(self.path),
                    )
            else:
                crc = zlib.crc32(body, zlib.crc32(head, crc))
            try:
                c = _Cursor(body)
                if op == OP_SCHEMA:
                    s = _parse_schema(c)
                    self.schemas.setdefault(s.id, s)
                elif op == OP_CHANNEL:
                    ch = _parse_channel(c)
                    self.channels.setdefault(ch.id, ch)
                elif op == OP_METADATA:
                    name = c.string()
                    self.metadata[name] = c.str_map()
                elif op == OP_MESSAGE:
                    if length < _MSG_HEAD.size:
                        raise ValueError("message record shorter than its header")
                    cid, _seq, log_time, _pub = _MSG_HEAD.unpack_from(body, 0)
                    if wanted(cid):
                        yield cid, log_time, body[_MSG_HEAD.size :]
            except (ValueError, struct.error, UnicodeDecodeError) as exc:
                raise self._corrupt(f"damaged record (opcode {op:#04x}): {exc}", pos) from exc
            if op == OP_CHUNK:
                yield from self._chunk_records(body, pos, wanted)
            elif op == OP_FOOTER:
                return
            pos += 9 + length

    def fingerprint(self) -> str | None:
        """A content hash that does not read the chunk payloads: sha256 over every byte of
        the file except the compressed records of each chunk, which are stood for by the
        chunk's header (sizes and the CRC32 of its uncompressed records, hashed with it).

        A change anywhere outside the chunk payloads changes it; a change inside a payload
        changes it through the CRC (unless made to keep the CRC32, i.e. on purpose).

        Returns:
            The hex digest, or None when the file has no chunk index or a chunk has no CRC
            (then only a full-file hash identifies the content).
        """
        if not (self.indexed and self._summary is not None):
            return None
        import hashlib

        h = hashlib.sha256(b"stylepredict mcap framing v1\0")
        h.update(self.size.to_bytes(8, "little"))
        pos = 0

        def take(start: int, stop: int) -> None:
            while start < stop:
                k = min(1 << 20, stop - start)
                h.update(self._read_at(start, k))
                start += k

        for ci in self._summary.chunk_indexes:
            comp = ci.compression.encode()
            data_start = ci.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + len(comp) + 8
            if data_start < pos or data_start + ci.compressed_size > self.size:
                return None  # overlapping or odd chunk indexes: no shortcut
            crc_at = ci.chunk_start_offset + 9 + 24  # inside [pos, data_start)
            if data_start - pos <= 1 << 20 and pos <= crc_at:  # one read: hash it, take the CRC
                region = self._read_at(pos, data_start - pos)
                h.update(region)
                (crc,) = _U32.unpack_from(region, crc_at - pos)
            else:
                take(pos, data_start)
                crc = _U32.unpack_from(self._read_at(crc_at, 4), 0)[0]
            if crc == 0:
                return None
            pos = data_start + ci.compressed_size
        take(pos, self.size)
        return h.hexdigest()

    def _mark_truncated(self, pos: int) -> None:
        self.truncated_at = pos
        self.warnings.append(
            f"{self.path}: file is truncated at byte {pos} of {self.size}; "
            "recovered the complete records before it"
        )

    def message_counts(self) -> dict[int, int]:
        """Messages per channel id: from the summary's statistics, else by a full scan."""
        if self._summary is not None and self._summary.channel_message_counts is not None:
            return dict(self._summary.channel_message_counts)
        counts: dict[int, int] = {}
        for cid, _t, _d in self.iter_messages(None):
            counts[cid] = counts.get(cid, 0) + 1
        return counts

    def scan_channels(self) -> None:
        """Make sure every Schema/Channel record is known (a full scan when there is no summary)."""
        if self._summary is None:
            for _ in self._linear(set()):
                pass
