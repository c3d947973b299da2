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

import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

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

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_OPLEN = struct.Struct("<BQ")
_MSG_HEAD = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time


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
    """The parts of an MCAP ChunkIndex record this reader uses."""

    chunk_start_offset: int
    chunk_length: int
    channel_ids: frozenset[int]
    compression: str
    uncompressed_size: int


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


def _parse_chunk_index(c: _Cursor) -> ChunkIndexRecord:
    c.u64()  # message_start_time
    c.u64()  # message_end_time
    start = c.u64()
    length = c.u64()
    n = c.u32()
    c._need(n)
    stop = c.pos + n
    ids = set()
    while c.pos < stop:
        ids.add(c.u16())
        c.u64()
    c.u64()  # message_index_length
    compression = c.string()
    c.u64()  # compressed_size
    uncompressed = c.u64()
    return ChunkIndexRecord(start, length, frozenset(ids), compression, uncompressed)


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


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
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

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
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
        """Close the file."""
        self._fh.close()

    def __enter__(self) -> McapFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _corrupt(self, what: str, offset: int) -> CorruptLogError:
        return CorruptLogError(f"{what} (record at byte {offset})", file=str(self.path))

    def _read_at(self, offset: int, n: int) -> bytes:
        self._fh.seek(offset)
        data = self._fh.read(n)
        if len(data) != n:
            raise self._corrupt("record runs past the end of the file", offset)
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
        self, body: bytes, offset: int, wanted: Callable[[int], bool]
    ) -> Iterator[tuple[int, int, bytes]]:
        """Check a chunk's CRC and yield (channel_id, log_time, data) of the wanted messages."""
        try:
            c = _Cursor(body)
            c.u64()  # message_start_time
            c.u64()  # message_end_time
            size = c.u64()
            crc = c.u32()
            compression = c.string()
            n = c.u64()
            compressed = c.raw(n)
            if size > MAX_RECORD_BYTES:
                raise ValueError(f"chunk claims {size} uncompressed bytes")
            records = _decompress(compression, compressed, size)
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
        yield from self._iter_records(records, offset, wanted)

    def _iter_records(
        self, records: bytes, chunk_offset: int, wanted: Callable[[int], bool]
    ) -> Iterator[tuple[int, int, bytes]]:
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
                            raise ValueError(f"message on unknown channel {cid}")
                        yield cid, log_time, records[start + _MSG_HEAD.size : end]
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
            for ci in self._summary.chunk_indexes:
                if ids is not None and ci.channel_ids and not (ci.channel_ids & ids):
                    continue
                offset = ci.chunk_start_offset
                if not (len(MAGIC) <= offset < self.size):
                    raise self._corrupt("chunk index points outside the file", offset)
                head = self._read_at(offset, 9)
                op, length = _OPLEN.unpack_from(head, 0)
                if op != OP_CHUNK or length > self.size - offset - 9:
                    raise self._corrupt(f"chunk index points to opcode {op:#04x}", offset)
                body = self._read_at(offset + 9, length)
                yield from self._chunk_records(
                    body, offset, (lambda cid: True) if ids is None else ids.__contains__
                )
            return
        yield from self._linear(topics)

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
