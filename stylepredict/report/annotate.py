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
- ``/stylepredict/detected_events``: the events ``stylepredict.detect`` finds (lane changes,
  sudden lane changes, overtakes, weaving, overspeeding; the model's detector, else the
  default one), each a labelled marker at its moment ``t`` for 2 s, as ``detect --markers``
  writes them (``detection.markers``);
- beside the file, a Foxglove layout (``<out>.layout.json``, ``foxglove.layout``): a 3D panel
  following the traffic frame, plots of ζ_c, ζ_d and the SLEs of a selected agent, the events.
  Open the MCAP in Foxglove, import the layout (*Layouts → Import from file*) and play.

**Time base.** The tracks' ``t`` is relative to the first observation of the ingested topic
(``ingest._finish_episode``). **Decision:** the annotation of frame f is stamped
``t0 + f / rate`` with ``t0`` the earliest log time of the ingested topic(s), so the behaviour
of a frame lines up with the source message it came from in logs whose header stamps equal
their log times (the simulator's, most recorders'); with a constant stamp/log-time offset the
overlay is shifted by that offset.

**Memory.** The engine runs a block of frames at a time (``stylepredict.engine.windowed``,
``block_frames``, with a margin so the values equal the whole-log ones); each block's per-frame
rows go to a temporary Parquet file while the per-agent aggregates accumulate (the rule's
quantiles and a model's features need the whole log). The added messages are then built a
block at a time, merged by time with the original messages as they are copied. What is held
is the tracks table, the per-agent tables and one block per episode.

**Prediction.**

- ``--model DIR`` (``stylepredict.models.save_model`` folder of a model reading the engine's
  summary features: lr, svm, mlp, majority): ``predict_proba`` on each agent's features over its
  whole track (a scoring bundle's own feature set, with the detected events when it reads
  them); the class is constant along the track (the model sees the whole track).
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
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from stylepredict.engine.features import (
    EngineParams,
    EngineResult,
    feature_columns,
    model_feature_columns,
)
from stylepredict.engine.styles import STYLE_ABBREVIATIONS, STYLES
from stylepredict.engine.windowed import DEFAULT_BLOCK_FRAMES, WindowedEngine
from stylepredict.report import ReportError
from stylepredict.report import foxglove as fx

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


def rule_scales(features: pl.DataFrame) -> dict[str, float]:
    """The running-SLE rule's q_s per style: the ``RULE_QUANTILE`` quantile of SLE_max_s.

    Returns:
        q_s per style (``inf`` where the quantile is not a positive number: that style then
        scores 0).
    """
    scales = {}
    for style in STYLES:
        q = features[f"sle_max_{style}"].quantile(RULE_QUANTILE)
        scales[style] = float(q) if q is not None and math.isfinite(q) and q > 0 else math.inf
    return scales


def rule_block(
    styles: pl.DataFrame, scales: dict[str, float], carry: pl.DataFrame | None = None
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """The running-SLE rule (module docstring) on consecutive frames of the agents' tracks.

    Args:
        styles: per-frame ``sle_<style>`` with ``episode_id, agent_id, frame``: a whole log,
            or one block of frames after the blocks before it.
        scales: ``rule_scales`` of the whole log's features.
        carry: the running maxima after the previous blocks (the second value this returned
            for them); ``None`` for the first block.

    Returns:
        ``episode_id, agent_id, frame, p_aggressive, dominant_style`` sorted by agent and
        frame, and the running maxima to carry into the next block.
    """
    keys = ["episode_id", "agent_id"]
    maxima = [f"_m_{style}" for style in STYLES]
    out = styles.sort(*keys, "frame").select(
        *keys,
        "frame",
        *(
            pl.col(f"sle_{style}").fill_nan(0.0).fill_null(0.0).cum_max().over(keys).alias(m)
            for style, m in zip(STYLES, maxima, strict=True)
        ),
    )
    if carry is not None and carry.height:
        out = out.join(carry, on=keys, how="left", suffix="_c", maintain_order="left")
        out = out.with_columns(pl.max_horizontal(m, f"{m}_c").alias(m) for m in maxima).drop(
            f"{m}_c" for m in maxima
        )
    last = out.group_by(keys, maintain_order=True).agg(pl.col(m).last() for m in maxima)
    if carry is not None and carry.height:
        last = pl.concat([carry.join(last, on=keys, how="anti"), last])
    ratios = [
        (pl.col(m) / scales[style]).clip(upper_bound=RULE_CAP)
        for style, m in zip(STYLES, maxima, strict=True)
    ]
    r = out.select(ratios).to_numpy()
    score = r.max(axis=1) if r.size else np.zeros(0)
    best = np.argmax(r, axis=1) if r.size else np.zeros(0, dtype=np.int64)
    abbrev = np.array([STYLE_ABBREVIATIONS[s] for s in STYLES])
    dominant = np.where(score > 0, abbrev[best], "")
    p = 1.0 / (1.0 + np.exp(-RULE_GAIN * (score - 1.0)))
    preds = out.select(*keys, "frame").with_columns(
        pl.Series("p_aggressive", p, dtype=pl.Float64),
        pl.Series("dominant_style", dominant, dtype=pl.String),
    )
    return preds, last


def rule_predictions(result: EngineResult) -> pl.DataFrame:
    """The running-SLE rule (module docstring) per frame of a whole engine result.

    Returns:
        ``episode_id, agent_id, frame, p_aggressive, dominant_style``.
    """
    return rule_block(result.styles, rule_scales(result.features))[0]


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
        detected_events: detected events marked (``/stylepredict/detected_events``).
        lane_lines: lane centre lines drawn (0 when the input has no lanes).
        layout: the Foxglove layout written, if one.
        agent: the agent the layout's plots show first (the most aggressive one).
        blocks: engine blocks the log was processed in.
        largest_block_rows: per-frame rows of the largest block (what is held at a time).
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
    detected_events: int = 0
    blocks: int = 0
    largest_block_rows: int = 0


#: Per-frame columns a scratch block keeps for the added messages.
#: The fits' derivatives, kept in the scratch blocks for a model that reads per-frame sequences.
POLYNOMIAL_DERIVATIVES = ("closeness_d1", "closeness_d2", "degree_d1", "degree_d2")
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


def _time_base(log: Path, topics: dict[str, set[str]]) -> dict[str, int]:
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


def _engine_blocks(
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


def _block_polynomials(block_files: dict[str, list[Path]]) -> pl.DataFrame:
    """The per-frame fits and derivatives of every block (what an rnn bundle's sequences read:
    a few floats per track row, not the log)."""
    columns = ["episode_id", "agent_id", "frame", "closeness_fit", "degree_fit"]
    files = [f for paths in block_files.values() for f in paths]
    return pl.concat(
        [pl.read_parquet(f, columns=[*columns, *POLYNOMIAL_DERIVATIVES]) for f in files],
        how="vertical_relaxed",
    )


@dataclass
class _AddedMessages:
    """The added messages of a log, built a block of frames at a time while the log is copied.

    Attributes:
        block_files: the engine's per-frame rows per episode (``_engine_blocks``).
        preds: per-agent ``p_aggressive`` of a model, or ``None`` for the running-SLE rule.
        scales: the rule's q_s (``rule_scales``).
        predictor: the rule or model name written into every message.
        rates: frame rate per episode [Hz].
        t0: the time base per episode [ns] (``_time_base``).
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


def annotate_log(
    log: str | Path,
    out: str | Path,
    *,
    params: EngineParams | None = None,
    model: str | Path | None = None,
    topic: str | None = None,
    frame_id: str = "map",
    layout: str | Path | None = None,
    block_frames: int = DEFAULT_BLOCK_FRAMES,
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
        block_frames: frames per engine block (``stylepredict.engine.windowed``): memory
            follows the block, not the log; the output does not depend on it.

    Returns:
        What was written.

    Raises:
        AnnotateError: not an MCAP file, ``out`` equals ``log``, unusable model, unwritable
            output or layout.
        IngestError: the log cannot be read into tracks.
    """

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
    engine = WindowedEngine(tracks, params, block_frames=block_frames)
    topics = {
        ep.episode_id: {t.strip() for t in ep.topic.split(",") if t.strip()}
        for ep in ingested.episodes
    }
    rates = {ep.episode_id: float(ep.rate_hz) for ep in ingested.episodes}
    t0 = _time_base(log, topics)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        # in the system's temporary folder (TMPDIR): a killed run leaves nothing beside OUT
        scratch = tempfile.TemporaryDirectory(prefix="stylepredict-annotate-")
    except OSError as exc:
        raise AnnotateError(f"cannot write {out}: {exc}") from exc
    with scratch as scratch_dir:
        # pass 1: the engine a block at a time; each block's per-frame rows go to a scratch
        # Parquet file, the per-agent aggregates accumulate (they need the whole log)
        block_files = _engine_blocks(engine, tracks, Path(scratch_dir), out)
        result = engine.result()
        from stylepredict.detection import DEFAULT_DETECTOR
        from stylepredict.models.feature_sets import detected_events, model_table

        detector = bundle.detector if bundle is not None else DEFAULT_DETECTOR
        detected = detected_events(tracks, detector)
        if bundle is not None:
            model_in, _ = model_table(
                result.features, bundle.feature_set, tracks, detected, bundle.detector
            )
            from stylepredict.models.serving import predict_agents

            polys = _block_polynomials(block_files) if bundle.input == "sequences" else None
            preds = predict_agents(bundle, model_in, polys, tracks, str(log)).select(
                "episode_id", "agent_id", "p_aggressive"
            )
            predictor = f"model:{bundle.name}"
        elif model is not None:
            preds, predictor = model_predictions(result, model)
        else:
            preds, predictor = None, RULE_NAME
        scales = rule_scales(result.features)
        written = _write_annotated(
            log,
            out,
            _AddedMessages(
                block_files=block_files,
                preds=preds,
                scales=scales,
                predictor=predictor,
                rates=rates,
                t0=t0,
                frame_id=frame_id,
                tracks=tracks,
                result=result,
                detected=fx.detected_markers(detected, tracks, t0, frame_id),
            ),
            predictor=predictor,
            params=params,
            frame_id=frame_id,
        )
    added = written.added
    layout_path = None
    agent = added.layout_agent()
    episode_ids = added.episode_ids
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
        copied=written.copied,
        behavior_messages=written.seq["behavior"],
        scene_messages=written.seq["scene"],
        predictor=predictor,
        agents=int(tracks.select("episode_id", "agent_id").n_unique()),
        seconds=time.perf_counter() - start,
        transform_messages=written.seq["tf"],
        event_markers=added.counts["events"],
        lane_lines=sum(len(v) for v in added.lanes.values()),
        layout=layout_path,
        agent=agent,
        blocks=sum(len(v) for v in block_files.values()),
        largest_block_rows=engine.largest_block_rows,
        detected_events=written.seq["detected"],
    )


@dataclass
class _Written:
    """What ``_write_annotated`` wrote."""

    copied: int
    seq: dict[str, int]
    added: _AddedMessages


def _write_annotated(
    log: Path,
    out: Path,
    added: _AddedMessages,
    *,
    predictor: str,
    params: EngineParams,
    frame_id: str,
) -> _Written:
    """Copy ``log`` into ``out`` (through a temporary file) with ``added``'s messages merged in.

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
                "tf": writer.register_channel(fx.TF_TOPIC, "protobuf", tf_schema),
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
    return _Written(copied, seq, added)
