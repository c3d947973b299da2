"""The CLI's process keeps freed memory for reuse (``stylepredict._allocator``).

Observed, not assumed: in a fresh process, 16 MiB are allocated, touched and freed, and the
process's resident memory is read before and after the free. With glibc's defaults that
block is mapped for itself and returned at once; after ``stylepredict.cli.main`` has run
(the console script's function) it stays resident for the next array. Where the user chose
malloc settings, or ``STYLEPREDICT_MALLOC=default``, nothing is changed.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from stylepredict._allocator import tune_allocator

PROBE = """
import json, os, sys
import numpy as np
if sys.argv[1] == "cli":
    from stylepredict.cli import main
    main(["--version"])
page = os.sysconf("SC_PAGE_SIZE")
def resident():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * page
a = np.ones(16 << 17)  # 16 MiB, every page touched
before = resident()
del a
print(json.dumps({"kept_mb": (resident() - before + (16 << 20)) / 2**20}))
"""

glibc = pytest.mark.skipif(
    not (os.confstr("CS_GNU_LIBC_VERSION") or "").startswith("glibc")
    if hasattr(os, "confstr")
    else True,
    reason="mallopt is glibc's",
)


def _kept_mb(mode: str, **env: str) -> float:
    clean = {k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "GLIBC_"))}
    clean.pop("STYLEPREDICT_MALLOC", None)
    out = subprocess.run(
        [sys.executable, "-c", PROBE, mode],
        capture_output=True,
        text=True,
        check=True,
        env={**clean, **env},
    ).stdout
    return float(json.loads(out.splitlines()[-1])["kept_mb"])


@glibc
def test_the_cli_process_keeps_a_freed_array_resident() -> None:
    assert _kept_mb("bare") < 2  # control: glibc returns the block at once
    assert _kept_mb("cli") > 14


@glibc
def test_the_users_choice_is_left_alone() -> None:
    assert _kept_mb("cli", STYLEPREDICT_MALLOC="default") < 2
    assert _kept_mb("cli", MALLOC_ARENA_MAX="2") < 2


def test_the_reasons_it_gives() -> None:
    assert tune_allocator({"STYLEPREDICT_MALLOC": "default"}).startswith("left alone")
    assert "MALLOC_TOP_PAD_" in tune_allocator({"MALLOC_TOP_PAD_": "1"})
    assert "GLIBC_TUNABLES" in tune_allocator({"GLIBC_TUNABLES": "glibc.malloc.tcache_count=0"})
