"""Whether a process keeps freed memory for reuse (the CLI's malloc settings), observed.

``kept_mb(prelude, *args)`` runs ``prelude`` in a fresh Python process (with ``sys.argv[1:]``
set to ``args``, and the user's malloc settings taken out of its environment), then allocates
and touches 16 MiB, frees them and returns how many MiB stayed resident: about 16 where the
settings hold, about 0 with glibc's defaults (the block is mapped for itself and returned).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

TAIL = """
import json as _json, os as _os
import numpy as _np
_page = _os.sysconf("SC_PAGE_SIZE")
def _resident():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * _page
_a = _np.ones(16 << 17)  # 16 MiB, every page touched
_before = _resident()
del _a
print(_json.dumps({"kept_mb": (_resident() - _before + (16 << 20)) / 2**20}))
"""

glibc = pytest.mark.skipif(
    not (os.confstr("CS_GNU_LIBC_VERSION") or "").startswith("glibc")
    if hasattr(os, "confstr")
    else True,
    reason="mallopt is glibc's",
)


def kept_mb(prelude: str, *args: str, **env: str) -> float:
    clean = {k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "GLIBC_"))}
    clean.pop("STYLEPREDICT_MALLOC", None)
    out = subprocess.run(
        [sys.executable, "-c", prelude + "\n" + TAIL, *args],
        capture_output=True,
        text=True,
        check=True,
        env={**clean, **env},
    ).stdout
    return float(json.loads(out.splitlines()[-1])["kept_mb"])
