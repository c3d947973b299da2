"""The Zenoh input's decoder on another ROS type, with the definition from a file and the type
read from an rmw_zenoh key; bad input is named."""

from __future__ import annotations

from pathlib import Path

import pytest
from ingest import msgdefs as md
from ingest.ingest_helpers import stamp
from mcap_ros2._dynamic import serialize_dynamic

from stylepredict.live import LiveError
from stylepredict.live.zenoh_io import MessageDecoder, read_msgdef

OBJECT_ARRAY = "derived_object_msgs/msg/ObjectArray"
KEY = "0/objects/derived_object_msgs::msg::dds_::ObjectArray_/RIHS01_00"
T_NS = 1_700_000_000_500_000_000


def object_array(n: int) -> bytes:
    enc = serialize_dynamic(OBJECT_ARRAY, md.OBJECT_ARRAY)[OBJECT_ARRAY]
    objs = [
        {"header": {"stamp": stamp(0), "frame_id": ""}, "id": 40 + k, "detection_level": 1,
         "object_classified": True, "pose": md.pose(10.0 * k, 3.5), "twist":
         {"linear": md.vec(20.0 + k), "angular": md.vec()}, "classification": 6,
         "classification_certainty": 200, "classification_age": 3}
        for k in range(n)
    ]  # fmt: skip
    return enc({"header": {"stamp": stamp(T_NS), "frame_id": "map"}, "objects": objs})


def test_object_array_from_a_definition_file_and_the_key(tmp_path: Path) -> None:
    path = tmp_path / "ObjectArray.msg"
    path.write_text(md.OBJECT_ARRAY)
    decoder = MessageDecoder(None, read_msgdef(path), rate=10.0)  # type from the key
    frame = decoder.decode(KEY, "/objects", object_array(3), 0)
    assert decoder.type_name == OBJECT_ARRAY
    assert frame.agent_id == ["40", "41", "42"]
    assert frame.x.tolist() == [0.0, 10.0, 20.0] and frame.y.tolist() == [3.5] * 3
    assert frame.vx.tolist() == [20.0, 21.0, 22.0]
    assert frame.t == T_NS / 1e9 and frame.frame == round(T_NS / 1e8)


def test_wrong_payload_and_missing_definition_are_named() -> None:
    decoder = MessageDecoder(OBJECT_ARRAY, md.OBJECT_ARRAY, rate=10.0)
    with pytest.raises(LiveError, match=r"zenoh .*ObjectArray_.*: message 7: CDR does not fit"):
        decoder.decode(KEY, "/objects", object_array(2)[:-9], 7)
    with pytest.raises(LiveError, match="--msgdef"):
        MessageDecoder(OBJECT_ARRAY, None, rate=10.0)
    with pytest.raises(LiveError, match="no adapter"):
        MessageDecoder("std_msgs/msg/String", "string data", rate=10.0)
