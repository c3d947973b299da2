"""The Table V grid runner: one row per setting, resumes from finished settings."""

from __future__ import annotations

from pathlib import Path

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
    ]
    assert (tmp_path / "gcn-n3-conservative" / "policy.pt").is_file()
    assert (tmp_path / "table_v.parquet").is_file()
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("policy.pt")}
    again = run_table_v(tmp_path, **kwargs)  # type: ignore[arg-type]
    assert_frame_equal(again, table)
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("policy.pt")} == before
