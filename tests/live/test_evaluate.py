"""Pairing causal with offline events (``live.evaluate``), on hand-built tables."""

from __future__ import annotations

import json
import math

import polars as pl

from stylepredict.detection.schema import events_frame
from stylepredict.live import Event
from stylepredict.live.evaluate import events_table, lag_summary, lag_table
from stylepredict.live.messages import events_json


def ev(agent: str, style: str, t: float) -> dict[str, object]:
    return {
        "episode_id": "e", "agent_id": agent, "style": style, "t": t, "t_start": t - 1.0,
        "t_end": t + 1.0, "score": 1.0, "detector": "x",
    }  # fmt: skip


def test_pairs_nearest_first_one_to_one_within_the_limit() -> None:
    offline = events_frame(
        [ev("a", "lane_change", 10.0), ev("a", "lane_change", 12.0), ev("b", "overtaking", 5.0)]
    )
    causal = events_frame(
        [
            ev("a", "lane_change", 12.3),  # nearest to 12.0 (0.3), then 10.0 is left for 10.9
            ev("a", "lane_change", 10.9),
            ev("a", "lane_change", 30.0),  # nothing within 3 s
            ev("b", "lane_change", 5.0),  # another style: no pair
            ev("b", "overtaking", 1.5),  # 3.5 s away: no pair
        ]
    ).with_columns((pl.col("t") + 2.0).alias("t_fired"))
    lags = lag_table(causal, offline)
    assert lags.select("agent_id", "t_offline", "t_causal").rows() == [
        ("a", 10.0, 10.9),
        ("a", 12.0, 12.3),
    ]
    assert [round(v, 9) for v in lags["lag"]] == [0.9, 0.3]
    assert [round(v, 9) for v in lags["delay"]] == [2.0, 2.0]
    summary = {r["style"]: r for r in lag_summary(lags, causal, offline)}
    assert summary["lane_change"]["pairs"] == 2 and summary["lane_change"]["causal"] == 4
    assert math.isclose(float(summary["lane_change"]["median_lag_s"]), 0.6)
    assert summary["overtaking"]["pairs"] == 0


def test_live_events_as_a_table_and_as_json() -> None:
    e = Event("a", "overtaking", 3.0, 4.5, 2.0, "left", "kinematic", 2.0, 4.5, "b", "ep")
    p = Event("a", "sudden_lane_change", 1.0, 1.1, 0.1, "", "paper")  # no span: NaN
    table = events_table([e, p])
    assert table["t"].to_list() == [1.0, 3.0] and table["t_fired"].to_list() == [1.1, 4.5]
    assert table["other_agent_id"].to_list() == [None, "b"]
    doc = json.loads(events_json([e, p], 4.5))
    assert doc["events"][0]["other_agent_id"] == "b" and doc["events"][0]["t_end"] == 4.5
    assert "t_start" not in doc["events"][1]  # JSON has no NaN: a field without a value is left out
