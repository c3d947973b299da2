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
    # options are checked before anything is trained
    fresh = tmp_path / "fresh"
    with pytest.raises(NavConfigError, match="'foo'"):
        run_table_v(fresh, **{**kwargs, "traffic": ["default", "foo"]})  # type: ignore[arg-type]
    assert not fresh.exists()
