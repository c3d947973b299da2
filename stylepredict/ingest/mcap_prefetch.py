"""The chunk loop of an indexed file: chunks in file order, the next ones read, decompressed and
checked ahead by a small thread pool (order, counters and errors as in the serial loop)."""

from __future__ import annotations

from collections.abc import Iterator

from stylepredict.ingest.mcap_chunks import ChunkReading, _Buffers, _NeedsReader
from stylepredict.ingest.mcap_records import PARTIAL_MIN_BYTES, PREFETCH_GROUP, ChunkIndexRecord

# what a prefetching task hands over per chunk: its selected messages, the error it raised
# (any exception: raised when the reader reaches that chunk), or None when the reader must
# read it itself
_Prefetched = list[tuple[int, int, bytes]] | Exception | None


class Prefetching(ChunkReading):
    """Iteration over the selected chunks with prefetching threads."""

    def _iter_chunks(
        self, chunks: list[ChunkIndexRecord], ids: set[int] | None
    ) -> Iterator[tuple[int, int, bytes]]:
        """The selected messages of ``chunks``, chunk by chunk in file order
        (``_chunk_messages``).

        Reading, decompressing and checking the CRC of a chunk is the bulk of the work. With
        more than one kernel thread (``stylepredict.threads.kernel_threads``), a selection of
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
            from stylepredict.threads import kernel_threads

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
