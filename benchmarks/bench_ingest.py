"""Ingest benchmarks (run: ``.venv/bin/pytest -m benchmark -s -p no:cacheprovider
benchmarks/bench_ingest.py``).

1. Decoding a ROS 2 MCAP of ``TrackedAgentArray`` (10,000 messages × 50 objects): objects/s of
   the whole ``ingest_file`` (container, batch CDR decoder, polars frame, resampling,
   validation, content hash) and of its decoder alone, against
   ``mcap_ros2.decoder.DecoderFactory`` measured in the same run. Target: ``ingest_file``
   ≥ 2× the reference's objects/s.
2. Topic selection: a lidar-sized log (2 MB ``sensor_msgs/PointCloud2`` at 10 Hz, 250 tracked
   objects at 10 Hz, 1 MiB chunks, zstd) written with mcap's own writer, in which the objects
   are ~1 % of the bytes; ``ingest_file(topic=/objects)`` against decoding every message with
   mcap_ros2 (and with our reader + rosbags) in the same run. Target ≤ 5 %. The chunk layout
   the writer produced is read back with the ``mcap`` library's summary and printed.

Both compare warm paths: the numba kernels are loaded once per process (from numba's cache,
compiled on the very first run); that one-time cost is measured and printed separately. Both
run with the malloc settings the CLI's process has (``stylepredict._allocator``, printed; the
reference under the same ones); ``STYLEPREDICT_MALLOC=default`` runs them with glibc's.
``STYLEPREDICT_BENCH_SCALE`` (default 1) scales the message counts.
"""

from __future__ import annotations

import gc
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

SCALE = float(os.environ.get("STYLEPREDICT_BENCH_SCALE", "1"))
TYPE = "stylepredict_msgs/msg/TrackedAgentArray"
POINTCLOUD2_DEF = """std_msgs/Header header
uint32 height
uint32 width
PointField[] fields
bool is_bigendian
uint32 point_step
uint32 row_step
uint8[] data
bool is_dense
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: sensor_msgs/PointField
uint8 INT8=1
uint8 UINT8=2
uint8 INT16=3
uint8 UINT16=4
uint8 INT32=5
uint8 UINT32=6
uint8 FLOAT32=7
uint8 FLOAT64=8
string name
uint32 offset
uint8 datatype
uint32 count
"""


def _agents(f: int, n: int) -> list[dict[str, Any]]:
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


def _objects_msg(f: int, t: int, n: int, episode: str) -> dict[str, Any]:
    return {
        "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "map"},
        "episode_id": episode,
        "agents": _agents(f, n),
    }


def write_objects_log(path: Path, n_msgs: int, n_objects: int) -> Path:
    from mcap_ros2.writer import Writer

    from stylepredict.ingest.writer import tracked_agent_array_schema

    with open(path, "wb") as fh:
        w = Writer(fh)
        s = w.register_msgdef(TYPE, tracked_agent_array_schema())
        for f in range(n_msgs):
            t = 10**18 + f * 10**8
            w.write_message(
                "/objects", s, _objects_msg(f, t, n_objects, "bench"), log_time=t, publish_time=t
            )
        w.finish()
    return path


def _timed(fn: Callable[[], Any], repeat: int = 1) -> tuple[float, float, Any]:
    """(wall s, CPU s, result) of the best of ``repeat`` runs by wall clock (the machine is
    shared: the minimum is the signal; CPU time counts every thread of the process)."""
    best = (float("inf"), 0.0)
    out = None
    for _ in range(repeat):
        gc.collect()  # every run starts without the garbage of the one before (untimed)
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        run = (time.perf_counter() - t0, time.process_time() - c0)
        best = min(best, run)
    return best[0], best[1], out


def _mcap_ros2_objects(path: Path) -> int:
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


def _ours_batch(path: Path) -> int:
    from stylepredict.ingest.cdr import decode_tracked_agent_batch
    from stylepredict.ingest.mcap_container import McapFile

    with McapFile(path) as f:
        payloads = [d for _cid, _t, d in f.iter_messages({"/objects"})]
    return len(decode_tracked_agent_batch(payloads).x)


def _ours_per_message(path: Path) -> int:
    from stylepredict.ingest.cdr import FastTrackedAgentArray
    from stylepredict.ingest.mcap_container import McapFile
    from stylepredict.ingest.observations import Observations

    out = Observations()
    with McapFile(path) as f:
        for i, (_cid, _t, data) in enumerate(f.iter_messages({"/objects"})):
            FastTrackedAgentArray.decode_into(data, out, i)
    return len(out)


def _warm_up(tmp: Path) -> float:
    """Set malloc up as the CLI does (``stylepredict._allocator``; the reference runs under
    the same settings) and load the numba kernels (one-time per process); returns the
    seconds the kernels took."""
    from stylepredict._allocator import tune_allocator
    from stylepredict.ingest import ingest_file

    print(f"\n[allocator] {tune_allocator()} (as the CLI's process)")

    small = write_objects_log(tmp / "warm.mcap", 5, 3)
    t0 = time.perf_counter()
    ingest_file(small)
    return time.perf_counter() - t0


@pytest.mark.benchmark
def test_bench_decode_tracked_objects(tmp_path: Path) -> None:
    from stylepredict.ingest import ingest_file

    t_warm = _warm_up(tmp_path)
    n_msgs, n_obj = int(10_000 * SCALE), 50
    path = write_objects_log(tmp_path / "objects.mcap", n_msgs, n_obj)
    total = n_msgs * n_obj
    t_ref, c_ref, n_ref = _timed(lambda: _mcap_ros2_objects(path))
    t_batch, c_batch, n_batch = _timed(lambda: _ours_batch(path), repeat=3)
    t_msg, c_msg, n_msg = _timed(lambda: _ours_per_message(path))
    t_full, c_full, res = _timed(lambda: ingest_file(path), repeat=3)
    assert n_ref == n_batch == n_msg == total
    assert res.tracks.height == total
    print(f"\n[decode] {n_msgs} messages x {n_obj} objects, {path.stat().st_size / 1e6:.1f} MB")
    print(f"  one-time numba kernel load (first ingest_file of the process): {t_warm:.2f} s")
    for name, t, cpu in (
        ("mcap_ros2 DecoderFactory (reference)", t_ref, c_ref),
        ("ours: container + batch CDR kernel (decode only)", t_batch, c_batch),
        ("ours: container + per-message struct decoder", t_msg, c_msg),
        ("ours: full ingest_file (resample+validate+hash)", t_full, c_full),
    ):
        print(
            f"  {name:50s} {t:7.2f} s  {total / t / 1e3:8.0f} k objects/s  {t_ref / t:5.1f}x"
            f"  (CPU {cpu:6.2f} s, {c_ref / cpu:5.1f}x)"
        )
    assert t_ref / t_full >= 2.0, "ingest_file must reach 2x mcap_ros2's decoder"


def write_lidar_log(
    path: Path, n_frames: int, n_objects: int, cloud_bytes: int, compression: str = "zstd"
) -> Path:
    """Point clouds and tracked objects at 10 Hz, with mcap's writer and its default chunk
    size (1 MiB); objects are written before the cloud of the same frame."""
    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer

    from stylepredict.ingest.writer import tracked_agent_array_schema

    rng = np.random.default_rng(0)
    n_points = cloud_bytes // 16
    fields = [
        {"name": n, "offset": 4 * k, "datatype": 7, "count": 1}
        for k, n in enumerate(("x", "y", "z", "intensity"))
    ]
    with open(path, "wb") as fh:
        comp = {"zstd": CompressionType.ZSTD, "": CompressionType.NONE}[compression]
        w = Writer(fh, chunk_size=1024 * 1024, compression=comp)
        s_obj = w.register_msgdef(TYPE, tracked_agent_array_schema())
        s_pc = w.register_msgdef("sensor_msgs/msg/PointCloud2", POINTCLOUD2_DEF)
        for f in range(n_frames):
            t = 10**18 + f * 10**8
            w.write_message(
                "/objects",
                s_obj,
                _objects_msg(f, t, n_objects, "lidar"),
                log_time=t,
                publish_time=t,
            )
            pts = rng.normal(0, 30, (n_points, 4)).astype(np.float32)
            pts[:, 3] = rng.integers(0, 256, n_points)  # intensity
            cloud = {
                "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "map"},
                "height": 1,
                "width": n_points,
                "fields": fields,
                "is_bigendian": False,
                "point_step": 16,
                "row_step": 16 * n_points,
                "data": pts.tobytes(),
                "is_dense": True,
            }
            w.write_message("/lidar/points", s_pc, cloud, log_time=t + 1, publish_time=t + 1)
        w.finish()
    return path


def chunk_layout(path: Path, topic: str) -> dict[str, float]:
    """From the ``mcap`` library's summary: chunks, chunks without ``topic``, and the bytes."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    cid = next(c.id for c in summary.channels.values() if c.topic == topic)
    chunks = summary.chunk_indexes
    without = [c for c in chunks if cid not in c.message_index_offsets]
    return {
        "chunks": len(chunks),
        "chunks_without_topic": len(without),
        "mean_chunk_mb": float(np.mean([c.uncompressed_size for c in chunks])) / 1e6,
        "ratio": sum(c.uncompressed_size for c in chunks) / sum(c.compressed_size for c in chunks),
    }


@pytest.mark.benchmark
@pytest.mark.parametrize("compression", ["zstd", ""])
def test_bench_topic_selection(tmp_path: Path, compression: str) -> None:
    from mcap.reader import make_reader

    from stylepredict.ingest import ingest_file
    from stylepredict.ingest.cdr import RosTypes
    from stylepredict.ingest.mcap_container import McapFile

    _warm_up(tmp_path)
    n_frames, n_obj, cloud = int(300 * SCALE), 250, 2_000_000
    path = write_lidar_log(tmp_path / "lidar.mcap", n_frames, n_obj, cloud, compression)

    def decode_everything_mcap_ros2() -> int:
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

    sizes = {"/objects": 0, "/lidar/points": 0}
    with open(path, "rb") as fh:
        for _s, ch, m in make_reader(fh).iter_messages(log_time_order=False):
            sizes[ch.topic] += len(m.data)
    share = sizes["/objects"] / sum(sizes.values())
    layout = chunk_layout(path, "/objects")
    # best of five for every path, the reference included
    t_ref, c_ref, n_ref = _timed(decode_everything_mcap_ros2, repeat=5)
    t_all, c_all, n_all = _timed(decode_everything_rosbags, repeat=5)
    t_sel, c_sel, res = _timed(
        lambda: ingest_file(path, topic="/objects", verify_crc=False), repeat=5
    )
    t_ver, c_ver, res_v = _timed(lambda: ingest_file(path, topic="/objects"), repeat=5)
    assert n_ref == n_all == 2 * n_frames
    assert res.tracks.height == res_v.tracks.height == n_obj * n_frames
    assert res.tracks.equals(res_v.tracks)
    extra = res.episodes[0].extra
    mb = path.stat().st_size / 1e6
    print(
        f"\n[topic selection] {mb:.0f} MB, {n_frames} frames, objects = {100 * share:.2f} % of "
        f"message bytes; chunks: {layout['chunks']:.0f} of {layout['mean_chunk_mb']:.2f} MB "
        f"(compression {compression or 'none'}, ratio {layout['ratio']:.2f}), "
        f"{layout['chunks_without_topic']:.0f} without /objects (mcap summary)"
    )
    print(
        f"  ingest read {extra['chunks_read_in_part']} chunks in part, {extra['chunks_read']} "
        f"whole: {extra['chunk_bytes_read'] / 1e6:.1f} MB of chunk bytes "
        f"({100 * extra['chunk_bytes_read'] / path.stat().st_size:.2f} % of the file)"
    )
    for name, t, cpu in (
        ("decode every message, mcap_ros2 (reference)", t_ref, c_ref),
        ("decode every message, our reader + rosbags", t_all, c_all),
        ("ingest_file(topic, verify_crc=False)", t_sel, c_sel),
        ("ingest_file(topic), default: every CRC checked", t_ver, c_ver),
    ):
        print(
            f"  {name:46s} {t:7.3f} s  {100 * t / t_ref:6.1f} % of the reference "
            f"(CPU {cpu:6.3f} s, {100 * cpu / c_ref:5.1f} %)"
        )
    assert t_sel / t_ref <= 0.05, "topic selection must take <= 5 % of decoding everything"
