"""A simulated episode's MCAP, byte for byte what ``write_tracks_mcap`` writes, encoded with numpy.

``stylepredict.ingest.writer.write_tracks_mcap`` encodes each ``TrackedAgentArray`` through
mcap_ros2's dynamic CDR encoder, field by field in Python (~0.15 s for a 40 s, 21-agent
episode — more than the vector simulator spends on the episode itself). A simulated episode has
the same agents, in the same order, in every frame, so every message has the same layout: the
same strings (frame id, episode id, agent ids, types, labels) at the same offsets and the numbers
at fixed offsets. :func:`write_sim_mcap` lays out one message with the CDR rules (little-endian
encapsulation, alignment of each primitive to its size counted after the 4-byte header), fills
the numeric fields of all frames at once through strided numpy views, and hands each message to
the same mcap writer with the same records in the same order (header, schema, metadata, channel,
messages), so the file is identical (tests/sim/test_vector_mcap.py compares the bytes).

Tables whose frames do not all hold the same agents go through ``write_tracks_mcap`` unchanged.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import polars as pl

from stylepredict.ingest.writer import (
    DEFAULT_FRAME_ID,
    DEFAULT_TOPIC,
    TRACKED_AGENT_ARRAY,
    tracked_agent_array_schema,
    write_tracks_mcap,
)

START_TIME_NS = 1_700_000_000_000_000_000  # write_tracks_mcap's default log time of frame 0 [ns]
CDR_LE_HEADER = b"\x00\x01\x00\x00"  # CDR little-endian encapsulation kind + options
CDR_HEADER_BYTES = 4  # alignment is counted after the encapsulation header
AGENT_FLOAT_FIELDS = ("x", "y", "vx", "vy", "heading")  # float64 fields of TrackedAgent, in order


class _Layout:
    """A CDR byte layout under construction: fixed bytes plus the offsets of numeric fields."""

    def __init__(self) -> None:
        self.buf = bytearray(CDR_LE_HEADER)

    def _align(self, size: int) -> None:
        misalignment = (len(self.buf) - CDR_HEADER_BYTES) % size
        if misalignment:
            self.buf.extend(b"\0" * (size - misalignment))

    def placeholder(self, size: int) -> int:
        """Reserve an aligned primitive of ``size`` bytes; return its offset."""
        self._align(size)
        offset = len(self.buf)
        self.buf.extend(b"\0" * size)
        return offset

    def uint32(self, value: int) -> None:
        self._align(4)
        self.buf.extend(struct.pack("<I", value))

    def string(self, value: str) -> None:
        data = value.encode("utf-8")
        self.uint32(len(data) + 1)
        self.buf.extend(data + b"\0")


def _same_agents_every_frame(df: pl.DataFrame) -> bool:
    """Every frame holds the same agents, once each (``df`` sorted by frame and agent id)."""
    n_frames = df["frame"].n_unique()
    if n_frames == 0 or df.height % n_frames:
        return False
    ids = df["agent_id"].to_numpy().reshape(n_frames, -1)
    return bool((ids == ids[0]).all()) and len(set(ids[0])) == ids.shape[1]


def write_sim_mcap(
    tracks: pl.DataFrame,
    path: str | Path,
    *,
    labels: Mapping[str, str] | None = None,
    metadata: Mapping[str, str] | None = None,
    topic: str = DEFAULT_TOPIC,
    frame_id: str = DEFAULT_FRAME_ID,
    start_time_ns: int = START_TIME_NS,
) -> Path:
    """Write one simulated episode as ``write_tracks_mcap`` does (same bytes), fast.

    Args:
        tracks: one episode's tracks with a ``heading`` column (``SIM_TRACKS_SCHEMA``), no nulls.
        path: the ``.mcap`` file to write.
        labels: the driver class per agent id (``label`` field).
        metadata: extra key/values of the ``stylepredict`` metadata record.
        topic: the topic name.
        frame_id: the fixed frame of the positions.
        start_time_ns: log time of frame 0 [ns].

    Returns:
        The path written.

    Raises:
        ValueError: the table holds more or less than one episode.
        OSError: the file cannot be written.
    """
    from mcap_ros2.writer import Writer as Ros2Writer

    nullable = ("x", "y", "vx", "vy", "heading", "lane", "agent_type")
    df = tracks.sort("frame", "agent_id")
    if (
        "heading" not in df.columns
        or any(c not in df.columns or df[c].null_count() for c in nullable)
        or not _same_agents_every_frame(df)
    ):
        return write_tracks_mcap(
            tracks,
            path,
            topic=topic,
            frame_id=frame_id,
            start_time_ns=start_time_ns,
            labels=labels,
            metadata=metadata,
        )
    episodes = tracks["episode_id"].unique().to_list()
    if len(episodes) != 1:
        raise ValueError(f"write_sim_mcap writes one episode per file, got {len(episodes)}")
    episode_id = str(episodes[0])
    frames = df["frame"].unique(maintain_order=True)
    n_frames = frames.len()
    n_agents = df.height // n_frames
    first = df.slice(0, n_agents)
    agent_ids = first["agent_id"].to_list()
    agent_types = first["agent_type"].to_list()
    label_of = labels or {}

    layout = _Layout()
    sec_offset = layout.placeholder(4)
    nanosec_offset = layout.placeholder(4)
    layout.string(frame_id)
    layout.string(episode_id)
    layout.uint32(n_agents)
    float_offsets = np.zeros((n_agents, len(AGENT_FLOAT_FIELDS)), dtype=np.int64)
    lane_offsets = np.zeros(n_agents, dtype=np.int64)
    for k, (agent_id, agent_type) in enumerate(zip(agent_ids, agent_types, strict=True)):
        layout.string(str(agent_id))
        for f in range(len(AGENT_FLOAT_FIELDS)):
            float_offsets[k, f] = layout.placeholder(8)
        lane_offsets[k] = layout.placeholder(2)
        layout.string(agent_type or "unknown")
        layout.string(label_of.get(str(agent_id), ""))
    size = len(layout.buf)
    messages = np.tile(np.frombuffer(bytes(layout.buf), dtype=np.uint8), (n_frames, 1))

    t = df["t"].to_numpy().reshape(n_frames, n_agents)[:, 0]
    stamps = [start_time_ns + round(float(v) * 1e9) for v in t]
    sec = np.array([s // 1_000_000_000 for s in stamps], dtype="<i4")
    nanosec = np.array([s % 1_000_000_000 for s in stamps], dtype="<u4")
    messages[:, sec_offset : sec_offset + 4] = sec.view(np.uint8).reshape(n_frames, 4)
    messages[:, nanosec_offset : nanosec_offset + 4] = nanosec.view(np.uint8).reshape(n_frames, 4)
    for f, name in enumerate(AGENT_FLOAT_FIELDS):
        values = df[name].to_numpy().astype("<f8").reshape(n_frames, n_agents)
        as_bytes = values.view(np.uint8).reshape(n_frames, n_agents, 8)
        for k in range(n_agents):
            o = int(float_offsets[k, f])
            messages[:, o : o + 8] = as_bytes[:, k, :]
    lanes = df["lane"].to_numpy().astype("<i2").reshape(n_frames, n_agents)
    lane_bytes = lanes.view(np.uint8).reshape(n_frames, n_agents, 2)
    for k in range(n_agents):
        o = int(lane_offsets[k])
        messages[:, o : o + 2] = lane_bytes[:, k, :]

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    data = messages.tobytes()
    with open(out, "wb") as fh:
        writer = Ros2Writer(fh)
        schema = writer.register_msgdef(TRACKED_AGENT_ARRAY, tracked_agent_array_schema())
        meta = {"episode_id": episode_id}
        meta.update({str(k): str(v) for k, v in (metadata or {}).items()})
        writer.add_metadata("stylepredict", meta)
        mcap = writer._writer  # the mcap writer behind mcap_ros2's (its write_message encodes)
        channel_id = mcap.register_channel(topic=topic, message_encoding="cdr", schema_id=schema.id)
        for k, stamp in enumerate(stamps):
            mcap.add_message(
                channel_id=channel_id,
                log_time=stamp,
                publish_time=stamp,
                sequence=0,
                data=data[k * size : (k + 1) * size],
            )
        writer.finish()
    return out
