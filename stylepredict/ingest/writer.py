"""Writers for the project's own messages: tracks → MCAP (ROS 2 CDR) with embedded definitions.

The definitions live in ``schemas/msg`` (ROS 2 ``.msg``); the MCAP file carries them as the
schema text (sections separated by exactly 80 ``=``, which both rosbags and mcap_ros2 accept),
so any reader can decode the file without the project installed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import polars as pl
from mcap_ros2.writer import Writer as Ros2Writer

from stylepredict.tracks import conform_tracks

SCHEMA_DIR = Path(__file__).resolve().parent.parent / "schemas"
TRACKED_AGENT_ARRAY = "stylepredict_msgs/msg/TrackedAgentArray"
DEFAULT_TOPIC = "/stylepredict/agents"
DEFAULT_FRAME_ID = "map"
SEPARATOR = "=" * 80

_HEADER_MSG = """builtin_interfaces/Time stamp
string frame_id"""
_TIME_MSG = """int32 sec
uint32 nanosec"""


def _strip_comments(text: str) -> str:
    lines = []
    for line in text.splitlines():
        code = line.split("#", 1)[0].rstrip()
        if code:
            lines.append(code)
    return "\n".join(lines)


def read_msg_definition(name: str) -> str:
    """The text of ``schemas/msg/<name>.msg`` with comments stripped."""
    return _strip_comments((SCHEMA_DIR / "msg" / f"{name}.msg").read_text())


def behavior_array_schema() -> str:
    """The ROS 2 schema text of ``BehaviorArray`` (the behaviour topic of ``annotate`` and
    ``live``) with its dependencies embedded."""
    sections = [
        read_msg_definition("BehaviorArray"),
        f"{SEPARATOR}\nMSG: std_msgs/Header\n{_HEADER_MSG}",
        f"{SEPARATOR}\nMSG: builtin_interfaces/Time\n{_TIME_MSG}",
        f"{SEPARATOR}\nMSG: stylepredict_msgs/AgentBehavior\n"
        + read_msg_definition("AgentBehavior"),
    ]
    return "\n".join(sections) + "\n"


def tracked_agent_array_schema() -> str:
    """The full ROS 2 schema text of ``TrackedAgentArray`` with its dependencies embedded."""
    sections = [
        read_msg_definition("TrackedAgentArray"),
        f"{SEPARATOR}\nMSG: std_msgs/Header\n{_HEADER_MSG}",
        f"{SEPARATOR}\nMSG: builtin_interfaces/Time\n{_TIME_MSG}",
        f"{SEPARATOR}\nMSG: stylepredict_msgs/TrackedAgent\n{read_msg_definition('TrackedAgent')}",
    ]
    return "\n".join(sections) + "\n"


def _nan_to(value: Any, default: float = math.nan) -> float:
    return default if value is None else float(value)


def write_tracks_mcap(
    tracks: pl.DataFrame,
    path: str | Path,
    *,
    topic: str = DEFAULT_TOPIC,
    frame_id: str = DEFAULT_FRAME_ID,
    start_time_ns: int = 1_700_000_000_000_000_000,
    heading: Mapping[tuple[int, str], float] | None = None,
    labels: Mapping[str, str] | None = None,
    metadata: Mapping[str, str] | None = None,
) -> Path:
    """Write one episode's tracks as ``TrackedAgentArray`` messages, one per frame.

    Args:
        tracks: a tracks table holding exactly one episode.
        path: the ``.mcap`` file to write.
        topic: the topic name.
        frame_id: the fixed frame the positions are in.
        start_time_ns: log time of frame 0 [ns since the Unix epoch].
        heading: optional yaw [rad] per (frame, agent_id); a ``heading`` column in ``tracks``
            is used first.
        labels: optional driver class per agent_id (written to ``label``).
        metadata: extra key/values for an MCAP metadata record named ``stylepredict``
            (``episode_id`` is always written).

    Returns:
        The path written.
    """
    has_heading = "heading" in tracks.columns
    heading_col = tracks["heading"] if has_heading else None
    df = conform_tracks(tracks)
    if has_heading and heading_col is not None:
        df = df.with_columns(heading_col.alias("heading"))
    episodes = df["episode_id"].unique().to_list()
    if len(episodes) != 1:
        raise ValueError(f"write_tracks_mcap writes one episode per file, got {len(episodes)}")
    episode_id = episodes[0]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    df = df.sort("frame", "agent_id")
    with open(path, "wb") as fh:
        writer = Ros2Writer(fh)
        schema = writer.register_msgdef(TRACKED_AGENT_ARRAY, tracked_agent_array_schema())
        meta = {"episode_id": str(episode_id)}
        meta.update({str(k): str(v) for k, v in (metadata or {}).items()})
        writer._writer.add_metadata("stylepredict", meta)
        for (frame,), g in df.group_by(["frame"], maintain_order=True):
            t = float(g["t"][0])
            stamp_ns = start_time_ns + round(t * 1e9)
            agents = []
            for row in g.iter_rows(named=True):
                yaw = row.get("heading") if has_heading else None
                if yaw is None and heading is not None:
                    yaw = heading.get((int(frame), row["agent_id"]))
                lane = row["lane"]
                agents.append(
                    {
                        "id": row["agent_id"],
                        "x": float(row["x"]),
                        "y": float(row["y"]),
                        "vx": _nan_to(row["vx"]),
                        "vy": _nan_to(row["vy"]),
                        "heading": _nan_to(yaw),
                        "lane": -1 if lane is None else int(lane),
                        "agent_type": row["agent_type"] or "unknown",
                        "label": (labels or {}).get(row["agent_id"], ""),
                    }
                )
            msg = {
                "header": {
                    "stamp": {
                        "sec": stamp_ns // 1_000_000_000,
                        "nanosec": stamp_ns % 1_000_000_000,
                    },
                    "frame_id": frame_id,
                },
                "episode_id": str(episode_id),
                "agents": agents,
            }
            writer.write_message(topic, schema, msg, log_time=stamp_ns, publish_time=stamp_ns)
        writer.finish()
    return path


JSONSCHEMA_PATH = SCHEMA_DIR / "jsonschema" / "TrackedAgentArray.json"


def write_tracks_mcap_json(
    tracks: pl.DataFrame,
    path: str | Path,
    *,
    topic: str = DEFAULT_TOPIC,
    frame_id: str = DEFAULT_FRAME_ID,
    start_time_ns: int = 1_700_000_000_000_000_000,
    metadata: Mapping[str, str] | None = None,
) -> Path:
    """Write one episode as JSON ``TrackedAgentArray`` messages (schema ``jsonschema``).

    The JSON Schema is ``schemas/jsonschema/TrackedAgentArray.json``; unknown velocities are
    ``null`` and an unknown lane is ``-1``, as in the ROS 2 message.

    Returns:
        The path written.
    """
    import json

    from mcap.writer import Writer

    df = conform_tracks(tracks).sort("frame", "agent_id")
    episodes = df["episode_id"].unique().to_list()
    if len(episodes) != 1:
        raise ValueError(f"write_tracks_mcap_json writes one episode per file, got {len(episodes)}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="stylepredict")
        sid = w.register_schema(
            name=TRACKED_AGENT_ARRAY, encoding="jsonschema", data=JSONSCHEMA_PATH.read_bytes()
        )
        cid = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        meta = {"episode_id": str(episodes[0])}
        meta.update({str(k): str(v) for k, v in (metadata or {}).items()})
        w.add_metadata("stylepredict", meta)
        for (_frame,), g in df.group_by(["frame"], maintain_order=True):
            stamp_ns = start_time_ns + round(float(g["t"][0]) * 1e9)
            agents = [
                {
                    "id": r["agent_id"],
                    "x": r["x"],
                    "y": r["y"],
                    "vx": r["vx"],
                    "vy": r["vy"],
                    "heading": None,
                    "lane": -1 if r["lane"] is None else int(r["lane"]),
                    "agent_type": r["agent_type"] or "unknown",
                    "label": "",
                }
                for r in g.iter_rows(named=True)
            ]
            msg = {
                "header": {
                    "stamp": {
                        "sec": stamp_ns // 1_000_000_000,
                        "nanosec": stamp_ns % 1_000_000_000,
                    },
                    "frame_id": frame_id,
                },
                "episode_id": str(episodes[0]),
                "agents": agents,
            }
            w.add_message(
                cid, log_time=stamp_ns, publish_time=stamp_ns, data=json.dumps(msg).encode()
            )
        w.finish()
    return path
