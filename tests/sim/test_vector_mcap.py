"""The numpy MCAP writer writes write_tracks_mcap's bytes; ingest reads it back."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest

from stylepredict.ingest.writer import write_tracks_mcap
from stylepredict.sim.recorder import ScenarioConfig, simulate_episode
from stylepredict.sim.vector_mcap import write_sim_mcap


@pytest.fixture(scope="module")
def episode():
    return simulate_episode(
        ScenarioConfig(vehicles=11, lanes=3, aggressive_share=0.5, duration=5.0), 3, engine="vector"
    )


def _labels(episode) -> dict[str, str]:
    return dict(zip(episode.labels["agent_id"], episode.labels["behavior"], strict=True))


def test_bytes_equal_write_tracks_mcap(tmp_path: Path, episode) -> None:
    meta = {"seed": "3", "note": "ünïcode"}
    labels = _labels(episode)
    write_tracks_mcap(episode.tracks, tmp_path / "ref.mcap", labels=labels, metadata=meta)
    write_sim_mcap(episode.tracks, tmp_path / "fast.mcap", labels=labels, metadata=meta)
    assert (tmp_path / "fast.mcap").read_bytes() == (tmp_path / "ref.mcap").read_bytes()


def test_bytes_equal_with_odd_string_lengths(tmp_path: Path, episode) -> None:
    # Ids, types and labels of every length modulo 8 move the float64 fields' alignment.
    tracks = episode.tracks.with_columns(
        (pl.lit("agent-") + pl.col("agent_id") + pl.lit("x")).alias("agent_id"),
        pl.lit("truck").alias("agent_type"),
    )
    labels = {a: "c" * (k % 9) for k, a in enumerate(sorted(set(tracks["agent_id"])))}
    write_tracks_mcap(tracks, tmp_path / "ref.mcap", labels=labels, frame_id="odom")
    write_sim_mcap(tracks, tmp_path / "fast.mcap", labels=labels, frame_id="odom")
    assert (tmp_path / "fast.mcap").read_bytes() == (tmp_path / "ref.mcap").read_bytes()


def test_ragged_frames_fall_back_to_write_tracks_mcap(tmp_path: Path, episode) -> None:
    ragged = episode.tracks.filter(~((pl.col("agent_id") == "2") & (pl.col("frame") > 10)))
    write_tracks_mcap(ragged, tmp_path / "ref.mcap")
    write_sim_mcap(ragged, tmp_path / "fast.mcap")
    assert (tmp_path / "fast.mcap").read_bytes() == (tmp_path / "ref.mcap").read_bytes()


def test_duplicated_agent_falls_back(tmp_path: Path, episode) -> None:
    # Frame 0 lists agent "1" twice and agent "2" not at all: same row count, other agents.
    tracks = episode.tracks.with_columns(
        pl.when((pl.col("frame") == 0) & (pl.col("agent_id") == "2"))
        .then(pl.lit("1"))
        .otherwise(pl.col("agent_id"))
        .alias("agent_id")
    )
    write_tracks_mcap(tracks, tmp_path / "ref.mcap")
    write_sim_mcap(tracks, tmp_path / "fast.mcap")
    assert (tmp_path / "fast.mcap").read_bytes() == (tmp_path / "ref.mcap").read_bytes()


def test_ingest_reads_the_episode_back(tmp_path: Path, episode) -> None:
    from stylepredict.ingest import ingest_file

    paths = episode.write(tmp_path)
    result = ingest_file(paths["mcap"])
    tracks = result.tracks
    columns = ["frame", "agent_id", "x", "y", "vx", "vy", "lane"]
    back = tracks.sort("frame", "agent_id").select(columns)
    assert back.height == episode.tracks.height
    assert back.equals(episode.tracks.sort("frame", "agent_id").select(columns))


def test_two_episodes_are_refused(tmp_path: Path, episode) -> None:
    two = pl.concat(
        [episode.tracks, episode.tracks.with_columns(pl.lit("other").alias("episode_id"))]
    )
    with pytest.raises(ValueError, match="one episode"):
        write_sim_mcap(two, tmp_path / "x.mcap")
