"""A flow task sets malloc as the CLI does, in the process that runs it (``start_task``).

The flows package travels to Dask workers by value, so only function bodies run there; the
test calls the ingest task's function, as a worker does, in a fresh process, and then frees a
16 MiB array: it stays resident for reuse. The control does the same ingest through the plain
pipeline step: glibc returns the array at once.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from reliability import faults

from stylepredict.ingest.writer import write_tracks_mcap

PROBE = """
import json, os, sys
import numpy as np
from stylepredict.commands.flows import load_flows
mode, log, root = sys.argv[1:4]
tasks = load_flows("tasks")
if mode == "task":
    tasks.ingest_task.fn(log, root)
else:
    from stylepredict import pipeline
    pipeline.ingest_step(log, root)
page = os.sysconf("SC_PAGE_SIZE")
def resident():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * page
a = np.ones(16 << 17)  # 16 MiB, every page touched
before = resident()
del a
print(json.dumps({"kept_mb": (resident() - before + (16 << 20)) / 2**20}))
"""


def _kept_mb(mode: str, log: Path, root: Path) -> float:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "GLIBC_"))}
    env.pop("STYLEPREDICT_MALLOC", None)
    out = subprocess.run(
        [sys.executable, "-c", PROBE, mode, str(log), str(root)],
        capture_output=True,
        text=True,
        check=True,
        env=env,
    ).stdout
    return float(json.loads(out.splitlines()[-1])["kept_mb"])


@pytest.mark.skipif(
    not (os.confstr("CS_GNU_LIBC_VERSION") or "").startswith("glibc")
    if hasattr(os, "confstr")
    else True,
    reason="mallopt is glibc's",
)
def test_the_ingest_task_keeps_freed_memory_in_its_process(tmp_path: Path) -> None:
    log = write_tracks_mcap(faults.road_scene(), tmp_path / "scene.mcap")
    assert _kept_mb("step", log, tmp_path / "plain") < 2  # control: the same ingest, no task
    assert _kept_mb("task", log, tmp_path / "task") > 14
