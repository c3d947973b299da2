"""Detected events as Foxglove markers: ``foxglove.SceneUpdate`` on ``/stylepredict/events``.

Each event becomes, at its moment ``t``, a text label ``<style> <direction>`` above the agent's
position and a small sphere there, kept for ``lifetime_s``. Messages are stamped
``t0_ns + t · 1e9``: give the log's own first log time as ``t0_ns`` and Foxglove Studio lines the
markers up with the log when both files are opened together; for a tracks table or dataset,
``origins`` put them on the input's own clock (the times of the events file).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import polars as pl

from stylepredict.detection.schema import check_events
from stylepredict.errors import ConfigError

EVENTS_TOPIC = "/stylepredict/events"
DEFAULT_LIFETIME_S = 2.0  # [s] how long a marker stays visible after its event
MARKER_HEIGHT_M = 3.0  # [m] height of the label above the road
SPHERE_M = 1.0  # [m] diameter of the marker sphere
STYLE_COLOURS: dict[str, tuple[float, float, float]] = {
    "lane_change": (0.95, 0.77, 0.06),
    "sudden_lane_change": (0.90, 0.30, 0.10),
    "overtaking": (0.20, 0.70, 0.30),
    "weaving": (0.60, 0.25, 0.75),
    "overspeeding": (0.85, 0.10, 0.15),
}


def write_event_markers(
    events: pl.DataFrame,
    tracks: pl.DataFrame,
    path: str | Path,
    *,
    t0_ns: int = 0,
    origins: Mapping[str, float] | None = None,
    frame_id: str = "map",
    lifetime_s: float = DEFAULT_LIFETIME_S,
) -> int:
    """Write the events as ``SceneUpdate`` markers into a new MCAP file.

    Args:
        events: an events table.
        tracks: the tracks the events came from (positions at the event times).
        path: the ``.mcap`` file to write.
        t0_ns: log time of ``t = 0`` [ns].
        origins: per episode, the input time [s] of the tracks' ``t = 0``
            (``stylepredict.ingest.read_input``): markers are then stamped on the input's own
            clock, as ``on_input_axis`` puts the events.
        frame_id: the fixed frame of the positions.
        lifetime_s: how long each marker stays [s].

    Returns:
        The number of messages written (one per event).

    Raises:
        ConfigError: not an events table, or the file cannot be written.
    """
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcap_protobuf.writer import Writer

    events = check_events(events)
    pos = tracks.select("episode_id", "agent_id", pl.col("t").alias("t_pos"), "x", "y")
    placed = (
        events.sort("t")
        .with_row_index("_event")
        .join(pos, on=["episode_id", "agent_id"], how="left")
        .sort("_event", (pl.col("t") - pl.col("t_pos")).abs())
        .unique("_event", keep="first", maintain_order=True)
    )
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as fh:
            writer = Writer(fh)
            for k, row in enumerate(placed.iter_rows(named=True)):
                origin = origins.get(row["episode_id"], 0.0) if origins else 0.0
                stamp = t0_ns + round((row["t"] + origin) * 1e9)
                update = SceneUpdate()
                entity = update.entities.add()
                entity.timestamp.FromNanoseconds(stamp)
                entity.frame_id = frame_id
                entity.id = f"event/{k}"
                entity.lifetime.FromNanoseconds(round(lifetime_s * 1e9))
                for key in ("style", "agent_id", "detector"):
                    meta = entity.metadata.add()
                    meta.key, meta.value = key, str(row[key])
                x = row["x"] if row["x"] is not None else math.nan
                y = row["y"] if row["y"] is not None else math.nan
                r, g, b = STYLE_COLOURS.get(row["style"], (1.0, 1.0, 1.0))
                sphere = entity.spheres.add()
                sphere.pose.position.x, sphere.pose.position.y = x, y
                sphere.pose.position.z = MARKER_HEIGHT_M - 1.0
                sphere.pose.orientation.w = 1.0
                sphere.size.x = sphere.size.y = sphere.size.z = SPHERE_M
                sphere.color.r, sphere.color.g, sphere.color.b, sphere.color.a = r, g, b, 0.9
                text = entity.texts.add()
                text.pose.position.x, text.pose.position.y = x, y
                text.pose.position.z = MARKER_HEIGHT_M
                text.pose.orientation.w = 1.0
                text.billboard = True
                text.font_size = 14.0
                text.scale_invariant = True
                text.color.r, text.color.g, text.color.b, text.color.a = r, g, b, 1.0
                direction = f" {row['direction']}" if row["direction"] else ""
                text.text = f"{row['agent_id']} {row['style']}{direction}"
                writer.write_message(
                    topic=EVENTS_TOPIC, message=update, log_time=stamp, publish_time=stamp
                )
            writer.finish()
    except OSError as exc:
        raise ConfigError(f"cannot write {path}: {exc}") from exc
    return placed.height
