"""Message adapters on logs written by independent encoders (mcap_ros2, protobuf, json).

Every expectation is computed directly from the scenario below, not from the code under test.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from stylepredict.ingest import MissingEgoPoseError, ingest_file, inspect_log

from . import msgdefs as md
from .ingest_helpers import stamp, write_ros2_mcap

T0 = 1_600_000_000_000_000_000
N = 20  # messages at 10 Hz
SPEEDS = {0: 10.0, 1: 20.0, 2: 15.0}  # [m/s] along x


def pos_of(k: int, f: int) -> tuple[float, float]:
    """Object k at frame f, in the fixed frame."""
    return 5.0 * k + SPEEDS[k] * f / 10.0, 3.5 * k


def t_ns(f: int) -> int:
    return T0 + f * 100_000_000


def check(res_tracks: pl.DataFrame, ids: dict[int, str], with_velocity: bool) -> None:
    assert sorted(res_tracks["agent_id"].unique()) == sorted(ids.values())
    assert res_tracks["frame"].max() == N - 1
    for k, aid in ids.items():
        g = res_tracks.filter(pl.col("agent_id") == aid).sort("frame")
        f = g["frame"].to_numpy()
        exp = np.array([pos_of(k, int(i)) for i in f])
        np.testing.assert_allclose(g["x"].to_numpy(), exp[:, 0], atol=1e-9)
        np.testing.assert_allclose(g["y"].to_numpy(), exp[:, 1], atol=1e-9)
        np.testing.assert_allclose(g["t"].to_numpy(), f / 10.0, atol=1e-12)
        if with_velocity:
            np.testing.assert_allclose(g["vx"].to_numpy(), SPEEDS[k], atol=1e-9)


def test_derived_object_array(tmp_path: Path) -> None:
    msgs = []
    for f in range(N):
        objs = []
        for k in range(3):
            x, y = pos_of(k, f)
            objs.append(
                {
                    "header": {"stamp": stamp(0), "frame_id": ""},
                    "id": 17 + k,
                    "detection_level": 1,
                    "object_classified": True,
                    "pose": md.pose(x, y),
                    "twist": {"linear": md.vec(SPEEDS[k]), "angular": md.vec()},
                    "classification": [6, 7, 8][k],
                    "classification_certainty": 200,
                    "classification_age": 3,
                }
            )
        msgs.append(
            (t_ns(f), {"header": {"stamp": stamp(t_ns(f)), "frame_id": "map"}, "objects": objs})
        )
    path = write_ros2_mcap(
        tmp_path / "obj.mcap",
        {"/objects": ("derived_object_msgs/msg/ObjectArray", md.OBJECT_ARRAY, msgs)},
    )
    res = ingest_file(path)
    check(res.tracks, {0: "17", 1: "18", 2: "19"}, with_velocity=True)
    types = dict(res.tracks.select("agent_id", "agent_type").unique().iter_rows())
    assert types == {"17": "car", "18": "truck", "19": "motorcycle"}
    (info,) = inspect_log(path)
    assert info.adapter == "object_array" and info.message_count == N


def test_detection3d_array(tmp_path: Path) -> None:
    msgs = []
    for f in range(N):
        dets = []
        for k in range(3):
            x, y = pos_of(k, f)
            dets.append(
                {
                    "header": {"stamp": stamp(t_ns(f)), "frame_id": "map"},
                    "results": [
                        {
                            "hypothesis": {"class_id": "pedestrian", "score": 0.1},
                            "pose": {"pose": md.pose(0, 0), "covariance": [0.0] * 36},
                        },
                        {
                            "hypothesis": {"class_id": ["car", "bus", "truck"][k], "score": 0.9},
                            "pose": {"pose": md.pose(0, 0), "covariance": [0.0] * 36},
                        },
                    ],
                    "bbox": {"center": md.pose(x, y), "size": md.vec(4, 2)},
                    "id": f"trk-{k}",
                }
            )
        msgs.append(
            (t_ns(f), {"header": {"stamp": stamp(t_ns(f)), "frame_id": "map"}, "detections": dets})
        )
    path = write_ros2_mcap(
        tmp_path / "det.mcap",
        {"/dets": ("vision_msgs/msg/Detection3DArray", md.DETECTION3D_ARRAY, msgs)},
        compression="lz4",
    )
    res = ingest_file(path)
    check(res.tracks, {k: f"trk-{k}" for k in range(3)}, with_velocity=False)
    assert res.tracks["vx"].null_count() == res.tracks.height
    types = dict(res.tracks.select("agent_id", "agent_type").unique().iter_rows())
    assert types == {"trk-0": "car", "trk-1": "bus", "trk-2": "truck"}


def test_autoware_tracked_objects_rotates_body_twist(tmp_path: Path) -> None:
    yaw = 0.4  # objects heading 0.4 rad; body-frame twist (v, 0) → world (v cos, v sin)
    msgs = []
    for f in range(N):
        objs = []
        for k in range(3):
            x, y = pos_of(k, f)
            objs.append(
                {
                    "object_id": {"uuid": list(range(k, k + 16))},
                    "existence_probability": 1.0,
                    "classification": [
                        {"label": 1, "probability": 0.2},
                        {"label": [2, 3, 7][k], "probability": 0.8},
                    ],
                    "kinematics": {
                        "pose_with_covariance": {
                            "pose": md.pose(x, y, yaw),
                            "covariance": [0.0] * 36,
                        },
                        "orientation_availability": 1,
                        "twist_with_covariance": {
                            "twist": {"linear": md.vec(SPEEDS[k]), "angular": md.vec()},
                            "covariance": [0.0] * 36,
                        },
                        "is_stationary": False,
                    },
                }
            )
        msgs.append(
            (t_ns(f), {"header": {"stamp": stamp(t_ns(f)), "frame_id": "map"}, "objects": objs})
        )
    path = write_ros2_mcap(
        tmp_path / "aw.mcap",
        {
            "/perception/objects": (
                "autoware_perception_msgs/msg/TrackedObjects",
                md.TRACKED_OBJECTS,
                msgs,
            )
        },
    )
    res = ingest_file(path)
    ids = {k: bytes(range(k, k + 16)).hex() for k in range(3)}
    check(res.tracks, ids, with_velocity=False)
    for k, aid in ids.items():
        g = res.tracks.filter(pl.col("agent_id") == aid)
        np.testing.assert_allclose(g["vx"].to_numpy(), SPEEDS[k] * math.cos(yaw), atol=1e-9)
        np.testing.assert_allclose(g["vy"].to_numpy(), SPEEDS[k] * math.sin(yaw), atol=1e-9)
    types = dict(res.tracks.select("agent_id", "agent_type").unique().iter_rows())
    assert types == {ids[0]: "truck", ids[1]: "bus", ids[2]: "pedestrian"}


def test_marker_array_skips_deletes(tmp_path: Path) -> None:
    msgs = []
    for f in range(N):
        markers = []
        for k in range(3):
            x, y = pos_of(k, f)
            markers.append(
                {
                    "header": {"stamp": stamp(t_ns(f)), "frame_id": "map"},
                    "ns": "vehicles",
                    "id": k,
                    "type": 1,
                    "action": 0,
                    "pose": md.pose(x, y),
                    "scale": md.vec(4, 2),
                    "text": "",
                }
            )
        markers.append(
            {
                "header": {"stamp": stamp(t_ns(f)), "frame_id": "map"},
                "ns": "vehicles",
                "id": 99,
                "type": 1,
                "action": 2,
                "pose": md.pose(1e6, 1e6),
                "scale": md.vec(),
                "text": "",
            }
        )
        msgs.append((t_ns(f), {"markers": markers}))
    path = write_ros2_mcap(
        tmp_path / "mk.mcap",
        {"/viz": ("visualization_msgs/msg/MarkerArray", md.MARKER_ARRAY, msgs)},
    )
    res = ingest_file(path)
    check(res.tracks, {k: f"vehicles/{k}" for k in range(3)}, with_velocity=False)
    assert set(res.tracks["agent_type"]) == {"car"}  # "vehicles" is a class word


def _odom(
    f: int, x: float, y: float, yaw: float, v: float, child: str, frame: str = "map"
) -> tuple[int, dict]:
    return (
        t_ns(f),
        {
            "header": {"stamp": stamp(t_ns(f)), "frame_id": frame},
            "child_frame_id": child,
            "pose": {"pose": md.pose(x, y, yaw), "covariance": [0.0] * 36},
            "twist": {
                "twist": {"linear": md.vec(v), "angular": md.vec()},
                "covariance": [0.0] * 36,
            },
        },
    )


def test_odometry_topics_as_agents(tmp_path: Path) -> None:
    topics = {}
    for k in range(3):
        msgs = [_odom(f, *pos_of(k, f), 0.0, SPEEDS[k], f"car{k}/base_link") for f in range(N)]
        topics[f"/car{k}/odom"] = ("nav_msgs/msg/Odometry", md.ODOMETRY, msgs)
    path = write_ros2_mcap(tmp_path / "odom.mcap", topics)
    res = ingest_file(path)
    check(res.tracks, {k: f"/car{k}/odom" for k in range(3)}, with_velocity=True)


# -- moving frame → fixed frame ----------------------------------------------------------

EGO_V, EGO_Y, EGO_YAW = 12.0, 2.0, 0.3


def ego(f: int) -> tuple[float, float, float]:
    return EGO_V * f / 10.0, EGO_Y, EGO_YAW


def local_objects(f: int) -> list[tuple[float, float]]:
    """Object k seen from the ego (base_link) so that in the map it is at pos_of(k, f)."""
    ex, ey, yaw = ego(f)
    out = []
    for k in range(3):
        mx, my = pos_of(k, f)
        dx, dy = mx - ex, my - ey
        c, s = math.cos(yaw), math.sin(yaw)
        out.append((c * dx + s * dy, -s * dx + c * dy))
    return out


def _local_object_msgs() -> list[tuple[int, dict]]:
    msgs = []
    for f in range(N):
        objs = [
            {
                "header": {"stamp": stamp(0), "frame_id": ""},
                "id": k,
                "detection_level": 1,
                "object_classified": True,
                "pose": md.pose(lx, ly),
                "twist": {"linear": md.vec(1.0), "angular": md.vec()},
                "classification": 6,
                "classification_certainty": 1,
                "classification_age": 1,
            }
            for k, (lx, ly) in enumerate(local_objects(f))
        ]
        msgs.append(
            (
                t_ns(f),
                {"header": {"stamp": stamp(t_ns(f)), "frame_id": "base_link"}, "objects": objs},
            )
        )
    return msgs


def test_objects_in_base_link_with_tf(tmp_path: Path) -> None:
    tf = []
    for f in range(-1, N + 1):  # the pose spans the objects' stamps
        ex, ey, yaw = ego(f)
        tf.append(
            (
                t_ns(f),
                {
                    "transforms": [
                        {
                            "header": {"stamp": stamp(t_ns(f)), "frame_id": "map"},
                            "child_frame_id": "base_link",
                            "transform": {"translation": md.vec(ex, ey), "rotation": md.quat(yaw)},
                        }
                    ]
                },
            )
        )
    path = write_ros2_mcap(
        tmp_path / "tf.mcap",
        {
            "/objects": (
                "derived_object_msgs/msg/ObjectArray",
                md.OBJECT_ARRAY,
                _local_object_msgs(),
            ),
            "/tf": ("tf2_msgs/msg/TFMessage", md.TF_MESSAGE, tf),
        },
    )
    res = ingest_file(path)
    check(res.tracks, {k: str(k) for k in range(3)}, with_velocity=False)
    assert res.tracks["vx"].null_count() == res.tracks.height  # relative velocities dropped


def test_objects_in_base_link_with_ego_odometry(tmp_path: Path) -> None:
    odom = [_odom(f, *ego(f), EGO_V, "base_link") for f in range(-1, N + 1)]
    path = write_ros2_mcap(
        tmp_path / "eo.mcap",
        {
            "/objects": (
                "derived_object_msgs/msg/ObjectArray",
                md.OBJECT_ARRAY,
                _local_object_msgs(),
            ),
            "/ego/odom": ("nav_msgs/msg/Odometry", md.ODOMETRY, odom),
        },
    )
    res = ingest_file(path)
    check(res.tracks, {k: str(k) for k in range(3)}, with_velocity=False)


def test_objects_in_base_link_without_pose_fail(tmp_path: Path) -> None:
    path = write_ros2_mcap(
        tmp_path / "np.mcap",
        {
            "/objects": (
                "derived_object_msgs/msg/ObjectArray",
                md.OBJECT_ARRAY,
                _local_object_msgs(),
            ),
        },
    )
    with pytest.raises(MissingEgoPoseError, match="base_link"):
        ingest_file(path)


# -- Foxglove SceneUpdate ------------------------------------------------------------------


def test_scene_update_protobuf(tmp_path: Path) -> None:
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcap_protobuf.writer import Writer

    path = tmp_path / "scene.mcap"
    with open(path, "wb") as fh, Writer(fh) as w:
        for f in range(N):
            msg = SceneUpdate()
            for k in range(3):
                e = msg.entities.add()
                e.timestamp.FromNanoseconds(t_ns(f))
                e.frame_id = "map"
                e.id = f"veh{k}"
                kv = e.metadata.add()
                kv.key, kv.value = "class", ["car", "truck", "bus"][k]
                cube = e.cubes.add()
                x, y = pos_of(k, f)
                cube.pose.position.x, cube.pose.position.y = x, y
            w.write_message("/scene", msg, log_time=t_ns(f), publish_time=t_ns(f))
    res = ingest_file(path)
    check(res.tracks, {k: f"veh{k}" for k in range(3)}, with_velocity=False)
    types = dict(res.tracks.select("agent_id", "agent_type").unique().iter_rows())
    assert types == {"veh0": "car", "veh1": "truck", "veh2": "bus"}
    (info,) = inspect_log(path)
    assert info.adapter == "scene_update" and info.encoding == "protobuf/protobuf"


def test_scene_update_json(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "scene_json.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema(name="foxglove.SceneUpdate", encoding="jsonschema", data=b"{}")
        cid = w.register_channel(topic="/scene", message_encoding="json", schema_id=sid)
        for f in range(N):
            ents = []
            for k in range(3):
                x, y = pos_of(k, f)
                ents.append(
                    {
                        "timestamp": {"sec": t_ns(f) // 10**9, "nsec": t_ns(f) % 10**9},
                        "frame_id": "map",
                        "id": f"veh{k}",
                        "lifetime": {"sec": 0, "nsec": 0},
                        "frame_locked": False,
                        "metadata": [],
                        "spheres": [{"pose": md.pose(x, y), "size": md.vec(1, 1)}],
                    }
                )
            w.add_message(
                cid,
                log_time=t_ns(f),
                publish_time=t_ns(f),
                data=json.dumps({"deletions": [], "entities": ents}).encode(),
            )
        w.finish()
    res = ingest_file(path)
    check(res.tracks, {k: f"veh{k}" for k in range(3)}, with_velocity=False)


# -- user mapping ------------------------------------------------------------------------


def _custom_log(tmp_path: Path) -> Path:
    msgs = []
    for f in range(N):
        things = [
            {"track": 100 + k, "px": pos_of(k, f)[0], "py": pos_of(k, f)[1], "kind": "Truck"}
            for k in range(3)
        ]
        msgs.append(
            (t_ns(f), {"header": {"stamp": stamp(t_ns(f)), "frame_id": "map"}, "things": things})
        )
    return write_ros2_mcap(
        tmp_path / "custom.mcap", {"/acme": ("acme_msgs/msg/ThingArray", md.CUSTOM_THINGS, msgs)}
    )


@pytest.mark.parametrize("suffix", [".yaml", ".toml"])
def test_user_mapping(tmp_path: Path, suffix: str) -> None:
    path = _custom_log(tmp_path)
    spec = tmp_path / f"map{suffix}"
    if suffix == ".yaml":
        spec.write_text(
            "type: acme_msgs/msg/ThingArray\narray: things\nid: track\nx: px\ny: py\n"
            "class: kind\nstamp: header.stamp\nframe_id: header.frame_id\n"
        )
    else:
        spec.write_text(
            'topic = "/acme"\narray = "things"\nid = "track"\nx = "px"\ny = "py"\nclass = "kind"\n'
        )
    res = ingest_file(path, mapping=spec)
    check(res.tracks, {k: str(100 + k) for k in range(3)}, with_velocity=False)
    assert set(res.tracks["agent_type"]) == {"truck"}


def test_mapping_with_a_wrong_path(tmp_path: Path) -> None:
    from stylepredict.ingest import MappingError, MissingFieldError

    path = _custom_log(tmp_path)
    spec = tmp_path / "bad.yaml"
    spec.write_text("topic: /acme\narray: things\nid: track\nx: pos.x\ny: py\n")
    with pytest.raises(MissingFieldError) as info:
        ingest_file(path, mapping=spec)
    assert info.value.field == "things[0].pos" and info.value.message_index == 0
    spec.write_text("topic: /acme\nid: track\n")
    with pytest.raises(MappingError, match="'x'"):
        ingest_file(path, mapping=spec)
