"""Plausibility filter speed at highway scale, beside reading the same rows.

Run: ``.venv/bin/pytest -m benchmark -s -p no:cacheprovider benchmarks/bench_plausibility.py``
or ``python benchmarks/bench_plausibility.py``. One simulated highway episode (101 vehicles,
5 lanes, 180 s, vector simulator) is laid ``COPIES`` times side by side into one recording
(about 1.8 million raw samples at 10 Hz, a 15-minute I-80 file's size) and written as the
generic tracks CSV. Timed, best of ``REPEATS``: polars reading that CSV (the reference:
what reading costs anyway), ``check_observations`` on the rows read (every physical-limit
test, the spike and path-deviation tests included), and ``read_input`` on the file (the route
``stylepredict detect FILE`` takes: read, check, resample onto the grid). Prints the ratios to
the CSV read. Not a timed test.
"""

from __future__ import annotations

import tempfile
import timeit
from collections.abc import Callable
from pathlib import Path

import polars as pl
import pytest

from stylepredict.ingest import read_input
from stylepredict.sim.recorder import ScenarioConfig, simulate_episode
from stylepredict.tracks.plausibility import check_observations

COPIES = 10  # episodes side by side in one recording
SHIFT_M = 20_000.0  # [m] between copies along the road
REPEATS = 3  # best of


def _best(fn: Callable[[], object], repeats: int = REPEATS) -> float:
    """The best wall time of ``repeats`` calls [s] (``timeit``: garbage collection off)."""
    return min(timeit.repeat(fn, repeat=repeats, number=1))


def raw_rows(copies: int = COPIES) -> pl.DataFrame:
    """The raw samples of ``copies`` copies of one simulated highway episode, side by side."""
    config = ScenarioConfig(vehicles=100, lanes=5, duration=180.0, name="highway")
    tracks = simulate_episode(config, seed=300, engine="vector").tracks
    base = tracks.select("agent_id", "t", "x", "y", "vx", "vy")
    return pl.concat(
        base.with_columns(
            pl.lit("highway").alias("episode_id"),
            (pl.lit(f"{k}-") + pl.col("agent_id")).alias("agent_id"),
            pl.col("x") + k * SHIFT_M,
        )
        for k in range(copies)
    ).select("episode_id", "agent_id", "t", "x", "y", "vx", "vy")


def main(copies: int = COPIES) -> dict[str, float]:
    rows = raw_rows(copies)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "highway.csv"
        rows.write_csv(path)
        read = _best(lambda: pl.read_csv(path))
        df = pl.read_csv(path, schema_overrides={"episode_id": pl.String, "agent_id": pl.String})
        result = check_observations(df, file=str(path))
        check = _best(lambda: check_observations(df, file=str(path)))
        route = _best(lambda: read_input(path, min_agents=1), repeats=1)
    print(f"{rows.height} raw samples, {rows['agent_id'].n_unique()} agents, {copies} copies")
    print(f"dropped by the filter: {result.dropped}")
    print(f"polars read_csv:       {read:.3f} s ({rows.height / read / 1e6:.2f} M rows/s)")
    print(f"check_observations:    {check:.3f} s ({rows.height / check / 1e6:.2f} M rows/s)")
    print(f"read_input (the route): {route:.3f} s")
    print(f"ratio check / read_csv: {check / read:.2f}")
    print(f"ratio read_input / read_csv: {route / read:.2f}")
    return {
        "rows": float(rows.height),
        "dropped": float(result.dropped),
        "read_s": read,
        "check_s": check,
        "route_s": route,
    }


@pytest.mark.benchmark
def test_plausibility_speed() -> None:
    figures = main(copies=2)
    # the simulator's own motion holds a few lateral velocity steps above 3 g (its lane-change
    # chatter, docs/BENCHMARKS.md); anything more on clean traffic would be the filter's fault
    assert figures["dropped"] <= 1e-4 * figures["rows"]


if __name__ == "__main__":
    main()
