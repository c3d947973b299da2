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

import tempfile
import time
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
)
from stylepredict.engine.windowed import DEFAULT_BLOCK_FRAMES, WindowedEngine
from stylepredict.report import foxglove as fx
from stylepredict.report.annotate_rule import RULE_NAME, rule_predictions, rule_scales
from stylepredict.report.annotate_write import (
    ADDED_TOPICS,
    BEHAVIOR_ARRAY,
    BEHAVIOR_TOPIC,
    SCENE_TOPIC,
    AddedMessages,
    AnnotateError,
    behavior_array_schema,
    block_polynomials,
    engine_blocks,
    time_base,
    write_annotated,
)

__all__ = [
    "ADDED_TOPICS",
    "BEHAVIOR_ARRAY",
    "BEHAVIOR_TOPIC",
    "RULE_NAME",
    "SCENE_TOPIC",
    "AnnotateError",
    "AnnotateResult",
    "annotate_log",
    "behavior_array_schema",
    "model_predictions",
    "rule_predictions",
    "rule_scales",
]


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
    from stylepredict.live.messages import EVENTS_TOPIC as LIVE_EVENTS_TOPIC
    from stylepredict.report.annotate_write import log_topics

    # the topics annotate adds (its /tf moves aside when the log has one), and a live
    # recording's: a second channel on one of them, often of another schema, would make one
    # topic hold two kinds of message
    ours = (set(ADDED_TOPICS) - {fx.TF_TOPIC}) | {fx.OWN_TF_TOPIC, LIVE_EVENTS_TOPIC}
    log_has = log_topics(log)
    clash = sorted(ours & log_has)
    if clash:
        raise AnnotateError(
            f"{log} already has {', '.join(clash)} (an annotated log or a live recording): "
            "annotate the log it was made from"
        )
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
    t0 = time_base(log, topics)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        # in the system's temporary folder (TMPDIR): a killed run leaves nothing beside OUT
        scratch = tempfile.TemporaryDirectory(prefix="stylepredict-annotate-")
    except OSError as exc:
        raise AnnotateError(f"cannot write {out}: {exc}") from exc
    with scratch as scratch_dir:
        # pass 1: the engine a block at a time; each block's per-frame rows go to a scratch
        # Parquet file, the per-agent aggregates accumulate (they need the whole log)
        block_files = engine_blocks(engine, tracks, Path(scratch_dir), out)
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

            polys = block_polynomials(block_files) if bundle.input == "sequences" else None
            preds = predict_agents(bundle, model_in, polys, tracks, str(log)).select(
                "episode_id", "agent_id", "p_aggressive"
            )
            predictor = f"model:{bundle.name}"
        elif model is not None:
            preds, predictor = model_predictions(result, model)
        else:
            preds, predictor = None, RULE_NAME
        scales = rule_scales(result.features)
        written = write_annotated(
            log,
            out,
            AddedMessages(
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
            # a log with its own /tf keeps it: one topic, one schema
            tf_topic=fx.OWN_TF_TOPIC if fx.TF_TOPIC in log_has else fx.TF_TOPIC,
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
