"""``scripts/detect_report.py``'s per-crossing table, whose figures docs/DETECTION.md reports:
the move across the flow against the hand-built scene's own geometry, the nearest detection
against hand-placed events."""

from __future__ import annotations

import math
from types import ModuleType

import numpy as np
import polars as pl
import pytest

from detect.scenes import LANE, lane_change_scene, smooth_step
from detect.scripts import load_script


@pytest.fixture(scope="module")
def report() -> ModuleType:
    return load_script("detect_report")


def _events(times: list[float], style: str = "lane_change", agent: str = "lc") -> pl.DataFrame:
    return pl.DataFrame(
        {"episode_id": "ep", "agent_id": agent, "style": style, "t": times},
        schema_overrides={"t": pl.Float64},
    )


@pytest.mark.parametrize("angle", [0.0, 2.0])
def test_the_move_across_the_flow_is_the_scenes_own(report: ModuleType, angle: float) -> None:
    # lc moves one lane (3.5 m) to the left from 4.5 s to 7.5 s; the reference interval is a
    # part of it, 5.25-6.75 s: the half-cosine covers 3.5 * (s(6.75) - s(5.25)) of it
    tracks, t_cross = lane_change_scene(angle=angle)
    lo, hi = 5.25, 6.75
    confirmed = pl.DataFrame(
        {"episode_id": ["ep"], "agent_id": ["lc"], "t_ref": [t_cross], "t_start": [lo]}
    ).with_columns(pl.lit(hi).alias("t_end"))
    runs = {
        "near": _events([1.0, t_cross + 0.4, t_cross + 2.0]),
        "late": _events([t_cross - 1.3]),
        "none": _events([t_cross], agent="a"),
        "other_style": _events([t_cross], style="overtaking"),
    }
    (row,) = report.crossings(report.lateral_signal(tracks), confirmed, runs)
    span = smooth_step(np.array([lo, hi]), 4.5, 3.0)
    assert row.across_flow_m == pytest.approx(LANE * (span[1] - span[0]), abs=0.05)
    assert row.nearest["near"] == pytest.approx(0.4)
    assert row.nearest["late"] == pytest.approx(-1.3)
    assert row.nearest["none"] is None and row.nearest["other_style"] is None
    assert row.found("near") and not row.found("late") and not row.found("none")


def test_detections_are_true_false_or_left_out_as_precision_counts(
    report: ModuleType,
) -> None:
    # lc changes lanes from 4.5 s to 7.5 s; a detection is true within 1.5 s of a confirmed
    # crossing of the vehicle, left out within 1.5 s of an unconfirmed switch only, else false
    tracks, t_cross = lane_change_scene()
    ev = _events([t_cross]).with_columns(pl.lit(4.5).alias("t_start"), pl.lit(7.5).alias("t_end"))

    def refs(times: list[float]) -> pl.DataFrame:
        return pl.DataFrame(
            {"episode_id": ["ep"] * len(times), "agent_id": ["lc"] * len(times), "t_ref": times},
            schema={"episode_id": pl.String, "agent_id": pl.String, "t_ref": pl.Float64},
        )

    none, near, far = refs([]), refs([t_cross + 1.4]), refs([t_cross + 1.6])
    cases = ((none, none, [False]), (near, none, [True]), (none, near, []), (far, near, []))
    for confirmed, ambiguous, truth in cases:
        rows = report.counted_detections(
            tracks, report.lateral_signal(tracks), ev, confirmed, ambiguous
        )
        assert [r.true for r in rows] == truth
    (row,) = report.counted_detections(tracks, report.lateral_signal(tracks), ev, far, none)
    assert row.across_flow_m == pytest.approx(LANE, abs=0.05)
    assert row.cut is False and row.track_turn_deg == pytest.approx(0.0, abs=1.0)
    # the track ends at 7.6 s, inside the detector's 0.3 s edge of the move's end: cut
    trimmed = tracks.filter((pl.col("agent_id") != "lc") | (pl.col("t") <= 7.6 + 1e-9))
    (row,) = report.counted_detections(trimmed, report.lateral_signal(trimmed), ev, none, none)
    assert row.cut is True


NO_REFS = pl.DataFrame(schema={"episode_id": pl.String, "agent_id": pl.String, "t_ref": pl.Float64})


@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["left", "right"])
def test_the_track_turn_is_its_headings_change(report: ModuleType, sign: float) -> None:
    # lc drives 5 s along +x at 10 m/s, a quarter circle of R = 20 m to the left (right),
    # then straight on along +y (-y): its track turns +90° (-90°)
    t = np.arange(0.0, 12.0 + 1e-9, 0.1)
    v, r, t0 = 10.0, 20.0, 5.0
    t1 = t0 + (math.pi / 2) * r / v
    phi = np.clip(v * (t - t0) / r, 0.0, math.pi / 2)
    x = np.where(t < t0, v * t, v * t0 + r * np.sin(phi))
    y = r * (1.0 - np.cos(phi)) + v * np.clip(t - t1, 0.0, None)
    tracks = pl.DataFrame(
        {"episode_id": "ep", "frame": np.arange(t.size), "t": t, "agent_id": "lc",
         "x": x, "y": sign * y}
    )  # fmt: skip
    ev = _events([2.0]).with_columns(pl.lit(1.0).alias("t_start"), pl.lit(3.0).alias("t_end"))
    (row,) = report.counted_detections(tracks, report.lateral_signal(tracks), ev, NO_REFS, NO_REFS)
    assert row.track_turn_deg == pytest.approx(sign * 90.0, abs=2.0)
    # a track of ten frames has nine moving steps: too few for a turn
    short = tracks.filter(pl.col("t") <= 0.9 + 1e-9)
    ev = _events([0.5]).with_columns(pl.lit(0.2).alias("t_start"), pl.lit(0.8).alias("t_end"))
    (row,) = report.counted_detections(short, report.lateral_signal(short), ev, NO_REFS, NO_REFS)
    assert row.track_turn_deg is None
