"""MCAP records: opcodes and limits, the record types this reader keeps, a bounds-checked
cursor, the parsers of Schema/Channel/ChunkIndex/Statistics records, and the base class with
the state of an open file and its positioned reads."""

from __future__ import annotations

import os
import struct
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from stylepredict.ingest.errors import CorruptLogError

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


class McapBase:
    """The state of an open MCAP file and what every layer reads with: positioned reads with
    bounds checks, and the closing-magic test.

    ``McapFile`` (``mcap_container``) sets these attributes in its constructor; the chunk
    readers (``mcap_chunks``) and the prefetching loop (``mcap_prefetch``) build on them.
    """

    path: Path
    size: int
    verify_crcs: bool
    chunks_read: int
    chunks_read_in_part: int
    bytes_read: int
    schemas: dict[int, SchemaRecord]
    channels: dict[int, ChannelRecord]
    metadata: dict[str, dict[str, str]]
    truncated_at: int | None
    warnings: list[str]
    _fh: BinaryIO
    _count_lock: threading.Lock
    _pools: set[Any]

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
