"""Behaviour-annotated MCAP: a log's own messages, untouched, plus behaviour topics for Foxglove.

``annotate_log(log, out)`` reads the tracks of ``log`` through the project's ingestion
(``stylepredict.ingest.ingest_file``), runs the engine, and writes ``out`` holding:

- **every original record copied byte-for-byte**: each schema (name, encoding, data), each
  channel (topic, message encoding, metadata), each message (log time, publish time, sequence,
  data), every attachment and metadata record. Schema and channel *ids* may be renumbered (an
  id is a file-local handle, not content); chunking and compression are the writer's (zstd).
- ``/stylepredict/behavior`` (``stylepredict_msgs/msg/BehaviorArray``, ROS 2 CDR, definition in
  ``schemas/msg``): per frame and agent, ζ_c and ζ_d, their fitted polynomials, the SLE/SIE of
  every style, the predicted class with its probabilities and the dominant style;
- ``/stylepredict/scene`` (``foxglove.SceneUpdate``, protobuf): a cube per agent coloured by
  the predicted class (red aggressive, blue conservative, the opacity following the
  probability) with a text label ``<id> <class> <p> <style>``; the entity id is the agent id,
  so selecting a car sets the layout variable the plots read;
- ``/tf``, ``/stylepredict/lanes`` and ``/stylepredict/events`` (``stylepredict.report.foxglove``):
  a frame that moves with the traffic (and one per agent), lane centre lines where the tracks
  carry lanes, and markers of the style events;
- beside the file, a Foxglove layout (``<out>.layout.json``, ``foxglove.layout``): a 3D panel
  following the traffic frame, plots of ζ_c, ζ_d and the SLEs of a selected agent, the events.
  Open the MCAP in Foxglove, import the layout (*Layouts → Import from file*) and play.

**Time base.** The tracks' ``t`` is relative to the first observation of the ingested topic
(``ingest._finish_episode``). **Decision:** the annotation of frame f is stamped
``t0 + f / rate`` with ``t0`` the earliest log time of the ingested topic(s), so the behaviour
of a frame lines up with the source message it came from in logs whose header stamps equal
their log times (the simulator's, most recorders'); with a constant stamp/log-time offset the
overlay is shifted by that offset.

**Prediction.**

- ``--model DIR`` (``stylepredict.models.save_model`` folder of a model reading the engine's
  summary features: lr, svm, mlp, majority): ``predict_proba`` on each agent's features over its
  whole track; the class is constant along the track (the model sees the whole track).
- Otherwise the **running-SLE rule** (``rule:running-sle-v1``), causal so the styles *appear*
  as the log plays: for style s, r_s(t) = max_{u ≤ t} SLE_s(u) / q_s, with q_s the 75th
  percentile of the per-agent SLE_max_s over this log's agents (a car as extreme as the top
  quarter of the log scores 1); score(t) = max_s min(r_s(t), 3); p_aggressive(t) =
  1 / (1 + exp(−4 (score(t) − 1))). The dominant style is the argmax of r_s. It is
  relative to the log's own traffic: in a log of only calm drivers, the calmest still look calm
  but the top quarter crosses 0.5; use a trained model for absolute judgements.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stylepredict.engine.features import (
    EngineParams,
    EngineResult,
    feature_columns,
    model_feature_columns,
    run_engine,
)
from stylepredict.engine.styles import STYLE_ABBREVIATIONS, STYLES
from stylepredict.report import ReportError
from stylepredict.report import foxglove as fx

BEHAVIOR_ARRAY = "stylepredict_msgs/msg/BehaviorArray"
BEHAVIOR_TOPIC = "/stylepredict/behavior"
SCENE_TOPIC = "/stylepredict/scene"
ADDED_TOPICS = (BEHAVIOR_TOPIC, SCENE_TOPIC, fx.TF_TOPIC, fx.LANES_TOPIC, fx.EVENTS_TOPIC)
RULE_NAME = "rule:running-sle-v1"
RULE_QUANTILE = 0.75  # per-agent SLE_max quantile that scores 1
#: Bits of the per-episode sequence number in an added message's order (a few per frame < 2**40).
EPISODE_ORDER_BITS = 40
RULE_CAP = 3.0  # cap of a style's normalised score
RULE_GAIN = 4.0  # slope of the logistic at score 1
VEHICLE_SIZE = (4.5, 1.8, 1.5)  # [m] cube length, width, height drawn per agent
COLOURS = {"aggressive": (0.84, 0.15, 0.16), "conservative": (0.12, 0.47, 0.71)}


class AnnotateError(ReportError):
    """The log cannot be annotated (not an MCAP file, no tracks, a model that does not fit)."""


def behavior_array_schema() -> str:
    """The ROS 2 schema text of ``BehaviorArray`` (``ingest.writer.behavior_array_schema``)."""
    from stylepredict.ingest.writer import behavior_array_schema as schema

    return schema()


# --------------------------------------------------------------------------------------------
# Prediction
# --------------------------------------------------------------------------------------------


def rule_predictions(result: EngineResult) -> pl.DataFrame:
    """The running-SLE rule (module docstring) per frame.

    Returns:
        ``episode_id, agent_id, frame, p_aggressive, dominant_style``.
    """
    styles = result.styles.sort("episode_id", "agent_id", "frame")
    feats = result.features
    exprs = []
    ratios = []
    for style in STYLES:
        q = feats[f"sle_max_{style}"].quantile(RULE_QUANTILE)
        scale = float(q) if q is not None and math.isfinite(q) and q > 0 else math.inf
        name = f"_r_{style}"
        ratios.append(name)
        exprs.append(
            (
                pl.col(f"sle_{style}")
                .fill_nan(0.0)
                .fill_null(0.0)
                .cum_max()
                .over("episode_id", "agent_id")
                / scale
            )
            .clip(upper_bound=RULE_CAP)
            .alias(name)
        )
    out = styles.with_columns(*exprs).select("episode_id", "agent_id", "frame", *ratios)
    score = out.select(pl.max_horizontal(ratios)).to_series().to_numpy()
    r = out.select(ratios).to_numpy()
    best = np.argmax(r, axis=1)
    abbrev = np.array([STYLE_ABBREVIATIONS[s] for s in STYLES])
    dominant = np.where(r.max(axis=1) > 0, abbrev[best], "")
    p = 1.0 / (1.0 + np.exp(-RULE_GAIN * (score - 1.0)))
    return out.select("episode_id", "agent_id", "frame").with_columns(
        pl.Series("p_aggressive", p), pl.Series("dominant_style", dominant)
    )


def _scoring_bundle(model: str | Path | None) -> Any:
    """The scoring bundle (``stylepredict.models.bundle``) at ``model``, or None if it is none.

    Raises:
        AnnotateError: a bundle that cannot be loaded.
    """
    from stylepredict.models.bundle import SCORING_FILE, load_scoring_model

    if model is None or not (Path(model) / SCORING_FILE).is_file():
        return None
    try:
        return load_scoring_model(model)
    except Exception as exc:  # ModelError and what loaders raise on foreign folders
        raise AnnotateError(f"--model {model}: {' '.join(str(exc).split())}") from exc


def model_predictions(result: EngineResult, model_dir: str | Path) -> tuple[pl.DataFrame, str]:
    """Per-agent probabilities from a saved model (constant along each agent's track).

    Returns:
        ``episode_id, agent_id, p_aggressive`` and the predictor's name.

    Raises:
        AnnotateError: the model cannot be loaded or does not read summary features.
    """
    from stylepredict.models import load_model

    try:
        model = load_model(model_dir)
    except Exception as exc:  # ModelError and what loaders raise on foreign folders
        raise AnnotateError(f"--model {model_dir}: {' '.join(str(exc).split())}") from exc
    from stylepredict.models.rnn import SequenceRNNClassifier

    name = Path(model_dir).name
    if isinstance(model, SequenceRNNClassifier):
        raise AnnotateError(
            f"--model {model_dir}: an RNN reads per-frame sequences, annotate feeds summary "
            "features (use lr, svm, mlp or majority)"
        )
    cols = model_feature_columns(feature_columns(result.params))[0]
    expected = getattr(model, "n_features_in_", None)
    if expected is not None and int(expected) != len(cols):
        raise AnnotateError(
            f"--model {model_dir}: the model reads {expected} features, the engine gives "
            f"{len(cols)} ({'with' if result.params.kinematic_features else 'without'} "
            "kinematic features)"
        )
    X = result.features.select(cols).to_numpy().astype(np.float64)
    try:
        proba = np.asarray(model.predict_proba(X), dtype=np.float64)
        classes = [str(c) for c in getattr(model, "classes_", ["aggressive", "conservative"])]
    except Exception as exc:
        raise AnnotateError(
            f"--model {model_dir}: predict_proba failed on {len(cols)} features: "
            f"{' '.join(str(exc).split())}"
        ) from exc
    if "aggressive" not in classes:
        raise AnnotateError(f"--model {model_dir}: classes {classes} lack 'aggressive'")
    p = proba[:, classes.index("aggressive")]
    keys = result.features.select("episode_id", "agent_id")
    return keys.with_columns(pl.Series("p_aggressive", p)), f"model:{name}"


# --------------------------------------------------------------------------------------------
# Messages
# --------------------------------------------------------------------------------------------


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


@dataclass
class AnnotateResult:
    """What ``annotate_log`` wrote.

    Attributes:
        path: the output file.
        copied: original messages copied.
        behavior_messages: ``BehaviorArray`` messages added.
        scene_messages: ``SceneUpdate`` messages added.
        predictor: the rule or model used.
        agents: agents annotated.
        seconds: wall time.
        transform_messages: ``FrameTransforms`` messages added (one per frame).
        event_markers: style events marked.
        lane_lines: lane centre lines drawn (0 when the input has no lanes).
        layout: the Foxglove layout written, if one.
        agent: the agent the layout's plots show first (the most aggressive one).
    """

    path: Path
    copied: int
    behavior_messages: int
    scene_messages: int
    predictor: str
    agents: int
    seconds: float
    transform_messages: int = 0
    event_markers: int = 0
    lane_lines: int = 0
    layout: Path | None = None
    agent: str = ""


def _frames(
    tracks: pl.DataFrame,
    result: EngineResult,
    preds: pl.DataFrame,
    per_frame: bool,
) -> pl.DataFrame:
    keys = ["episode_id", "agent_id", "frame"]
    table = (
        tracks.select(*keys, "x", "y", "vx", "vy")
        .join(
            result.polynomials.select(*keys, "closeness", "degree", "closeness_fit", "degree_fit"),
            on=keys,
            how="left",
        )
        .join(result.styles.drop("t"), on=keys, how="left")
    )
    if per_frame:
        table = table.join(preds, on=keys, how="left")
    else:
        table = table.join(preds, on=["episode_id", "agent_id"], how="left").with_columns(
            pl.lit("").alias("dominant_style")
        )
    return table.with_columns(
        pl.col("p_aggressive").fill_null(0.0), pl.col("dominant_style").fill_null("")
    ).sort("episode_id", "frame", "agent_id")


def _f(v: Any) -> float:
    return math.nan if v is None else float(v)


def annotate_log(
    log: str | Path,
    out: str | Path,
    *,
    params: EngineParams | None = None,
    model: str | Path | None = None,
    topic: str | None = None,
    frame_id: str = "map",
    layout: str | Path | None = None,
) -> AnnotateResult:
    """Copy ``log`` into ``out`` and add the behaviour topics (module docstring).

    Args:
        log: an MCAP file.
        out: the annotated MCAP to write (must differ from ``log``).
        params: engine parameters (``radius`` etc.).
        model: a saved model folder; default the running-SLE rule.
        topic: the topic(s) to ingest (default: the one an adapter fits).
        frame_id: the frame the positions are in (written into headers and scene entities).
        layout: where to write the Foxglove layout (JSON); ``None``: no layout.

    Returns:
        What was written.

    Raises:
        AnnotateError: not an MCAP file, ``out`` equals ``log``, unusable model, unwritable
            output or layout.
        IngestError: the log cannot be read into tracks.
    """
    from mcap.reader import make_reader
    from mcap.writer import Writer
    from mcap_protobuf.schema import build_file_descriptor_set
    from mcap_ros2._dynamic import serialize_dynamic

    from stylepredict.ingest import ingest_file

    start = time.perf_counter()
    log, out = Path(log), Path(out)
    with open(log, "rb") as fh:
        if fh.read(8) != b"\x89MCAP0\r\n":
            raise AnnotateError(f"{log}: not an MCAP file (annotate copies MCAP logs)")
    from stylepredict.safeio import OutputError, check_output

    try:
        check_output(out, [log])
    except OutputError as exc:
        raise AnnotateError(str(exc)) from None
    ingested = ingest_file(log, topic=topic)
    tracks = ingested.tracks
    params = params or EngineParams()
    bundle = _scoring_bundle(model)
    if bundle is not None:
        params = bundle.engine  # the features the model was trained on
    result = run_engine(tracks, params)
    if bundle is not None:
        from stylepredict.models.serving import predict_agents

        preds = predict_agents(
            bundle, result.features, result.polynomials, tracks, str(log)
        ).select("episode_id", "agent_id", "p_aggressive")
        predictor = f"model:{bundle.name}"
        per_frame = False
    elif model is not None:
        preds, predictor = model_predictions(result, model)
        per_frame = False
    else:
        preds, predictor = rule_predictions(result), RULE_NAME
        per_frame = True
    table = _frames(tracks, result, preds, per_frame)
    topics = {
        ep.episode_id: {t.strip() for t in ep.topic.split(",") if t.strip()}
        for ep in ingested.episodes
    }
    rates = {ep.episode_id: float(ep.rate_hz) for ep in ingested.episodes}

    # the time base: earliest log time of the ingested topic(s)
    t0: dict[str, int] = {}
    with open(log, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            del schema
            for ep, ts in topics.items():
                if channel.topic in ts or not ts:
                    t0[ep] = min(t0.get(ep, message.log_time), message.log_time)
    missing = [ep for ep in topics if ep not in t0]
    if missing:
        raise AnnotateError(f"{log}: no message on the ingested topic(s) of episode {missing[0]!r}")

    encoder = serialize_dynamic(BEHAVIOR_ARRAY, behavior_array_schema())[BEHAVIOR_ARRAY]
    episode_ids = sorted(topics)
    centres = {
        (r["episode_id"], r["frame"]): (float(r["cx"]), float(r["cy"]))
        for r in fx.traffic_centroids(table, rates).iter_rows(named=True)
    }
    lanes = fx.lane_lines(tracks)
    events = fx.style_events(result).join(
        table.select("episode_id", "agent_id", "frame", "x", "y"),
        on=["episode_id", "agent_id", "frame"],
        how="inner",
    )
    events_at: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for row in events.iter_rows(named=True):
        events_at.setdefault((row["episode_id"], row["frame"]), []).append(row)
    counts = {"events": 0}
    lanes_written: set[str] = set()

    def episode_messages(index: int, part: pl.DataFrame) -> Iterator[tuple[int, int, str, bytes]]:
        """One episode's added messages (log_time, order, kind, data), a frame at a time."""
        order = index << EPISODE_ORDER_BITS
        for (ep, frame), g in part.group_by(["episode_id", "frame"], maintain_order=True):
            rate = rates[str(ep)]
            stamp_ns = t0[str(ep)] + round(int(frame) / rate * 1e9)  # type: ignore[call-overload]
            if str(ep) not in lanes_written:  # lanes once per episode, at its first frame
                lanes_written.add(str(ep))
                if str(ep) in lanes:
                    update = fx.lanes_update(lanes[str(ep)], stamp_ns, frame_id)
                    yield (stamp_ns, order, "lanes", update.SerializeToString())
                    order += 1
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
                            f"{kind}_{s}": _f(row[f"{kind}_{s}"])
                            for s in STYLES
                            for kind in ("sle", "sie")
                        },
                        "behavior": behavior,
                        "p_aggressive": p,
                        "p_conservative": 1.0 - p,
                        "dominant_style": str(row["dominant_style"]),
                    }
                )
                vx, vy = _f(row["vx"]), _f(row["vy"])
                yaw = (
                    math.atan2(vy, vx)
                    if math.isfinite(vx) and math.isfinite(vy) and (vx or vy)
                    else 0.0
                )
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
            msg = {
                "header": {"stamp": _stamp(stamp_ns), "frame_id": frame_id},
                "episode_id": str(ep),
                "predictor": predictor,
                "agents": agents,
            }
            yield (stamp_ns, order, "behavior", encoder(msg))
            life_ns = round(2e9 / rate)  # an agent that leaves vanishes after two frames
            scene = _scene_update(scene_rows, stamp_ns, frame_id, life_ns)
            yield (stamp_ns, order + 1, "scene", scene.SerializeToString())
            traffic = fx.traffic_frame_name(str(ep), episode_ids)
            centre = centres[(str(ep), int(frame))]  # type: ignore[call-overload]
            transforms = fx.frame_transforms(stamp_ns, frame_id, traffic, centre, scene_rows)
            yield (stamp_ns, order + 2, "tf", transforms.SerializeToString())
            order += 3
            marked = events_at.get((str(ep), int(frame)))  # type: ignore[call-overload]
            if marked:
                life = round(fx.EVENT_LIFETIME_S * 1e9)
                update = fx.events_update(marked, stamp_ns, frame_id, life)
                yield (stamp_ns, order, "events", update.SerializeToString())
                counts["events"] += len(marked)
                order += 1

    # episodes' frames interleave by time: merge the per-episode streams instead of building
    # and sorting every added message (memory bounded by a frame per episode, not the log)
    parts = table.partition_by("episode_id", maintain_order=True)
    new_messages = heapq.merge(
        *(
            episode_messages(i, part.sort("frame", maintain_order=True))
            for i, part in enumerate(parts)
        ),
        key=lambda m: (m[0], m[1]),
    )
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    top = (
        table.group_by("agent_id")
        .agg(pl.col("p_aggressive").max())
        .sort("p_aggressive", "agent_id", descending=[True, False])
    )
    agent = str(top["agent_id"][0]) if top.height else ""

    copied = 0
    out.parent.mkdir(parents=True, exist_ok=True)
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
                "tf": writer.register_channel(fx.TF_TOPIC, "protobuf", tf_schema),
                "lanes": writer.register_channel(fx.LANES_TOPIC, "protobuf", scene_schema),
                "events": writer.register_channel(fx.EVENTS_TOPIC, "protobuf", scene_schema),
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

            added = new_messages
            # originals first at equal log times (-1 sorts before every added message's order)
            merged = heapq.merge(
                originals(), added, key=lambda m: (m[0], m[1], m[2] if m[1] < 0 else 0)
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
                    "agent": agent,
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
    layout_path = None
    if layout is not None:
        layout_path = Path(layout)
        spec = fx.layout(
            agent=agent,
            frame_id=frame_id,
            traffic_frame=fx.traffic_frame_name(episode_ids[0], episode_ids),
            behavior_topic=BEHAVIOR_TOPIC,
            scene_topic=SCENE_TOPIC,
        )
        try:
            layout_path.parent.mkdir(parents=True, exist_ok=True)
            layout_path.write_text(spec.to_json() + "\n")
        except OSError as exc:
            raise AnnotateError(f"cannot write the layout {layout_path}: {exc}") from exc
    return AnnotateResult(
        path=out,
        copied=copied,
        behavior_messages=seq["behavior"],
        scene_messages=seq["scene"],
        predictor=predictor,
        agents=int(tracks.select("episode_id", "agent_id").n_unique()),
        seconds=time.perf_counter() - start,
        transform_messages=seq["tf"],
        event_markers=counts["events"],
        lane_lines=sum(len(v) for v in lanes.values()),
        layout=layout_path,
        agent=agent,
    )
