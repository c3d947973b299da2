"""The pipeline steps' output names: one cache entry per log, whatever its name holds."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest
from orchestration_helpers import example_traffic

from stylepredict.engine.features import EngineParams
from stylepredict.pipeline.cache import log_stem
from stylepredict.pipeline.steps import features_step
from stylepredict.tracks import write_tracks


@pytest.mark.parametrize(
    ("name", "stem"),
    [
        ("drive-2026-12-25.csv", "drive-2026-12-25"),
        ("drive-2026.12.25.mcap", "drive-2026.12.25"),
        (f"drive-2026.12.25-{'0a' * 12}.parquet", "drive-2026.12.25"),
        (f"sim-n8-l3-s1-{'f' * 24}.features.parquet", "sim-n8-l3-s1"),
        ("bag_folder", "bag_folder"),
    ],
)
def test_log_stem(name: str, stem: str) -> None:
    assert log_stem(Path("/x") / name) == stem


def test_two_logs_with_dots_in_their_names_get_their_own_features(tmp_path: Path) -> None:
    # with_suffix cut "drive-2026.12.25-<key>" at its last dot, key and all: both logs then
    # shared "drive-2026.12.done.json" and the second was given the first one's features
    engine = EngineParams()
    made = {}
    for k, name in enumerate(("drive-2026.12.25", "drive-2026.12.26")):
        tracks, _ = example_traffic(1, k)
        path = write_tracks(tracks, tmp_path / "tracks" / f"{name}-{'0' * 24}.parquet")
        made[name] = (tracks, features_step(path, tmp_path / "data", engine))
    paths = {step["features"] for _, step in made.values()}
    assert len(paths) == 2
    for name, (tracks, step) in made.items():
        assert Path(step["features"]).name.startswith(f"{name}-")
        feats = pl.read_parquet(step["features"])
        assert set(feats["episode_id"]) == set(tracks["episode_id"]), name
