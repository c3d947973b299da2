"""A flow task sets malloc as the CLI does, in the process that runs it (``start_task``).

The flows package travels to Dask workers by value, so only function bodies run there; the
test calls the ingest task's function, as a worker does, in a fresh process, and then frees a
16 MiB array (``malloc_probe``): it stays resident for reuse. The control does the same ingest
through the plain pipeline step: glibc returns the array at once.
"""

from __future__ import annotations

from pathlib import Path

from malloc_probe import glibc, kept_mb
from reliability import faults

from stylepredict.ingest.writer import write_tracks_mcap

INGEST = """
import sys
from stylepredict.commands.flows import load_flows
mode, log, root = sys.argv[1:4]
tasks = load_flows("tasks")
if mode == "task":
    tasks.ingest_task.fn(log, root)
else:
    from stylepredict import pipeline
    pipeline.ingest_step(log, root)
"""


@glibc
def test_the_ingest_task_keeps_freed_memory_in_its_process(tmp_path: Path) -> None:
    log = str(write_tracks_mcap(faults.road_scene(), tmp_path / "scene.mcap"))
    assert kept_mb(INGEST, "step", log, str(tmp_path / "plain")) < 2  # control: no task
    assert kept_mb(INGEST, "task", log, str(tmp_path / "task")) > 14
