"""Table V's note in the paper tables: where the table came from, and that it is one seed."""

from __future__ import annotations

from pathlib import Path

from stylepredict.report.builders import NAV_NOT_RUN, table_v_from

#: a real grid of one tiny setting (seconds)
TINY_GRID = {
    "policies": ["mlp"],
    "vehicles": [3],
    "traffic": ["conservative"],
    "total_timesteps": 40,
    "episodes": 1,
    "track": False,
}


def test_table_v_says_it_is_one_training_seed(tmp_path: Path) -> None:
    # no grid and nothing to run: the table is absent and the note says how to get it
    table, note = table_v_from(tmp_path / "nav", None, seed=0)
    assert table is None and note == NAV_NOT_RUN
    # a finished grid (tiny, real): read, and the note warns that the intervals are over
    # evaluation episodes of one trained policy, pointing at the seed spread
    from stylepredict.nav.grid import run_table_v

    run_table_v(tmp_path / "nav", **TINY_GRID)  # type: ignore[arg-type]
    table, note = table_v_from(tmp_path / "nav", None, seed=0)
    assert table is not None and table.height == 2  # the policy and the random reference
    assert table["policy"].to_list() == ["mlp", "random"]
    assert note.startswith(f"read from {tmp_path / 'nav' / 'table_v.parquet'}; one training seed")
    assert "stylepredict nav spread" in note


def test_a_grid_this_run_trains_is_not_read_from_another_runs_folder(tmp_path: Path) -> None:
    # tables --preset … trains its grid under work/nav: a finished table there from another
    # seed was read as this run's; now the grid's settings are checked first
    import pytest

    from stylepredict.nav.errors import NavConfigError
    from stylepredict.nav.grid import run_table_v

    run_table_v(tmp_path / "nav", **TINY_GRID)  # type: ignore[arg-type]
    with pytest.raises(NavConfigError, match="seed 0 there, 7 now"):
        table_v_from(tmp_path / "nav", "quick", seed=7)


def test_a_table_not_run_this_time_leaves_no_earlier_csv(tmp_path: Path) -> None:
    import polars as pl

    from stylepredict.report.render import write_tables
    from stylepredict.report.tables import TableSet

    def tables(with_v: bool) -> TableSet:
        t = {"table_v": pl.DataFrame({"policy": ["mlp"], "return": [1.0]})} if with_v else {}
        params = {"preset": {"name": "test"}, "seed": 0}
        return TableSet(tables=t, notes={}, data=None, params=params, seconds={})  # type: ignore[arg-type]

    write_tables(tables(True), tmp_path)
    assert (tmp_path / "table_v.csv").is_file()
    write_tables(tables(False), tmp_path)
    assert not (tmp_path / "table_v.csv").exists()
