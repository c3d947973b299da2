"""Recorded episodes: grid, determinism, velocities, sidecars, MCAP round trip through ingest."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from polars.testing import assert_frame_equal

from stylepredict.sim.maneuvers import MANEUVER_STYLES, MANEUVERS_SCHEMA
from stylepredict.sim.recorder import (
    LABELS_SCHEMA,
    ScenarioConfig,
    SimulationError,
    simulate_episode,
)
from stylepredict.tracks import DEFAULT_RATE_HZ, validate_tracks

CONFIG = ScenarioConfig(vehicles=7, lanes=3, aggressive_share=0.5, duration=6.0)


@pytest.fixture(scope="module")
def episode():
    return simulate_episode(CONFIG, seed=4)


def test_grid_and_schema(episode) -> None:
    tracks = episode.tracks
    assert tracks.height == 8 * 61  # 8 vehicles (7 + ego), frames 0..60 at 10 Hz
    assert CONFIG.record_rate == DEFAULT_RATE_HZ
    assert np.allclose(tracks["t"].to_numpy(), tracks["frame"].to_numpy() / 10.0, atol=0, rtol=0)
    validated, report = validate_tracks(tracks.drop("heading"))
    assert report.total == 0 and validated.height == tracks.height
    assert set(tracks["agent_id"].unique()) == set(episode.labels["agent_id"])
    assert dict(episode.labels.schema) == LABELS_SCHEMA
    assert dict(episode.maneuvers.schema) == MANEUVERS_SCHEMA
    assert set(episode.maneuvers["style"].unique()) <= set(MANEUVER_STYLES)
    assert set(episode.labels["behavior"]) <= {"aggressive", "conservative"}
    assert episode.labels.filter(pl.col("behavior") == "aggressive").height == 4  # round(0.5*8)


def test_same_seed_same_tracks_bit_for_bit(episode) -> None:
    again = simulate_episode(CONFIG, seed=4)
    for col in ("x", "y", "vx", "vy", "heading"):
        a = episode.tracks[col].to_numpy()
        b = again.tracks[col].to_numpy()
        assert a.tobytes() == b.tobytes(), col
    assert_frame_equal(episode.labels, again.labels)
    assert_frame_equal(episode.maneuvers, again.maneuvers)
    other = simulate_episode(CONFIG, seed=5)
    assert not np.array_equal(other.tracks["x"].to_numpy(), episode.tracks["x"].to_numpy())


def test_velocity_is_the_last_steps_displacement_rate() -> None:
    # Independent reference: record every integration step, then the velocity must equal the
    # backward difference of positions (what highway-env's integrator actually moved).
    config = ScenarioConfig(
        vehicles=7, lanes=3, aggressive_share=0.5, duration=6.0, simulation_frequency=10
    )
    ep = simulate_episode(config, seed=4)
    lateral_speeds = []
    for _, g in ep.tracks.sort("frame").group_by("agent_id"):
        x, y = g["x"].to_numpy(), g["y"].to_numpy()
        vx, vy = g["vx"].to_numpy(), g["vy"].to_numpy()
        np.testing.assert_allclose(vx[1:], np.diff(x) / 0.1, rtol=0, atol=1e-6)
        np.testing.assert_allclose(vy[1:], np.diff(y) / 0.1, rtol=0, atol=1e-6)
        lateral_speeds.append(np.abs(vy).max())
    assert max(lateral_speeds) > 0.5  # some lane change happened, so the check had teeth


def test_bad_config_is_a_clear_error() -> None:
    with pytest.raises(SimulationError, match="multiple of record_rate"):
        simulate_episode(ScenarioConfig(simulation_frequency=15), seed=0)
    with pytest.raises(SimulationError, match="aggressive_share"):
        simulate_episode(ScenarioConfig(aggressive_share=2.0), seed=0)


def _decode_mcap(path: Path) -> pl.DataFrame:
    rows = []
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, _, message, msg in reader.iter_decoded_messages():
            t = (message.log_time - 1_700_000_000_000_000_000) / 1e9
            for a in msg.agents:
                rows.append((round(t * 10), a.id, a.x, a.y, a.vx, a.heading, a.lane, a.label))
    return pl.DataFrame(
        rows,
        schema=["frame", "agent_id", "x", "y", "vx", "heading", "lane", "label"],
        orient="row",
    )


def test_written_files_decode_and_ingest(episode, tmp_path: Path) -> None:
    paths = episode.write(tmp_path)
    assert paths["mcap"].name == f"{episode.episode_id}.mcap"
    labels = pl.read_parquet(paths["labels"])
    maneuvers = pl.read_parquet(paths["maneuvers"])
    assert_frame_equal(labels, episode.labels)
    assert_frame_equal(maneuvers, episode.maneuvers)

    # 1) a library's own decoder (mcap_ros2)
    decoded = _decode_mcap(paths["mcap"]).sort("frame", "agent_id")
    expected = episode.tracks.sort("frame", "agent_id")
    assert decoded["x"].to_list() == expected["x"].to_list()
    assert decoded["heading"].to_list() == expected["heading"].to_list()
    assert decoded["lane"].to_list() == expected["lane"].to_list()
    cls = dict(zip(labels["agent_id"], labels["behavior"], strict=True))
    assert all(cls[a] == lab for a, lab in zip(decoded["agent_id"], decoded["label"], strict=True))

    # 2) the project's ingestion: same agent ids, same positions on the same grid
    from stylepredict.ingest import ingest_file

    ingested = ingest_file(paths["mcap"]).tracks.sort("frame", "agent_id")
    assert sorted(ingested["agent_id"].unique().to_list()) == sorted(labels["agent_id"].to_list())
    assert ingested["frame"].to_list() == expected["frame"].to_list()
    assert np.allclose(ingested["x"].to_numpy(), expected["x"].to_numpy(), rtol=0, atol=1e-9)
    assert np.allclose(ingested["y"].to_numpy(), expected["y"].to_numpy(), rtol=0, atol=1e-9)
