"""The accumulated neighbour relation against a brute-force loop (SPEC §2)."""

from __future__ import annotations

import numpy as np
import polars as pl
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from engine.reference import brute_force_accumulated_edges
from engine.strategies import episodes
from stylepredict.graph import accumulated_edges, frame_edges, frame_layout


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tracks=episodes(), radius=st.sampled_from([5.0, 20.0, 35.0]))
def test_accumulated_edges_equals_brute_force(tracks: pl.DataFrame, radius: float) -> None:
    got = accumulated_edges(tracks, radius=radius)
    want = brute_force_accumulated_edges(tracks, radius)
    assert got.height == want.height
    assert (
        got.select("episode_id", "agent_i", "agent_j").rows()
        == want.select("episode_id", "agent_i", "agent_j").rows()
    )
    assert got["first_frame"].cast(pl.Int64).to_list() == want["first_frame"].to_list()
    np.testing.assert_allclose(
        got["distance"].to_numpy(), want["distance"].to_numpy(), rtol=0, atol=1e-12
    )
    assert (got["distance"] < radius).all()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tracks=episodes(), radius=st.sampled_from([5.0, 20.0]))
def test_frame_edges_are_the_pairs_within_radius(tracks: pl.DataFrame, radius: float) -> None:
    layout = frame_layout(tracks)
    rows_i, rows_j = frame_edges(layout, radius)
    want = set()
    for f in range(len(layout.offsets) - 1):
        s, e = layout.offsets[f], layout.offsets[f + 1]
        for i in range(s, e):
            for j in range(i + 1, e):
                dx = layout.x[i] - layout.x[j]
                dy = layout.y[i] - layout.y[j]
                if dx * dx + dy * dy < radius * radius:
                    want.add((i, j))
    got = list(zip(rows_i.tolist(), rows_j.tolist(), strict=True))
    assert len(got) == len(set(got))
    assert set(got) == want
    # frame order: the frame group index of every edge never decreases
    group = np.searchsorted(layout.offsets, rows_i, side="right")
    assert np.all(np.diff(group) >= 0)
