"""ROS 2 message definitions of third-party types, as a log's schema would embed them.

Trimmed to the fields the adapters read plus a few others (so decoding must skip fields);
written by mcap_ros2's own writer in the tests, which is an independent CDR encoder.
"""

from __future__ import annotations

SEP = "=" * 80

_COMMON = {
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w",
    "geometry_msgs/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/PoseWithCovariance": "geometry_msgs/Pose pose\nfloat64[36] covariance",
    "geometry_msgs/TwistWithCovariance": "geometry_msgs/Twist twist\nfloat64[36] covariance",
}


def _defn(top: str, extra: dict[str, str], deps: list[str]) -> str:
    parts = [top]
    for name in deps:
        body = extra.get(name) or _COMMON[name]
        parts.append(f"{SEP}\nMSG: {name}\n{body}")
    return "\n".join(parts) + "\n"


OBJECT_ARRAY = _defn(
    "std_msgs/Header header\nderived_object_msgs/Object[] objects",
    {
        "derived_object_msgs/Object": "std_msgs/Header header\nuint32 id\nuint8 detection_level\n"
        "bool object_classified\ngeometry_msgs/Pose pose\ngeometry_msgs/Twist twist\n"
        "uint8 classification\nuint8 classification_certainty\nuint32 classification_age"
    },
    [
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "derived_object_msgs/Object",
        "geometry_msgs/Pose",
        "geometry_msgs/Point",
        "geometry_msgs/Quaternion",
        "geometry_msgs/Twist",
        "geometry_msgs/Vector3",
    ],
)

DETECTION3D_ARRAY = _defn(
    "std_msgs/Header header\nvision_msgs/Detection3D[] detections",
    {
        "vision_msgs/Detection3D": "std_msgs/Header header\n"
        "vision_msgs/ObjectHypothesisWithPose[] results\nvision_msgs/BoundingBox3D bbox\nstring id",
        "vision_msgs/ObjectHypothesisWithPose": "vision_msgs/ObjectHypothesis hypothesis\n"
        "geometry_msgs/PoseWithCovariance pose",
        "vision_msgs/ObjectHypothesis": "string class_id\nfloat64 score",
        "vision_msgs/BoundingBox3D": "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size",
    },
    [
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "vision_msgs/Detection3D",
        "vision_msgs/ObjectHypothesisWithPose",
        "vision_msgs/ObjectHypothesis",
        "vision_msgs/BoundingBox3D",
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/Pose",
        "geometry_msgs/Point",
        "geometry_msgs/Quaternion",
        "geometry_msgs/Vector3",
    ],
)

TRACKED_OBJECTS = _defn(
    "std_msgs/Header header\nautoware_perception_msgs/TrackedObject[] objects",
    {
        "autoware_perception_msgs/TrackedObject": "unique_identifier_msgs/UUID object_id\n"
        "float32 existence_probability\n"
        "autoware_perception_msgs/ObjectClassification[] classification\n"
        "autoware_perception_msgs/TrackedObjectKinematics kinematics",
        "unique_identifier_msgs/UUID": "uint8[16] uuid",
        "autoware_perception_msgs/ObjectClassification": "uint8 label\nfloat32 probability",
        "autoware_perception_msgs/TrackedObjectKinematics": "geometry_msgs/PoseWithCovariance "
        "pose_with_covariance\nuint8 orientation_availability\n"
        "geometry_msgs/TwistWithCovariance twist_with_covariance\nbool is_stationary",
    },
    [
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "autoware_perception_msgs/TrackedObject",
        "unique_identifier_msgs/UUID",
        "autoware_perception_msgs/ObjectClassification",
        "autoware_perception_msgs/TrackedObjectKinematics",
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/TwistWithCovariance",
        "geometry_msgs/Pose",
        "geometry_msgs/Point",
        "geometry_msgs/Quaternion",
        "geometry_msgs/Twist",
        "geometry_msgs/Vector3",
    ],
)

MARKER_ARRAY = _defn(
    "visualization_msgs/Marker[] markers",
    {
        "visualization_msgs/Marker": "std_msgs/Header header\nstring ns\nint32 id\nint32 type\n"
        "int32 action\ngeometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstring text"
    },
    [
        "visualization_msgs/Marker",
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "geometry_msgs/Pose",
        "geometry_msgs/Point",
        "geometry_msgs/Quaternion",
        "geometry_msgs/Vector3",
    ],
)

ODOMETRY = _defn(
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n"
    "geometry_msgs/TwistWithCovariance twist",
    {},
    [
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/TwistWithCovariance",
        "geometry_msgs/Pose",
        "geometry_msgs/Point",
        "geometry_msgs/Quaternion",
        "geometry_msgs/Twist",
        "geometry_msgs/Vector3",
    ],
)

TF_MESSAGE = _defn(
    "geometry_msgs/TransformStamped[] transforms",
    {
        "geometry_msgs/TransformStamped": "std_msgs/Header header\nstring child_frame_id\n"
        "geometry_msgs/Transform transform",
        "geometry_msgs/Transform": "geometry_msgs/Vector3 translation\n"
        "geometry_msgs/Quaternion rotation",
    },
    [
        "geometry_msgs/TransformStamped",
        "std_msgs/Header",
        "builtin_interfaces/Time",
        "geometry_msgs/Transform",
        "geometry_msgs/Vector3",
        "geometry_msgs/Quaternion",
    ],
)

CUSTOM_THINGS = _defn(
    "std_msgs/Header header\nacme_msgs/Thing[] things",
    {"acme_msgs/Thing": "int64 track\nfloat64 px\nfloat64 py\nstring kind"},
    ["std_msgs/Header", "builtin_interfaces/Time", "acme_msgs/Thing"],
)


def quat(yaw: float) -> dict[str, float]:
    import math

    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def pose(x: float, y: float, yaw: float = 0.0) -> dict:
    return {"position": {"x": x, "y": y, "z": 0.0}, "orientation": quat(yaw)}


def vec(x: float = 0.0, y: float = 0.0) -> dict[str, float]:
    return {"x": x, "y": y, "z": 0.0}
