"""``--labels`` (and ``--annotations``) take several files, a folder or a glob."""

from __future__ import annotations

import json
from pathlib import Path

import polars as pl
import pytest

from stylepredict.cli import main
from stylepredict.commands._inputs import expand_paths, read_labels_sources
from stylepredict.errors import ConfigError
from stylepredict.models.evaluation import LabelsError
from stylepredict.tracks import write_tracks

from .helpers import highway_tracks


def _episode_labels(folder: Path, episode: str, agents: list[str]) -> Path:
    """One labels file per episode, as `stylepredict simulate` writes them."""
    path = folder / f"{episode}.labels.parquet"
    pl.DataFrame(
        {
            "episode_id": [episode] * len(agents),
            "agent_id": agents,
            "behavior": ["aggressive" if i % 2 else "conservative" for i in range(len(agents))],
        }
    ).write_parquet(path)
    return path


@pytest.fixture
def sim_folder(tmp_path: Path) -> Path:
    folder = tmp_path / "sim"
    folder.mkdir()
    for k in range(3):
        _episode_labels(folder, f"ep{k}", [f"car{a}" for a in range(4)])
    (folder / "ep0.mcap").write_bytes(b"not labels")  # a folder holds other files too
    (folder / "ep0.maneuvers.parquet").write_bytes(b"")
    return folder


def test_folder_glob_and_files_read_the_same_rows(sim_folder: Path) -> None:
    files = sorted(sim_folder.glob("*.labels.parquet"))
    expected = pl.concat([pl.read_parquet(f) for f in files]).sort("episode_id", "agent_id")
    for specs in (
        [sim_folder],
        [str(sim_folder / "ep*.labels.parquet")],
        [str(f) for f in files],
        [files[0], str(sim_folder / "ep[12].labels.parquet")],
    ):
        got = read_labels_sources(specs).sort("episode_id", "agent_id")
        assert got.select("episode_id", "agent_id", "behavior").rows() == (
            expected.select("episode_id", "agent_id", "behavior").rows()
        ), specs


def test_repeats_are_read_once(sim_folder: Path) -> None:
    one = sim_folder / "ep0.labels.parquet"
    assert expand_paths([one, sim_folder], ["*.labels.parquet"], "--labels")[0] == one
    assert len(expand_paths([one, sim_folder], ["*.labels.parquet"], "--labels")) == 3


def test_errors_name_the_option_and_the_spec(sim_folder: Path, tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ConfigError, match=r"--labels .*empty: the folder holds no"):
        read_labels_sources([empty])
    with pytest.raises(ConfigError, match="matches no file"):
        read_labels_sources([str(tmp_path / "*.csv")])
    with pytest.raises(ConfigError, match="no such file or folder"):
        read_labels_sources([tmp_path / "gone.csv"])
    copy = tmp_path / "copy.labels.parquet"
    copy.write_bytes((sim_folder / "ep1.labels.parquet").read_bytes())
    with pytest.raises(LabelsError, match="labelled twice"):
        read_labels_sources([sim_folder, copy])


def test_evaluate_reads_a_simulate_folder(
    sim_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tracks = pl.concat(
        [highway_tracks(n_agents=4, n_frames=30, episode_id=f"ep{k}", seed=k) for k in range(3)]
    )
    path = tmp_path / "tracks.parquet"
    write_tracks(tracks, path)
    out = tmp_path / "table.json"
    argv = ["evaluate", "--tracks", str(path), "--labels", str(sim_folder), "--models", "lr"]
    argv += ["--folds", "3", "--no-tune", "--permutations", "0", "--json", str(out), "--no-mlflow"]
    assert main(argv) == 0
    payload = json.loads(out.read_text())
    assert payload["class_counts"] == {"aggressive": 6, "conservative": 6}
    assert "weighted acc" in capsys.readouterr().out
