"""The live kinematic detector == the batch detector on a causal flow frame, on the same tracks."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from stylepredict.detection import DetectParams, detect
from stylepredict.detection.lane_change import LaneChangeParams
from stylepredict.detection.schema import EVENT_STYLES, events_frame
from stylepredict.live import Event, LiveParams, Session
from stylepredict.live.kinematic import LIVE_MAX_STRETCH_S, Kinematic, causal_params
from stylepredict.live.replay import tracks_frames
from stylepredict.live.synthetic import highway_traffic, ring_traffic

TOL = 1e-9  # [s], [score units]: the batch sums run over the whole table (cumulative sums)
KEY = ["episode_id", "agent_id", "style", "t"]


def live_events(
    tracks: pl.DataFrame, params: DetectParams | None = None, until: int | None = None
) -> list[Event]:
    """Every event of a live run over ``tracks`` (frames up to ``until``; then no finish)."""
    session = Session(LiveParams(forget_after_s=1e9), [Kinematic(params or DetectParams())])
    out: list[Event] = []
    for f in tracks_frames(tracks):
        if until is not None and f.frame > until:
            return out
        session.push(f)
        out += session.last_events
    return out + session.finish()


def as_table(events: list[Event]) -> pl.DataFrame:
    return events_frame(
        [
            {
                "episode_id": e.episode_id, "agent_id": e.agent_id, "style": e.style, "t": e.t,
                "t_start": e.t_start, "t_end": e.t_end, "score": e.score,
                "direction": e.direction or None, "detector": e.detector,
                "other_agent_id": e.other_agent_id or None,
            }
            for e in events
        ]
    )  # fmt: skip


def assert_same(live: pl.DataFrame, batch: pl.DataFrame) -> None:
    live, batch = live.sort(KEY), batch.sort(KEY)
    assert live.height == batch.height
    for col in ("episode_id", "agent_id", "style", "direction", "detector", "other_agent_id"):
        assert live[col].to_list() == batch[col].to_list(), col
    for col in ("t", "t_start", "t_end", "score"):
        a, b = live[col].to_numpy(), batch[col].to_numpy()
        assert np.allclose(a, b, rtol=TOL, atol=TOL), (col, np.max(np.abs(a - b)))


@pytest.mark.parametrize(
    ("seed", "heading", "params"),
    [
        (3, 30.0, DetectParams()),
        (7, -110.0, DetectParams(lane_change=LaneChangeParams(v_on=0.3, min_displacement_m=1.2))),
    ],
)
def test_live_equals_batch_causal_detector(seed: int, heading: float, params: DetectParams) -> None:
    tracks = highway_traffic(
        n_agents=24, duration_s=50.0, seed=seed, lane_changes_per_min=4.0, heading_deg=heading
    )
    live = as_table(live_events(tracks, params))
    batch = detect(tracks, detector="kinematic", params=causal_params(params))
    assert_same(live, batch)
    # the scene exercises every decision, and causal is not the offline detector
    counts = dict(batch["style"].value_counts().iter_rows())
    assert all(counts.get(s, 0) > 0 for s in EVENT_STYLES), counts
    offline = detect(tracks, detector="kinematic", params=params)
    assert not np.array_equal(
        offline.filter(pl.col("style") == "lane_change")["t"].to_numpy(),
        batch.filter(pl.col("style") == "lane_change")["t"].to_numpy(),
    )


def test_events_are_decided_after_their_evidence_and_ignore_the_future() -> None:
    tracks = highway_traffic(n_agents=18, duration_s=40.0, seed=11, lane_changes_per_min=4.0)
    full = live_events(tracks)
    assert len(full) > 50
    for e in full:
        assert e.t_start <= e.t <= e.t_fired + 1e-9, e
        assert e.t_end <= e.t_fired + 1e-9, e
    # a run cut at frame 250 fires, up to then, exactly what the full run fired by then
    cut = live_events(tracks, until=250)
    before = [e for e in full if e.t_fired <= 25.0 + 1e-9]
    assert_same(as_table(cut), as_table(before))


def test_rotation_and_translation_change_no_event() -> None:
    a = highway_traffic(n_agents=15, duration_s=30.0, seed=2, heading_deg=0.0)
    b = highway_traffic(n_agents=15, duration_s=30.0, seed=2, heading_deg=143.0).with_columns(
        pl.col("x") + 1234.5, pl.col("y") - 987.0
    )
    ea, eb = as_table(live_events(a)), as_table(live_events(b))
    assert ea.height > 10
    assert ea.select("agent_id", "style").rows() == eb.select("agent_id", "style").rows()
    assert np.allclose(ea["t"].to_numpy(), eb["t"].to_numpy(), atol=1e-6)


def test_state_follows_the_agents_in_view() -> None:
    """Agents leaving the scene are forgotten by the detector too: its state, the pairs and
    the rings stay bounded by the agents in view, not by the drive's length."""
    tracks = highway_traffic(n_agents=30, duration_s=60.0, seed=4, churn=0.8)
    det = Kinematic()
    session = Session(LiveParams(forget_after_s=1.0), [det])
    peak_slots = 0
    for f in tracks_frames(tracks):
        session.push(f)
        assert set(det.slot_of) == set(session._slot_of)
        assert set(det.lanes.agents) <= set(det.slot_of)
        assert all(a in det.id_of and b in det.id_of for a, b in det.crossings)
        peak_slots = max(peak_slots, len(det.slot_of))
    assert session.counters.forgotten > 10
    assert det.flow.capacity <= 2 * max(peak_slots, 64)
    assert det.flow.depth == det.flow.depth_default


def test_endless_drift_keeps_no_rows_and_still_equals_batch() -> None:
    """On a tight ring road the causal flow frame lags the curve, so every agent drifts across
    it for the whole drive: stretches longer than ``max_stretch_s`` are dropped (the batch
    decision drops them too) and the rings keep their default depth."""
    tracks = ring_traffic(n_agents=12, duration_s=60.0, seed=1, churn=0.0, dropout=False)
    det = Kinematic()
    session = Session(LiveParams(forget_after_s=1e9), [det])
    events: list[Event] = []
    longest = 0
    for f in tracks_frames(tracks):
        session.push(f)
        events += session.last_events
        longest = max(
            [longest, *(c.e - c.s + 1 for st in det.lanes.agents.values() if (c := st.open))]
        )
        assert det.flow.depth == det.flow.depth_default
    events += session.finish()
    assert longest * 0.1 > LIVE_MAX_STRETCH_S  # the scene does drift that long
    assert_same(as_table(events), detect(tracks, detector="kinematic", params=causal_params()))


def test_live_merges_the_crossings_of_one_noisy_pass_as_the_batch_does() -> None:
    from stylepredict.engine.noise import add_position_noise

    # position noise without velocities: slow passes cross zero several times, and both
    # detectors must make one overtake of each transit (overtaking.DEFAULT_HYSTERESIS_M)
    clean = highway_traffic(n_agents=24, duration_s=50.0, seed=5, lane_changes_per_min=2.0)
    tracks = add_position_noise(clean, 0.3, seed=2).with_columns(
        pl.lit(None, dtype=pl.Float64).alias("vx"), pl.lit(None, dtype=pl.Float64).alias("vy")
    )
    live = as_table(live_events(tracks))
    batch = detect(tracks, detector="kinematic", params=causal_params())
    assert_same(live, batch)
    from stylepredict.detection.overtaking import OvertakingParams

    every = DetectParams(overtaking=OvertakingParams(hysteresis_m=0.0))
    split = detect(tracks, detector="kinematic", params=causal_params(every))
    n = batch.filter(pl.col("style") == "overtaking").height
    assert split.filter(pl.col("style") == "overtaking").height > n > 0  # merges happened
    assert_same(as_table(live_events(tracks, every)), split)


def test_live_equals_batch_with_noise_and_dropped_frames() -> None:
    # a dropped frame starts a new run; with noise, a move in its first rows has a causal turn
    # span too short for a heading at each end, which the batch veto read from the rows before
    # the run (another run, or another agent) and the live one from an empty window
    from stylepredict.engine.noise import add_position_noise

    clean = highway_traffic(n_agents=24, duration_s=40.0, seed=0, lane_changes_per_min=2.0)
    keep = pl.Series(np.random.default_rng(0).random(clean.height) > 0.01)
    tracks = add_position_noise(clean, 0.4, seed=0).filter(keep)
    assert_same(
        as_table(live_events(tracks)), detect(tracks, detector="kinematic", params=causal_params())
    )
