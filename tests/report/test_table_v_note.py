"""Table V's note in the paper tables: where the table came from, and that it is one seed."""

from __future__ import annotations

from pathlib import Path

from stylepredict.report.builders import NAV_NOT_RUN, table_v_from


def test_table_v_says_it_is_one_training_seed(tmp_path: Path) -> None:
    # no grid and nothing to run: the table is absent and the note says how to get it
    table, note = table_v_from(tmp_path / "nav", None, seed=0)
    assert table is None and note == NAV_NOT_RUN
    # a finished grid (tiny, real): read, and the note warns that the intervals are over
    # evaluation episodes of one trained policy, pointing at the seed spread
    from stylepredict.nav.grid import run_table_v

    run_table_v(
        tmp_path / "nav",
        policies=["mlp"],
        vehicles=[3],
        traffic=["conservative"],
        total_timesteps=40,
        episodes=1,
        track=False,
    )
    table, note = table_v_from(tmp_path / "nav", None, seed=0)
    assert table is not None and table.height == 1
    assert note.startswith(f"read from {tmp_path / 'nav' / 'table_v.parquet'}; one training seed")
    assert "stylepredict nav spread" in note
