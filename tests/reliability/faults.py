"""Fault injection shared by the tests and by ``scripts/fault_figures.py``.

A campaign writes a clean log, ingests it once as the reference, then flips one bit of one
float64 field (x, y, vx or vy of one agent in one message) per run, located by its exact
bytes in the file, and ingests the damaged copy. Each run ends in one outcome:

- ``clean-error``: ingest raised a ``StylePredictError`` (one line, exit 2 at the CLI);
- ``caught``: ingest succeeded, warned, and every kept value is within the noise allowance of
  the reference;
- ``harmless``: the flip changed a value by less than the allowance (nothing to catch);
- ``silently-wrong``: ingest succeeded and some value is off by more than the allowance.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

from stylepredict.errors import StylePredictError

#: A value further than this from the reference counts as wrong [m for x/y, m/s for vx/vy];
#: the same as the plausibility check's position slack, the noise a log may carry.
POSITION_TOLERANCE_M = 1.0
VELOCITY_TOLERANCE_MPS = 2.0
FIELDS = ("x", "y", "vx", "vy")


@dataclass
class Outcome:
    kind: str
    detail: str


def road_scene(n_frames: int = 60, n_agents: int = 5) -> pl.DataFrame:
    """Plausible traffic with distinct float values (each findable by its bytes)."""
    from stylepredict.tracks import conform_tracks

    rng = np.random.default_rng(3)
    rows = []
    for a in range(n_agents):
        v = 12.0 + 4.0 * a + rng.uniform(0, 1)
        lane_y = 3.5 * (a % 3) + rng.uniform(0.01, 0.2)
        for f in range(n_frames):
            t = f / 10.0
            rows.append(
                {
                    "episode_id": "ep",
                    "frame": f,
                    "t": t,
                    "agent_id": f"{a + 1}",
                    "x": float(v * t + 9.0 * a + 0.123),
                    "y": float(lane_y + 0.001 * f),
                    "vx": float(v + 0.0001 * f),
                    "vy": float(0.01 * (a + 1) + 0.00001 * f),
                    "agent_type": "car",
                    "lane": a % 3,
                }
            )
    return conform_tracks(pl.DataFrame(rows))


def _store(ros1: bool):  # type: ignore[no-untyped-def]
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from stylepredict.ingest.writer import read_msg_definition

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types = {}
    types.update(
        get_types_from_msg(
            read_msg_definition("TrackedAgent"), "stylepredict_msgs/msg/TrackedAgent"
        )
    )
    types.update(
        get_types_from_msg(
            read_msg_definition("TrackedAgentArray"), "stylepredict_msgs/msg/TrackedAgentArray"
        )
    )
    store.register(types)
    return store


T0_NS = 1_650_000_000_000_000_000
ARRAY = "stylepredict_msgs/msg/TrackedAgentArray"


def _messages(store, tracks: pl.DataFrame, ros1: bool):  # type: ignore[no-untyped-def]
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    Agent = store.types["stylepredict_msgs/msg/TrackedAgent"]
    Array = store.types[ARRAY]
    for (frame,), g in tracks.sort("frame", "agent_id").group_by(["frame"], maintain_order=True):
        t = T0_NS + int(frame) * 100_000_000  # type: ignore[call-overload]
        stamp = Time(sec=t // 10**9, nanosec=t % 10**9)
        header = (
            Header(seq=int(frame), stamp=stamp, frame_id="map")  # type: ignore[call-overload]
            if ros1
            else Header(stamp=stamp, frame_id="map")
        )
        agents = [
            Agent(
                id=r["agent_id"],
                x=r["x"],
                y=r["y"],
                vx=r["vx"],
                vy=r["vy"],
                heading=0.0,
                lane=r["lane"],
                agent_type="car",
                label="",
            )
            for r in g.iter_rows(named=True)
        ]
        yield t, Array(header=header, episode_id="ep", agents=agents)


def write_ros1_bag(path: Path, tracks: pl.DataFrame) -> Path:
    """A ROS 1 bag (no checksums in the format) written by rosbags."""
    from rosbags.rosbag1 import Writer

    store = _store(ros1=True)
    with Writer(path) as w:
        conn = w.add_connection("/agents", ARRAY, typestore=store)
        for t, msg in _messages(store, tracks, ros1=True):
            w.write(conn, t, store.serialize_ros1(msg, ARRAY))
    return path


def write_sqlite3_bag(path: Path, tracks: pl.DataFrame) -> Path:
    """A ROS 2 bag folder with sqlite3 storage (no checksums) written by rosbags."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = _store(ros1=False)
    with Writer(path, version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        conn = w.add_connection("/agents", ARRAY, typestore=store)
        for t, msg in _messages(store, tracks, ros1=False):
            w.write(conn, t, store.serialize_cdr(msg, ARRAY))
    return path


def write_mcap_without_crc(path: Path, tracks: pl.DataFrame) -> Path:
    """An MCAP whose chunks carry no CRC and no compression (CRC fields 0)."""
    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer

    from stylepredict.ingest.writer import tracked_agent_array_schema

    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.NONE, enable_crcs=False)
        schema = w.register_msgdef(ARRAY, tracked_agent_array_schema())
        store = _store(ros1=False)
        for t, msg in _messages(store, tracks, ros1=False):
            as_dict = {
                "header": {
                    "stamp": {"sec": msg.header.stamp.sec, "nanosec": msg.header.stamp.nanosec},
                    "frame_id": "map",
                },
                "episode_id": "ep",
                "agents": [
                    {
                        "id": a.id,
                        "x": a.x,
                        "y": a.y,
                        "vx": a.vx,
                        "vy": a.vy,
                        "heading": 0.0,
                        "lane": a.lane,
                        "agent_type": "car",
                        "label": "",
                    }
                    for a in msg.agents
                ],
            }
            w.write_message("/agents", schema, as_dict, log_time=t, publish_time=t)
        w.finish()
    return path


def _data_file(path: Path) -> Path:
    if path.is_dir():
        return next(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
    return path


def flip_targets(tracks: pl.DataFrame) -> list[tuple[str, float]]:
    """Every (field, value) of the scene, each value unique in the scene."""
    out = []
    for col in FIELDS:
        out += [(col, float(v)) for v in tracks[col].to_list()]
    return out


def flip_bit(path: Path, value: float, bit: int) -> float:
    """Flip ``bit`` of the little-endian float64 ``value`` in the file; the new value."""
    data_file = _data_file(path)
    blob = bytearray(data_file.read_bytes())
    packed = struct.pack("<d", value)
    at = blob.find(packed)
    assert at >= 0 and blob.find(packed, at + 1) < 0, "value not unique in the file"
    word = struct.unpack("<Q", packed)[0] ^ (1 << bit)
    blob[at : at + 8] = struct.pack("<Q", word)
    data_file.write_bytes(bytes(blob))
    return float(struct.unpack("<d", struct.pack("<Q", word))[0])


def judge(reference: pl.DataFrame, ingest: Callable[[], object], changed: float) -> Outcome:
    """Run ``ingest`` on the damaged file and classify the outcome against the reference."""
    try:
        result = ingest()
    except StylePredictError as exc:
        return Outcome("clean-error", str(exc).splitlines()[0][:160])
    tracks: pl.DataFrame = result.tracks  # type: ignore[attr-defined]
    joined = tracks.join(reference, on=["frame", "agent_id"], suffix="_ref", how="inner")
    worst = 0.0
    for col in FIELDS:
        tol = POSITION_TOLERANCE_M if col in ("x", "y") else VELOCITY_TOLERANCE_MPS
        diff = (joined[col] - joined[f"{col}_ref"]).abs().fill_nan(math.inf).fill_null(0.0)
        worst = max(worst, float(diff.max() or 0.0) / tol)  # type: ignore[operator]
    warned = bool(result.warnings)  # type: ignore[attr-defined]
    if worst > 1.0:
        return Outcome("silently-wrong", f"worst error {worst:.3g} x tolerance")
    if warned:
        return Outcome("caught", "dropped and warned")
    return Outcome("harmless" if abs(changed) < math.inf else "caught", "within tolerance")


def campaign(
    writer: Callable[[Path, pl.DataFrame], Path],
    folder: Path,
    runs: int,
    seed: int = 0,
    bits: range = range(52, 64),
) -> Counter[str]:
    """``runs`` single-bit flips (exponent and sign bits by default) of one writer's log."""
    from stylepredict.ingest import ingest_file

    scene = road_scene()
    clean = writer(folder / f"clean{_suffix(writer)}", scene)
    reference = ingest_file(clean).tracks
    blob = _data_file(clean).read_bytes()
    targets = [(c, v) for c, v in flip_targets(scene) if blob.count(struct.pack("<d", v)) == 1]
    rng = np.random.default_rng(seed)
    counts: Counter[str] = Counter()
    import shutil

    for k in range(runs):
        col, value = targets[int(rng.integers(len(targets)))]
        bit = int(rng.choice(list(bits)))
        damaged = folder / f"run{k}{_suffix(writer)}"
        if clean.is_dir():
            shutil.copytree(clean, damaged)
        else:
            shutil.copy(clean, damaged)
        new = flip_bit(damaged, value, bit)
        outcome = judge(reference, lambda d=damaged: ingest_file(d), new - value)
        counts[outcome.kind] += 1
        if outcome.kind == "silently-wrong":
            counts[f"wrong:{col}:bit{bit}:{value:.4g}->{new:.4g}"] += 1
    return counts


def _suffix(writer: Callable[..., Path]) -> str:
    return {"write_ros1_bag": ".bag", "write_sqlite3_bag": "", "write_mcap_without_crc": ".mcap"}[
        writer.__name__
    ]


# --------------------------------------------------------------------------------------------
# Timestamp faults
# --------------------------------------------------------------------------------------------

#: Where a timestamp fault lands: the header stamp inside a message's payload, or the log
#: time the container stores beside it (every copy of it: record, index, chunk bounds).
STAMP_PLACES = ("header", "log")
#: What is done to it: one bit flipped, or the values of two messages swapped.
STAMP_FAULTS = ("flip", "swap")


def _stamp_pair(t: int) -> bytes:
    """A stamp as its two 32-bit fields (sec, nanosec), as ROS 1 and CDR headers hold it."""
    return struct.pack("<II", t // 10**9, t % 10**9)


def _header_at(blob: bytes, t: int, ros1: bool, frame: int) -> int:
    """Byte offset of message ``frame``'s header stamp (its payload copy) in ``blob``."""
    pattern = (struct.pack("<I", frame) if ros1 else b"\x00\x01\x00\x00") + _stamp_pair(t)
    at = blob.find(pattern)
    assert at >= 0 and blob.find(pattern, at + 1) < 0, "header stamp not unique in the file"
    return at + 4


def _log_copies(blob: bytes, t: int, ros1: bool, header_at: int) -> list[int]:
    """Offsets of every copy of the log time ``t`` outside the payload's header stamp."""
    pattern = _stamp_pair(t) if ros1 else struct.pack("<Q", t)
    out, at = [], blob.find(pattern)
    while at >= 0:
        if at != header_at:
            out.append(at)
        at = blob.find(pattern, at + 1)
    return out


def _sqlite_stamps(db: Path, fn: Callable[[list[tuple[int, int]]], list[tuple[int, int]]]) -> None:
    """Rewrite the ``messages.timestamp`` column of a ROS 2 sqlite3 bag through ``fn``."""
    import sqlite3

    con = sqlite3.connect(db)
    try:
        rows = con.execute("SELECT id, timestamp FROM messages ORDER BY id").fetchall()
        for row_id, stamp in fn(rows):
            con.execute("UPDATE messages SET timestamp = ? WHERE id = ?", (stamp, row_id))
        con.commit()
    finally:
        con.close()


def damage_stamp(
    path: Path, fmt: str, place: str, fault: str, rng: np.random.Generator, n_frames: int
) -> str:
    """Apply one timestamp fault to a log of ``n_frames`` messages (``T0_NS`` + 0.1 s each).

    Args:
        path: the log (a copy: it is changed in place).
        fmt: ``ros1``, ``sqlite3`` or ``mcap`` (the writers above).
        place: one of ``STAMP_PLACES``.
        fault: one of ``STAMP_FAULTS``.
        rng: picks the message(s), the copy and the bit.
        n_frames: messages in the log.

    Returns:
        What was done, for the record.
    """
    ros1 = fmt == "ros1"
    frames = [int(f) for f in rng.choice(n_frames, 2, replace=False)]
    stamps = [T0_NS + f * 100_000_000 for f in frames]
    if place == "log" and fmt == "sqlite3":
        db = _data_file(path)
        bit = int(rng.integers(64))

        def change(rows: list[tuple[int, int]]) -> list[tuple[int, int]]:
            a, b = rows[frames[0]], rows[frames[1]]
            if fault == "swap":
                return [(a[0], b[1]), (b[0], a[1])]
            flipped = a[1] ^ (1 << bit)
            return [(a[0], flipped - (1 << 64) if flipped >= 1 << 63 else flipped)]

        _sqlite_stamps(db, change)
        if fault == "swap":
            return f"{fmt} {place} swap frames {frames[0]}<->{frames[1]}"
        return f"{fmt} {place} flip frame {frames[0]} bit {bit}"
    data_file = _data_file(path)
    blob = bytearray(data_file.read_bytes())
    width = 8
    spots: list[list[int]] = []
    for f, t in zip(frames, stamps, strict=True):
        header = _header_at(bytes(blob), t, ros1, f)
        spots.append([header] if place == "header" else _log_copies(bytes(blob), t, ros1, header))
    if fault == "swap":
        first, second = spots[0], spots[1]
        # copies in file order; a message at a chunk's edge has one more (the chunk's bounds)
        for a, b in zip(first, second, strict=False):
            blob[a : a + width], blob[b : b + width] = blob[b : b + width], blob[a : a + width]
        detail = f"frames {frames[0]}<->{frames[1]}, {min(len(first), len(second))} copies"
    else:
        copies = spots[0]
        at = copies[int(rng.integers(len(copies)))]
        bit = int(rng.integers(64))
        word = struct.unpack("<Q", bytes(blob[at : at + width]))[0] ^ (1 << bit)
        blob[at : at + width] = struct.pack("<Q", word)
        detail = f"frame {frames[0]} copy {copies.index(at) + 1}/{len(copies)} bit {bit}"
    data_file.write_bytes(bytes(blob))
    return f"{fmt} {place} {fault} {detail}"


def _on_absolute_grid(result: object) -> pl.DataFrame:
    """The tracks with ``frame`` counted from ``T0_NS`` (the log's first stamp) instead of
    from the episode's first kept stamp (``extra["t0_ns"]``): a dropped first sample moves
    the origin of ``t``, not the time of the others."""
    tracks: pl.DataFrame = result.tracks  # type: ignore[attr-defined]
    t0_ns = int(result.episodes[0].extra["t0_ns"])  # type: ignore[attr-defined]
    rate = float(result.episodes[0].rate_hz)  # type: ignore[attr-defined]
    offset = (t0_ns - T0_NS) / 1e9
    return tracks.with_columns(
        ((pl.col("t") + offset) * rate).round().cast(pl.Int64).alias("frame")
    )


def judge_tracks(reference: object, ingest: Callable[[], object]) -> Outcome:
    """Classify a timestamp fault: every row of the reference must come back unchanged (same
    time, same values within the allowance) unless a warning names what was dropped.

    Args:
        reference: the ``IngestResult`` of the undamaged log.
        ingest: ingests the damaged log.
    """
    try:
        result = ingest()
    except StylePredictError as exc:
        return Outcome("clean-error", str(exc).splitlines()[0][:160])
    except Exception as exc:  # a traceback breaks the one-line rule
        return Outcome("silently-wrong", f"traceback: {type(exc).__name__}: {exc}"[:160])
    warned = bool(result.warnings)  # type: ignore[attr-defined]
    tracks = _on_absolute_grid(result)
    reference = _on_absolute_grid(reference)
    keys = ["frame", "agent_id"]
    joined = tracks.join(reference, on=keys, suffix="_ref", how="inner")
    worst = 0.0
    for col in FIELDS:
        tol = POSITION_TOLERANCE_M if col in ("x", "y") else VELOCITY_TOLERANCE_MPS
        diff = (joined[col] - joined[f"{col}_ref"]).abs().fill_nan(math.inf).fill_null(0.0)
        worst = max(worst, float(diff.max() or 0.0) / tol)  # type: ignore[operator]
    extra = tracks.join(reference, on=keys, how="anti").height
    missing = reference.join(tracks, on=keys, how="anti").height
    if worst > 1.0 or extra:
        return Outcome(
            "silently-wrong", f"worst error {worst:.3g} x tolerance, {extra} rows off the grid"
        )
    lost = reference.join(tracks, on=keys, how="anti")["frame"].unique().to_list()
    edges = {int(reference["frame"].min()), int(reference["frame"].max())}  # type: ignore[arg-type]
    if missing and not warned and len(lost) == 1 and lost[0] in edges:
        # a stamp moved by less than a frame can move the log's end across a grid point:
        # the grid then stops one frame earlier (nothing is wrong, one edge frame is missing)
        return Outcome("harmless", f"edge frame {lost[0]} outside the stamps' span")
    if missing and not warned:
        return Outcome("silently-wrong", f"{missing} rows lost without a warning")
    if warned:
        return Outcome("caught", f"{missing} rows dropped and warned")
    return Outcome("harmless", "tracks unchanged")


STAMP_WRITERS: dict[str, Callable[[Path, pl.DataFrame], Path]] = {
    "ros1": write_ros1_bag,
    "sqlite3": write_sqlite3_bag,
    "mcap": write_mcap_without_crc,
}


def stamp_campaign(
    fmt: str,
    folder: Path,
    runs: int,
    seed: int = 0,
    details: list[tuple[str, Outcome]] | None = None,
) -> Counter[str]:
    """``runs`` timestamp faults (place and fault taken in turn) on one format's log.

    Args:
        fmt: ``ros1``, ``sqlite3`` or ``mcap``.
        folder: where the logs are written.
        runs: faults to try.
        seed: picks messages, copies and bits.
        details: if given, receives (what was done, outcome) per run.

    Returns:
        Outcome counts (also per place and fault, and one entry per silently wrong run).
    """
    import shutil

    from stylepredict.ingest import ingest_file

    writer = STAMP_WRITERS[fmt]
    scene = road_scene()
    n_frames = int(scene["frame"].n_unique())
    clean = writer(folder / f"clean{_suffix(writer)}", scene)
    reference = ingest_file(clean)
    rng = np.random.default_rng([seed, list(STAMP_WRITERS).index(fmt)])
    counts: Counter[str] = Counter()
    for k in range(runs):
        place = STAMP_PLACES[k % 2]
        fault = STAMP_FAULTS[(k // 2) % 2]
        damaged = folder / f"stamp{k}{_suffix(writer)}"
        if clean.is_dir():
            shutil.copytree(clean, damaged)
        else:
            shutil.copy(clean, damaged)
        what = damage_stamp(damaged, fmt, place, fault, rng, n_frames)
        outcome = judge_tracks(reference, lambda d=damaged: ingest_file(d))
        counts[outcome.kind] += 1
        counts[f"{place}-{fault}:{outcome.kind}"] += 1
        if outcome.kind == "silently-wrong":
            counts[f"wrong: {what}: {outcome.detail}"] += 1
        if details is not None:
            details.append((what, outcome))
        if clean.is_dir():
            shutil.rmtree(damaged)
        else:
            damaged.unlink()
    return counts
