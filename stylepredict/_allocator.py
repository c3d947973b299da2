"""glibc's malloc settings for a process that ingests logs: freed memory is kept for reuse.

An ingest allocates and frees many arrays of 0.1–10 MB (payload buffers, decoded columns,
sort permutations, the frames of every stage). With glibc's defaults each one is either
mapped fresh from the kernel (above the mmap threshold, which starts at 128 KiB and rises
only as far as the largest block freed so far) or carved from a heap whose free top is
handed back to the kernel as soon as it exceeds the trim threshold; either way the next array
of that size touches new pages, and a page fault per 4 KiB page cost a quarter of the
selected ingest of the lidar benchmark (about 10 of 40 ms; docs/BENCHMARKS.md,
``benchmarks/ab_allocator.py``).

``tune_allocator`` sets, with ``mallopt``: blocks below 32 MiB from the heap
(``M_MMAP_THRESHOLD``), up to 256 MiB of free heap kept (``M_TRIM_THRESHOLD``) and 64 MiB of
headroom on each heap extension (``M_TOP_PAD``). The cost is memory that stays resident after
a peak, up to about 256 MiB more than glibc would keep (per malloc arena: a process with many
threads can keep more). The CLI calls it first thing (so every
command, and the flows it runs in its process, get it), and so does every flow task in the
process that runs it (``flows.tasks.start_task``: Dask workers); a program that uses the
library calls it itself if it wants it. It does nothing, and says why, where:

- the C library is not glibc (macOS, musl);
- ``STYLEPREDICT_MALLOC=default`` asks for glibc's defaults;
- the user already chose malloc settings (one of the variables in ``_USER_SETTINGS``, or
  ``glibc.malloc`` tunables in ``GLIBC_TUNABLES``).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping

__all__ = ["MALLOC_SETTINGS", "tune_allocator"]

#: glibc's mallopt parameters (malloc.h) and the values set.
M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
MALLOC_SETTINGS = {
    M_MMAP_THRESHOLD: 32 << 20,
    M_TRIM_THRESHOLD: 256 << 20,
    M_TOP_PAD: 64 << 20,
}
_USER_SETTINGS = (
    "MALLOC_MMAP_THRESHOLD_",
    "MALLOC_TRIM_THRESHOLD_",
    "MALLOC_TOP_PAD_",
    "MALLOC_MMAP_MAX_",
    "MALLOC_ARENA_MAX",
)


def tune_allocator(environ: Mapping[str, str] | None = None) -> str:
    """Keep freed memory for reuse (see the module docstring); once per process is enough.

    Args:
        environ: the environment to read (default ``os.environ``).

    Returns:
        What was done, in words: ``"tuned"``, or why it was left alone.
    """
    env = os.environ if environ is None else environ
    if env.get("STYLEPREDICT_MALLOC", "").strip().lower() == "default":
        return "left alone: STYLEPREDICT_MALLOC=default"
    chosen = [name for name in _USER_SETTINGS if name in env]
    if "glibc.malloc." in env.get("GLIBC_TUNABLES", ""):
        chosen.append("GLIBC_TUNABLES")
    if chosen:
        return f"left alone: {chosen[0]} is set"
    if not sys.platform.startswith("linux"):
        return f"left alone: not glibc ({sys.platform})"
    try:
        libc = os.confstr("CS_GNU_LIBC_VERSION") or ""
    except (ValueError, OSError):
        libc = ""
    if not libc.startswith("glibc"):
        return "left alone: not glibc"
    import ctypes

    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return "left alone: no mallopt in libc.so.6"
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    refused = [param for param, value in MALLOC_SETTINGS.items() if mallopt(param, value) != 1]
    return "tuned" if not refused else f"partly tuned: mallopt refused {refused}"
