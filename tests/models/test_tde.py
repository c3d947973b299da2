"""TDE protocol on hand-built windows: chance references, event times, flat and censored cases."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stylepredict.evaluation.annotations import (
    group_maneuvers,
    read_annotations,
    validate_annotations,
)
from stylepredict.evaluation.tde import (
    REASON_FLAT,
    tde_json,
    tde_per_maneuver,
    tde_summary,
)

RATE = 10.0  # [Hz]


def _series(peaks: dict[tuple[str, str], int | None], n: int = 200) -> pl.DataFrame:
    """Per agent an SLE series over frames 0..n-1 with one peak (None: flat zero)."""
    parts = []
    for (ep, agent), peak in peaks.items():
        sle = np.zeros(n)
        if peak is not None:
            sle[peak] = 1.0
        parts.append(
            pl.DataFrame(
                {
                    "episode_id": [ep] * n,
                    "agent_id": [agent] * n,
                    "frame": np.arange(n, dtype=np.int32),
                    "sle_sudden_lane_change": sle,
                }
            )
        )
    return pl.concat(parts)


def _ann(rows: list[tuple], events: list[float | None] | None = None) -> pl.DataFrame:
    """rows: (annotator, episode, agent, start, end)."""
    return validate_annotations(
        pl.DataFrame(
            {
                "annotator": [r[0] for r in rows],
                "episode_id": [r[1] for r in rows],
                "agent_id": [r[2] for r in rows],
                "style": ["SLC"] * len(rows),
                "start_frame": [r[3] for r in rows],
                "end_frame": [r[4] for r in rows],
                "event_frame": events if events is not None else [None] * len(rows),
            },
            schema_overrides={"event_frame": pl.Float64},
        )
    )


def test_random_detector_scores_its_chance_reference() -> None:
    # 400 maneuvers, each agent's peak at a uniformly random frame of its window [60, 120]
    rng = np.random.default_rng(3)
    peaks = {("e", f"a{i}"): int(rng.integers(60, 121)) for i in range(400)}
    ann = _ann([("x", "e", f"a{i}", 80, 100) for i in range(400)])
    per = tde_per_maneuver(_series(peaks), ann, rate=RATE, pad_s=2.0)
    assert per["scored"].all()
    # exact expectation of |U - 90| / 10 for U uniform on 60..120, computed by hand
    exact = np.abs(np.arange(60, 121) - 90).mean() / RATE
    np.testing.assert_allclose(per["random_s"].to_numpy(), exact)
    err = per["tde_s"].to_numpy()
    assert abs(err.mean() - exact) < 4 * err.std() / np.sqrt(err.size)
    within = (np.abs(np.arange(60, 121) - 90) <= 10).mean()
    np.testing.assert_allclose(per["random_within_1s"].to_numpy(), within)
    # an unclipped window is centred on E[T]: the centre reference scores 0 there
    np.testing.assert_allclose(per["centre_s"].to_numpy(), 0.0, atol=1e-9)


def test_detector_at_the_event_scores_zero_and_event_time_is_the_reference() -> None:
    # interval [80, 100] (E[T] = 90) with the crossing at frame 95
    ann = _ann([("geometry", "e", "a", 80, 100)], events=[95.0])
    per = tde_per_maneuver(_series({("e", "a"): 95}), ann, rate=RATE)
    row = per.row(0, named=True)
    assert row["reference"] == "event" and row["reference_frame"] == 95.0
    assert row["tde_s"] == 0.0 and row["signed_s"] == 0.0
    assert row["centre_s"] == pytest.approx(0.5)  # window [60, 120], centre 90
    early = tde_per_maneuver(_series({("e", "a"): 85}), ann, rate=RATE).row(0, named=True)
    assert early["signed_s"] == pytest.approx(-1.0) and early["tde_s"] == pytest.approx(1.0)


def test_flat_window_is_unscored_with_its_reason() -> None:
    ann = _ann([("x", "e", "a", 80, 100), ("x", "e", "b", 80, 100)])
    per = tde_per_maneuver(_series({("e", "a"): None, ("e", "b"): 90}), ann, rate=RATE)
    flat = per.filter(pl.col("agent_id") == "a").row(0, named=True)
    assert not flat["scored"] and flat["reason"] == REASON_FLAT and flat["tde_s"] is None
    summary = tde_summary(per).filter(pl.col("style") == "sudden_lane_change").row(0, named=True)
    assert summary["n_scored"] == 1 and summary["n_unscored"] == 1
    assert REASON_FLAT in summary["unscored_reasons"]


def test_one_annotators_touching_intervals_are_not_merged() -> None:
    ann = _ann(
        [
            ("sim", "e", "a", 20, 40),
            ("sim", "e", "a", 41, 60),  # touches the first: still its own maneuver
            ("bob", "e", "a", 38, 58),  # another annotator overlapping: joins one of them
        ]
    )
    maneuvers = group_maneuvers(ann)
    assert len(maneuvers) == 2
    assert sorted(len(m["intervals"]) for m in maneuvers) == [1, 2]
    assert all(len(set(m["annotators"])) == len(m["annotators"]) for m in maneuvers)


def test_peer_reference_and_censoring() -> None:
    # a performs the maneuver; b and c do not: their peaks in a's window are the peer reference
    ann = _ann([("x", "e", "a", 80, 100), ("x", "e", "d", 5, 15)])
    peaks = {("e", "a"): 90, ("e", "b"): 70, ("e", "c"): 110, ("e", "d"): 10}
    per = tde_per_maneuver(_series(peaks), ann, rate=RATE).sort("agent_id")
    a = per.row(0, named=True)
    assert a["n_peers"] == 2 and a["peer_s"] == pytest.approx((2.0 + 2.0) / 2)
    assert a["peer_within_1s"] == 0.0
    assert not a["censored"]
    d = per.row(1, named=True)
    assert d["censored"]  # starts 0.5 s after the track's first frame
    assert d["window_start"] == 0  # window clipped to the track
    assert d["centre_s"] == pytest.approx(abs((0 + 35) / 2 - 10) / RATE)
    summary = tde_summary(per).filter(pl.col("style") == "overall").row(0, named=True)
    assert summary["n_censored"] == 1 and summary["n_uncensored"] == 1
    entries = {e["style"]: e for e in tde_json(tde_summary(per))}
    assert set(entries) == {"sudden_lane_change", "overall"}
    assert entries["sudden_lane_change"]["mean_abs_s"] == pytest.approx(0.0, abs=1e-9)


def test_lane_change_event_table_is_read_with_event_frames(tmp_path: Path) -> None:
    path = tmp_path / "lane_changes.csv"
    path.write_text(
        "episode_id,agent_id,t_cross,t_start,t_end,from_lane,to_lane,direction,confirmed,flags\n"
        "e,7,3.25,2.0,4.5,1,2,left,True,\n"
        "e,8,1.0,0.5,1.5,1,2,left,False,marginal\n"
    )
    ann = read_annotations(path, rate=RATE)
    assert ann.height == 1  # unconfirmed switches are not lane changes
    row = ann.row(0, named=True)
    assert (row["start_frame"], row["end_frame"], row["event_frame"]) == (20, 45, 32.5)
    assert row["annotator"] == "lane_geometry" and row["style"] == "sudden_lane_change"
