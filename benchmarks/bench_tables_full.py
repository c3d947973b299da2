"""Wall and CPU time of ``tables --preset full`` (Tables I–IV at the paper's sizes), per stage.

What runs: ``stylepredict.report.run.build_report`` with the ``full`` preset (100 episodes × 7
settings × 40 s, the speed-matched control, 5 outer folds, nested search, 200 permuted refits
per Table IV row), its Table V read from a finished ``stylepredict nav grid`` folder when one is
given (``BENCH_NAV_DIR``) instead of training the grid. Each stage is printed with the wall time
and this process's CPU time (its worker processes' CPU is in ``/usr/bin/time``'s total) as it
finishes, so an interrupted run still says how far it got.

Run: ``/usr/bin/time -v .venv/bin/python benchmarks/bench_tables_full.py OUT`` (hours of CPU on a
2-core machine; not part of any test run), or
``BENCH_TABLES_OUT=OUT .venv/bin/pytest -m benchmark -s -p no:cacheprovider
benchmarks/bench_tables_full.py``.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

from stylepredict.report.presets import get_preset
from stylepredict.report.run import build_report


def run(out: Path, nav_dir: str | None = None, dask_address: str | None = None) -> dict[str, float]:
    """Build the full-preset report under ``out``; print every stage as it ends."""
    start = time.perf_counter()
    cpu0 = time.process_time()
    last = [start]

    def progress(message: str) -> None:
        now = time.perf_counter()
        print(
            f"[{now - start:8.1f} s wall, {time.process_time() - cpu0:8.1f} s CPU here] "
            f"(+{now - last[0]:.1f} s) next: {message}",
            flush=True,
        )
        last[0] = now

    real: dict[str, str] = {"nav_dir": nav_dir} if nav_dir else {}
    if dask_address:
        real["dask_address"] = dask_address
    result = build_report(
        out, replace(get_preset("full"), nav=None), 0, None, track=False, progress=progress, **real
    )
    seconds = dict(result.tables.seconds)
    total = time.perf_counter() - start
    print("stage seconds:", {k: round(v, 1) for k, v in seconds.items()}, flush=True)
    print(f"total {total:.1f} s wall; {time.process_time() - cpu0:.1f} s CPU in this process")
    return seconds


@pytest.mark.benchmark
def test_tables_full_preset() -> None:
    out = Path(os.environ.get("BENCH_TABLES_OUT", "bench-tables-full"))
    seconds = run(out, os.environ.get("BENCH_NAV_DIR"), os.environ.get("BENCH_DASK_ADDRESS"))
    assert seconds["total"] > 0


if __name__ == "__main__":
    run(
        Path(sys.argv[1] if len(sys.argv) > 1 else "bench-tables-full"),
        os.environ.get("BENCH_NAV_DIR"),
        os.environ.get("BENCH_DASK_ADDRESS"),
    )
