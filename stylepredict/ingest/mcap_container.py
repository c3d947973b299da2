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
import threading
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

from stylepredict.ingest.errors import CorruptLogError, CrcMismatchError
from stylepredict.ingest.mcap_prefetch import Prefetching
from stylepredict.ingest.mcap_records import (
    _MSG_HEAD,
    _OPLEN,
    _U32,
    FOOTER_RECORD_SIZE,
    MAGIC,
    MAX_RECORD_BYTES,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_DATA_END,
    OP_FOOTER,
    OP_MESSAGE,
    OP_METADATA,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    ChannelRecord,
    SchemaRecord,
    _Cursor,
    _parse_channel,
    _parse_chunk_index,
    _parse_schema,
    _parse_statistics,
    _Summary,
)


class McapFile(Prefetching):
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
        self._scanned_ids: set[int] | None = None  # channels with messages, after a full scan
        self._counted: dict[int, int] | None = None  # message_counts' full scan, once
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

    def _linear(
        self, topics: set[str] | None, seen: set[int] | None = None
    ) -> Iterator[tuple[int, int, bytes]]:
        """Scan the file record by record, checking the data-section CRC when it is stored
        (``seen``: gets the channel id of every message record, wanted or not)."""

        def wanted(cid: int) -> bool:
            if seen is not None:
                seen.add(cid)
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
        """Messages per channel id: from the summary's statistics, else by a full scan (made
        once per opened file)."""
        if self._summary is not None and self._summary.channel_message_counts is not None:
            return dict(self._summary.channel_message_counts)
        if self._counted is None:
            counts: dict[int, int] = {}
            for cid, _t, _d in self.iter_messages(None):
                counts[cid] = counts.get(cid, 0) + 1
            self._counted = counts
        return dict(self._counted)

    def scan_channels(self) -> None:
        """Make sure every Schema/Channel record is known: a full scan when there is no
        summary, or when the summary holds no Channel records or lacks a channel's Schema
        record (the spec makes repeating each kind there optional, apart:
        ``mcap.writer.Writer(repeat_channels=False)``, ``repeat_schemas=False``)."""
        schemaless = any(
            ch.schema_id != 0 and ch.schema_id not in self.schemas for ch in self.channels.values()
        )
        if self._summary is None or not self.channels or schemaless:
            seen: set[int] = set()
            for _ in self._linear(set(), seen):
                pass
            self._scanned_ids = seen

    def channels_with_messages(self) -> set[int] | None:
        """Ids of the channels that hold messages, where the file tells without reading a
        chunk: the summary's statistics, else the scan of ``scan_channels``, else the chunk
        indexes where each lists its channels; None where it does not tell."""
        summary = self._summary
        if summary is not None and summary.channel_message_counts is not None:
            return {cid for cid, n in summary.channel_message_counts.items() if n}
        if self._scanned_ids is not None:
            return set(self._scanned_ids)
        if (
            self.indexed
            and summary is not None
            and all(c.channel_ids for c in summary.chunk_indexes)
        ):
            return set().union(*(ci.channel_ids for ci in summary.chunk_indexes))
        return None
