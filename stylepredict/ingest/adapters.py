"""Message adapters: one decoded message → agent observations.

An adapter knows one message type (ROS ``pkg/msg/Type`` or a protobuf/JSON schema name) and
reads its objects' ids, positions, velocities and classes. Decoded messages are rosbags
dataclasses, protobuf messages or JSON dicts; ``field`` reads any of them, so one adapter
serves every encoding of a type (Foxglove ``SceneUpdate`` in protobuf and in JSON, our own
``TrackedAgentArray`` in CDR and JSON).

Conventions (documented in docs/INGEST.md):

* the time of an observation is its header stamp (the object's own header when it has one,
  else the array's); a zero stamp means "unset" and the message's log time is used;
* velocities are returned in the frame of the positions: autoware ``TrackedObject`` and
  ``nav_msgs/Odometry`` give twists in the body frame, rotated here by the object's yaw;
* classes are normalised to ``stylepredict.tracks.AGENT_TYPES``.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from stylepredict.ingest.observations import Observations

NAN = float("nan")


class FieldMissing(Exception):
    """Internal: a field path is absent or has the wrong type (wrapped into MissingFieldError)."""

    def __init__(self, path: str, why: str = "missing") -> None:
        self.path = path
        self.why = why
        super().__init__(f"{path}: {why}")


def field(obj: Any, name: str, path: str) -> Any:
    """``obj.name`` for objects, ``obj[name]`` for dicts; FieldMissing naming ``path`` if absent."""
    if isinstance(obj, Mapping):
        try:
            return obj[name]
        except KeyError:
            raise FieldMissing(path) from None
    try:
        return getattr(obj, name)
    except AttributeError:
        raise FieldMissing(path) from None


def number(obj: Any, name: str, path: str) -> float:
    """A numeric field as float (bool and strings are refused)."""
    v = field(obj, name, path)
    if isinstance(v, bool) or not isinstance(v, int | float):
        try:
            import numpy as np

            if isinstance(v, np.generic) and np.issubdtype(type(v), np.number):
                return float(v)
        except ImportError:  # pragma: no cover
            pass
        raise FieldMissing(path, f"expected a number, got {type(v).__name__}")
    return float(v)


def sequence(obj: Any, name: str, path: str) -> list[Any]:
    """A list field (protobuf repeated fields and numpy arrays included)."""
    v = field(obj, name, path)
    if isinstance(v, str | bytes | Mapping) or not hasattr(v, "__len__"):
        raise FieldMissing(path, f"expected a list, got {type(v).__name__}")
    return list(v)


def text(obj: Any, name: str, path: str) -> str:
    v = field(obj, name, path)
    if not isinstance(v, str):
        raise FieldMissing(path, f"expected a string, got {type(v).__name__}")
    return v


def stamp_ns(stamp: Any, path: str) -> int | None:
    """A ROS/Foxglove time (``sec``+``nanosec``, ``sec``+``nsec``, ``seconds``+``nanos``) in ns.

    Returns None for a zero stamp ("unset").
    """
    if isinstance(stamp, int) and not isinstance(stamp, bool):
        return _in_range(stamp * 1_000_000_000, path) or None  # exact, however large
    if isinstance(stamp, float):
        if not math.isfinite(stamp):
            raise FieldMissing(path, f"expected a finite time in seconds, got {stamp}")
        return _in_range(round(stamp * 1e9), path) or None
    for sec_name, frac_name in (("sec", "nanosec"), ("sec", "nsec"), ("seconds", "nanos")):
        try:
            sec = field(stamp, sec_name, f"{path}.{sec_name}")
            frac = field(stamp, frac_name, f"{path}.{frac_name}")
        except FieldMissing:
            continue
        if isinstance(sec, bool) or isinstance(frac, bool):
            raise FieldMissing(path, "expected integer seconds and nanoseconds")
        for name, v in ((sec_name, sec), (frac_name, frac)):  # int() would drop a fraction
            if isinstance(v, float) and not v.is_integer():
                raise FieldMissing(f"{path}.{name}", f"expected an integer, got {v}")
        try:
            ns = int(sec) * 1_000_000_000 + int(frac)
        except (TypeError, ValueError, OverflowError):
            raise FieldMissing(path, "expected integer seconds and nanoseconds") from None
        return _in_range(ns, f"{path}.{sec_name}") or None
    raise FieldMissing(path, "expected a time with sec/nanosec")


_INT64_MAX = 2**63 - 1  # the tracks' stamps are int64 nanoseconds


def _in_range(ns: int, path: str) -> int:
    """``ns`` if a 64-bit stamp holds it (about ± 292 years around 1970), else an error: a
    seconds field holding milliseconds or nanoseconds overflows it."""
    if not -_INT64_MAX <= ns <= _INT64_MAX:
        seconds = abs(ns) // 1_000_000_000
        said = f"{seconds:.3g}" if seconds < 10**300 else f"10^{len(str(seconds)) - 1}"
        raise FieldMissing(
            path,
            f"{'-' if ns < 0 else ''}{said} s is beyond a 64-bit time stamp (± 292 years): "
            "milliseconds or nanoseconds in a seconds field?",
        )
    return ns


def yaw_of(q: Any, path: str) -> float:
    """Yaw [rad] of a quaternion (x, y, z, w)."""
    x = number(q, "x", f"{path}.x")
    y = number(q, "y", f"{path}.y")
    z = number(q, "z", f"{path}.z")
    w = number(q, "w", f"{path}.w")
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def header(msg: Any, path: str) -> tuple[int | None, str]:
    """(stamp ns or None, frame_id) of a ``std_msgs/Header`` field."""
    h = field(msg, "header", f"{path}header")
    return stamp_ns(field(h, "stamp", f"{path}header.stamp"), f"{path}header.stamp"), text(
        h, "frame_id", f"{path}header.frame_id"
    )


_TYPE_WORDS: dict[str, str] = {
    "car": "car",
    "vehicle": "car",
    "sedan": "car",
    "suv": "car",
    "van": "car",
    "passenger_car": "car",
    "truck": "truck",
    "trailer": "truck",
    "lorry": "truck",
    "bus": "bus",
    "motorcycle": "motorcycle",
    "motorbike": "motorcycle",
    "moped": "motorcycle",
    "scooter": "motorcycle",
    "bicycle": "bicycle",
    "bike": "bicycle",
    "cyclist": "bicycle",
    "pedestrian": "pedestrian",
    "person": "pedestrian",
    "walker": "pedestrian",
    "ped": "pedestrian",
    "pedestrians": "pedestrian",
}


def normalise_agent_type(value: Any) -> str:
    """Map a class name from any source onto ``AGENT_TYPES`` (unknown words → ``unknown``)."""
    if value is None:
        return "unknown"
    word = str(value).strip().lower().replace(" ", "_").replace("-", "_")
    word = word.rsplit(".", 1)[-1].rsplit("/", 1)[-1]
    if word in _TYPE_WORDS:
        return _TYPE_WORDS[word]
    for plural in ("es", "s"):  # "vehicles", "buses"
        if word.endswith(plural) and word[: -len(plural)] in _TYPE_WORDS:
            return _TYPE_WORDS[word[: -len(plural)]]
    return "unknown"


# derived_object_msgs/msg/Object CLASSIFICATION_* constants
_DERIVED_CLASSES = {4: "pedestrian", 5: "bicycle", 6: "car", 7: "truck", 8: "motorcycle"}
# autoware_perception_msgs/msg/ObjectClassification labels
_AUTOWARE_CLASSES = {
    1: "car",
    2: "truck",
    3: "bus",
    4: "truck",
    5: "motorcycle",
    6: "bicycle",
    7: "pedestrian",
}


def _rotate(vx: float, vy: float, yaw: float) -> tuple[float, float]:
    c, s = math.cos(yaw), math.sin(yaw)
    return c * vx - s * vy, s * vx + c * vy


def adapt_tracked_agent_array(msg: Any, out: Observations, i: int) -> None:
    """``stylepredict_msgs/msg/TrackedAgentArray`` (CDR or JSON); positions in a fixed frame."""
    stamp, _frame = header(msg, "")
    for k, a in enumerate(sequence(msg, "agents", "agents")):
        p = f"agents[{k}]"
        lane = field(a, "lane", f"{p}.lane")
        if isinstance(lane, bool) or not isinstance(lane, int):
            lane = int(number(a, "lane", f"{p}.lane"))
        vx = field(a, "vx", f"{p}.vx")
        vy = field(a, "vy", f"{p}.vy")
        out.add(
            i,
            stamp,
            field(a, "id", f"{p}.id"),
            number(a, "x", f"{p}.x"),
            number(a, "y", f"{p}.y"),
            NAN if vx is None else number(a, "vx", f"{p}.vx"),
            NAN if vy is None else number(a, "vy", f"{p}.vy"),
            text(a, "agent_type", f"{p}.agent_type") or "unknown",
            None if lane < 0 else lane,
            None,
        )


def adapt_object_array(msg: Any, out: Observations, i: int) -> None:
    """``derived_object_msgs/msg/ObjectArray``: ``objects[].{id, pose, twist, classification}``.

    Each object's own header gives its stamp and frame when set, else the array's header.
    """
    stamp, frame = header(msg, "")
    for k, o in enumerate(sequence(msg, "objects", "objects")):
        p = f"objects[{k}]"
        ostamp, oframe = header(o, f"{p}.")
        pos = field(field(o, "pose", f"{p}.pose"), "position", f"{p}.pose.position")
        lin = field(field(o, "twist", f"{p}.twist"), "linear", f"{p}.twist.linear")
        cls = int(number(o, "classification", f"{p}.classification"))
        out.add(
            i,
            ostamp or stamp,
            field(o, "id", f"{p}.id"),
            number(pos, "x", f"{p}.pose.position.x"),
            number(pos, "y", f"{p}.pose.position.y"),
            number(lin, "x", f"{p}.twist.linear.x"),
            number(lin, "y", f"{p}.twist.linear.y"),
            _DERIVED_CLASSES.get(cls, "unknown"),
            None,
            oframe or frame,
        )


def adapt_detection3d_array(msg: Any, out: Observations, i: int) -> None:
    """``vision_msgs/msg/Detection3DArray``: ``detections[].{id, bbox.center, results}``.

    The class is the ``hypothesis.class_id`` of the best-scoring result. Detections without an
    id cannot form tracks and are an error (the adapter names the field).
    """
    stamp, frame = header(msg, "")
    for k, d in enumerate(sequence(msg, "detections", "detections")):
        p = f"detections[{k}]"
        dstamp, dframe = header(d, f"{p}.")
        center = field(field(d, "bbox", f"{p}.bbox"), "center", f"{p}.bbox.center")
        pos = field(center, "position", f"{p}.bbox.center.position")
        best, best_score = None, -math.inf
        for r_k, r in enumerate(sequence(d, "results", f"{p}.results")):
            hyp = field(r, "hypothesis", f"{p}.results[{r_k}].hypothesis")
            score = number(hyp, "score", f"{p}.results[{r_k}].hypothesis.score")
            if score > best_score:
                best = text(hyp, "class_id", f"{p}.results[{r_k}].hypothesis.class_id")
                best_score = score
        det_id = text(d, "id", f"{p}.id")
        if not det_id:
            raise FieldMissing(f"{p}.id", "empty detection id (no tracking id to follow)")
        out.add(
            i,
            dstamp or stamp,
            det_id,
            number(pos, "x", f"{p}.bbox.center.position.x"),
            number(pos, "y", f"{p}.bbox.center.position.y"),
            NAN,
            NAN,
            normalise_agent_type(best),
            None,
            dframe or frame,
        )


def adapt_autoware_tracked_objects(msg: Any, out: Observations, i: int) -> None:
    """``autoware_perception_msgs/msg/TrackedObjects``: UUID ids (hex), body-frame twists."""
    stamp, frame = header(msg, "")
    for k, o in enumerate(sequence(msg, "objects", "objects")):
        p = f"objects[{k}]"
        uuid = field(field(o, "object_id", f"{p}.object_id"), "uuid", f"{p}.object_id.uuid")
        try:
            oid = bytes(int(b) & 0xFF for b in uuid).hex()
        except (TypeError, ValueError):
            raise FieldMissing(f"{p}.object_id.uuid", "expected 16 bytes") from None
        kin = field(o, "kinematics", f"{p}.kinematics")
        pose = field(
            field(kin, "pose_with_covariance", f"{p}.kinematics.pose_with_covariance"),
            "pose",
            f"{p}.kinematics.pose_with_covariance.pose",
        )
        pp = f"{p}.kinematics.pose_with_covariance.pose"
        pos = field(pose, "position", f"{pp}.position")
        yaw = yaw_of(field(pose, "orientation", f"{pp}.orientation"), f"{pp}.orientation")
        tp = f"{p}.kinematics.twist_with_covariance.twist.linear"
        lin = field(
            field(
                field(kin, "twist_with_covariance", f"{p}.kinematics.twist_with_covariance"),
                "twist",
                f"{p}.kinematics.twist_with_covariance.twist",
            ),
            "linear",
            tp,
        )
        vx, vy = _rotate(number(lin, "x", f"{tp}.x"), number(lin, "y", f"{tp}.y"), yaw)
        best, best_p = 0, -math.inf
        for c_k, c in enumerate(sequence(o, "classification", f"{p}.classification")):
            prob = number(c, "probability", f"{p}.classification[{c_k}].probability")
            if prob > best_p:
                best = int(number(c, "label", f"{p}.classification[{c_k}].label"))
                best_p = prob
        out.add(
            i,
            stamp,
            oid,
            number(pos, "x", f"{pp}.position.x"),
            number(pos, "y", f"{pp}.position.y"),
            vx,
            vy,
            _AUTOWARE_CLASSES.get(best, "unknown"),
            None,
            frame,
        )


MARKER_DELETE = 2
MARKER_DELETEALL = 3


def adapt_marker_array(msg: Any, out: Observations, i: int) -> None:
    """``visualization_msgs/msg/MarkerArray``: one agent per (ns, id); DELETE markers skipped.

    The agent id is ``"<ns>/<id>"`` (just ``"<id>"`` when ``ns`` is empty); the class is read
    from ``ns`` or ``text`` when either is a known class word.
    """
    for k, m in enumerate(sequence(msg, "markers", "markers")):
        p = f"markers[{k}]"
        action = int(number(m, "action", f"{p}.action"))
        if action in (MARKER_DELETE, MARKER_DELETEALL):
            continue
        stamp, frame = header(m, f"{p}.")
        ns = text(m, "ns", f"{p}.ns")
        mid = int(number(m, "id", f"{p}.id"))
        pos = field(field(m, "pose", f"{p}.pose"), "position", f"{p}.pose.position")
        kind = normalise_agent_type(ns)
        if kind == "unknown":
            with contextlib.suppress(FieldMissing):
                kind = normalise_agent_type(text(m, "text", f"{p}.text"))
        out.add(
            i,
            stamp,
            f"{ns}/{mid}" if ns else str(mid),
            number(pos, "x", f"{p}.pose.position.x"),
            number(pos, "y", f"{p}.pose.position.y"),
            NAN,
            NAN,
            kind,
            None,
            frame,
        )


def odometry_pose(msg: Any) -> tuple[int | None, str, str, float, float, float, float, float]:
    """(stamp, frame_id, child_frame_id, x, y, yaw, vx, vy) of a ``nav_msgs/Odometry``.

    The twist (in the child frame, REP 105) is rotated into the header frame.
    """
    stamp, frame = header(msg, "")
    child = text(msg, "child_frame_id", "child_frame_id")
    pose = field(field(msg, "pose", "pose"), "pose", "pose.pose")
    pos = field(pose, "position", "pose.pose.position")
    yaw = yaw_of(field(pose, "orientation", "pose.pose.orientation"), "pose.pose.orientation")
    lin = field(
        field(field(msg, "twist", "twist"), "twist", "twist.twist"), "linear", "twist.twist.linear"
    )
    vx, vy = _rotate(
        number(lin, "x", "twist.twist.linear.x"), number(lin, "y", "twist.twist.linear.y"), yaw
    )
    return (
        stamp,
        frame,
        child,
        number(pos, "x", "pose.pose.position.x"),
        number(pos, "y", "pose.pose.position.y"),
        yaw,
        vx,
        vy,
    )


def make_odometry_adapter(agent_id: str) -> Callable[[Any, Observations, int], None]:
    """An adapter for one ``nav_msgs/Odometry`` topic whose messages are one agent."""

    def adapt(msg: Any, out: Observations, i: int) -> None:
        stamp, frame, _child, x, y, _yaw, vx, vy = odometry_pose(msg)
        out.add(i, stamp, agent_id, x, y, vx, vy, "unknown", None, frame)

    return adapt


_SCENE_PRIMITIVES = ("cubes", "spheres", "cylinders", "models", "arrows", "texts")


def adapt_scene_update(msg: Any, out: Observations, i: int) -> None:
    """Foxglove ``SceneUpdate`` (protobuf or JSON): one agent per entity id.

    The position is that of the entity's first primitive (cubes, spheres, cylinders, models,
    arrows, texts, in that order); the class comes from a metadata entry with key
    ``agent_type``, ``class``, ``type`` or ``category``. Entities without primitives are
    skipped (they carry no position).
    """
    for k, e in enumerate(sequence(msg, "entities", "entities")):
        p = f"entities[{k}]"
        ts = field(e, "timestamp", f"{p}.timestamp")
        stamp = stamp_ns(ts, f"{p}.timestamp")
        frame = text(e, "frame_id", f"{p}.frame_id")
        eid = text(e, "id", f"{p}.id")
        pose = None
        for prim in _SCENE_PRIMITIVES:
            try:
                items = sequence(e, prim, f"{p}.{prim}")
            except FieldMissing:
                continue
            if items:
                pose = (field(items[0], "pose", f"{p}.{prim}[0].pose"), f"{p}.{prim}[0].pose")
                break
        if pose is None:
            continue
        pos = field(pose[0], "position", f"{pose[1]}.position")
        kind = "unknown"
        try:
            for kv in sequence(e, "metadata", f"{p}.metadata"):
                key = str(field(kv, "key", f"{p}.metadata.key")).lower()
                if key in ("agent_type", "class", "type", "category"):
                    kind = normalise_agent_type(field(kv, "value", f"{p}.metadata.value"))
                    break
        except FieldMissing:
            pass
        out.add(
            i,
            stamp,
            eid,
            number(pos, "x", f"{pose[1]}.position.x"),
            number(pos, "y", f"{pose[1]}.position.y"),
            NAN,
            NAN,
            kind,
            None,
            frame,
        )


@dataclass(frozen=True)
class Adapter:
    """A named adapter for a set of type names."""

    name: str
    types: tuple[str, ...]
    fn: Callable[[Any, Observations, int], None]


ADAPTERS: tuple[Adapter, ...] = (
    Adapter(
        "tracked_agent_array",
        ("stylepredict_msgs/msg/TrackedAgentArray",),
        adapt_tracked_agent_array,
    ),
    Adapter("object_array", ("derived_object_msgs/msg/ObjectArray",), adapt_object_array),
    Adapter("detection3d_array", ("vision_msgs/msg/Detection3DArray",), adapt_detection3d_array),
    Adapter(
        "autoware_tracked_objects",
        (
            "autoware_perception_msgs/msg/TrackedObjects",
            "autoware_auto_perception_msgs/msg/TrackedObjects",
        ),
        adapt_autoware_tracked_objects,
    ),
    Adapter("marker_array", ("visualization_msgs/msg/MarkerArray",), adapt_marker_array),
    Adapter(
        "scene_update",
        ("foxglove.SceneUpdate", "foxglove_msgs/msg/SceneUpdate"),
        adapt_scene_update,
    ),
)
ODOMETRY_TYPES = ("nav_msgs/msg/Odometry",)
TF_TYPES = ("tf2_msgs/msg/TFMessage",)


def find_adapter(type_name: str) -> Adapter | None:
    """The adapter for an object-array type (ROS names normalised to ``pkg/msg/Type``)."""
    from stylepredict.ingest.cdr import normalise_type_name

    name = normalise_type_name(type_name)
    for a in ADAPTERS:
        if name in a.types or type_name in a.types:
            return a
    return None
