"""Fuzz: mutated and truncated logs of every format → valid tracks or an IngestError, nothing
else, and no hang (a per-case alarm). ~100 cases by default, a few hundred under ``slow``."""

from __future__ import annotations

import json
import random
import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from stylepredict.errors import IngestError
from stylepredict.ingest import ingest_file, write_tracks_mcap
from stylepredict.ingest.writer import write_tracks_mcap_json
from stylepredict.tracks import validate_tracks

from .ingest_helpers import synthetic_tracks

CASE_TIMEOUT_S = 20


@contextmanager
def alarm(seconds: int) -> Iterator[None]:
    def on_alarm(signum: int, frame: object) -> None:
        raise TimeoutError(f"fuzz case ran longer than {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _own_zstd(d: Path) -> Path:
    return write_tracks_mcap(synthetic_tracks(n_frames=15, n_agents=3), d / "own.mcap")


def _own_no_crc(d: Path) -> Path:
    """Uncompressed chunks without CRCs: mutations reach the CDR decoders themselves."""
    import math

    from mcap.writer import CompressionType
    from mcap_ros2.writer import Writer

    from stylepredict.ingest.writer import tracked_agent_array_schema

    path = d / "nocrc.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=512, compression=CompressionType.NONE, enable_crcs=False)
        s = w.register_msgdef(
            "stylepredict_msgs/msg/TrackedAgentArray", tracked_agent_array_schema()
        )
        for f in range(15):
            t = 10**18 + f * 10**8
            agents = [
                {
                    "id": f"a{k}",
                    "x": float(k * 4 + f),
                    "y": float(k),
                    "vx": math.nan,
                    "vy": 1.0,
                    "heading": 0.0,
                    "lane": k,
                    "agent_type": "car",
                    "label": "",
                }
                for k in range(3)
            ]
            msg = {
                "header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "map"},
                "episode_id": "nocrc",
                "agents": agents,
            }
            w.write_message("/agents", s, msg, log_time=t, publish_time=t)
        w.finish()
    return path


def _json(d: Path) -> Path:
    return write_tracks_mcap_json(synthetic_tracks(n_frames=15, n_agents=3), d / "json.mcap")


def _protobuf(d: Path) -> Path:
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcap_protobuf.writer import Writer

    path = d / "scene.mcap"
    with open(path, "wb") as fh, Writer(fh) as w:
        for f in range(15):
            msg = SceneUpdate()
            for k in range(3):
                e = msg.entities.add()
                e.timestamp.FromNanoseconds(10**18 + f * 10**8)
                e.frame_id, e.id = "map", f"v{k}"
                c = e.cubes.add()
                c.pose.position.x, c.pose.position.y = float(k * 5 + f), float(k)
            w.write_message(
                "/scene", msg, log_time=10**18 + f * 10**8, publish_time=10**18 + f * 10**8
            )
    return path


def _ros1_bag(d: Path) -> Path:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    Odom = store.types["nav_msgs/msg/Odometry"]
    T = store.types
    path = d / "odom.bag"
    with Writer(path) as w:
        conns = [
            w.add_connection(f"/car{k}/odom", "nav_msgs/msg/Odometry", typestore=store)
            for k in range(2)
        ]
        for f in range(15):
            for k, conn in enumerate(conns):
                t = 10**18 + f * 10**8
                msg = Odom(
                    header=T["std_msgs/msg/Header"](
                        seq=f,
                        stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9),
                        frame_id="map",
                    ),
                    child_frame_id=f"car{k}",
                    pose=T["geometry_msgs/msg/PoseWithCovariance"](
                        pose=T["geometry_msgs/msg/Pose"](
                            position=T["geometry_msgs/msg/Point"](
                                x=float(f + 10 * k), y=float(k), z=0.0
                            ),
                            orientation=T["geometry_msgs/msg/Quaternion"](
                                x=0.0, y=0.0, z=0.0, w=1.0
                            ),
                        ),
                        covariance=__import__("numpy").zeros(36),
                    ),
                    twist=T["geometry_msgs/msg/TwistWithCovariance"](
                        twist=T["geometry_msgs/msg/Twist"](
                            linear=T["geometry_msgs/msg/Vector3"](x=10.0, y=0.0, z=0.0),
                            angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                        ),
                        covariance=__import__("numpy").zeros(36),
                    ),
                )
                w.write(conn, t, store.serialize_ros1(msg, "nav_msgs/msg/Odometry"))
    return path


def _csv(d: Path) -> Path:
    path = d / "vehicle_tracks_000.csv"
    rows = ["track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy"]
    rows += [
        f"{a},{f},{f * 100},car,{a * 5 + f * 0.5},{a},5.0,0.0"
        for f in range(1, 16)
        for a in (1, 2, 3)
    ]
    path.write_text("\n".join(rows) + "\n")
    return path


SEEDS: dict[str, Callable[[Path], Path]] = {
    "own_zstd": _own_zstd,
    "own_no_crc": _own_no_crc,
    "json": _json,
    "protobuf": _protobuf,
    "ros1_bag": _ros1_bag,
    "csv": _csv,
}


@pytest.fixture(scope="module")
def seed_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("fuzz_seeds")
    out = {name: make(d) for name, make in SEEDS.items()}
    for name, p in out.items():  # every seed is valid before it is mutated
        assert ingest_file(p).tracks.height > 0, name
    return out


def mutate(data: bytes, rng: random.Random) -> bytes:
    buf = bytearray(data)
    kind = rng.choice(["truncate", "flip", "overwrite", "insert", "flip+truncate"])
    if kind in ("flip", "flip+truncate"):
        for _ in range(rng.randint(1, 4)):
            i = rng.randrange(len(buf))
            buf[i] ^= 1 << rng.randrange(8)
    if kind == "overwrite":
        i = rng.randrange(len(buf))
        n = rng.randint(1, 64)
        buf[i : i + n] = bytes(rng.randrange(256) for _ in range(n))
    if kind == "insert":
        i = rng.randrange(len(buf))
        buf[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 32)))
    if kind in ("truncate", "flip+truncate"):
        buf = buf[: rng.randrange(len(buf))]
    return bytes(buf)


def run_case(seed_path: Path, case: int, work: Path) -> str:
    rng = random.Random(case)
    data = seed_path.read_bytes()
    target = work / f"case{case}{seed_path.suffix}"
    target.write_bytes(mutate(data, rng))
    try:
        with alarm(CASE_TIMEOUT_S):
            res = ingest_file(target, accept_partial=rng.random() < 0.5)
        validate_tracks(res.tracks)  # what comes back is valid tracks
        return "ok"
    except IngestError as exc:
        assert str(exc), "an IngestError must say what is wrong"
        return type(exc).__name__
    finally:
        target.unlink(missing_ok=True)


def _run(seed_files: dict[str, Path], tmp_path: Path, n_per_format: int, offset: int) -> None:
    outcomes: dict[str, dict[str, int]] = {}
    for j, (name, path) in enumerate(seed_files.items()):
        for case in range(offset, offset + n_per_format):
            kind = run_case(path, case * 1000 + j, tmp_path)
            outcomes.setdefault(name, {}).setdefault(kind, 0)
            outcomes[name][kind] += 1
    print(json.dumps(outcomes, indent=1))
    # the mutations must really hit: most formats see some errors
    assert sum(n for o in outcomes.values() for k, n in o.items() if k != "ok") > 0


def test_fuzz_default(seed_files: dict[str, Path], tmp_path: Path) -> None:
    _run(seed_files, tmp_path, n_per_format=17, offset=0)


@pytest.mark.slow
def test_fuzz_long(seed_files: dict[str, Path], tmp_path: Path) -> None:
    _run(seed_files, tmp_path, n_per_format=80, offset=100)
