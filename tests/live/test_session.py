"""The Session API on a scene with one known aggressive driver."""

from __future__ import annotations

import numpy as np
import polars as pl

from stylepredict.engine.styles import STYLES
from stylepredict.examples import example_episode
from stylepredict.live import Frame, Session


def test_push_accepts_tracks_rows_and_returns_one_behaviour_per_agent_in_order() -> None:
    tracks, _ = example_episode(duration_s=12.0)
    s = Session()
    last = []
    for _, rows in tracks.sort("frame").group_by("frame", maintain_order=True):
        rows = rows.sample(fraction=1.0, shuffle=True, seed=1)  # any row order
        last = s.push(rows)
        assert [b.agent_id for b in last] == rows["agent_id"].to_list()
    assert s.counters.frames == tracks["frame"].n_unique()
    assert s.agents_in_view == tracks["agent_id"].n_unique()
    for b in last:
        assert set(b.sle) == set(b.sie) == set(STYLES)
        assert all(b.sle_max[st] >= b.sle[st] for st in STYLES)


def test_the_aggressive_driver_scores_highest_by_the_end() -> None:
    tracks, _ = example_episode(duration_s=30.0)
    s = Session()
    last = []
    for _, rows in tracks.sort("frame").group_by("frame", maintain_order=True):
        last = s.push(rows)
    by_p = sorted(last, key=lambda b: b.p_aggressive, reverse=True)
    assert by_p[0].agent_id == "aggressive"
    assert by_p[0].behavior == "aggressive"
    calm = [b for b in last if b.agent_id != "aggressive"]
    assert np.median([b.p_aggressive for b in calm]) < 0.5


def test_a_frame_of_arrays_and_an_empty_frame() -> None:
    s = Session()
    f = Frame(0, 0.0, [], np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0))
    assert s.push(f) == []
    out = s.push(
        Frame(1, 0.1, ["a", "b"], np.array([0.0, 5.0]), np.zeros(2), np.array([10.0, 12.0]),
              np.zeros(2))
    )  # fmt: skip
    assert [b.degree for b in out] == [0.0, 1.0]  # b is faster: a counts for b
    assert out[0].closeness == out[1].closeness == 1.0 / 5.0  # (n − 1) / Σ d, d = 5 m


def test_polars_frame_with_two_frames_is_refused() -> None:
    import pytest

    from stylepredict.live import LiveError

    rows = pl.DataFrame(
        {"episode_id": ["e", "e"], "frame": [0, 1], "t": [0.0, 0.1], "agent_id": ["a", "a"],
         "x": [0.0, 1.0], "y": [0.0, 0.0]}
    )  # fmt: skip
    with pytest.raises(LiveError, match="one frame number"):
        Session().push(rows)
