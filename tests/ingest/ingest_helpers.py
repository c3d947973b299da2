"""Fixture builders shared by the ingest tests (they write every input file themselves)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import polars as pl


def synthetic_tracks(
    n_frames: int = 30,
    n_agents: int = 4,
    episode_id: str = "ep_test",
    rate: float = 10.0,
    seed: int = 0,
) -> pl.DataFrame:
    """A small tracks table on the grid: straight lines with random speeds, some nulls."""
    rng = np.random.default_rng(seed)
    rows = []
    speeds = rng.uniform(5, 30, n_agents)
    for f in range(n_frames):
        for a in range(n_agents):
            rows.append(
                {
                    "episode_id": episode_id,
                    "frame": f,
                    "t": f / rate,
                    "agent_id": f"{a + 10}",
                    "x": float(speeds[a] * f / rate + 7.0 * a),
                    "y": float(3.5 * (a % 3)),
                    "vx": float(speeds[a]) if a != 1 else None,
                    "vy": 0.0 if a != 1 else None,
                    "agent_type": ["car", "truck", "bus", "motorcycle"][a % 4],
                    "lane": (a % 3) if a != 2 else None,
                }
            )
    from stylepredict.tracks import conform_tracks

    return conform_tracks(pl.DataFrame(rows))


def write_ros2_mcap(
    path: Path,
    topic_msgs: dict[str, tuple[str, str, list[tuple[int, dict]]]],
    chunk_size: int = 1024 * 1024,
    compression: str = "zstd",
) -> Path:
    """Write an MCAP with mcap_ros2's writer: topic → (type, definition text, [(t_ns, msg)])."""
    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer

    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}
    events = []
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=chunk_size, compression=comp[compression])
        schemas = {}
        for topic, (typ, text, msgs) in topic_msgs.items():
            schemas[topic] = w.register_msgdef(typ, text)
            events += [(t, topic, m) for t, m in msgs]
        events.sort(key=lambda e: e[0])
        for t, topic, m in events:
            w.write_message(topic, schemas[topic], m, log_time=t, publish_time=t)
        w.finish()
    return path


def stamp(t_ns: int) -> dict:
    return {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000}


def copy_mcap(
    src: Path,
    dst: Path,
    add: Any = None,
    **writer_options: Any,
) -> Path:
    """Copy ``src``'s schemas, channels and messages into a new MCAP ``dst`` with mcap's own
    writer (``writer_options`` passed to it, e.g. ``repeat_channels=False``).

    ``add(writer, schema_ids, summary)``, when given, runs once the copies are registered (to
    register more: ``schema_ids`` maps ``src``'s schema ids to ``dst``'s) and may return a
    callback that gets each copied message (to write more beside it).
    """
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as a, open(dst, "wb") as b:
        reader = make_reader(a)
        summary = reader.get_summary()
        assert summary is not None
        writer = Writer(b, **writer_options)
        writer.start(profile="ros2", library="test")
        sids = {
            k: writer.register_schema(s.name, s.encoding, s.data)
            for k, s in summary.schemas.items()
        }
        cids = {
            k: writer.register_channel(c.topic, c.message_encoding, sids[c.schema_id])
            for k, c in summary.channels.items()
        }
        after = add(writer, sids, summary) if add is not None else None
        for _s, ch, m in reader.iter_messages():
            writer.add_message(cids[ch.id], m.log_time, m.data, m.publish_time, m.sequence)
            if after is not None:
                after(m)
        writer.finish()
    return dst
