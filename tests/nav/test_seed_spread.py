"""``stylepredict nav spread``: Table V's cells across training seeds, counted by hand."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest

from stylepredict.cli import main
from stylepredict.nav import seeds as spread
from stylepredict.nav.errors import NavConfigError


def _run(folder: Path, rows: list[tuple[str, int, str, float, float, float]]) -> Path:
    """A grid folder whose ``table_v.parquet`` holds these (policy, n, traffic, speed,
    collision rate, return) rows; every interval is the value ± 0.5."""
    folder.mkdir()
    frame = pl.DataFrame(
        rows,
        schema=["policy", "vehicles", "traffic", "avg_speed", "collision_rate", "mean_return"],
        orient="row",
    ).with_columns(
        (pl.col("avg_speed") - 0.5).alias("avg_speed_ci_low"),
        (pl.col("avg_speed") + 0.5).alias("avg_speed_ci_high"),
        pl.lit(22.0).alias("avg_speed_paper"),
        pl.lit(1.0).alias("lane_changes"),
        pl.lit(0.5).alias("lane_changes_ci_low"),
        pl.lit(1.5).alias("lane_changes_ci_high"),
        pl.lit(2.0).alias("lane_changes_paper"),
        (pl.col("mean_return") - 0.5).alias("return_ci_low"),
        (pl.col("mean_return") + 0.5).alias("return_ci_high"),
    )
    frame.write_parquet(folder / "table_v.parquet")
    return folder


def test_spread_and_pairs_counted_by_hand(tmp_path: Path) -> None:
    a = _run(
        tmp_path / "seed0",
        [("mlp", 10, "default", 25.0, 0.5, 20.0), ("gcn", 10, "default", 27.0, 0.8, 15.0)],
    )
    b = _run(
        tmp_path / "seed1",
        [("mlp", 10, "default", 24.0, 0.6, 21.0), ("gcn", 10, "default", 23.0, 0.4, 25.0)],
    )
    runs = spread.read_runs([a, b])
    table = spread.spread_table(runs)
    lines = table.splitlines()
    assert len(lines) == 4  # header, rule, GCN, MLP
    gcn, mlp = lines[2], lines[3]
    assert gcn.startswith("| 10 | default | GCN | 27.00/23.00 (4.00) | 1.00 | 22.0 |")
    assert "| 15.0/25.0 (10.0) | 1.0 |" in gcn
    assert mlp.startswith("| 10 | default | MLP | 25.00/24.00 (1.00) | 1.00 |")
    assert "| 0.50/0.60 |" in mlp
    # run 0: GCN lower return, more collisions; run 1: higher return, fewer collisions
    assert spread.gcn_against_mlp(runs) == (2, 1, 1)


def test_a_cell_without_its_other_policy_is_no_pair(tmp_path: Path) -> None:
    a = _run(tmp_path / "seed0", [("mlp", 20, "aggressive", 29.0, 0.3, 30.0)])
    runs = spread.read_runs([a])
    assert spread.gcn_against_mlp(runs) == (0, 0, 0)
    assert "| 20 | aggressive | MLP | 29.00 (0.00) |" in spread.spread_table(runs)


def test_an_unfinished_grid_or_an_old_table_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(NavConfigError, match=r"no table_v\.parquet"):
        spread.read_runs([tmp_path / "empty"])
    old = _run(tmp_path / "old", [("mlp", 10, "default", 25.0, 0.5, 20.0)])
    pl.read_parquet(old / "table_v.parquet").drop("avg_speed_ci_low").write_parquet(
        old / "table_v.parquet"
    )
    with pytest.raises(NavConfigError, match=r"field 'avg_speed_ci_low' missing"):
        spread.read_runs([old])
    (tmp_path / "torn").mkdir()
    (tmp_path / "torn" / "table_v.parquet").write_bytes(b"PAR1 not a parquet file")
    with pytest.raises(NavConfigError, match=r"torn/table_v\.parquet: cannot read"):
        spread.read_runs([tmp_path / "torn"])
    # the command: one line, exit status 2
    assert main(["nav", "spread", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err
    assert "no table_v.parquet" in err and len(err.strip().splitlines()) == 1


def test_on_a_tiny_grid(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the route a user takes: two real `nav grid` folders (tiny), then the script's functions
    from stylepredict.nav.grid import run_table_v

    kwargs = {
        "policies": ["mlp", "gcn"],
        "vehicles": [3],
        "traffic": ["conservative"],
        "total_timesteps": 40,
        "episodes": 2,
        "track": False,
    }
    folders = []
    for seed in (0, 1):
        run_table_v(tmp_path / f"s{seed}", seed=seed, **kwargs)  # type: ignore[arg-type]
        folders.append(tmp_path / f"s{seed}")
    runs = spread.read_runs(folders)
    assert runs.height == 6  # mlp, gcn and the random policy's reference, in each run
    pairs, better, safer = spread.gcn_against_mlp(runs)
    assert pairs == 2 and 0 <= better <= 2 and 0 <= safer <= 2
    assert len(spread.spread_table(runs).splitlines()) == 5
    assert "None" not in spread.spread_table(runs)  # the random rows have no paper number
    # the command a user types prints the same table and the counts
    assert main(["nav", "spread", *map(str, folders)]) == 0
    out = capsys.readouterr().out
    assert spread.spread_table(runs) in out
    assert f"over 2 (n, traffic, run) pairs: higher return in {better}," in out
