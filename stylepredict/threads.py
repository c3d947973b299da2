"""How many threads the numba kernels (engine, ingest) and the MCAP prefetching pool use."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

from stylepredict.errors import ConfigError

THREADS_ENV = "STYLEPREDICT_THREADS"  # threads of the numba kernels (see ``kernel_threads``)


def kernel_threads() -> int:
    """How many threads the numba kernels use.

    ``$STYLEPREDICT_THREADS`` if set. Else: numba's default (one per core) when called from
    the main thread, and 1 — the serial kernels — from any other thread. Measured on this
    2-core machine when idle, two threads made the kernels 1.6–2× faster (urban benchmark
    8.6 → 4.3 ms); a worker thread (a flow's task runner, a thread pool) already runs beside
    others that keep the cores busy, and numba's default ``workqueue`` threading layer does
    not support parallel kernels launched from several threads at once. On a machine whose
    cores are busy with other jobs, a second kernel thread was measured 1.1–2.5× *slower*:
    set ``STYLEPREDICT_THREADS=1`` there.
    """
    import threading

    import numba

    most = int(getattr(numba.config, "NUMBA_NUM_THREADS", 1))
    raw = os.environ.get(THREADS_ENV)
    if raw:
        try:
            wanted = int(raw)
        except ValueError as exc:
            raise ConfigError(f"{THREADS_ENV} must be a whole number, got {raw!r}") from exc
        return max(1, min(wanted, most))
    if threading.current_thread() is not threading.main_thread():
        return 1
    return most


@contextmanager
def kernel_threading() -> Iterator[None]:
    """Run the enclosed numba kernels with ``kernel_threads()`` threads, then restore."""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(kernel_threads())
    try:
        yield
    finally:
        numba.set_num_threads(before)
