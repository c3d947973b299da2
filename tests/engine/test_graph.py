"""The accumulated neighbour relation against a brute-force loop (SPEC §2)."""

from __future__ import annotations

import numpy as np
import polars as pl
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from engine.reference import brute_force_accumulated_edges
from engine.strategies import episodes
from stylepredict.engine.graph import accumulated_edges, frame_edges, frame_layout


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


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tracks=episodes(max_frames=12), data=st.data())
def test_layout_speeds_equal_derive_velocities(tracks: pl.DataFrame, data: st.DataObject) -> None:
    """The layout's vectorised velocity fill is ``tracks.derive_velocities``, bit for bit."""
    from stylepredict.tracks import conform_tracks, derive_velocities

    if tracks.height:  # null out a random subset of the given velocities, per component
        for col in ("vx", "vy"):
            mask = data.draw(
                st.lists(st.booleans(), min_size=tracks.height, max_size=tracks.height)
            )
            tracks = tracks.with_columns(
                pl.when(pl.Series(mask)).then(None).otherwise(pl.col(col)).alias(col)
            )
    layout = frame_layout(tracks)
    want = derive_velocities(conform_tracks(tracks))
    want_speed = {
        (e, f, a): float(np.hypot(vx, vy))
        for e, f, a, vx, vy in want.select(
            "episode_id", "frame", "agent_id", "vx", "vy"
        ).iter_rows()
    }
    table = layout.table
    keys = list(
        zip(
            table["episode_id"].gather(layout.order).to_list(),
            table["frame"].gather(layout.order).to_list(),
            table["agent_id"].gather(layout.order).to_list(),
            strict=True,
        )
    )
    np.testing.assert_array_equal(layout.speed, np.array([want_speed[k] for k in keys]))
