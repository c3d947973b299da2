"""Longer runs (``-m slow``): the whole Table II grid through the CLI, and the calibration CLI."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest

from stylepredict.cli import main
from stylepredict.sim.batch import INDEX_FILE, TABLE2_LANES, TABLE2_VEHICLES


@pytest.mark.slow
def test_table_two_sweep_cli(tmp_path: Path) -> None:
    out = tmp_path / "table2"
    argv = ["simulate-sweep", "-o", str(out), "--episodes", "1", "--duration", "2", "--no-progress"]
    assert main(argv) == 0
    index = pl.read_parquet(out / INDEX_FILE)
    assert index.height == len(TABLE2_VEHICLES) * len(TABLE2_LANES)
    cells = set(zip(index["vehicles"].to_list(), index["lanes"].to_list(), strict=True))
    assert cells == {(n, m) for n in TABLE2_VEHICLES for m in TABLE2_LANES}
    assert (index["n_agents"] == index["vehicles"] + 1).all()
    for row in index.iter_rows(named=True):
        assert Path(row["mcap"]).exists() and Path(row["labels"]).exists()


@pytest.mark.slow
def test_calibrate_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "calib.parquet"
    argv = ["simulate-calibrate", "--iterations", "2", "--episodes", "1", "-n", "4", "-l", "2"]
    argv += ["--duration", "6", "-o", str(out), "--no-track"]
    assert main(argv) == 0
    table = pl.read_parquet(out)
    assert table["iteration"].to_list() == list(range(table.height))
    assert "converged" in capsys.readouterr().out
