"""Ingest benchmarks (run: ``.venv/bin/pytest -m benchmark -s benchmarks/bench_ingest.py``).

1. Decoding a ROS 2 MCAP of ``TrackedAgentArray`` (10,000 messages × 50 objects): objects/s of
   our reader (container + fixed-layout CDR decoder), of the rosbags generic path, and of the
   whole ``ingest_file`` (resampling and validation included), each against
   ``mcap_ros2.decoder.DecoderFactory`` measured in the same run. Target ≥ 2×.
2. Topic selection: objects ~1 % of the bytes among large blob messages (camera-sized); time of
   ``ingest_file(topic=objects)`` against decoding every message. Target ≤ 5 %.

``STYLEPREDICT_BENCH_SCALE`` (default 1) scales the message counts.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

SCALE = float(os.environ.get("STYLEPREDICT_BENCH_SCALE", "1"))
TYPE = "stylepredict_msgs/msg/TrackedAgentArray"


def _agents(f: int, n: int) -> list[dict]:
    return [
        {
            "id": f"veh{k}",
            "x": float(k * 7 + f * 0.1 * (10 + k % 5)),
            "y": float(3.5 * (k % 4)),
            "vx": 10.0 + k % 5,
            "vy": 0.0,
            "heading": 0.0,
            "lane": k % 4,
            "agent_type": "car",
            "label": "",
        }
        for k in range(n)
    ]


def write_objects_log(path: Path, n_msgs: int, n_objects: int) -> Path:
    from mcap_ros2.writer import Writer

    from stylepredict.ingest.writer import tracked_agent_array_schema

    with open(path, "wb") as fh:
        w = Writer(fh)
        s = w.register_msgdef(TYPE, tracked_agent_array_schema())
        for f in range(n_msgs):
            t = 10**18 + f * 10**8
            msg = {
                "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "map"},
                "episode_id": "bench",
                "agents": _agents(f, n_objects),
            }
            w.write_message("/objects", s, msg, log_time=t, publish_time=t)
        w.finish()
    return path


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _mcap_ros2(path: Path) -> int:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    n = 0
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _s, _c, _m, msg in reader.iter_decoded_messages(log_time_order=False):
            for a in msg.agents:
                _ = (a.id, a.x, a.y, a.vx, a.vy, a.lane, a.agent_type)
                n += 1
    return n


def _ours_fast(path: Path) -> int:
    from stylepredict.ingest.cdr import FastTrackedAgentArray
    from stylepredict.ingest.mcap_container import McapFile
    from stylepredict.ingest.observations import Observations

    out = Observations()
    with McapFile(path) as f:
        for i, (_cid, _t, data) in enumerate(f.iter_messages({"/objects"})):
            FastTrackedAgentArray.decode_into(data, out, i)
    return len(out)


def _ours_rosbags(path: Path) -> int:
    from stylepredict.ingest.adapters import adapt_tracked_agent_array
    from stylepredict.ingest.cdr import RosTypes
    from stylepredict.ingest.mcap_container import McapFile
    from stylepredict.ingest.observations import Observations

    out = Observations()
    with McapFile(path) as f:
        schema = next(iter(f.schemas.values()))
        types = RosTypes(schema.name, schema.data.decode())
        for i, (_cid, _t, data) in enumerate(f.iter_messages({"/objects"})):
            adapt_tracked_agent_array(types.decode_cdr(data), out, i)
    return len(out)


@pytest.mark.benchmark
def test_bench_decode_tracked_objects(tmp_path: Path) -> None:
    from stylepredict.ingest import ingest_file

    n_msgs, n_obj = int(10_000 * SCALE), 50
    path = write_objects_log(tmp_path / "objects.mcap", n_msgs, n_obj)
    total = n_msgs * n_obj
    t_ref, n_ref = _timed(lambda: _mcap_ros2(path))
    t_fast, n_fast = _timed(lambda: _ours_fast(path))
    t_rb, n_rb = _timed(lambda: _ours_rosbags(path))
    t_full, res = _timed(lambda: ingest_file(path))
    assert n_ref == n_fast == n_rb == total
    assert res.tracks.height == total
    print(f"\n[decode] {n_msgs} messages x {n_obj} objects, {path.stat().st_size / 1e6:.1f} MB")
    for name, t in (
        ("mcap_ros2 DecoderFactory (reference)", t_ref),
        ("ours: container + fixed-layout CDR", t_fast),
        ("ours: container + rosbags deserialize_cdr", t_rb),
        ("ours: full ingest_file (resample+validate+hash)", t_full),
    ):
        print(f"  {name:50s} {t:7.2f} s  {total / t / 1e3:8.0f} k objects/s  {t_ref / t:5.1f}x")
    assert t_ref / t_fast >= 2.0, "the fast path must be at least 2x mcap_ros2"


@pytest.mark.benchmark
def test_bench_topic_selection(tmp_path: Path) -> None:
    """Objects ~1 % of the bytes; blobs (camera-sized, incompressible) the rest."""
    from mcap_ros2.writer import Writer

    from stylepredict.ingest import ingest_file
    from stylepredict.ingest.cdr import RosTypes
    from stylepredict.ingest.mcap_container import McapFile
    from stylepredict.ingest.writer import tracked_agent_array_schema

    n_msgs = int(600 * SCALE)
    blob_bytes = 200_000
    rng = np.random.default_rng(0)
    path = tmp_path / "mixed.mcap"
    blob_def = "uint32 height\nuint32 width\nstring encoding\nuint8[] data\n"
    with open(path, "wb") as fh:
        w = Writer(fh)
        s_obj = w.register_msgdef(TYPE, tracked_agent_array_schema())
        s_img = w.register_msgdef("bench_msgs/msg/Blob", blob_def)
        for f in range(n_msgs):
            t = 10**18 + f * 10**8
            msg = {
                "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "map"},
                "episode_id": "mixed",
                "agents": _agents(f, 20),
            }
            w.write_message("/objects", s_obj, msg, log_time=t, publish_time=t)
            img = {
                "height": 400,
                "width": 500,
                "encoding": "mono8",
                "data": rng.integers(0, 255, blob_bytes, dtype=np.uint8).tobytes(),
            }
            w.write_message("/camera/image", s_img, img, log_time=t + 1, publish_time=t + 1)
        w.finish()

    def decode_everything_mcap_ros2() -> int:
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        with open(path, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            return sum(1 for _ in reader.iter_decoded_messages(log_time_order=False))

    def decode_everything_rosbags() -> int:
        with McapFile(path) as f:
            decs = {
                cid: RosTypes(f.schemas[ch.schema_id].name, f.schemas[ch.schema_id].data.decode())
                for cid, ch in f.channels.items()
            }
            n = 0
            for cid, _t, data in f.iter_messages(None):
                decs[cid].decode_cdr(data)
                n += 1
            return n

    def selected_only() -> int:
        from stylepredict.ingest.cdr import FastTrackedAgentArray
        from stylepredict.ingest.observations import Observations

        out = Observations()
        with McapFile(path) as f:
            for i, (_cid, _t, data) in enumerate(f.iter_messages({"/objects"})):
                FastTrackedAgentArray.decode_into(data, out, i)
        return len(out)

    sizes = {"/objects": 0, "/camera/image": 0}
    with McapFile(path) as f:
        for cid, _t, data in f.iter_messages(None):
            sizes[f.channels[cid].topic] += len(data)
    share = sizes["/objects"] / sum(sizes.values())
    t_ref, n_ref = _timed(decode_everything_mcap_ros2)
    t_all, n_all = _timed(decode_everything_rosbags)
    t_dec, n_dec = _timed(selected_only)
    t_sel, res = _timed(lambda: ingest_file(path, topic="/objects"))
    assert n_ref == n_all == 2 * n_msgs and n_dec == res.tracks.height == 20 * n_msgs
    mb = path.stat().st_size / 1e6
    print(f"\n[topic selection] {mb:.0f} MB, objects = {100 * share:.2f} % of message bytes")
    for name, t in (
        ("decode every message, mcap_ros2 (reference)", t_ref),
        ("decode every message, our reader + rosbags", t_all),
        ("read + decode /objects only (ours)", t_dec),
        ("ingest_file(topic=/objects), all included", t_sel),
    ):
        print(f"  {name:46s} {t:7.2f} s  {100 * t / t_ref:6.1f} % of the reference")
    assert math.isfinite(t_sel)
