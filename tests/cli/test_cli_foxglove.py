"""Foxglove extras of ``annotate``: traffic frame, lane lines, style events and the layout."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import polars as pl
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from stylepredict.cli import main
from stylepredict.report import foxglove as fx
from stylepredict.report.annotate import BEHAVIOR_TOPIC, SCENE_TOPIC, annotate_log

from .helpers import LANE_WIDTH_M, RATE_HZ, highway_tracks, write_log

MSG = Path(__file__).parents[2] / "schemas" / "msg" / "AgentBehavior.msg"


def test_traffic_centroid_is_a_smoothed_mean() -> None:
    table = pl.DataFrame(
        {
            "episode_id": ["e"] * 5,
            "frame": [0, 0, 1, 1, 2],
            "x": [0.0, 2.0, 10.0, 12.0, 30.0],
            "y": [0.0, 4.0, 0.0, 4.0, 8.0],
        }
    )
    got = fx.traffic_centroids(table, {"e": 10.0})
    a = 1.0 - math.exp(-0.1 / fx.TRAFFIC_SMOOTHING_S)
    cx = [1.0]
    cy = [2.0]
    for mx, my in ((11.0, 2.0), (30.0, 8.0)):
        cx.append(cx[-1] + a * (mx - cx[-1]))
        cy.append(cy[-1] + a * (my - cy[-1]))
    assert got["frame"].to_list() == [0, 1, 2]
    assert got["cx"].to_list() == pytest.approx(cx)
    assert got["cy"].to_list() == pytest.approx(cy)


def test_lane_lines_follow_the_lanes() -> None:
    lines = fx.lane_lines(highway_tracks(n_agents=6, n_frames=60))["ep0"]
    assert sorted(lane for lane, _ in lines) == [0, 1, 2]
    for lane, pts in lines:
        assert np.allclose(pts[:, 1], LANE_WIDTH_M * lane)
        assert np.all(np.diff(pts[:, 0]) > 0)  # ordered along the road


def test_no_lanes_without_a_lane_column() -> None:
    assert fx.lane_lines(highway_tracks().drop("lane")) == {}
    nulls = highway_tracks().with_columns(pl.lit(None, dtype=pl.Int16).alias("lane"))
    assert fx.lane_lines(nulls) == {}


def test_events_are_the_top_quarter_per_style() -> None:
    sle = [1.0, 2.0, 3.0, 4.0, 5.0]
    summary = pl.DataFrame(
        {
            "episode_id": ["e"] * 10,
            "agent_id": [f"a{i}" for i in range(5)] * 2,
            "style": ["overspeeding"] * 5 + ["weaving"] * 5,
            "sle_max": sle + [0.0] * 5,  # no weaving at all: no weaving event
            "t_sle_frame": [10, 11, 12, 13, 14] * 2,
        }
    )
    events = fx.style_events(SimpleNamespace(summary=summary))  # type: ignore[arg-type]
    q = float(np.quantile(sle, 0.75))  # polars' default interpolation ("nearest") gives 4.0
    assert q == 4.0
    assert events["agent_id"].to_list() == ["a3", "a4"]
    assert events["style"].unique().to_list() == ["overspeeding"]
    assert events["frame"].to_list() == [13, 14]
    assert events["ratio"].to_list() == pytest.approx([4.0 / q, 5.0 / q])


def _fields() -> set[str]:
    return {
        line.split()[1]
        for line in MSG.read_text().splitlines()
        if line.strip() and not line.startswith("#")
    }


def test_layout_panels_and_paths() -> None:
    doc = json.loads(fx.layout(agent="car3", frame_id="map").to_json())
    assert doc["variables"] == {"agent": "car3"}
    panels = []

    def walk(node: dict) -> None:
        if node.get("type") == "panel":
            panels.append(node)
        for item in node.get("items", []):
            walk(item["content"])

    walk(doc["content"])
    kinds = [p["panelType"] for p in panels]
    assert kinds.count("ThreeDee") == 1 and kinds.count("Plot") == 2
    three_d = next(p for p in panels if p["panelType"] == "ThreeDee")["config"]
    assert three_d["followTf"] == "traffic" and three_d["followMode"] == "follow-position"
    assert three_d["topics"][SCENE_TOPIC]["selectedIdVariable"] == "agent"
    assert set(three_d["topics"]) >= {fx.EVENTS_TOPIC, fx.LANES_TOPIC}
    fields = _fields()
    plotted = []
    for p in panels:
        for series in p["config"].get("paths", []):
            m = re.fullmatch(
                re.escape(BEHAVIOR_TOPIC) + r"\.agents\[:\]\{id==\$agent\}\.(\w+)", series["value"]
            )
            assert m, series["value"]
            assert m.group(1) in fields  # a field the BehaviorArray really has
            plotted.append(m.group(1))
    assert {"closeness", "degree", "sle_overspeeding", "sle_weaving"} <= set(plotted)


@pytest.fixture(scope="module")
def annotated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, pl.DataFrame]:
    tmp = tmp_path_factory.mktemp("fox")
    tracks = highway_tracks(n_agents=6, n_frames=50)
    log = write_log(tmp / "hw.mcap", n_agents=6, n_frames=50)
    out = tmp / "hw.styles.mcap"
    assert main(["annotate", str(log), "-o", str(out)]) == 0
    return out, tmp / "hw.styles.layout.json", tracks


def test_annotate_writes_the_traffic_frame(annotated: tuple[Path, Path, pl.DataFrame]) -> None:
    out, _, tracks = annotated
    means = tracks.group_by("frame").agg(pl.col("x").mean(), pl.col("y").mean()).sort("frame")
    a = 1.0 - math.exp(-(1.0 / RATE_HZ) / fx.TRAFFIC_SMOOTHING_S)
    expected = []
    cx, cy = means["x"][0], means["y"][0]
    for mx, my in means.select("x", "y").iter_rows():
        cx, cy = cx + a * (mx - cx), cy + a * (my - cy)
        expected.append((cx, cy))
    got, stamps, behavior_stamps = [], [], []
    with open(out, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[ProtobufDecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(
            topics=[fx.TF_TOPIC, fx.LANES_TOPIC], log_time_order=True
        ):
            if channel.topic == fx.LANES_TOPIC:
                lanes = decoded
                continue
            traffic = [t for t in decoded.transforms if t.child_frame_id == "traffic"]
            assert len(traffic) == 1 and traffic[0].parent_frame_id == "map"
            got.append((traffic[0].translation.x, traffic[0].translation.y))
            stamps.append(message.log_time)
            agents = {t.child_frame_id for t in decoded.transforms} - {"traffic"}
            assert agents == {f"agent_car{i}" for i in range(6)}
        for _, _channel, message in reader.iter_messages(topics=[BEHAVIOR_TOPIC]):
            behavior_stamps.append(message.log_time)
    assert np.allclose(got, expected)
    assert stamps == behavior_stamps  # one transform per annotated frame, same time
    lane_y = sorted(e.lines[0].points[0].y for e in lanes.entities)
    assert lane_y == pytest.approx([0.0, LANE_WIDTH_M, 2 * LANE_WIDTH_M])


def test_layout_file_and_command_agree(
    annotated: tuple[Path, Path, pl.DataFrame], capsys: pytest.CaptureFixture[str]
) -> None:
    out, layout_path, tracks = annotated
    written = json.loads(layout_path.read_text())
    assert written["variables"]["agent"] in set(tracks["agent_id"])
    capsys.readouterr()
    assert main(["foxglove-layout", str(out)]) == 0
    assert json.loads(capsys.readouterr().out) == written


def test_annotate_log_without_layout(tmp_path: Path) -> None:
    log = write_log(tmp_path / "a.mcap", n_frames=30)
    result = annotate_log(log, tmp_path / "b.mcap")
    assert result.layout is None and not list(tmp_path.glob("*.json"))
    assert result.transform_messages == result.behavior_messages == 30
    assert result.lane_lines == 3
