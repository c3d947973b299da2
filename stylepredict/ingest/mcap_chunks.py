"""Reading chunks: a chunk whole (decompressed, CRC checked) or, for a topic selection without
CRC checks, only the byte ranges or the compressed prefix that hold the selected messages;
the buffers reused from chunk to chunk and the decompressors."""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Callable, Iterator
from typing import Any

from stylepredict.ingest.errors import CorruptLogError, CrcMismatchError
from stylepredict.ingest.mcap_records import (
    _CHUNK_HEAD,
    _MSG_HEAD,
    _MSG_INDEX_HEAD,
    _OPLEN,
    _U64,
    MAGIC,
    MAX_RECORD_BYTES,
    OP_CHANNEL,
    OP_CHUNK,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_SCHEMA,
    PARTIAL_MAX_FRACTION,
    PARTIAL_MIN_BYTES,
    ZSTD_BLOCK_MAX,
    ChunkIndexRecord,
    McapBase,
    _Cursor,
    _parse_channel,
    _parse_schema,
)


class _NeedsReader(Exception):
    """A prefetching thread met a chunk that the reader must read itself, in file order."""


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


class ChunkReading(McapBase):
    """The messages of one chunk, read whole or in part (see the module docstring)."""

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
