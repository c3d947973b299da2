"""Weaving from alternating lane changes, and overspeeding against the flow or a posted limit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl

from detect.scenes import LANE, scene, smooth_step
from stylepredict.cli import main
from stylepredict.detection import DetectParams, detect
from stylepredict.detection.overspeeding import OverspeedingParams
from stylepredict.detection.weaving import weaving_events


def _lc(t: float, direction: str) -> dict[str, object]:
    return {
        "episode_id": "e",
        "agent_id": "a",
        "style": "lane_change",
        "t": t,
        "t_start": t - 1.0,
        "t_end": t + 1.0,
        "direction": direction,
        "detector": "kinematic",
        "score": 3.5,
    }


def test_weaving_needs_alternating_changes_within_the_window() -> None:
    rows = weaving_events([_lc(2.0, "left"), _lc(5.0, "right"), _lc(20.0, "left")])
    assert len(rows) == 1
    assert rows[0]["t"] == 3.5 and rows[0]["score"] == 2.0
    assert rows[0]["t_start"] == 1.0 and rows[0]["t_end"] == 6.0
    assert weaving_events([_lc(2.0, "left"), _lc(5.0, "left")]) == []
    assert weaving_events([_lc(2.0, "left"), _lc(12.0, "right")]) == []


def test_weaving_scene_left_then_right() -> None:
    t = np.arange(121) / 10.0
    move = LANE * (smooth_step(t, 2.0, 2.5) - smooth_step(t, 6.0, 2.5))
    vehicles = {
        "w": (0.0, 15.0, 0.0, move),
        "a": (20.0, 15.0, 0.0, None),
        "b": (-18.0, 15.0, 0.0, None),
        "c": (-10.0, 15.0, LANE, None),
        "d": (28.0, 15.0, LANE, None),
    }
    events = detect(scene(vehicles))
    lc = events.filter(pl.col("style") == "lane_change")
    assert lc["direction"].to_list() == ["left", "right"]
    assert np.allclose(lc["t"].to_numpy(), [3.25, 7.25], atol=0.1)
    weave = events.filter(pl.col("style") == "weaving")
    assert weave.height == 1 and weave["agent_id"][0] == "w"


def _speeder_scene() -> pl.DataFrame:
    # "fast" drives 15 m/s, then 28 m/s from t = 3 s to t = 8 s, then 15 m/s again
    t = np.arange(121) / 10.0
    v = np.where((t >= 3.0) & (t < 8.0), 28.0, 15.0)
    s_fast = np.concatenate([[0.0], np.cumsum(v[:-1] * 0.1)])
    vehicles = {
        k: (s0, 15.0, d0, None) for k, s0, d0 in [("a", 10, 0), ("b", -10, 0), ("c", 0, LANE)]
    }
    base = scene(vehicles)
    fast = base.filter(pl.col("agent_id") == "a").with_columns(
        pl.lit("fast").alias("agent_id"), pl.Series("x", s_fast), pl.lit(-LANE).alias("y")
    )
    return pl.concat([base, fast])


def test_overspeeding_against_the_flow() -> None:
    events = detect(_speeder_scene()).filter(pl.col("style") == "overspeeding")
    assert events["agent_id"].to_list() == ["fast"]
    # the speed chord (± 0.5 s) crosses the thresholds within half a second of the step
    assert abs(events["t"][0] - 3.0) <= 0.5
    assert abs(events["t_end"][0] - 8.0) <= 0.6


def test_overspeeding_against_a_posted_limit() -> None:
    params = DetectParams(overspeeding=OverspeedingParams(speed_limit=14.0))
    events = detect(_speeder_scene(), params=params).filter(pl.col("style") == "overspeeding")
    # everyone drives above 14 m/s all along: one stretch per agent over the whole track
    assert sorted(events["agent_id"].to_list()) == ["a", "b", "c", "fast"]


def test_detect_takes_a_posted_speed_limit(tmp_path: Path, capsys) -> None:
    # the flow drives 15 m/s and "fast" 28 m/s from 3 s to 8 s: over the flow (by × 1.3 and
    # + 4 m/s) without a limit; given a posted limit of 14 m/s, everyone is over it all along
    src = tmp_path / "tracks.csv"
    _speeder_scene().select("episode_id", "agent_id", "t", "x", "y").write_csv(src)
    runs = {}
    for name, extra in (("flow", []), ("limit", ["--speed-limit", "14"])):
        out = tmp_path / f"{name}.parquet"
        args = ["detect", str(src), "-o", str(out), "--style", "overspeeding", *extra]
        assert main(args) == 0
        runs[name] = sorted(pl.read_parquet(out)["agent_id"].to_list())
    assert runs == {"flow": ["fast"], "limit": ["a", "b", "c", "fast"]}
    capsys.readouterr()
    # a bad limit, or a limit for the paper's detector (which has none), is refused before the
    # tracks are read: a table that cannot be read shows it
    junk = tmp_path / "junk.csv"
    junk.write_text("not,a,table\n")
    for limit, extra, want in (
        ("-3", [], "--speed-limit must be a speed > 0 m/s, got -3.0"),
        ("inf", [], "got inf"),
        ("nan", [], "got nan"),
        ("14", ["--detector", "paper"], "the paper detector reads overspeeding off its SLE"),
    ):
        out = tmp_path / "x.parquet"
        bad = ["detect", str(junk), "-o", str(out), "--speed-limit", limit, *extra]
        assert main(bad) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and want in err[0], err
        assert not out.exists()
