"""Annotate's peak memory against ingest's on the same log (run: ``.venv/bin/pytest -m
benchmark -s -p no:cacheprovider benchmarks/bench_annotate_memory.py``).

Both commands run as their own process through the console script; peak RSS is the child's
``ru_maxrss`` from ``os.wait4``. Ingest is the reference: its memory is bounded by a window
of the log, so annotate, which ingests first, should stay within a small factor of it as the
log grows. ``BENCH_ANNOTATE_AGENTS`` / ``BENCH_ANNOTATE_FRAMES`` size the generated log.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import polars as pl
import pytest

SCRIPT = Path(sys.executable).parent / "stylepredict"
AGENTS = int(os.environ.get("BENCH_ANNOTATE_AGENTS", "40"))
FRAMES = int(os.environ.get("BENCH_ANNOTATE_FRAMES", "3000"))  # 300 s at 10 Hz


def _log(path: Path) -> Path:
    from stylepredict.ingest.writer import write_tracks_mcap
    from stylepredict.tracks import conform_tracks

    rng = np.random.default_rng(0)
    t = np.arange(FRAMES) / 10.0
    parts = []
    for a in range(AGENTS):
        v = rng.uniform(18, 32)
        parts.append(
            pl.DataFrame(
                {
                    "episode_id": "bench",
                    "frame": np.arange(FRAMES),
                    "t": t,
                    "agent_id": f"a{a}",
                    "x": v * t + 12.0 * a,
                    "y": np.full(FRAMES, 3.5 * (a % 4)),
                    "vx": np.full(FRAMES, v),
                    "vy": np.zeros(FRAMES),
                }
            )
        )
    return write_tracks_mcap(conform_tracks(pl.concat(parts)), path)


def peak_rss_mb(*args: str | Path) -> float:
    """Run the console script; its peak resident memory [MB]."""
    proc = subprocess.Popen(
        [str(SCRIPT), *map(str, args)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    _pid, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    assert proc.returncode == 0, proc.stderr.read() if proc.stderr else ""
    return usage.ru_maxrss / 1024.0  # KiB on Linux


def run() -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        log = _log(root / "bench.mcap")
        ingest = peak_rss_mb("ingest", log, "-o", root / "t.parquet")
        annotate = peak_rss_mb("annotate", log, "-o", root / "out.mcap")
        figures = {
            "log_mb": log.stat().st_size / 1e6,
            "ingest_mb": ingest,
            "annotate_mb": annotate,
            "ratio": annotate / ingest,
        }
    print(
        f"\nannotate memory: log {figures['log_mb']:.0f} MB ({AGENTS} agents x {FRAMES} "
        f"frames); peak RSS ingest {ingest:.0f} MB, annotate {annotate:.0f} MB "
        f"(x{figures['ratio']:.2f} of ingest)"
    )
    return figures


@pytest.mark.benchmark
def test_bench_annotate_memory() -> None:
    run()


if __name__ == "__main__":
    run()
