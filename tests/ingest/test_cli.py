"""The `stylepredict ingest` and `stylepredict inspect` commands (through the real entry point)."""

from __future__ import annotations

from pathlib import Path

import pytest

from stylepredict.cli import main
from stylepredict.ingest import write_tracks_mcap
from stylepredict.tracks import read_episode_metadata, read_tracks

from .ingest_helpers import synthetic_tracks


def test_ingest_writes_parquet_and_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a = write_tracks_mcap(synthetic_tracks(episode_id="a"), tmp_path / "a.mcap")
    b = write_tracks_mcap(synthetic_tracks(episode_id="b", seed=2), tmp_path / "b.mcap")
    out = tmp_path / "tracks.parquet"
    assert main(["ingest", str(a), str(b), "-o", str(out)]) == 0
    tracks, _ = read_tracks(out)
    assert set(tracks["episode_id"]) == {"a", "b"}
    assert {m.episode_id for m in read_episode_metadata(out)} == {"a", "b"}
    text = capsys.readouterr().out
    assert "episodes" in text and "nothing dropped" in text


def test_ingest_failures_listed_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = write_tracks_mcap(synthetic_tracks(n_frames=30), tmp_path / "good.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[:-200])
    out = tmp_path / "t.parquet"
    assert main(["ingest", str(good), str(cut), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "TruncatedLogError" in err and "cut.mcap" in err
    assert out.exists()  # the good file was still written


def test_inspect(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = write_tracks_mcap(synthetic_tracks(n_frames=9), tmp_path / "x.mcap")
    assert main(["inspect", str(p)]) == 0
    text = capsys.readouterr().out
    assert "ros2msg/cdr" in text and "9" in text
    assert main(["inspect", str(tmp_path / "missing.mcap")]) == 2
