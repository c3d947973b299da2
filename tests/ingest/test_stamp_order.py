"""``ingest.core._check_stamps``' test of stamps going backwards, against polars' window
expression it replaced (the same count, the same first row and step)."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from stylepredict.ingest.core import _check_stamps
from stylepredict.ingest.errors import InvalidTracksError
from stylepredict.tracks import DropReport


def _raw(seed: int) -> pl.DataFrame:
    rng = np.random.default_rng(seed)
    n = 3000
    agents: list[str | None] = [f"a{i}" for i in rng.integers(0, 40, n)]
    for i in rng.integers(0, n, 20):
        agents[i] = None
    stamps = np.sort(rng.integers(0, 10**10, n))
    for i in rng.integers(1, n, 5):  # a few damaged stamps
        stamps[i] -= rng.integers(10**6, 10**9)
    return pl.DataFrame({"agent_id": agents, "stamp_ns": stamps, "x": np.zeros(n)})


def _reference(raw: pl.DataFrame) -> pl.DataFrame:
    return (
        raw.select("agent_id", "stamp_ns")
        .with_row_index("_row")
        .with_columns(pl.col("stamp_ns").diff().over("agent_id").alias("_dt"))
        .filter(pl.col("_dt") < 0)
    )


@pytest.mark.parametrize("seed", range(6))
def test_stamps_going_backwards_as_polars_finds_them(seed: int) -> None:
    raw = _raw(seed)
    back = _reference(raw)
    assert back.height > 0
    report = DropReport()
    _check_stamps(raw, file="f", topic="t", max_gap=1.0, on_invalid="drop", report=report)
    assert report.counts["stamps out of order (re-sorted)"] == back.height
    first = back.row(0, named=True)
    with pytest.raises(InvalidTracksError) as err:
        _check_stamps(raw, file="f", topic="t", max_gap=1.0, on_invalid="raise", report=report)
    text = str(err.value)
    assert f"agent {first['agent_id']!r} at observation {first['_row']} " in text
    assert f"stamped {-first['_dt'] / 1e9:.6g} s before" in text


def test_stamps_that_ascend_per_agent_pass() -> None:
    raw = _raw(0).sort("stamp_ns")
    assert _reference(raw).height == 0
    report = DropReport()
    out, warning = _check_stamps(
        raw, file="f", topic="t", max_gap=1.0, on_invalid="raise", report=report
    )
    assert warning is None and out.height == raw.height


def test_unsigned_stamps_going_backwards_are_found() -> None:
    raw = pl.DataFrame({"agent_id": ["a"] * 3, "stamp_ns": [5, 3, 9], "x": [0.0] * 3})
    raw = raw.with_columns(pl.col("stamp_ns").cast(pl.UInt64))
    report = DropReport()
    with pytest.raises(InvalidTracksError, match="observation 1 is stamped 2e-09 s before"):
        _check_stamps(raw, file="f", topic="t", max_gap=1.0, on_invalid="raise", report=report)
