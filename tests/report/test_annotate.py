"""``annotate``: the original messages byte-identical, the new topics decodable and right."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ingest.ingest_helpers import copy_mcap
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from stylepredict.cli import main
from stylepredict.engine.features import run_engine
from stylepredict.ingest import ingest_file
from stylepredict.report.annotate import (
    ADDED_TOPICS,
    BEHAVIOR_ARRAY,
    BEHAVIOR_TOPIC,
    SCENE_TOPIC,
    AnnotateError,
    annotate_log,
)


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from stylepredict.sim.recorder import ScenarioConfig, simulate_episode

    out = tmp_path_factory.mktemp("annotate")
    episode = simulate_episode(ScenarioConfig(vehicles=6, lanes=3, duration=8.0), 5)
    path = Path(episode.write(out)["mcap"])
    # an attachment to carry over, written by appending through a second file
    from mcap.writer import Writer

    with_attachment = out / "with_attachment.mcap"
    with open(path, "rb") as src, open(with_attachment, "wb") as dst:
        reader = make_reader(src)
        writer = Writer(dst)
        writer.start(profile=reader.get_header().profile, library="test")
        summary = reader.get_summary()
        assert summary is not None
        sids = {
            k: writer.register_schema(s.name, s.encoding, s.data)
            for k, s in summary.schemas.items()
        }
        cids = {
            k: writer.register_channel(
                c.topic, c.message_encoding, sids[c.schema_id], dict(c.metadata)
            )
            for k, c in summary.channels.items()
        }
        for _, ch, m in reader.iter_messages():
            writer.add_message(cids[ch.id], m.log_time, m.data, m.publish_time, m.sequence)
        for md in reader.iter_metadata():
            writer.add_metadata(md.name, dict(md.metadata))
        writer.add_attachment(1, 2, "calib.yaml", "text/yaml", b"k: 1\n")
        writer.finish()
    return with_attachment


def _records(path: Path) -> dict[str, object]:
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None
        messages = [
            (ch.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _, ch, m in reader.iter_messages(log_time_order=False)
        ]
        return {
            "messages": messages,
            "schemas": {(s.name, s.encoding, s.data) for s in summary.schemas.values()},
            "channels": {
                (c.topic, c.message_encoding, tuple(sorted(c.metadata.items())))
                for c in summary.channels.values()
            },
            "metadata": [(m.name, dict(m.metadata)) for m in reader.iter_metadata()],
            "attachments": [
                (a.name, a.media_type, a.data, a.log_time) for a in reader.iter_attachments()
            ],
        }


def test_annotated_log_keeps_originals_and_adds_topics(log: Path, tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    result = annotate_log(log, out)
    before, after = _records(log), _records(out)
    new_topics = {BEHAVIOR_TOPIC, SCENE_TOPIC}
    originals = sorted(m for m in after["messages"] if m[0] not in ADDED_TOPICS)  # type: ignore[attr-defined]
    assert originals == sorted(before["messages"])  # type: ignore[call-overload]
    assert before["schemas"] <= after["schemas"]  # type: ignore[operator]
    assert before["channels"] <= after["channels"]  # type: ignore[operator]
    for record in before["metadata"]:  # type: ignore[attr-defined]
        assert record in after["metadata"]  # type: ignore[operator]
    assert after["attachments"] == before["attachments"]
    assert result.copied == len(before["messages"])  # type: ignore[arg-type]

    tracks = ingest_file(log).tracks
    engine = run_engine(tracks)
    frames = tracks["frame"].n_unique()
    assert result.behavior_messages == frames == result.scene_messages
    closeness = {
        (r["frame"], r["agent_id"]): r["closeness"]
        for r in engine.polynomials.select("frame", "agent_id", "closeness").iter_rows(named=True)
    }
    first_time = min(m[1] for m in before["messages"])  # type: ignore[attr-defined]

    with open(out, "rb") as fh:
        reader = make_reader(
            fh,
            validate_crcs=True,
            decoder_factories=[Ros2DecoderFactory(), ProtobufDecoderFactory()],
        )
        seen = {BEHAVIOR_TOPIC: 0, SCENE_TOPIC: 0}
        running: dict[str, float] = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages(
            topics=sorted(new_topics), log_time_order=True
        ):
            seen[channel.topic] += 1
            if channel.topic == BEHAVIOR_TOPIC:
                assert schema is not None and schema.name == BEHAVIOR_ARRAY
                stamp = decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec
                assert stamp == message.log_time
                frame = round((message.log_time - first_time) / 1e8)
                for agent in decoded.agents:
                    assert agent.closeness == pytest.approx(closeness[(frame, agent.id)])
                    assert 0.0 <= agent.p_aggressive <= 1.0
                    assert agent.p_conservative == pytest.approx(1.0 - agent.p_aggressive)
                    assert agent.behavior == (
                        "aggressive" if agent.p_aggressive >= 0.5 else "conservative"
                    )
                    # the rule is causal: a running maximum never decreases
                    assert agent.p_aggressive >= running.get(agent.id, 0.0) - 1e-12
                    running[agent.id] = agent.p_aggressive
            else:
                assert schema is not None and schema.name == "foxglove.SceneUpdate"
                assert schema.encoding == "protobuf"
                assert len(decoded.entities) > 0
                for entity in decoded.entities:
                    assert len(entity.cubes) == 1 and entity.frame_id == "map"
                    kind = entity.metadata[0].value
                    cube = entity.cubes[0]
                    assert (cube.color.r > cube.color.b) == (kind == "aggressive")
        assert seen == {BEHAVIOR_TOPIC: frames, SCENE_TOPIC: frames}


def test_annotate_with_a_saved_model(log: Path, tmp_path: Path) -> None:
    from stylepredict.engine.features import feature_columns, model_feature_columns
    from stylepredict.models import make_model, save_model

    tracks = ingest_file(log).tracks
    feats = run_engine(tracks).features
    X = feats.select(model_feature_columns(feature_columns())[0]).to_numpy()
    y = np.where(
        feats["sle_max_overspeeding"].to_numpy() > feats["sle_max_overspeeding"].median(),
        "aggressive",
        "conservative",
    )
    model = make_model("lr").fit(X, y)
    folder = save_model(model, tmp_path / "lr")
    out = tmp_path / "model.mcap"
    result = annotate_log(log, out, model=folder)
    assert result.predictor.startswith("model:")
    expected = dict(
        zip(
            feats["agent_id"],
            model.predict_proba(X)[:, list(model.classes_).index("aggressive")],
            strict=True,
        )
    )
    with open(out, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True, decoder_factories=[Ros2DecoderFactory()])
        for _, _, _, decoded in reader.iter_decoded_messages(topics=[BEHAVIOR_TOPIC]):
            for agent in decoded.agents:
                assert agent.p_aggressive == pytest.approx(expected[agent.id])


def test_annotate_refuses_bad_input(
    tmp_path: Path, log: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = tmp_path / "not.mcap"
    text.write_text("hello")
    with pytest.raises(AnnotateError, match="not an MCAP"):
        annotate_log(text, tmp_path / "o.mcap")
    with pytest.raises(AnnotateError, match="overwrite"):
        annotate_log(log, log)
    assert main(["annotate", str(text), "-o", str(tmp_path / "o.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "not.mcap" in err[0]
    # a log cut short: ingest's one line naming the byte, not mcap's exception from the
    # topic check before it (a review's reproducer: a 40-line traceback, exit 1)
    cut = tmp_path / "cut.mcap"
    data = log.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    assert main(["annotate", str(cut), "-o", str(tmp_path / "cut.styles.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "cut.mcap" in err[0], err
    assert "truncated" in err[0]


def test_cli_annotate(log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli.mcap"
    assert main(["annotate", str(log), "-o", str(out), "--radius", "30"]) == 0
    assert "BehaviorArray" in capsys.readouterr().out
    with open(out, "rb") as fh:
        meta = {m.name: dict(m.metadata) for m in make_reader(fh).iter_metadata()}
    assert meta["stylepredict.annotate"]["radius_m"] == "30.0"


def test_annotate_refuses_a_model_of_the_wrong_width(log: Path, tmp_path: Path) -> None:
    from stylepredict.models import make_model, save_model

    model = make_model("lr").fit(
        np.random.default_rng(0).random((20, 3)), ["aggressive", "conservative"] * 10
    )
    folder = save_model(model, tmp_path / "narrow")
    with pytest.raises(AnnotateError, match="reads 3 features"):
        annotate_log(log, tmp_path / "o.mcap", model=folder)
    with pytest.raises(AnnotateError, match="--model"):
        annotate_log(log, tmp_path / "o.mcap", model=tmp_path / "no-model")


def test_annotate_marks_the_detected_events_at_their_times(log: Path, tmp_path: Path) -> None:
    """One marker per event of ``stylepredict.detect`` on the ingested tracks, stamped at the
    log's first time + t, at the agent's position there, labelled with the style."""
    import polars as pl

    from stylepredict.detection import detect
    from stylepredict.report.foxglove import DETECTED_EVENTS_TOPIC

    out = tmp_path / "events.mcap"
    result = annotate_log(log, out)
    tracks = ingest_file(log).tracks
    events = detect(tracks)
    assert events.height > 0
    assert result.detected_events == events.height
    first_time = min(m[1] for m in _records(log)["messages"])  # type: ignore[attr-defined]
    want = sorted(
        (first_time + round(r["t"] * 1e9), r["agent_id"], r["style"])
        for r in events.iter_rows(named=True)
    )
    got = []
    with open(out, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[ProtobufDecoderFactory()])
        for _, _, message, decoded in reader.iter_decoded_messages(topics=[DETECTED_EVENTS_TOPIC]):
            (entity,) = decoded.entities
            meta = {m.key: m.value for m in entity.metadata}
            assert entity.timestamp.ToNanoseconds() == message.log_time
            assert meta["style"] in entity.texts[0].text
            got.append((message.log_time, meta["agent_id"], meta["style"]))
            row = events.filter(
                (pl.col("agent_id") == meta["agent_id"]) & (pl.col("style") == meta["style"])
            )
            t = min(row["t"].to_list(), key=lambda v: abs(first_time + v * 1e9 - message.log_time))
            own = tracks.filter(pl.col("agent_id") == meta["agent_id"])
            near = own.row(int(np.argmin(np.abs(own["t"].to_numpy() - t))), named=True)
            assert entity.spheres[0].pose.position.x == pytest.approx(near["x"])
            assert entity.spheres[0].pose.position.y == pytest.approx(near["y"])
    assert sorted(got) == want


def test_the_annotated_log_reads_back_as_the_same_tracks(log: Path, tmp_path: Path) -> None:
    """``ingest`` on an annotated log picks the original topic: the added SceneUpdate topics
    (the project's own drawings) also fit an adapter, and every read of the annotated file
    without ``--topic`` failed with "several topics fit an adapter"."""
    from stylepredict.live.messages import SCENE_TOPIC as LIVE_SCENE_TOPIC

    out = tmp_path / "round.mcap"
    annotate_log(log, out)
    before, after = ingest_file(log), ingest_file(out)
    assert after.tracks.equals(before.tracks)
    assert [e.topic for e in after.episodes] == [e.topic for e in before.episodes]
    # a live recording's scene topic is one of the project's drawings too
    from stylepredict.ingest.selection import DRAWN_TOPICS

    assert {*ADDED_TOPICS, LIVE_SCENE_TOPIC} - {BEHAVIOR_TOPIC, "/tf"} <= DRAWN_TOPICS


def test_an_annotated_log_with_a_declared_empty_topic_reads_back(log: Path, tmp_path: Path) -> None:
    """The two ways of setting a fitting topic aside (declared but never written; one of the
    project's drawings) each decided only where it alone left one topic: an annotated copy of
    a log that also declares an unused array topic was ambiguous (a review's reproducer)."""
    read = ingest_file(log).episodes[0].topic

    def declare(writer: Any, sids: dict[int, int], summary: Any) -> None:
        (tracks,) = [c for c in summary.channels.values() if c.topic == read]
        writer.register_channel("/tracks_unused", "cdr", sids[tracks.schema_id])

    src = copy_mcap(log, tmp_path / "declared.mcap", declare)
    out = tmp_path / "declared.styles.mcap"
    annotate_log(src, out)
    assert ingest_file(out).tracks.equals(ingest_file(src).tracks)


def test_a_log_with_its_own_tf_keeps_one_schema_per_topic(log: Path, tmp_path: Path) -> None:
    """A ROS ``/tf`` (``tf2_msgs/msg/TFMessage``) in the log: the added transforms go to
    ``/stylepredict/tf``. They were a second ``/tf`` channel of another schema (protobuf),
    which ``ingest`` then decoded as TFMessage CDR and failed on."""
    from mcap_ros2._dynamic import serialize_dynamic

    tf_def = (
        "geometry_msgs/TransformStamped[] transforms\n" + "=" * 80 + "\n"
        "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\n"
        "Transform transform\n" + "=" * 80 + "\n"
        "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n" + "=" * 80 + "\n"
        "MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n" + "=" * 80 + "\n"
        "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n" + "=" * 80 + "\n"
        "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
    )
    encode = serialize_dynamic("tf2_msgs/msg/TFMessage", tf_def)["tf2_msgs/msg/TFMessage"]

    def add_tf(writer: Any, _sids: dict[int, int], _summary: Any) -> Any:
        tf = writer.register_channel(
            "/tf",
            "cdr",
            writer.register_schema("tf2_msgs/msg/TFMessage", "ros2msg", tf_def.encode()),
        )

        def beside(m: Any) -> None:
            stamp = {"sec": m.log_time // 10**9, "nanosec": m.log_time % 10**9}
            transform = {
                "header": {"stamp": stamp, "frame_id": "map"},
                "child_frame_id": "base_link",
                "transform": {
                    "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
                    "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                },
            }
            writer.add_message(tf, m.log_time, encode({"transforms": [transform]}), m.log_time)

        return beside

    with_tf = copy_mcap(log, tmp_path / "with_tf.mcap", add_tf)
    out = tmp_path / "tf.mcap"
    annotate_log(with_tf, out)
    with open(out, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {}
        for c in summary.channels.values():
            schemas.setdefault(c.topic, set()).add(summary.schemas[c.schema_id].name)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert schemas["/tf"] == {"tf2_msgs/msg/TFMessage"}
    assert schemas["/stylepredict/tf"] == {"foxglove.FrameTransforms"}
    assert meta["stylepredict.annotate"]["tf_topic"] == "/stylepredict/tf"
    topic = "/stylepredict/agents"
    assert ingest_file(out, topic=topic).tracks.equals(ingest_file(with_tf, topic=topic).tracks)


def test_annotating_an_annotated_log_or_a_live_recording_is_refused(
    log: Path, tmp_path: Path
) -> None:
    """Both already hold the topics annotate adds: a second set of channels on them (for a
    live recording, annotate's protobuf SceneUpdate beside its JSON events on
    /stylepredict/events) made one topic hold two kinds of message (a review's reproducer)."""
    import subprocess
    import sys

    once = tmp_path / "once.mcap"
    annotate_log(log, once)
    with pytest.raises(AnnotateError, match=r"already has /stylepredict/behavior, .*annotate"):
        annotate_log(once, tmp_path / "twice.mcap")
    assert not (tmp_path / "twice.mcap").exists()
    recording = tmp_path / "live.mcap"
    live = [sys.executable, "-m", "stylepredict.cli", "live", str(log), "--rate", "max"]
    done = subprocess.run(
        [*live, "--no-serve", "--record", str(recording)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert main(["annotate", str(recording), "-o", str(tmp_path / "rec.styles.mcap")]) == 2
