"""The writing side of ``annotate``: the engine a block of frames at a time, and the copied log
with the added messages merged in by time.

``engine_blocks`` runs the windowed engine and keeps each block's per-frame rows
(``BLOCK_COLUMNS``) in scratch Parquet; ``AddedMessages`` builds the added messages (behaviour,
scene, transforms, lanes, style events, detected events) a block at a time; ``write_annotated``
copies the log and merges them in by log time, into a temporary file renamed into place when
complete. Memory is bounded by a block per episode, not by the log.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import polars as pl

from stylepredict.engine.features import (
    EngineParams,
    EngineResult,
)
from stylepredict.engine.styles import STYLES
from stylepredict.engine.windowed import WindowedEngine
from stylepredict.report import ReportError
from stylepredict.report import foxglove as fx
from stylepredict.report.annotate_rule import rule_block

BEHAVIOR_ARRAY = "stylepredict_msgs/msg/BehaviorArray"


BEHAVIOR_TOPIC = "/stylepredict/behavior"


SCENE_TOPIC = "/stylepredict/scene"


ADDED_TOPICS = (
    BEHAVIOR_TOPIC,
    SCENE_TOPIC,
    fx.TF_TOPIC,
    fx.LANES_TOPIC,
    fx.EVENTS_TOPIC,
    fx.DETECTED_EVENTS_TOPIC,
)


#: Bits of the per-episode sequence number in an added message's order (a few per frame < 2**40).
EPISODE_ORDER_BITS = 40


VEHICLE_SIZE = (4.5, 1.8, 1.5)  # [m] cube length, width, height drawn per agent


COLOURS = {"aggressive": (0.84, 0.15, 0.16), "conservative": (0.12, 0.47, 0.71)}


class AnnotateError(ReportError):
    """The log cannot be annotated (not an MCAP file, no tracks, a model that does not fit)."""


def behavior_array_schema() -> str:
    """The ROS 2 schema text of ``BehaviorArray`` (``ingest.writer.behavior_array_schema``)."""
    from stylepredict.ingest.writer import behavior_array_schema as schema

    return schema()


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def _scene_update(rows: list[dict[str, Any]], stamp_ns: int, frame_id: str, life_ns: int) -> Any:
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    update = SceneUpdate()
    for row in rows:
        entity = update.entities.add()
        entity.timestamp.FromNanoseconds(stamp_ns)
        entity.frame_id = frame_id
        entity.id = str(row["id"])  # the agent id: selecting it sets the layout variable
        entity.lifetime.FromNanoseconds(life_ns)
        entity.frame_locked = False
        meta = entity.metadata.add()
        meta.key, meta.value = "behavior", row["behavior"]
        cube = entity.cubes.add()
        cube.pose.position.x, cube.pose.position.y = row["x"], row["y"]
        cube.pose.position.z = VEHICLE_SIZE[2] / 2
        yaw = row["yaw"]
        cube.pose.orientation.z, cube.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        cube.size.x, cube.size.y, cube.size.z = VEHICLE_SIZE
        r, g, b = COLOURS[row["behavior"]]
        cube.color.r, cube.color.g, cube.color.b = r, g, b
        p = row["p_aggressive"] if row["behavior"] == "aggressive" else 1.0 - row["p_aggressive"]
        cube.color.a = 0.35 + 0.65 * p
        text = entity.texts.add()
        text.pose.position.x, text.pose.position.y = row["x"], row["y"]
        text.pose.position.z = VEHICLE_SIZE[2] + 1.0
        text.pose.orientation.w = 1.0
        text.billboard = True
        text.font_size = 14.0
        text.scale_invariant = True
        text.color.r = text.color.g = text.color.b = text.color.a = 1.0
        style = f" {row['dominant_style']}" if row["dominant_style"] else ""
        text.text = f"{row['id']} {row['behavior'][:4]} {row['p_aggressive']:.2f}{style}"
    return update


#: The fits' derivatives, kept in the scratch blocks for a model that reads per-frame sequences.
POLYNOMIAL_DERIVATIVES = ("closeness_d1", "closeness_d2", "degree_d1", "degree_d2")


#: Per-frame columns a scratch block keeps for the added messages.
BLOCK_COLUMNS: tuple[str, ...] = (
    "episode_id",
    "agent_id",
    "frame",
    "x",
    "y",
    "vx",
    "vy",
    "closeness",
    "degree",
    "closeness_fit",
    "degree_fit",
    *POLYNOMIAL_DERIVATIVES,
    *(f"{kind}_{s}" for s in STYLES for kind in ("sle", "sie")),
)


def time_base(log: Path, topics: dict[str, set[str]]) -> dict[str, int]:
    """The earliest log time [ns] of each episode's ingested topic(s) (module docstring).

    Raises:
        AnnotateError: an episode without a message on its topic(s).
    """
    from mcap.reader import make_reader

    wanted = set().union(*topics.values()) if all(topics.values()) else None
    t0: dict[str, int] = {}
    with open(log, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        for _schema, channel, message in reader.iter_messages(
            topics=sorted(wanted) if wanted else None, log_time_order=False
        ):
            for ep, ts in topics.items():
                if channel.topic in ts or not ts:
                    t0[ep] = min(t0.get(ep, message.log_time), message.log_time)
    missing = [ep for ep in topics if ep not in t0]
    if missing:
        raise AnnotateError(f"{log}: no message on the ingested topic(s) of episode {missing[0]!r}")
    return t0


def engine_blocks(
    engine: WindowedEngine, tracks: pl.DataFrame, scratch: Path, out: Path
) -> dict[str, list[Path]]:
    """Run ``engine`` block by block; write each block's ``BLOCK_COLUMNS`` to ``scratch``.

    Returns:
        The scratch files per episode, in frame order.

    Raises:
        AnnotateError: a scratch file that cannot be written.
    """
    keys = ["episode_id", "agent_id", "frame"]
    motion = tracks.select(*keys, "x", "y", "vx", "vy")
    files: dict[str, list[Path]] = {}
    n = 0
    for ep in engine.episodes():
        mine = motion.filter(pl.col("episode_id") == ep)
        for block in engine.blocks(ep):
            lo, hi = block["frame"].min(), block["frame"].max()
            part = block.join(
                mine.filter(pl.col("frame").is_between(lo, hi)),
                on=keys,
                how="left",
                maintain_order="left",
            ).select(BLOCK_COLUMNS)
            path = scratch / f"block-{n:06d}.parquet"
            n += 1
            try:
                part.write_parquet(path, compression="lz4")
            except OSError as exc:
                raise AnnotateError(f"cannot write {out}: scratch file {path}: {exc}") from exc
            files.setdefault(ep, []).append(path)
    return files


def block_polynomials(block_files: dict[str, list[Path]]) -> pl.DataFrame:
    """The per-frame fits and derivatives of every block (what an rnn bundle's sequences read:
    a few floats per track row, not the log)."""
    columns = ["episode_id", "agent_id", "frame", "closeness_fit", "degree_fit"]
    files = [f for paths in block_files.values() for f in paths]
    return pl.concat(
        [pl.read_parquet(f, columns=[*columns, *POLYNOMIAL_DERIVATIVES]) for f in files],
        how="vertical_relaxed",
    )


@dataclass
class AddedMessages:
    """The added messages of a log, built a block of frames at a time while the log is copied.

    Attributes:
        block_files: the engine's per-frame rows per episode (``engine_blocks``).
        preds: per-agent ``p_aggressive`` of a model, or ``None`` for the running-SLE rule.
        scales: the rule's q_s (``rule_scales``).
        predictor: the rule or model name written into every message.
        rates: frame rate per episode [Hz].
        t0: the time base per episode [ns] (``time_base``).
        frame_id: the frame of the positions.
        tracks: the log's tracks (lanes, traffic centroid and event positions).
        result: the engine's per-agent tables (events read its summary).
        detected: the detected events' markers, ``(log_time_ns, SceneUpdate bytes)`` in time
            order (``foxglove.detected_markers``).
    """

    block_files: dict[str, list[Path]]
    preds: pl.DataFrame | None
    scales: dict[str, float]
    predictor: str
    rates: dict[str, float]
    t0: dict[str, int]
    frame_id: str
    tracks: pl.DataFrame
    result: EngineResult
    detected: list[tuple[int, bytes]] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=lambda: {"events": 0})
    top_p: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from mcap_ros2._dynamic import serialize_dynamic

        self.encoder = serialize_dynamic(BEHAVIOR_ARRAY, behavior_array_schema())[BEHAVIOR_ARRAY]
        self.episode_ids = sorted(self.t0)
        self.centres = {
            (r["episode_id"], r["frame"]): (float(r["cx"]), float(r["cy"]))
            for r in fx.traffic_centroids(
                self.tracks.select("episode_id", "frame", "x", "y"), self.rates
            ).iter_rows(named=True)
        }
        self.lanes = fx.lane_lines(self.tracks)
        events = fx.style_events(self.result).join(
            self.tracks.select("episode_id", "agent_id", "frame", "x", "y"),
            on=["episode_id", "agent_id", "frame"],
            how="inner",
        )
        self.events_at: dict[tuple[str, int], list[dict[str, Any]]] = {}
        for row in events.iter_rows(named=True):
            self.events_at.setdefault((row["episode_id"], row["frame"]), []).append(row)

    def messages(self) -> Iterator[tuple[int, int, str, bytes]]:
        """Every added message (log_time, order, kind, data) in time order.

        Episodes' frames interleave by time: the per-episode streams are merged, so what is
        held is one block of frames per episode.
        """
        marker_order = len(self.episode_ids) << EPISODE_ORDER_BITS  # after the episodes' own
        markers = (
            (stamp, marker_order + k, "detected", data)
            for k, (stamp, data) in enumerate(self.detected)
        )
        return heapq.merge(
            *(self._episode(i, ep) for i, ep in enumerate(self.episode_ids)),
            markers,
            key=lambda m: (m[0], m[1]),
        )

    def layout_agent(self) -> str:
        """The agent the layout's plots show first: the highest p_aggressive, then the id."""
        if not self.top_p:
            return ""
        return min(self.top_p.items(), key=lambda kv: (-kv[1], kv[0]))[0]

    def _blocks(self, ep: str) -> Iterator[pl.DataFrame]:
        """The episode's per-frame rows with predictions, a block at a time, by frame."""
        carry: pl.DataFrame | None = None
        for path in self.block_files.get(ep, []):
            block = pl.read_parquet(path)
            if self.preds is None:
                preds, carry = rule_block(block, self.scales, carry)
                table = block.join(preds, on=["episode_id", "agent_id", "frame"], how="left")
            else:
                table = block.join(
                    self.preds, on=["episode_id", "agent_id"], how="left"
                ).with_columns(pl.lit("").alias("dominant_style"))
            table = table.with_columns(
                pl.col("p_aggressive").fill_null(0.0), pl.col("dominant_style").fill_null("")
            ).sort("frame", "agent_id")
            for agent, p in (
                table.group_by("agent_id").agg(pl.col("p_aggressive").max()).iter_rows()
            ):
                self.top_p[agent] = max(self.top_p.get(agent, p), p)
            yield table

    def _episode(self, index: int, ep: str) -> Iterator[tuple[int, int, str, bytes]]:
        """One episode's added messages (log_time, order, kind, data), a frame at a time."""
        order = index << EPISODE_ORDER_BITS
        rate = self.rates[ep]
        frame_id = self.frame_id
        traffic = fx.traffic_frame_name(ep, self.episode_ids)
        life_ns = round(2e9 / rate)  # an agent that leaves vanishes after two frames
        first = True
        for table in self._blocks(ep):
            for (frame,), g in table.group_by(["frame"], maintain_order=True):
                stamp_ns = self.t0[ep] + round(int(frame) / rate * 1e9)
                if first:  # lanes once per episode, at its first frame
                    first = False
                    if ep in self.lanes:
                        update = fx.lanes_update(self.lanes[ep], stamp_ns, frame_id)
                        yield (stamp_ns, order, "lanes", update.SerializeToString())
                        order += 1
                agents, scene_rows = _frame_rows(g)
                msg = {
                    "header": {"stamp": _stamp(stamp_ns), "frame_id": frame_id},
                    "episode_id": ep,
                    "predictor": self.predictor,
                    "agents": agents,
                }
                yield (stamp_ns, order, "behavior", self.encoder(msg))
                scene = _scene_update(scene_rows, stamp_ns, frame_id, life_ns)
                yield (stamp_ns, order + 1, "scene", scene.SerializeToString())
                centre = self.centres[(ep, int(frame))]
                transforms = fx.frame_transforms(stamp_ns, frame_id, traffic, centre, scene_rows)
                yield (stamp_ns, order + 2, "tf", transforms.SerializeToString())
                order += 3
                marked = self.events_at.get((ep, int(frame)))
                if marked:
                    life = round(fx.EVENT_LIFETIME_S * 1e9)
                    update = fx.events_update(marked, stamp_ns, frame_id, life)
                    yield (stamp_ns, order, "events", update.SerializeToString())
                    self.counts["events"] += len(marked)
                    order += 1


def _frame_rows(g: pl.DataFrame) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """One frame's ``BehaviorArray`` agents and scene rows."""
    agents, scene_rows = [], []
    for row in g.iter_rows(named=True):
        p = float(row["p_aggressive"])
        behavior = "aggressive" if p >= 0.5 else "conservative"
        agents.append(
            {
                "id": str(row["agent_id"]),
                "x": float(row["x"]),
                "y": float(row["y"]),
                "closeness": _f(row["closeness"]),
                "degree": _f(row["degree"]),
                "closeness_fit": _f(row["closeness_fit"]),
                "degree_fit": _f(row["degree_fit"]),
                **{
                    f"{kind}_{s}": _f(row[f"{kind}_{s}"]) for s in STYLES for kind in ("sle", "sie")
                },
                "behavior": behavior,
                "p_aggressive": p,
                "p_conservative": 1.0 - p,
                "dominant_style": str(row["dominant_style"]),
            }
        )
        vx, vy = _f(row["vx"]), _f(row["vy"])
        yaw = math.atan2(vy, vx) if math.isfinite(vx) and math.isfinite(vy) and (vx or vy) else 0.0
        scene_rows.append(
            {
                "id": str(row["agent_id"]),
                "x": float(row["x"]),
                "y": float(row["y"]),
                "yaw": yaw,
                "behavior": behavior,
                "p_aggressive": p,
                "dominant_style": str(row["dominant_style"]),
            }
        )
    return agents, scene_rows


def _f(v: Any) -> float:
    return math.nan if v is None else float(v)


def log_topics(log: Path) -> set[str]:
    """The topics of ``log``'s channels, as ``ingest`` reads them (its summary, else a scan).

    The project's own container reader, not ``mcap``'s: a damaged file gives the channels before the
    damage (``ingest_file`` then names the damage in one line) instead of ``mcap``'s
    exception.
    """
    from stylepredict.ingest.mcap_container import McapFile

    file = McapFile(log)
    try:
        file.scan_channels()
        return {ch.topic for ch in file.channels.values()}
    finally:
        file.close()


@dataclass
class Written:
    """What ``write_annotated`` wrote."""

    copied: int
    seq: dict[str, int]
    added: AddedMessages


def write_annotated(
    log: Path,
    out: Path,
    added: AddedMessages,
    *,
    predictor: str,
    params: EngineParams,
    frame_id: str,
    tf_topic: str,
) -> Written:
    """Copy ``log`` into ``out`` (through a temporary file) with ``added``'s messages merged in;
    the transforms go to ``tf_topic`` (``/stylepredict/tf`` where the log has its own ``/tf``).

    Raises:
        AnnotateError: an unwritable output.
    """
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcap.reader import make_reader
    from mcap.writer import Writer
    from mcap_protobuf.schema import build_file_descriptor_set

    episode_ids = added.episode_ids
    new_messages = added.messages()
    copied = 0
    tmp = out.with_suffix(out.suffix + ".tmp")
    try:
        with open(log, "rb") as src, open(tmp, "wb") as dst:
            reader = make_reader(src, validate_crcs=True)
            header = reader.get_header()
            writer = Writer(dst)
            writer.start(profile=header.profile, library="stylepredict annotate")
            schema_ids: dict[int, int] = {}
            channel_ids: dict[int, int] = {}
            summary = reader.get_summary()
            if summary is not None:
                for sid, schema in sorted(summary.schemas.items()):
                    schema_ids[sid] = writer.register_schema(
                        schema.name, schema.encoding, schema.data
                    )
                for cid, channel in sorted(summary.channels.items()):
                    channel_ids[cid] = writer.register_channel(
                        channel.topic,
                        channel.message_encoding,
                        schema_ids.get(channel.schema_id, 0),
                        dict(channel.metadata),
                    )
            ros_schema = writer.register_schema(
                BEHAVIOR_ARRAY, "ros2msg", behavior_array_schema().encode()
            )
            behavior_channel = writer.register_channel(BEHAVIOR_TOPIC, "cdr", ros_schema)
            scene_schema = writer.register_schema(
                SceneUpdate.DESCRIPTOR.full_name,
                "protobuf",
                build_file_descriptor_set(SceneUpdate).SerializeToString(),
            )
            scene_channel = writer.register_channel(SCENE_TOPIC, "protobuf", scene_schema)
            tf_schema = writer.register_schema(
                FrameTransforms.DESCRIPTOR.full_name,
                "protobuf",
                build_file_descriptor_set(FrameTransforms).SerializeToString(),
            )
            new_channel = {
                "behavior": behavior_channel,
                "scene": scene_channel,
                "tf": writer.register_channel(tf_topic, "protobuf", tf_schema),
                "lanes": writer.register_channel(fx.LANES_TOPIC, "protobuf", scene_schema),
                "events": writer.register_channel(fx.EVENTS_TOPIC, "protobuf", scene_schema),
                "detected": writer.register_channel(
                    fx.DETECTED_EVENTS_TOPIC, "protobuf", scene_schema
                ),
            }
            seq = dict.fromkeys(new_channel, 0)

            def originals() -> Iterator[tuple[int, int, Any, Any]]:
                for k, (schema, channel, message) in enumerate(
                    reader.iter_messages(log_time_order=True)
                ):
                    if channel.id not in channel_ids:  # a file without a summary section
                        if schema is not None and schema.id not in schema_ids:
                            schema_ids[schema.id] = writer.register_schema(
                                schema.name, schema.encoding, schema.data
                            )
                        channel_ids[channel.id] = writer.register_channel(
                            channel.topic,
                            channel.message_encoding,
                            schema_ids.get(channel.schema_id, 0),
                            dict(channel.metadata),
                        )
                    yield (message.log_time, -1, k, message)

            # originals first at equal log times (-1 sorts before every added message's order)
            merged = heapq.merge(
                originals(), new_messages, key=lambda m: (m[0], m[1], m[2] if m[1] < 0 else 0)
            )
            for log_time, o, a, b in merged:
                if o < 0:
                    message = b
                    writer.add_message(
                        channel_ids[message.channel_id],
                        message.log_time,
                        message.data,
                        message.publish_time,
                        message.sequence,
                    )
                    copied += 1
                else:
                    writer.add_message(new_channel[a], log_time, b, log_time, seq[a])
                    seq[a] += 1
            for attachment in reader.iter_attachments():
                writer.add_attachment(
                    attachment.create_time,
                    attachment.log_time,
                    attachment.name,
                    attachment.media_type,
                    attachment.data,
                )
            for record in reader.iter_metadata():
                writer.add_metadata(record.name, dict(record.metadata))
            writer.add_metadata(
                "stylepredict.annotate",
                {
                    "source": str(log),
                    "predictor": predictor,
                    "behavior_topic": BEHAVIOR_TOPIC,
                    "scene_topic": SCENE_TOPIC,
                    "radius_m": str(params.radius),
                    "window_frames": str(params.window),
                    "frame_id": frame_id,
                    "traffic_frame": fx.traffic_frame_name(episode_ids[0], episode_ids),
                    "tf_topic": tf_topic,
                    "agent": added.layout_agent(),
                },
            )
            writer.finish()
        tmp.replace(out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise AnnotateError(f"cannot write {out}: {exc}") from exc
    except BaseException:  # the added messages are built while writing: leave no partial file
        tmp.unlink(missing_ok=True)
        raise
    return Written(copied, seq, added)
