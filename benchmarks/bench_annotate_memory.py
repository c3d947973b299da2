"""Annotate's peak memory against ingest's on the same log (run: ``.venv/bin/pytest -m
benchmark -s -p no:cacheprovider benchmarks/bench_annotate_memory.py``, or this file as a
script).

Both commands run as their own process through the console script; peak RSS is the child's
``ru_maxrss`` from ``os.wait4``. Ingest is the reference measured in the same run: annotate
ingests the log first, and streams the rest (the engine a block of frames at a time, the
original messages copied as they are read), so its peak should stay near ingest's whatever
the log's length.

The log is generated deterministically: a lidar-style recording with ``/objects``
(``TrackedAgentArray``, ``BENCH_ANNOTATE_AGENTS`` vehicles on a 4-lane road, some changing
lanes) and a ``sensor_msgs/PointCloud2`` of ``BENCH_ANNOTATE_CLOUD_KB`` KiB per frame on
``/lidar/points``, ``BENCH_ANNOTATE_FRAMES`` frames at 10 Hz, 1 MiB zstd chunks.
The default is a small log; the recorded figure (docs/BENCHMARKS.md) is a 1.86 GB one:
``BENCH_ANNOTATE_FRAMES=6000 BENCH_ANNOTATE_AGENTS=60 BENCH_ANNOTATE_CLOUD_KB=300``.
``BENCH_ANNOTATE_DIR`` sets where the log is written (default: a temporary folder), which is
deleted afterwards.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bench_ingest import POINTCLOUD2_DEF  # the same sensor_msgs/PointCloud2 definition

SCRIPT = Path(sys.executable).parent / "stylepredict"
AGENTS = int(os.environ.get("BENCH_ANNOTATE_AGENTS", "40"))
FRAMES = int(os.environ.get("BENCH_ANNOTATE_FRAMES", "3000"))  # 300 s at 10 Hz
CLOUD_KB = int(os.environ.get("BENCH_ANNOTATE_CLOUD_KB", "16"))  # [KiB] per point cloud
RATE_HZ = 10.0
LANE_M = 3.5  # [m] lane width
TARGET_MB = 600.0  # annotate's peak RSS target for the 1.86 GB log
TRACKED = "stylepredict_msgs/msg/TrackedAgentArray"


def _agents(f: int, speeds: np.ndarray, phases: np.ndarray) -> list[dict[str, Any]]:
    """The vehicles at frame ``f``: constant speeds, every fifth one weaving between lanes."""
    t = f / RATE_HZ
    out = []
    for k, (v, ph) in enumerate(zip(speeds, phases, strict=True)):
        lane = k % 4
        y = LANE_M * lane
        vy = 0.0
        if k % 5 == 0:  # a weaver: ±1 lane with a 12 s period
            y += LANE_M * np.sin(2 * np.pi * t / 12.0 + ph)
            vy = LANE_M * 2 * np.pi / 12.0 * np.cos(2 * np.pi * t / 12.0 + ph)
        out.append(
            {
                "id": f"veh{k}",
                "x": float(15.0 * (k // 4) + v * t),
                "y": float(y),
                "vx": float(v),
                "vy": float(vy),
                "heading": 0.0,
                "lane": lane,
                "agent_type": "car",
                "label": "",
            }
        )
    return out


def write_log(
    path: Path, frames: int = FRAMES, agents: int = AGENTS, cloud_kb: int = CLOUD_KB
) -> Path:
    """The benchmark's MCAP (module docstring); deterministic for given sizes."""
    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer

    from stylepredict.ingest.writer import tracked_agent_array_schema

    rng = np.random.default_rng(0)
    speeds = rng.uniform(22.0, 30.0, agents)  # similar speeds: the convoy stays together
    phases = rng.uniform(0, 2 * np.pi, agents)
    n_points = cloud_kb * 1024 // 16
    fields = [
        {"name": n, "offset": 4 * k, "datatype": 7, "count": 1}
        for k, n in enumerate(("x", "y", "z", "intensity"))
    ]
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=1024 * 1024, compression=CompressionType.ZSTD)
        s_obj = w.register_msgdef(TRACKED, tracked_agent_array_schema())
        s_pc = w.register_msgdef("sensor_msgs/msg/PointCloud2", POINTCLOUD2_DEF)
        for f in range(frames):
            t = 1_700_000_000_000_000_000 + f * 100_000_000
            stamp = {"sec": t // 10**9, "nanosec": t % 10**9}
            msg = {
                "header": {"stamp": stamp, "frame_id": "map"},
                "episode_id": "bench",
                "agents": _agents(f, speeds, phases),
            }
            w.write_message("/objects", s_obj, msg, log_time=t, publish_time=t)
            cloud = {
                "header": {"stamp": stamp, "frame_id": "lidar"},
                "height": 1,
                "width": n_points,
                "fields": fields,
                "is_bigendian": False,
                "point_step": 16,
                "row_step": 16 * n_points,
                "data": rng.bytes(16 * n_points),  # incompressible, as real returns nearly are
                "is_dense": True,
            }
            w.write_message("/lidar/points", s_pc, cloud, log_time=t + 1, publish_time=t + 1)
        w.finish()
    return path


def peak_rss_mb(*args: str | Path) -> tuple[float, float]:
    """Run the console script; its peak resident memory [MB] and wall time [s]."""
    start = time.perf_counter()
    proc = subprocess.Popen(
        [str(SCRIPT), *map(str, args)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    _pid, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    assert proc.returncode == 0, proc.stderr.read() if proc.stderr else ""
    return usage.ru_maxrss / 1024.0, time.perf_counter() - start  # KiB on Linux


def run() -> dict[str, float]:
    """Generate the log, measure both commands, print and return the figures."""
    base = os.environ.get("BENCH_ANNOTATE_DIR")
    with tempfile.TemporaryDirectory(dir=base) as tmp:
        root = Path(tmp)
        start = time.perf_counter()
        log = write_log(root / "bench.mcap")
        written_s = time.perf_counter() - start
        ingest, ingest_s = peak_rss_mb("ingest", log, "-o", root / "t.parquet")
        annotate, annotate_s = peak_rss_mb("annotate", log, "-o", root / "out.mcap")
        figures = {
            "log_mb": log.stat().st_size / 1e6,
            "observations": float(AGENTS * FRAMES),
            "ingest_mb": ingest,
            "annotate_mb": annotate,
            "ratio": annotate / ingest,
            "annotate_over_log": annotate / (log.stat().st_size / 1e6),
            "annotate_s": annotate_s,
        }
    print(
        f"\nannotate memory: log {figures['log_mb']:.0f} MB ({AGENTS} agents x {FRAMES} "
        f"frames = {AGENTS * FRAMES} observations, {CLOUD_KB} KiB clouds; written in "
        f"{written_s:.0f} s); peak RSS ingest {ingest:.0f} MB ({ingest_s:.0f} s), annotate "
        f"{annotate:.0f} MB ({annotate_s:.0f} s): x{figures['ratio']:.2f} of ingest, "
        f"{figures['annotate_over_log']:.3f} of the log size; target < {TARGET_MB:.0f} MB"
    )
    return figures


@pytest.mark.benchmark
def test_bench_annotate_memory() -> None:
    run()


if __name__ == "__main__":
    run()
