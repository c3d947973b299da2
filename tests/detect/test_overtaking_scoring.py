"""Overtaking on a hand-built pass, event scoring against hand-computed values, features, CLI."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from detect.scenes import LANE, lane_change_scene, scene
from stylepredict.cli import main
from stylepredict.detection import detect
from stylepredict.detection.features import event_features
from stylepredict.detection.schema import events_frame
from stylepredict.detection.scoring import (
    REFERENCE_SCHEMA,
    match_events,
    nearest_offsets,
    score_events,
)


@pytest.mark.parametrize("angle_deg", [0.0, 120.0])
def test_one_overtake_at_the_passing_moment(angle_deg: float) -> None:
    # A (20 m/s, lane 0) starts 30 m behind B (15 m/s, one lane to the left): passes at t = 6 s
    tracks = scene(
        {"A": (0.0, 20.0, 0.0, None), "B": (30.0, 15.0, LANE, None)},
        angle=math.radians(angle_deg),
    )
    ot = detect(tracks).filter(pl.col("style") == "overtaking")
    assert ot.height == 1
    row = ot.row(0, named=True)
    assert row["agent_id"] == "A" and row["other_agent_id"] == "B"
    assert abs(row["t"] - 6.0) <= 0.1
    assert row["direction"] == "right"  # B is on A's left: A passes on the right


def _slow_pass(extra_s: np.ndarray) -> pl.DataFrame:
    """A (10.5 m/s, lane 0) starts 8 m behind B (10 m/s, one lane to the left), plus
    ``extra_s`` along the road: without it A passes at t = 16 s."""
    t = np.arange(401) / 10.0
    rows = []
    for agent, s0, v, d, extra in (("A", 0.0, 10.5, 0.0, extra_s), ("B", 8.0, 10.0, LANE, 0.0)):
        s = s0 + v * t + extra
        rows += [("ep", k, float(t[k]), agent, float(s[k]), d) for k in range(len(t))]
    df = pl.DataFrame(rows, schema=["episode_id", "frame", "t", "agent_id", "x", "y"], orient="row")
    return df.with_columns(
        pl.col("frame").cast(pl.Int32),
        pl.lit(None, dtype=pl.Float64).alias("vx"),
        pl.lit(None, dtype=pl.Float64).alias("vy"),
    )


def test_a_jittering_slow_pass_is_one_overtake_at_the_middle_of_its_crossings() -> None:
    from stylepredict.detection import DetectParams
    from stylepredict.detection.overtaking import OvertakingParams

    t = np.arange(401) / 10.0
    tracks = _slow_pass(0.4 * np.sin(2 * np.pi * t))  # s crosses 0 three times near t = 16 s
    rel = (
        tracks.filter(pl.col("agent_id") == "A")["x"]
        - tracks.filter(pl.col("agent_id") == "B")["x"]
    ).to_numpy()
    up = np.flatnonzero((rel[:-1] <= 0) & (rel[1:] > 0))
    assert len(up) >= 2  # the scene does what it says
    crossings = t[up] + rel[up] / (rel[up] - rel[up + 1]) * 0.1
    ot = detect(tracks).filter(pl.col("style") == "overtaking")
    assert ot.height == 1
    assert ot["t"][0] == pytest.approx(0.5 * (crossings[0] + crossings[-1]), abs=1e-6)
    assert abs(ot["t"][0] - 16.0) <= 0.5
    # without the hysteresis every crossing is an overtake
    none = DetectParams(overtaking=OvertakingParams(hysteresis_m=0.0))
    assert detect(tracks, params=none).filter(pl.col("style") == "overtaking").height == len(up)


def test_falling_back_beyond_the_hysteresis_and_passing_again_is_two_overtakes() -> None:
    t = np.arange(401) / 10.0
    # A's lead over B: −8 m, up to +1 m at 18 s, back to −3 m at 26 s, then on to +8.5 m
    lead = np.interp(t, [0, 18, 26, 40], [-8.0, 1.0, -3.0, 8.5])
    tracks = _slow_pass(lead - (-8.0 + 0.5 * t))
    ot = detect(tracks).filter(pl.col("style") == "overtaking").sort("t")
    assert ot.height == 2
    # zero crossings of the piecewise-linear lead: 8 / 0.5 s after 0, 3 / (11.5 / 14) s after 26
    assert ot["t"].to_numpy() == pytest.approx([16.0, 26.0 + 3.0 * 14 / 11.5], abs=0.05)


def test_same_lane_follower_is_no_overtake() -> None:
    tracks = scene({"A": (0.0, 15.0, 0.0, None), "B": (20.0, 15.0, 0.0, None)})
    assert detect(tracks).filter(pl.col("style") == "overtaking").height == 0


def _refs(rows: list[tuple[str, str, str, float, float, float]]) -> pl.DataFrame:
    return pl.DataFrame(rows, schema=REFERENCE_SCHEMA, orient="row")


def _track(duration: float = 10.0) -> pl.DataFrame:
    t = np.arange(int(duration * 10) + 1) / 10.0
    return pl.DataFrame({"episode_id": "e", "agent_id": "a", "t": t})


def test_scoring_against_hand_computed_chance() -> None:
    tracks = _track()
    refs = _refs([("e", "a", "lane_change", 5.0, 4.0, 6.0)])
    exact = events_frame(
        [{"episode_id": "e", "agent_id": "a", "style": "lane_change", "t": 5.0, "detector": "x"}]
    )
    s = score_events(exact, refs, tracks, "lane_change")
    assert s.recall == 1.0 and s.median_abs_dt == 0.0 and s.precision == 1.0
    # window [2, 8]: 61 frames; 21 within 1 s; E|U − 5| = 2·(0.1+…+3.0)/61
    assert s.recall_random == pytest.approx(21 / 61)
    assert s.median_abs_dt_random == pytest.approx(2 * sum(k / 10 for k in range(1, 31)) / 61)
    assert s.median_abs_dt_centre == pytest.approx(0.0)
    # precision chance: frames within 1.5 s of 5.0 on a 101-frame track: 31
    assert s.precision_random == pytest.approx(31 / 101)


def test_scoring_counts_misses_as_infinitely_far() -> None:
    tracks = _track()
    refs = _refs(
        [("e", "a", "lane_change", 5.0, 4.0, 6.0), ("e", "a", "lane_change", 9.0, 8.5, 9.5)]
    )
    late = events_frame(
        [{"episode_id": "e", "agent_id": "a", "style": "lane_change", "t": 5.8, "detector": "x"}]
    )
    s = score_events(late, refs, tracks, "lane_change")
    assert s.recall == 0.5
    assert s.median_abs_dt == math.inf  # one of two missed: the median is the missing one
    assert s.median_abs_dt_matched == pytest.approx(0.8)


def test_nearest_offsets_are_the_matches_of_the_scoring() -> None:
    tracks = _track()
    refs = _refs(
        [("e", "a", "lane_change", 5.0, 4.0, 6.0), ("e", "a", "lane_change", 9.0, 8.5, 9.5)]
    )

    def at(*times: float) -> pl.DataFrame:
        rows = [
            {"episode_id": "e", "agent_id": "a", "style": "lane_change", "t": t, "detector": "x"}
            for t in times
        ]
        return events_frame(rows)

    # 3.1 and 5.4 lie in the first window [2, 8], 5.4 nearer; 9.0 is the second's own moment
    offsets = nearest_offsets(at(3.1, 5.4, 9.0), refs, tracks, "lane_change")
    assert offsets == pytest.approx([0.4, 0.0])
    # 1.5 lies outside the first window and 5.8 outside the second ([6.5, 10] on the track)
    offsets = nearest_offsets(at(1.5, 5.8), refs, tracks, "lane_change")
    assert offsets[0] == pytest.approx(0.8) and math.isnan(offsets[1])
    s = score_events(at(1.5, 5.8), refs, tracks, "lane_change")
    assert s.median_abs_dt_matched == pytest.approx(abs(offsets[0]))
    assert nearest_offsets(at(5.0), refs, tracks, "overtaking").size == 0


def test_match_rows_are_what_the_scoring_counts() -> None:
    # every outcome written by hand: a's windows are [2, 8] and [7, 10]; b's [1, 5]
    tracks = pl.concat([_track(), _track().with_columns(pl.lit("b").alias("agent_id"))])
    refs = _refs(
        [
            ("e", "a", "lane_change", 5.0, 4.0, 6.0),
            ("e", "a", "lane_change", 9.0, 9.0, 8.0),  # a moment (span reversed: none)
            ("e", "b", "lane_change", 3.0, 3.0, 3.0),
        ]
    ).with_columns(pl.Series("direction", ["left", "right", None], dtype=pl.String))
    ambiguous = _refs([("e", "b", "lane_change", 7.0, 7.0, 7.0)]).with_columns(
        pl.lit("right").alias("direction")
    )
    rows = [
        ("a", 5.4, "left"),  # 0.4 s after a's first: found, and true
        ("a", 2.5, "right"),  # in the first window but 2.5 s early, 4 s from any: false
        ("b", 4.5, None),  # 1.5 s after b's: outside recall (1 s), true for precision (1.5 s)
        ("b", 7.6, "left"),  # 0.6 s from the ambiguous 7.0: left out of precision
        ("c", 1.0, None),  # no reference of c at all: false
    ]
    events = events_frame(
        [
            {"episode_id": "e", "agent_id": a, "style": "lane_change", "t": t, "direction": d}
            | {"detector": "x"}
            for a, t, d in rows
        ]
    )
    tracks = pl.concat([tracks, _track().with_columns(pl.lit("c").alias("agent_id"))])
    m = match_events(events, refs, tracks, "lane_change", ambiguous=ambiguous)
    got_refs = m.filter(pl.col("kind") == "reference")
    assert got_refs.select("agent_id", "t_ref", "t_detect", "outcome").rows() == [
        ("a", 5.0, 5.4, "found"),
        ("a", 9.0, None, "none"),  # the window [7, 10] holds no detection of a
        ("b", 3.0, 4.5, "outside"),
    ]
    assert got_refs["dt"].to_list()[0] == pytest.approx(0.4)
    assert got_refs["direction_ref"].to_list() == ["left", "right", None]
    assert got_refs["direction_detected"].to_list() == ["left", None, None]
    det = m.filter(pl.col("kind") == "detection")  # in the events table's order (by time)
    assert det.select("agent_id", "t_detect", "t_ref", "outcome").rows() == [
        ("a", 2.5, 5.0, "false"),
        ("a", 5.4, 5.0, "true"),
        ("b", 4.5, 3.0, "true"),
        ("b", 7.6, 7.0, "ambiguous"),  # the ambiguous reference it is near
        ("c", 1.0, None, "false"),
    ]
    # the ambiguous row's side is its unconfirmed reference's
    assert det["direction_ref"].to_list() == ["left", "left", None, "right", None]
    s = score_events(events, refs, tracks, "lane_change", ambiguous=ambiguous)
    outcomes = m["outcome"].to_list()
    assert s.recall == pytest.approx(outcomes.count("found") / 3)
    assert s.n_precision_excluded == outcomes.count("ambiguous") == 1
    assert s.precision == pytest.approx(2 / 4)  # true of true and false: 2 of 4
    assert s.n_matched == 2  # found or outside: a detection in the window
    from stylepredict.errors import ConfigError

    with pytest.raises(ConfigError, match="≥ 0"):
        match_events(events, refs, tracks, "lane_change", recall_tol_s=-1.0)


def test_direction_agreement_counts_the_matches_that_state_a_direction() -> None:
    tracks = _track()
    refs = _refs(
        [("e", "a", "lane_change", 5.0, 4.0, 6.0), ("e", "a", "lane_change", 9.0, 8.5, 9.5)]
    )
    rows = [
        ("e", "a", "lane_change", 5.2, "left"),
        ("e", "a", "lane_change", 9.1, "left"),
        ("e", "a", "lane_change", 2.0, "right"),  # nearer no reference than the others
    ]
    events = events_frame(
        [
            {"episode_id": e, "agent_id": a, "style": st, "t": t, "direction": d, "detector": "x"}
            for e, a, st, t, d in rows
        ]
    )
    plain = score_events(events, refs, tracks, "lane_change")
    assert plain.n_direction == 0 and math.isnan(plain.direction_agreement)  # none stated
    with_dirs = refs.with_columns(pl.Series("direction", ["left", "right"]))
    s = score_events(events, with_dirs, tracks, "lane_change")
    assert (s.n_direction, s.direction_agreement) == (2, 0.5)
    unstated = with_dirs.with_columns(pl.Series("direction", ["left", None], dtype=pl.String))
    s = score_events(events, unstated, tracks, "lane_change")
    assert (s.n_direction, s.direction_agreement) == (1, 1.0)
    silent = events.with_columns(pl.lit(None, dtype=pl.String).alias("direction"))
    assert score_events(silent, with_dirs, tracks, "lane_change").n_direction == 0
    # the events in another order: each direction stays with its own detection
    s = score_events(events.reverse(), with_dirs, tracks, "lane_change")
    assert (s.n_direction, s.direction_agreement) == (2, 0.5)
    # a match in the window but more than the recall tolerance away states no agreement
    late = events.with_columns(pl.Series("t", [5.2, 10.0, 2.0]))  # 9 → 10: 1.0 s, still in
    assert score_events(late, with_dirs, tracks, "lane_change").n_direction == 2
    later = refs.with_columns(
        pl.Series("direction", ["left", "left"]), pl.Series("t_ref", [5.0, 8.6])
    )
    s = score_events(events, later, tracks, "lane_change")  # 9.1 is 0.5 s from 8.6: counted
    assert (s.n_direction, s.direction_agreement) == (2, 1.0)
    far = refs.with_columns(
        pl.Series("direction", ["left", "left"]), pl.Series("t_ref", [5.0, 7.9])
    )
    s = score_events(events, far, tracks, "lane_change")  # 9.1 is 1.2 s from 7.9: not
    assert (s.n_direction, s.recall) == (1, 0.5)


def test_event_features_count_and_rate() -> None:
    tracks, _ = lane_change_scene()
    events = detect(tracks)
    feats = event_features(events, tracks)
    lc = feats.filter(pl.col("agent_id") == "lc").row(0, named=True)
    n = events.filter((pl.col("agent_id") == "lc") & (pl.col("style") == "lane_change")).height
    assert lc["lane_change_count"] == n == 1
    assert lc["observed_s"] == pytest.approx(12.1)
    assert lc["lane_change_per_min"] == pytest.approx(60.0 / 12.1)
    assert feats.filter(pl.col("agent_id") == "a")["lane_change_count"][0] == 0


def test_cli_writes_events_and_fails_in_one_line(tmp_path: Path, capsys) -> None:
    tracks, t_cross = lane_change_scene()
    src = tmp_path / "tracks.parquet"
    tracks.write_parquet(src)
    out = tmp_path / "events.parquet"
    assert main(["detect", str(src), "-o", str(out)]) == 0
    ev = pl.read_parquet(out)
    assert abs(ev.filter(pl.col("style") == "lane_change")["t"][0] - t_cross) <= 0.1
    assert main(["detect", str(src), "-o", str(out), "--detector", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0]
    assert main(["detect", str(src), "-o", str(out), "--radius", "-1"]) == 2


def test_paper_detector_is_the_sle_argmax() -> None:
    from stylepredict.engine.features import style_series

    tracks, _ = lane_change_scene()
    ev = detect(tracks, detector="paper").filter(pl.col("style") == "overtaking")
    series = style_series(tracks, radius=20.0)
    for agent, t in ev.select("agent_id", "t").rows():
        part = series.filter(pl.col("agent_id") == agent)
        assert t == part["t"][int(np.argmax(part["sle_overtaking"].to_numpy()))]


@pytest.mark.parametrize(
    "kw",
    [
        {"hysteresis_m": -0.1},
        {"hysteresis_m": 6.0},  # above the 5 m margin: a transit could outlast the pass
        {"margin_m": 1.0},  # the default 2 m hysteresis above a smaller margin
        {"hysteresis_m": float("nan")},
    ],
)
def test_bad_hysteresis_is_refused_through_detect(kw: dict[str, float]) -> None:
    from stylepredict.detection import DetectParams
    from stylepredict.detection.overtaking import OvertakingParams
    from stylepredict.errors import ConfigError

    tracks = scene({"A": (0.0, 20.0, 0.0, None), "B": (30.0, 15.0, LANE, None)})
    with pytest.raises(ConfigError, match="hysteresis_m"):
        detect(tracks, params=DetectParams(overtaking=OvertakingParams(**kw)))
