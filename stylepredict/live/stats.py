"""Run statistics of a live session: frames, agents, latency percentiles, memory.

Latencies go into a fixed histogram (``BIN_MS`` wide up to ``MAX_MS``, the exact maximum kept
aside), so a run of any length keeps the same few hundred kilobytes.
"""

from __future__ import annotations

import json
import resource
from pathlib import Path
from typing import Any

import numpy as np

BIN_MS = 0.01  # [ms] histogram resolution of the latency percentiles
MAX_MS = 1000.0  # [ms] latencies above go to the last bin (the maximum is exact)


def rss_mb() -> float:
    """The resident set size now [MiB] (from /proc; the peak where /proc is missing)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, IndexError, ValueError):
        return peak_rss_mb()
    return pages * resource.getpagesize() / 2**20


def peak_rss_mb() -> float:
    """The peak resident set size of this process [MiB] (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class LatencyStats:
    """Per-frame latencies [ms] (push → result, every stage)."""

    def __init__(self) -> None:
        self.counts = np.zeros(int(MAX_MS / BIN_MS) + 1, dtype=np.int64)
        self.n = 0
        self.max_ms = 0.0

    def add(self, ms: float) -> None:
        """Record one latency."""
        self.counts[min(int(ms / BIN_MS), len(self.counts) - 1)] += 1
        self.n += 1
        self.max_ms = max(self.max_ms, ms)

    def percentile(self, q: float) -> float:
        """The q-th percentile [ms] (upper edge of its bin; 0 with no data)."""
        if self.n == 0:
            return 0.0
        rank = max(1, int(np.ceil(q / 100.0 * self.n)))
        k = int(np.searchsorted(np.cumsum(self.counts), rank))
        return min((k + 1) * BIN_MS, self.max_ms)


def stats_dict(latency: LatencyStats, counters: Any, extra: dict[str, Any]) -> dict[str, Any]:
    """The ``--stats-json`` content."""
    out = {
        "frames": counters.frames,
        "agents": counters.agents_seen,
        "latency_p50_ms": round(latency.percentile(50), 3),
        "latency_p99_ms": round(latency.percentile(99), 3),
        "latency_max_ms": round(latency.max_ms, 3),
        "peak_rss_mb": round(peak_rss_mb(), 1),
        "late_frames": counters.late,
        "dropped_frames": counters.dropped,
        "malformed_messages": counters.malformed,
        "resets": counters.resets,
        "forgotten_agents": counters.forgotten,
        "last_error": counters.last_error,
    }
    out.update(extra)
    return out


def write_stats(path: str | Path, stats: dict[str, Any]) -> Path:
    """Write the statistics as JSON."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(stats, indent=2) + "\n")
    return path
