"""The Table V grid runner: one row per setting, resumes from finished settings."""

from __future__ import annotations

from pathlib import Path

import polars as pl
from polars.testing import assert_frame_equal

from stylepredict.nav.grid import run_table_v


def test_tiny_grid_and_resume(tmp_path: Path) -> None:
    kwargs = {
        "policies": ["gcn"],
        "vehicles": [3],
        "traffic": ["conservative"],
        "total_timesteps": 40,
        "episodes": 1,
        "track": False,
    }
    table = run_table_v(tmp_path, **kwargs)  # type: ignore[arg-type]
    assert table.select("policy", "vehicles", "traffic").rows() == [
        ("gcn", 3, "conservative"),
        ("random", 3, "conservative"),  # the chance reference, on the same scenes
    ]
    random = pl.read_parquet(tmp_path / "random-n3-conservative" / "episodes.parquet")
    trained = pl.read_parquet(tmp_path / "gcn-n3-conservative" / "episodes.parquet")
    assert random["seed"].to_list() == trained["seed"].to_list()
    assert (tmp_path / "gcn-n3-conservative" / "policy.pt").is_file()
    assert (tmp_path / "table_v.parquet").is_file()
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("policy.pt")}
    again = run_table_v(tmp_path, **kwargs)  # type: ignore[arg-type]
    assert_frame_equal(again, table)
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("policy.pt")} == before


def test_a_grid_folder_made_with_other_settings_is_refused(tmp_path: Path) -> None:
    import json

    import pytest

    from stylepredict.nav.errors import NavConfigError

    kwargs = {
        "policies": ["mlp"],
        "vehicles": [3],
        "traffic": ["default"],
        "total_timesteps": 40,
        "episodes": 1,
        "track": False,
    }
    run_table_v(tmp_path, **kwargs)  # type: ignore[arg-type]
    assert json.loads((tmp_path / "grid.json").read_text())["seed"] == 0
    # another seed or preset: refused, not the earlier rows under the new settings' name
    with pytest.raises(NavConfigError, match="seed 0 there, 7 now"):
        run_table_v(tmp_path, seed=7, **kwargs)  # type: ignore[arg-type]
    with pytest.raises(NavConfigError, match="preset 'quick' there, 'full' now"):
        run_table_v(tmp_path, preset="full", **kwargs)  # type: ignore[arg-type]
    # a folder of trained settings without the record (made before it existed): refused too
    (tmp_path / "grid.json").unlink()
    with pytest.raises(NavConfigError, match=r"no grid\.json"):
        run_table_v(tmp_path, **kwargs)  # type: ignore[arg-type]
    # options are checked before anything is trained, and a mistyped preset or engine leaves
    # no record behind that would refuse the corrected command
    fresh = tmp_path / "fresh"
    with pytest.raises(NavConfigError, match="'foo'"):
        run_table_v(fresh, **{**kwargs, "traffic": ["default", "foo"]})  # type: ignore[arg-type]
    with pytest.raises(NavConfigError, match="preset"):
        run_table_v(fresh, preset="fulll", **kwargs)  # type: ignore[arg-type]
    with pytest.raises(NavConfigError, match="engine"):
        run_table_v(fresh, engine="vectr", **kwargs)  # type: ignore[arg-type]
    assert not fresh.exists()
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(NavConfigError, match="a file is there"):
        run_table_v(afile, **kwargs)  # type: ignore[arg-type]


def test_a_default_and_its_value_are_one_grid_setting(tmp_path: Path) -> None:
    from stylepredict.nav.grid import GRID_FILE, check_grid_settings, grid_settings
    from stylepredict.nav.presets import get_preset

    quick = get_preset("quick")
    implicit = grid_settings("quick", 0, 10_000, None, None, "vector")
    spelled = grid_settings(
        "quick", 0, 10_000, quick.eval_episodes, quick.total_timesteps, "vector"
    )
    assert implicit == spelled
    check_grid_settings(tmp_path / "g", implicit, record=False)  # only a check: nothing written
    assert not (tmp_path / "g" / GRID_FILE).exists()
    check_grid_settings(tmp_path / "g", implicit)
    check_grid_settings(tmp_path / "g", spelled)  # the same grid: resumed
