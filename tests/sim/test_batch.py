"""Batches: worker processes give the same files as one process; the grid; the CLI."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest
from polars.testing import assert_frame_equal

from stylepredict.cli import main
from stylepredict.sim.batch import (
    INDEX_FILE,
    TABLE2_LANES,
    TABLE2_VEHICLES,
    grid_jobs,
    scenario_jobs,
    simulate_batch,
)
from stylepredict.sim.recorder import ScenarioConfig, SimulationError, simulate_episode

SMALL = ScenarioConfig(vehicles=4, lanes=2, aggressive_share=0.5, duration=3.0)


def test_two_workers_equal_in_process(tmp_path: Path) -> None:
    jobs = scenario_jobs(SMALL, episodes=2, seed=10)
    index = simulate_batch(jobs, tmp_path / "par", workers=2, progress=False)
    assert index["seed"].to_list() == [10, 11]
    assert_frame_equal(pl.read_parquet(tmp_path / "par" / INDEX_FILE), index)
    for row in index.iter_rows(named=True):
        direct = simulate_episode(SMALL, row["seed"])  # independent in-process run
        labels = pl.read_parquet(row["labels"])
        maneuvers = pl.read_parquet(row["maneuvers"])
        assert_frame_equal(labels, direct.labels)
        assert_frame_equal(maneuvers, direct.maneuvers)
        assert Path(row["mcap"]).stat().st_size > 0


def test_grid_is_table_two() -> None:
    jobs = grid_jobs(SMALL, episodes=2, seed=0)
    cells = {(cfg.vehicles, cfg.lanes) for cfg, _ in jobs}
    assert cells == {(n, m) for n in TABLE2_VEHICLES for m in TABLE2_LANES}
    assert len(jobs) == 16 * 2
    assert len({cfg.episode_id(seed) for cfg, seed in jobs}) == len(jobs)
    with pytest.raises(SimulationError, match="episodes"):
        scenario_jobs(SMALL, episodes=0, seed=0)
    with pytest.raises(SimulationError, match="same episode id"):
        simulate_batch([(SMALL, 1), (SMALL, 1)], "/nonexistent-never-created", progress=False)


def test_cli_simulate_and_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli"
    argv = ["simulate", "--vehicles", "3", "--lanes", "2", "--episodes", "1", "--seed", "2"]
    argv += ["--duration", "2", "-o", str(out), "--workers", "1", "--no-progress"]
    assert main(argv) == 0
    assert (out / "sim-n3-l2-a0p30-s2.mcap").exists()
    assert (out / "sim-n3-l2-a0p30-s2.labels.parquet").exists()
    assert (out / "sim-n3-l2-a0p30-s2.maneuvers.parquet").exists()
    code = main(["simulate", "--aggressive-share", "1.5", "-o", str(out), "--no-progress"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: ") and "aggressive_share" in err[-1]
    code = main(["simulate-sweep", "--vehicles", "3,x", "-o", str(out), "--no-progress"])
    assert code == 2
