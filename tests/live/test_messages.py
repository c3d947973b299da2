"""The hand-written CDR encoders against mcap_ros2's encoder (bytes) and rosbags' decoder."""

from __future__ import annotations

import math

import numpy as np
from mcap_ros2._dynamic import serialize_dynamic

from stylepredict.engine.styles import STYLES
from stylepredict.ingest.cdr import RosTypes
from stylepredict.live import AgentBehavior, Frame
from stylepredict.live.messages import (
    BEHAVIOR_ARRAY,
    PREDICTOR,
    TRACKED_AGENT_ARRAY,
    Encoders,
    behavior_array_schema,
    tracked_agent_array_schema,
)

STAMP = 1_700_000_123_456_789_012  # [ns]


def behaviors() -> list[AgentBehavior]:
    out = []
    for k, agent in enumerate(["a", "long-agent-id-7", "é"]):
        v = 0.1 * (k + 1)
        out.append(
            AgentBehavior(
                "ep", agent, 3, 0.3, 1.5 + k, -2.0, v, 4.0 + k, v / 2, v * 3, v * 4,
                4.0, 0.5, 0.25, {s: v + i for i, s in enumerate(STYLES)},
                {s: v * i for i, s in enumerate(STYLES)}, {}, {},
                p_aggressive=[0.9, 0.2, math.nan][k], dominant_style=["OT", "", "W"][k],
            )
        )  # fmt: skip
    return out


def test_behavior_array_matches_the_reference_encoder_and_decodes() -> None:
    bs = behaviors()
    data = Encoders("odom").behavior(bs, "ep", STAMP)
    reference = serialize_dynamic(BEHAVIOR_ARRAY, behavior_array_schema())[BEHAVIOR_ARRAY]
    agents = []
    for b in bs:
        p = b.p_aggressive if math.isfinite(b.p_aggressive) else 0.0
        row = {"id": b.agent_id, "x": b.x, "y": b.y, "closeness": b.closeness,
               "degree": b.degree, "closeness_fit": b.closeness_fit, "degree_fit": b.degree_fit,
               "behavior": b.behavior, "p_aggressive": p, "p_conservative": 1 - p,
               "dominant_style": b.dominant_style}  # fmt: skip
        for s in STYLES:
            row[f"sle_{s}"], row[f"sie_{s}"] = b.sle[s], b.sie[s]
        agents.append(row)
    stamp = {"sec": STAMP // 10**9, "nanosec": STAMP % 10**9}
    ref = reference(
        {"header": {"stamp": stamp, "frame_id": "odom"}, "episode_id": "ep",
         "predictor": PREDICTOR, "agents": agents}
    )  # fmt: skip
    assert data == ref
    msg = RosTypes(BEHAVIOR_ARRAY, behavior_array_schema()).decode_cdr(data)
    assert [a.id for a in msg.agents] == ["a", "long-agent-id-7", "é"]
    assert msg.agents[1].sle_weaving == bs[1].sle["weaving"]
    assert [a.behavior for a in msg.agents] == ["aggressive", "conservative", ""]


def test_tracked_agent_array_decodes_with_the_ingest_decoder() -> None:
    frame = Frame(
        7, 0.7, ["x1", "y22"], np.array([1.0, 2.0]), np.array([3.0, 4.0]),
        np.array([5.0, np.nan]), np.array([6.0, np.nan]), "ep",
    )  # fmt: skip
    data = Encoders().agents(frame, STAMP)
    msg = RosTypes(TRACKED_AGENT_ARRAY, tracked_agent_array_schema()).decode_cdr(data)
    assert msg.header.stamp.sec == STAMP // 10**9
    assert [(a.id, a.x, a.y, a.vx, a.lane) for a in msg.agents] == [
        ("x1", 1.0, 3.0, 5.0, -1),
        ("y22", 2.0, 4.0, msg.agents[1].vx, -1),
    ]
    assert math.isnan(msg.agents[1].vy)


def test_tracked_agent_array_bytes_match_the_reference_encoder() -> None:
    frame = Frame(
        3, 0.3, ["a", "bb", "ccc", "dddd"], np.arange(4.0), np.arange(4.0) * 2,
        np.arange(4.0) * 3, np.full(4, np.nan), "ep",
    )  # fmt: skip
    enc = serialize_dynamic(TRACKED_AGENT_ARRAY, tracked_agent_array_schema())[TRACKED_AGENT_ARRAY]
    stamp = {"sec": STAMP // 10**9, "nanosec": STAMP % 10**9}
    agents = [
        {"id": a, "x": float(frame.x[k]), "y": float(frame.y[k]), "vx": float(frame.vx[k]),
         "vy": float(frame.vy[k]), "heading": math.nan, "lane": -1, "agent_type": "unknown",
         "label": ""}
        for k, a in enumerate(frame.agent_id)
    ]  # fmt: skip
    ref = enc({"header": {"stamp": stamp, "frame_id": "map"}, "episode_id": "ep", "agents": agents})
    assert Encoders().agents(frame, STAMP) == ref


def test_events_json_fits_its_own_schema_with_unknown_spans() -> None:
    """An event without a span (NaN ``t_start``/``t_end``: an overtake, a paper peak) was
    written as null, which its schema's "number" refused. A first fix let the schema say
    ["number", "null"], which Foxglove's JSON-schema reader (one string per ``type``) cannot
    parse, losing the whole channel there; such fields are now left out."""
    import json

    import jsonschema

    from stylepredict.live.behavior import Event
    from stylepredict.live.messages import EVENTS_SCHEMA, events_json

    events = [
        Event("a", "overtaking", 4.0, 4.5, 1.0, "left", "kinematic", other_agent_id="b"),
        Event("c", "lane_change", 3.0, 4.5, 0.8, "right", "kinematic", 2.5, 3.5),
    ]
    doc = json.loads(events_json(events, 4.5))
    assert "t_start" not in doc["events"][0] and "t_end" not in doc["events"][0]
    assert doc["events"][1]["t_start"] == 2.5 and doc["events"][0]["other_agent_id"] == "b"
    jsonschema.validate(doc, EVENTS_SCHEMA)

    def types(schema: dict) -> list:
        found = [schema["type"]] if "type" in schema else []
        for sub in [*schema.get("properties", {}).values(), schema.get("items", {})]:
            found += types(sub) if sub else []
        return found

    assert all(isinstance(t, str) for t in types(EVENTS_SCHEMA)), types(EVENTS_SCHEMA)
