"""Foxglove extras of an annotated log: a moving frame, lane lines, style events and a layout.

``stylepredict annotate`` adds, beside its behaviour topics:

- ``/tf`` (``foxglove.FrameTransforms``; ``/stylepredict/tf`` when the log has its own ``/tf``,
  ``OWN_TF_TOPIC``): per frame, ``<frame_id> → traffic``, a frame at the
  smoothed centroid of the agents present (an exponential moving average with time constant
  ``TRAFFIC_SMOOTHING_S``, so that agents entering or leaving do not make it jump), and
  ``<frame_id> → agent_<id>`` per agent (heading along its velocity). A 3D panel following
  ``traffic`` keeps the traffic in view without moving the camera by hand.
- ``/stylepredict/lanes`` (``foxglove.SceneUpdate``), once per episode, only when the tracks
  carry a ``lane`` column: each lane's centre line, estimated from the tracks as the median
  position of the agents on that lane in ``LANE_BIN_M`` bins along the road's principal axis
  (the largest-variance direction of every position), so a straight or gently curved road is
  drawn where its cars drove.
- ``/stylepredict/events`` (``foxglove.SceneUpdate``): a marker per (agent, style) whose
  SLE_max reaches the log's ``EVENT_QUANTILE`` quantile over agents (the running-SLE rule's
  threshold: "as extreme as the top quarter of this log"), shown at the agent's position from
  t_SLE (the frame of its maximum SLE) for ``EVENT_LIFETIME_S``. t_SLE comes from a centred
  polynomial window, so the marker is an after-the-fact annotation, not a causal detection.
- ``/stylepredict/detected_events`` (``foxglove.SceneUpdate``): the events of
  ``stylepredict.detect`` as ``detect --markers`` draws them (``detection.markers``: a
  labelled sphere at the agent's position from the event's moment ``t``), built by
  ``detected_markers``.

``layout(...)`` builds the Foxglove layout that shows them (``foxglove.layouts``, the format
Foxglove imports through *Layouts → Import from file*): a 3D panel following ``traffic``, a plot
of ζ_c and ζ_d (raw and fitted) and a plot of the four SLEs for the agent held in the layout
variable ``agent`` (clicking a car in the 3D panel sets it), and a table of the events.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from stylepredict.engine.styles import STYLE_ABBREVIATIONS, STYLES
from stylepredict.report import ReportError

if TYPE_CHECKING:
    import foxglove.layouts as fl

    from stylepredict.engine.features import EngineResult

TF_TOPIC = "/tf"
#: Where the transforms go when the log already has a ``/tf`` topic (a ROS ``tf2_msgs``
#: one): two schemas on one topic is not one topic to Foxglove or to ``ingest``. The 3D
#: panel reads ``foxglove.FrameTransforms`` on any topic.
OWN_TF_TOPIC = "/stylepredict/tf"
LANES_TOPIC = "/stylepredict/lanes"
EVENTS_TOPIC = "/stylepredict/events"
#: Detected events (``stylepredict.detect``) as markers (``detection.markers``), written by
#: ``annotate`` beside the SLE-based style events.
DETECTED_EVENTS_TOPIC = "/stylepredict/detected_events"
TRAFFIC_FRAME = "traffic"
AGENT_FRAME_PREFIX = "agent_"
AGENT_VARIABLE = "agent"  # layout variable holding the agent the plots show
TRAFFIC_SMOOTHING_S = 1.0  # [s] time constant of the traffic frame's moving average
LANE_BIN_M = 10.0  # [m] bin length along the road for lane centre lines
LANE_MIN_POINTS = 3  # positions a bin needs to place a lane point
LANE_THICKNESS_M = 0.15  # [m] drawn width of a lane centre line
LANE_COLOUR = (0.75, 0.75, 0.75, 0.8)  # RGBA of lane lines
EVENT_QUANTILE = 0.75  # per-agent SLE_max quantile an event must reach
EVENT_LIFETIME_S = 2.0  # [s] how long an event marker stays visible
EVENT_MARKER_M = 1.2  # [m] radius of an event's sphere
EVENT_HEIGHT_M = 3.5  # [m] height of the marker above the road
EVENT_COLOURS = {
    "overspeeding": (1.0, 0.55, 0.0),
    "overtaking": (0.9, 0.2, 0.8),
    "sudden_lane_change": (1.0, 0.9, 0.1),
    "weaving": (0.2, 0.9, 0.3),
}  # RGB per style
CAMERA_DISTANCE_M = 90.0  # [m] camera distance from the traffic frame
CAMERA_PHI_DEG = 35.0  # [deg] camera polar angle (0 looks straight down)


def traffic_frame_name(episode_id: str, episodes: Sequence[str]) -> str:
    """The moving frame of an episode: ``traffic``, or ``traffic_<episode>`` when several."""
    return TRAFFIC_FRAME if len(episodes) <= 1 else f"{TRAFFIC_FRAME}_{episode_id}"


def traffic_centroids(table: pl.DataFrame, rates: dict[str, float]) -> pl.DataFrame:
    """The traffic frame's position per episode and frame: a smoothed centroid of the agents.

    Args:
        table: ``episode_id, frame, x, y`` per agent and frame.
        rates: frame rate per episode [Hz].

    Returns:
        ``episode_id, frame, cx, cy`` [m], one row per (episode, frame), sorted.
    """
    mean = (
        table.group_by("episode_id", "frame")
        .agg(pl.col("x").mean().alias("mx"), pl.col("y").mean().alias("my"))
        .sort("episode_id", "frame")
    )
    out = []
    for (ep,), g in mean.group_by(["episode_id"], maintain_order=True):
        dt = 1.0 / rates[str(ep)]
        keep = 1.0 - math.exp(-dt / TRAFFIC_SMOOTHING_S)  # weight of the new centroid
        cx = g["mx"].ewm_mean(alpha=keep, adjust=False)
        cy = g["my"].ewm_mean(alpha=keep, adjust=False)
        out.append(g.select("episode_id", "frame").with_columns(cx.alias("cx"), cy.alias("cy")))
    if not out:
        return pl.DataFrame(
            schema={"episode_id": pl.String, "frame": pl.Int64, "cx": pl.Float64, "cy": pl.Float64}
        )
    return pl.concat(out)


def frame_transforms(
    stamp_ns: int,
    parent: str,
    traffic: str,
    centre: tuple[float, float],
    agents: list[dict[str, Any]],
) -> Any:
    """One ``foxglove.FrameTransforms``: the traffic frame and a frame per agent.

    Args:
        stamp_ns: the message time [ns].
        parent: the tracks' fixed frame.
        traffic: the traffic frame's name.
        centre: the traffic frame's origin (x, y) [m] in ``parent``.
        agents: ``id, x, y, yaw`` per agent ([m], [rad]).

    Returns:
        The protobuf message.
    """
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

    message = FrameTransforms()
    tf = message.transforms.add()
    tf.timestamp.FromNanoseconds(stamp_ns)
    tf.parent_frame_id, tf.child_frame_id = parent, traffic
    tf.translation.x, tf.translation.y = centre
    tf.rotation.w = 1.0
    for agent in agents:
        tf = message.transforms.add()
        tf.timestamp.FromNanoseconds(stamp_ns)
        tf.parent_frame_id = parent
        tf.child_frame_id = f"{AGENT_FRAME_PREFIX}{agent['id']}"
        tf.translation.x, tf.translation.y = agent["x"], agent["y"]
        tf.rotation.z = math.sin(agent["yaw"] / 2)
        tf.rotation.w = math.cos(agent["yaw"] / 2)
    return message


def lane_lines(tracks: pl.DataFrame) -> dict[str, list[tuple[int, np.ndarray]]]:
    """Lane centre lines per episode, estimated from the tracks' ``lane`` column.

    Args:
        tracks: tracks with ``episode_id, x, y`` and, where known, ``lane`` (null or negative:
            unknown).

    Returns:
        episode → ``[(lane, points)]`` with ``points`` an (n, 2) array [m] ordered along the
        road; empty when the tracks have no lane information.
    """
    if "lane" not in tracks.columns:
        return {}
    known = tracks.filter(pl.col("lane").is_not_null() & (pl.col("lane") >= 0))
    if known.height == 0:
        return {}
    out: dict[str, list[tuple[int, np.ndarray]]] = {}
    for (ep,), g in known.group_by(["episode_id"], maintain_order=True):
        xy = g.select("x", "y").to_numpy().astype(np.float64)
        centre = xy.mean(axis=0)
        _, _, vt = np.linalg.svd(xy - centre, full_matrices=False)
        axis = vt[0] if vt[0][0] >= 0 else -vt[0]  # the road's direction, pointing to +x
        along = (xy - centre) @ axis
        bins = np.floor(along / LANE_BIN_M).astype(np.int64)
        lanes = g["lane"].to_numpy()
        lines = []
        for lane in np.unique(lanes):
            on = lanes == lane
            frame = pl.DataFrame({"bin": bins[on], "x": xy[on, 0], "y": xy[on, 1]})
            pts = (
                frame.group_by("bin")
                .agg(pl.col("x").median(), pl.col("y").median(), pl.len().alias("n"))
                .filter(pl.col("n") >= LANE_MIN_POINTS)
                .sort("bin")
            )
            if pts.height >= 2:
                lines.append((int(lane), pts.select("x", "y").to_numpy()))
        if lines:
            out[str(ep)] = lines
    return out


def lanes_update(lines: list[tuple[int, np.ndarray]], stamp_ns: int, frame_id: str) -> Any:
    """A ``foxglove.SceneUpdate`` drawing lane centre lines (kept until replaced).

    Args:
        lines: ``lane_lines`` of one episode.
        stamp_ns: the message time [ns].
        frame_id: the frame the points are in.

    Returns:
        The protobuf message.
    """
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    update = SceneUpdate()
    for lane, points in lines:
        entity = update.entities.add()
        entity.timestamp.FromNanoseconds(stamp_ns)
        entity.frame_id = frame_id
        entity.id = f"lane/{lane}"
        entity.frame_locked = True
        line = entity.lines.add()
        line.type = LinePrimitive.LINE_STRIP
        line.thickness = LANE_THICKNESS_M
        line.pose.orientation.w = 1.0
        line.color.r, line.color.g, line.color.b, line.color.a = LANE_COLOUR
        for x, y in points:
            p = line.points.add()
            p.x, p.y = float(x), float(y)
    return update


def style_events(result: EngineResult) -> pl.DataFrame:
    """The (agent, style) pairs whose SLE_max reaches the log's ``EVENT_QUANTILE`` quantile.

    Args:
        result: the engine's result on the log's tracks.

    Returns:
        ``episode_id, agent_id, style, frame, sle_max, ratio`` (SLE_max over the quantile),
        sorted by episode and frame.
    """
    summary = result.summary.filter(pl.col("sle_max").is_not_null() & (pl.col("sle_max") > 0))
    frames = []
    for style in STYLES:
        rows = summary.filter(pl.col("style") == style)
        q = rows["sle_max"].quantile(EVENT_QUANTILE) if rows.height else None
        if q is None or not math.isfinite(q) or q <= 0:
            continue
        frames.append(
            rows.filter(pl.col("sle_max") >= q).select(
                "episode_id",
                "agent_id",
                "style",
                pl.col("t_sle_frame").cast(pl.Int64).alias("frame"),
                "sle_max",
                (pl.col("sle_max") / q).alias("ratio"),
            )
        )
    if not frames:
        return pl.DataFrame(
            schema={
                "episode_id": pl.String,
                "agent_id": pl.String,
                "style": pl.String,
                "frame": pl.Int64,
                "sle_max": pl.Float64,
                "ratio": pl.Float64,
            }
        )
    return pl.concat(frames).drop_nulls("frame").sort("episode_id", "frame", "agent_id")


def events_update(rows: list[dict[str, Any]], stamp_ns: int, frame_id: str, life_ns: int) -> Any:
    """A ``foxglove.SceneUpdate`` with one marker (sphere + label) per style event.

    Args:
        rows: ``agent_id, style, x, y, ratio`` per event starting at this frame.
        stamp_ns: the message time [ns].
        frame_id: the frame of the positions.
        life_ns: how long the markers stay [ns].

    Returns:
        The protobuf message.
    """
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    update = SceneUpdate()
    for row in rows:
        entity = update.entities.add()
        entity.timestamp.FromNanoseconds(stamp_ns)
        entity.frame_id = frame_id
        entity.id = f"event/{row['agent_id']}/{row['style']}"
        entity.lifetime.FromNanoseconds(life_ns)
        meta = entity.metadata.add()
        meta.key, meta.value = "style", row["style"]
        sphere = entity.spheres.add()
        sphere.pose.position.x, sphere.pose.position.y = row["x"], row["y"]
        sphere.pose.position.z = EVENT_HEIGHT_M
        sphere.pose.orientation.w = 1.0
        sphere.size.x = sphere.size.y = sphere.size.z = 2 * EVENT_MARKER_M
        r, g, b = EVENT_COLOURS[row["style"]]
        sphere.color.r, sphere.color.g, sphere.color.b, sphere.color.a = r, g, b, 0.9
        text = entity.texts.add()
        text.pose.position.x, text.pose.position.y = row["x"], row["y"]
        text.pose.position.z = EVENT_HEIGHT_M + 2 * EVENT_MARKER_M
        text.pose.orientation.w = 1.0
        text.billboard = True
        text.scale_invariant = True
        text.font_size = 16.0
        text.color.r, text.color.g, text.color.b, text.color.a = r, g, b, 1.0
        text.text = f"{STYLE_ABBREVIATIONS[row['style']]} {row['agent_id']} ×{row['ratio']:.1f}"
    return update


def _agent_path(field: str, topic: str) -> str:
    return f"{topic}.agents[:]{{id==${AGENT_VARIABLE}}}.{field}"


def layout(
    *,
    agent: str = "",
    frame_id: str = "map",
    traffic_frame: str = TRAFFIC_FRAME,
    behavior_topic: str = "/stylepredict/behavior",
    scene_topic: str = "/stylepredict/scene",
) -> fl.Layout:
    """The Foxglove layout of an annotated log (module docstring).

    Args:
        agent: the agent the plots show first (the layout variable ``agent``).
        frame_id: the tracks' fixed frame.
        traffic_frame: the moving frame the 3D panel follows.
        behavior_topic: the ``BehaviorArray`` topic.
        scene_topic: the agents' ``SceneUpdate`` topic (selecting a car sets ``agent``).

    Returns:
        The layout (``.to_json()`` gives the file Foxglove imports).
    """
    import foxglove.layouts as fl

    three_d = fl.ThreeDeePanel(
        title="traffic (follows the traffic frame)",
        config=fl.ThreeDeeConfig(
            follow_tf=traffic_frame,
            fixed_frame=frame_id,
            follow_mode="follow-position",
            camera_state=fl.ThreeDeeCameraState(
                distance=CAMERA_DISTANCE_M,
                perspective=True,
                phi=CAMERA_PHI_DEG,
                theta_offset=0.0,
                target_offset=(0.0, 0.0, 0.0),
            ),
            topics={
                scene_topic: fl.BaseRendererSceneUpdateTopicSettings(
                    visible=True, selected_id_variable=AGENT_VARIABLE
                ),
                EVENTS_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                DETECTED_EVENTS_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                LANES_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            },
        ),
    )
    centrality = fl.PlotPanel(
        title="ζ_c and ζ_d of the selected agent ($agent)",
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(
                    value=_agent_path(f, behavior_topic),
                    label=label,
                    enabled=True,
                    timestamp_method="receiveTime",
                )
                for f, label in (
                    ("closeness", "ζ_c closeness"),
                    ("closeness_fit", "ζ_c fitted"),
                    ("degree", "ζ_d degree"),
                    ("degree_fit", "ζ_d fitted"),
                )
            ],
            show_legend=True,
        ),
    )
    sle = fl.PlotPanel(
        title="SLE per style and p(aggressive) of the selected agent ($agent)",
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(
                    value=_agent_path(f"sle_{s}", behavior_topic),
                    label=f"SLE {STYLE_ABBREVIATIONS[s]}",
                    enabled=True,
                    timestamp_method="receiveTime",
                )
                for s in STYLES
            ]
            + [
                fl.PlotSeries(
                    value=_agent_path("p_aggressive", behavior_topic),
                    label="p(aggressive)",
                    enabled=True,
                    timestamp_method="receiveTime",
                )
            ],
            show_legend=True,
        ),
    )
    events = fl.RawMessagesPanel(
        title="style events",
        config=fl.RawMessagesConfig(topic_path=f"{EVENTS_TOPIC}.entities[:].texts[0].text"),
    )
    content = fl.SplitContainer(
        direction="row",
        items=[
            fl.SplitItem(proportion=3, content=three_d),
            fl.SplitItem(
                proportion=2,
                content=fl.SplitContainer(
                    direction="column",
                    items=[
                        fl.SplitItem(content=centrality),
                        fl.SplitItem(content=sle),
                        fl.SplitItem(proportion=0.6, content=events),
                    ],
                ),
            ),
        ],
    )
    return fl.Layout(content=content, variables={AGENT_VARIABLE: agent})


def detected_markers(
    events: pl.DataFrame, tracks: pl.DataFrame, t0: dict[str, int], frame_id: str
) -> list[tuple[int, bytes]]:
    """The detected events as serialised ``foxglove.SceneUpdate`` markers, in time order.

    The markers are the ones ``detect --markers`` writes (``detection.markers``), each
    episode stamped on its own time base ``t0[episode] + t``.

    Args:
        events: an events table of ``tracks``.
        tracks: the tracks (positions at the event times).
        t0: log time of each episode's ``t = 0`` [ns].
        frame_id: the frame of the positions.

    Returns:
        ``(log_time_ns, SceneUpdate bytes)`` per event.

    Raises:
        ReportError: an event of an episode without a time base.
    """
    import tempfile

    from mcap.reader import make_reader

    from stylepredict.detection.markers import write_event_markers

    out: list[tuple[int, bytes]] = []
    with tempfile.TemporaryDirectory(prefix="stylepredict-markers-") as scratch:
        for k, ((ep,), part) in enumerate(events.group_by(["episode_id"], maintain_order=True)):
            if str(ep) not in t0:
                raise ReportError(f"detected events of episode {ep!r}, which has no time base")
            path = Path(scratch) / f"{k}.mcap"
            write_event_markers(
                part,
                tracks.filter(pl.col("episode_id").cast(pl.String) == str(ep)),
                path,
                t0_ns=t0[str(ep)],
                frame_id=frame_id,
            )
            with open(path, "rb") as fh:
                for _, _, message in make_reader(fh).iter_messages(log_time_order=True):
                    out.append((message.log_time, message.data))
    out.sort(key=lambda m: m[0])
    return out
