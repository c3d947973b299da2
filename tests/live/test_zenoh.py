"""ROS 2 over Zenoh: a loopback peer publishes CDR tracked objects under rmw_zenoh keys,
``stylepredict live --zenoh`` answers with behaviour messages."""

from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path

import polars as pl
import zenoh
from mcap_ros2._dynamic import serialize_dynamic

from stylepredict.ingest.cdr import RosTypes
from stylepredict.live.messages import (
    BEHAVIOR_ARRAY,
    TRACKED_AGENT_ARRAY,
    behavior_array_schema,
    tracked_agent_array_schema,
)
from stylepredict.live.synthetic import ring_traffic
from stylepredict.live.zenoh_io import type_from_key, zenoh_config

TOPIC = "/perception/objects"
KEY = f"0/perception/objects/stylepredict_msgs::msg::dds_::TrackedAgentArray_/RIHS01_{'ab' * 32}"
REPLY_KEY = "stylepredict/behavior"
T0_NS = 1_800_000_000_000_000_000


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def payloads(tracks: pl.DataFrame) -> list[tuple[int, list[str], bytes]]:
    """(frame, agents, CDR) per frame, encoded by mcap_ros2 (not the project's encoder)."""
    enc = serialize_dynamic(TRACKED_AGENT_ARRAY, tracked_agent_array_schema())[TRACKED_AGENT_ARRAY]
    out = []
    for (frame,), g in tracks.sort("frame", "agent_id").group_by(["frame"], maintain_order=True):
        ns = T0_NS + int(frame) * 100_000_000
        agents = [
            {"id": r["agent_id"], "x": r["x"], "y": r["y"],
             "vx": r["vx"] if r["vx"] is not None else float("nan"),
             "vy": r["vy"] if r["vy"] is not None else float("nan"),
             "heading": float("nan"), "lane": -1, "agent_type": "car", "label": ""}
            for r in g.iter_rows(named=True)
        ]  # fmt: skip
        msg = {
            "header": {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": "map"},
            "episode_id": "z",
            "agents": agents,
        }
        out.append((int(frame), [a["id"] for a in agents], enc(msg)))
    return out


def test_type_from_rmw_zenoh_key() -> None:
    assert type_from_key(KEY, TOPIC) == TRACKED_AGENT_ARRAY
    assert type_from_key("0/perception/objects", TOPIC) is None


def test_zenoh_peer_in_behaviour_out(live_process, tmp_path: Path) -> None:
    tracks = ring_traffic(n_agents=10, duration_s=4.0, seed=7, churn=0.0, dropout=False)
    frames = payloads(tracks)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    stats = tmp_path / "stats.json"
    replies: list[bytes] = []
    lock = threading.Lock()

    def on_reply(sample: zenoh.Sample) -> None:
        with lock:
            replies.append(sample.payload.to_bytes())

    with zenoh.open(zenoh_config(connect=None, listen=endpoint)) as peer:
        sub = peer.declare_subscriber(REPLY_KEY, on_reply)
        pub = peer.declare_publisher(KEY, congestion_control=zenoh.CongestionControl.BLOCK)
        proc = live_process(
            ["--zenoh", TOPIC, "--zenoh-endpoint", endpoint, "--zenoh-publish", REPLY_KEY,
             "--no-serve", "--idle-exit", "4", "--stats-json", str(stats)]
        )  # fmt: skip
        proc.wait_line(r"zenoh: listening on 0/perception/objects/\*\*")
        end = time.monotonic() + 30
        while not pub.matching_status and time.monotonic() < end:
            time.sleep(0.05)
        assert pub.matching_status, "the live process never subscribed"
        time.sleep(0.5)  # its reply publisher matching our subscriber
        for k, (_, _, data) in enumerate(frames):
            pub.put(data)
            if k == 10:
                pub.put(b"\x00\x01\x00\x00garbage")  # malformed: skipped, counted, named
            time.sleep(0.01)
        end = time.monotonic() + 30
        while time.monotonic() < end:
            with lock:
                if len(replies) >= len(frames):
                    break
            time.sleep(0.05)
        code, _out, err = proc.finish()
        pub.undeclare()
        sub.undeclare()
    assert code == 0, err
    decoder = RosTypes(BEHAVIOR_ARRAY, behavior_array_schema())
    got = [decoder.decode_cdr(r) for r in replies]
    assert len(got) == len(frames)
    assert [sorted(a.id for a in m.agents) for m in got] == [sorted(a) for _, a, _ in frames]
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got]
    assert stamps == [T0_NS + f * 100_000_000 for f, _, _ in frames]
    assert max(a.degree for m in got for a in m.agents) > 0  # the graph did its work
    s = json.loads(stats.read_text())
    assert s["frames"] == len(frames)
    assert s["malformed_messages"] == 1
    assert "message 11" in s["last_error"] and KEY.split("/")[0] in s["last_error"]
    assert "skipped" in err and "message 11" in err
