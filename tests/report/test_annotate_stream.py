"""``annotate`` streams: blocks of frames give the whole-log output; what it holds is a block."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from mcap.reader import make_reader

from stylepredict.engine.features import EngineParams
from stylepredict.engine.windowed import margin_frames
from stylepredict.report.annotate import annotate_log

ONE_BLOCK = 10**9  # frames: the whole log in one block


def _records(path: Path) -> tuple[list[tuple[str, int, int, bytes]], list[tuple[str, dict]]]:
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        messages = [
            (c.topic, m.log_time, m.publish_time, m.data) for _, c, m in reader.iter_messages()
        ]
        metadata = [(r.name, dict(r.metadata)) for r in reader.iter_metadata()]
    return messages, metadata


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

    out = tmp_path_factory.mktemp("stream")
    episode = simulate_episode(ScenarioConfig(vehicles=10, lanes=3, duration=45.0), 3)
    return Path(episode.write(out)["mcap"])


def test_blocks_give_the_whole_log_output(sim_log: Path, tmp_path: Path) -> None:
    whole = annotate_log(sim_log, tmp_path / "whole.mcap", block_frames=ONE_BLOCK)
    blocks = annotate_log(sim_log, tmp_path / "blocks.mcap", block_frames=1)
    assert whole.blocks == 1
    assert blocks.blocks >= 4  # 450 frames in blocks of the margin (~110 frames)
    assert _records(tmp_path / "blocks.mcap") == _records(tmp_path / "whole.mcap")
    assert (blocks.event_markers, blocks.agent) == (whole.event_markers, whole.agent)
    assert whole.event_markers > 0  # the comparison covers event markers too
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocks.mcap", "whole.mcap"]


def _straight_log(path: Path, frames: int) -> Path:
    from stylepredict.ingest.writer import write_tracks_mcap
    from stylepredict.tracks import conform_tracks

    f = np.arange(frames)
    tracks = pl.concat(
        pl.DataFrame(
            {
                "episode_id": "straight",
                "frame": f,
                "t": f / 10.0,
                "agent_id": f"v{a}",
                "x": 9.0 * a + (18.0 + a) * f / 10.0,
                "y": np.full(frames, 3.5 * (a % 3)),
                "vx": np.full(frames, 18.0 + a),
                "vy": np.zeros(frames),
            }
        )
        for a in range(8)
    )
    return write_tracks_mcap(conform_tracks(tracks), path)


def test_rows_held_do_not_grow_with_the_log(tmp_path: Path) -> None:
    held, blocks = [], []
    for frames in (500, 2000):
        log = _straight_log(tmp_path / f"s{frames}.mcap", frames)
        result = annotate_log(log, tmp_path / f"a{frames}.mcap", block_frames=200)
        held.append(result.largest_block_rows)
        blocks.append(result.blocks)
        assert result.behavior_messages == frames
    assert held[0] == held[1] == 200 * 8  # one block of 200 frames of 8 agents
    assert blocks == [3, 10]
    assert margin_frames(EngineParams(), 10.0) < 200
