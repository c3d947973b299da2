"""A/B of the plausibility check: a git revision's ``check_observations`` against this tree's.

Run: ``.venv/bin/python benchmarks/ab_plausibility.py [--rev 8ece1a8] [--rounds 30]``. The
revision's ``stylepredict/tracks/plausibility.py`` is read with ``git show`` and loaded as a
module of its own beside the current one; the two run alternately in one process, so the
machine's drift between runs (large on shared machines) falls on both alike. Timed, best and
median:

- ``check_observations`` on the raw rows of the topic-selection benchmark's lidar log (75,000
  objects, ``bench_ingest.write_lidar_log``) and on the 1.8 M raw samples of the highway-scale
  plausibility benchmark (``bench_plausibility.raw_rows``);
- the selected ingest of the lidar log (``ingest_file(topic="/objects", verify_crc=False)``,
  uncompressed and zstd), with either check in place.

Both versions must drop the same samples with the same warning (checked). Not a test.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import subprocess
import sys
import tempfile
import time
import types
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import polars as pl

import stylepredict.tracks.plausibility as current
from stylepredict.ingest import ingest_file

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_ingest import write_lidar_log  # noqa: E402
from bench_plausibility import raw_rows  # noqa: E402

Check = Callable[..., current.PlausibilityResult]


def load_revision(rev: str) -> types.ModuleType:
    """``stylepredict/tracks/plausibility.py`` as it was at ``rev``, as a module of its own."""
    source = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{rev}:stylepredict/tracks/plausibility.py"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    module = types.ModuleType(f"plausibility_at_{rev}")
    sys.modules[module.__name__] = module  # dataclasses look their module up
    exec(compile(source, f"{rev}:stylepredict/tracks/plausibility.py", "exec"), module.__dict__)
    return module


def alternate(runs: Mapping[str, Callable[[], object]], rounds: int) -> dict[str, list[float]]:
    """Wall times [s] of each run, called in turn ``rounds`` times after one untimed call."""
    for run in runs.values():
        run()
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(rounds):
        for name, run in runs.items():
            start = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - start)
    return times


def lidar_rows(path: Path) -> tuple[pl.DataFrame, dict[str, Any]]:
    """The raw rows the ingest of ``path`` hands to the check, and its arguments."""
    seen: dict[str, Any] = {}
    check = current.check_observations

    def spy(df: pl.DataFrame, **kwargs: Any) -> current.PlausibilityResult:
        seen.update(df=df, kwargs=kwargs)
        return check(df, **kwargs)

    current.check_observations = spy
    try:
        ingest_file(path, topic="/objects", verify_crc=False)
    finally:
        current.check_observations = check
    return seen["df"], seen["kwargs"]


def report(title: str, times: dict[str, list[float]]) -> None:
    print(title)
    for name, values in times.items():
        print(
            f"  {name:16s} best {min(values) * 1e3:9.1f} ms  "
            f"median {statistics.median(values) * 1e3:9.1f} ms"
        )


def _ingest_with(check: Check, path: Path) -> None:
    """The selected ingest of ``path`` with ``check`` as the plausibility check."""
    current.check_observations = check
    ingest_file(path, topic="/objects", verify_crc=False)


def main(rev: str, rounds: int) -> None:
    old = load_revision(rev)
    mine = current.check_observations
    checks: dict[str, Check] = {rev: old.check_observations, "this tree": mine}
    with tempfile.TemporaryDirectory() as tmp:
        logs = {
            name: write_lidar_log(Path(tmp) / f"lidar-{name}.mcap", 300, 250, 2_000_000, codec)
            for name, codec in (("none", ""), ("zstd", "zstd"))
        }
        lidar_df, lidar_kwargs = lidar_rows(logs["none"])
        for name, df, kwargs in (
            ("the lidar log's rows", lidar_df, lidar_kwargs),
            ("the highway rows", raw_rows(), {}),
        ):
            results = {k: check(df, **kwargs) for k, check in checks.items()}
            outcomes = {(r.dropped, r.warning) for r in results.values()}
            assert len(outcomes) == 1, f"the two versions disagree on {name}: {outcomes}"
            n_rounds = rounds if df.height < 500_000 else max(3, rounds // 6)
            runs = {k: functools.partial(check, df, **kwargs) for k, check in checks.items()}
            report(
                f"check_observations, {name} ({df.height} rows, {n_rounds} rounds; both "
                f"dropped {results[rev].dropped})",
                alternate(runs, n_rounds),
            )
        for codec, path in logs.items():
            ingests = {k: functools.partial(_ingest_with, c, path) for k, c in checks.items()}
            try:
                times = alternate(ingests, rounds)
            finally:
                current.check_observations = mine
            report(f"selected ingest of the lidar log ({codec}, {rounds} rounds)", times)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rev", default="8ece1a8", help="the revision to compare with")
    parser.add_argument("--rounds", type=int, default=30, help="alternations per measurement")
    args = parser.parse_args()
    main(args.rev, args.rounds)
