"""Decoding ROS 2 CDR messages: a fixed-layout fast path for ``TrackedAgentArray`` and the
generic path through rosbags' type system for every other type the log defines.

The generic path registers the types from the schema text the file itself carries (rosbags'
``get_types_from_msg``; sections separated by a line of ``=``, which rosbags accepts only with
exactly 80 of them, so separator lines are normalised first), so nothing has to be
pre-registered. The fast path reads ``stylepredict_msgs/msg/TrackedAgentArray`` field by field
with precompiled ``struct`` formats, following the CDR rules (XCDR1 plain CDR: every primitive
aligned to its size relative to the end of the 4-byte encapsulation header; strings are a
uint32 length including the terminating NUL, then the bytes).
"""

from __future__ import annotations

import re
import struct
from typing import Any

from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore

from stylepredict.ingest.observations import Observations

_SEPARATOR_LINE = re.compile(r"^={3,}\s*$", re.MULTILINE)
CDR_LITTLE = (b"\x00\x01", b"\x00\x03")  # CDR_LE, PL_CDR_LE
CDR_BIG = (b"\x00\x00", b"\x00\x02")


def normalise_msgdef(text: str) -> str:
    """Rewrite every ``=``-separator line of a ROS message definition to exactly 80 ``=``."""
    return _SEPARATOR_LINE.sub("=" * 80, text)


def normalise_type_name(name: str) -> str:
    """``pkg/Type`` → ``pkg/msg/Type`` (ROS 1 and old ROS 2 spellings); others unchanged."""
    parts = name.strip().split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name.strip()


class RosTypes:
    """A rosbags typestore built from one schema's embedded definition text.

    Args:
        name: the top-level type (``pkg/msg/Type`` or ``pkg/Type``).
        text: the definition, with dependencies in ``MSG:`` sections.

    Raises:
        ValueError: the text does not parse (the caller wraps it into UnknownSchemaError).
    """

    def __init__(self, name: str, text: str) -> None:
        self.name = normalise_type_name(name)
        self.store = get_typestore(Stores.EMPTY)
        try:
            types = get_types_from_msg(normalise_msgdef(text), self.name)
            self.store.register(types)
            self.store.get_msgdef(self.name)
        except (TypesysError, KeyError, IndexError, AttributeError) as exc:
            raise ValueError(f"cannot parse the message definition of {name}: {exc}") from exc

    def decode_cdr(self, data: bytes | memoryview) -> Any:
        """Deserialise one CDR message.

        Raises:
            ValueError: the bytes do not fit the type.
        """
        try:
            return self.store.deserialize_cdr(data, self.name)
        except (SerdeError, struct.error, IndexError, UnicodeDecodeError, ValueError) as exc:
            raise ValueError(f"CDR does not fit {self.name}: {type(exc).__name__}: {exc}") from exc
        except AssertionError as exc:  # rosbags asserts the consumed length in some paths
            raise ValueError(f"CDR does not fit {self.name}: {exc}") from exc

    def decode_ros1(self, data: bytes | memoryview) -> Any:
        """Deserialise one ROS 1 message.

        Raises:
            ValueError: the bytes do not fit the type.
        """
        try:
            return self.store.deserialize_ros1(data, self.name)
        except (SerdeError, struct.error, IndexError, UnicodeDecodeError, ValueError) as exc:
            raise ValueError(f"ROS 1 bytes do not fit {self.name}: {exc}") from exc
        except AssertionError as exc:
            raise ValueError(f"ROS 1 bytes do not fit {self.name}: {exc}") from exc


class FastTrackedAgentArray:
    """Fixed-layout decoder for ``stylepredict_msgs/msg/TrackedAgentArray`` (either endianness).

    Only valid for the exact definition in ``schemas/msg``; ``matches`` checks a schema text.
    """

    FIELDS_AGENT = (
        "string id",
        "float64 x",
        "float64 y",
        "float64 vx",
        "float64 vy",
        "float64 heading",
        "int16 lane",
        "string agent_type",
        "string label",
    )

    @classmethod
    def matches(cls, text: str) -> bool:
        """True when the schema text defines exactly the layout this decoder reads."""
        sections = _SEPARATOR_LINE.split(text)
        top = [ln.split("#")[0].strip() for ln in sections[0].splitlines()]
        top = [" ".join(ln.split()) for ln in top if ln]
        if top != ["std_msgs/Header header", "string episode_id", "TrackedAgent[] agents"]:
            return False
        for sec in sections[1:]:
            lines = [" ".join(ln.split("#")[0].split()) for ln in sec.strip().splitlines()]
            lines = [ln for ln in lines if ln]
            if not lines:
                continue
            name = lines[0].removeprefix("MSG: ").strip()
            body = lines[1:]
            if name.endswith("TrackedAgent") and tuple(body) != cls.FIELDS_AGENT:
                return False
            if name.endswith("Header") and body != [
                "builtin_interfaces/Time stamp",
                "string frame_id",
            ]:
                return False
            if name.endswith("Time") and body != ["int32 sec", "uint32 nanosec"]:
                return False
        return True

    @staticmethod
    def decode_into(data: bytes, out: Observations, msg_index: int) -> tuple[int, str, str]:
        """Append one message's agents to ``out``.

        Returns:
            (header stamp [ns], header.frame_id, episode_id).

        Raises:
            ValueError: the bytes do not fit the layout (field named in the message).
        """
        enc = data[:2]
        if enc in CDR_LITTLE:
            e = "<"
        elif enc in CDR_BIG:
            e = ">"
        else:
            raise ValueError(f"unknown CDR encapsulation {enc.hex()}")
        u32 = struct.Struct(e + "I")
        head = struct.Struct(e + "iI")
        five = struct.Struct(e + "5d")
        i16 = struct.Struct(e + "h")
        n_data = len(data)
        fld = "header.stamp"
        try:
            sec, nsec = head.unpack_from(data, 4)
            pos = 12
            fld = "header.frame_id"
            (n,) = u32.unpack_from(data, pos)
            if pos + 4 + n > n_data:
                raise ValueError("string runs past the end")
            frame_id = data[pos + 4 : pos + 3 + n].decode()
            pos += 4 + n
            pos += -(pos - 4) % 4
            fld = "episode_id"
            (n,) = u32.unpack_from(data, pos)
            if pos + 4 + n > n_data:
                raise ValueError("string runs past the end")
            episode_id = data[pos + 4 : pos + 3 + n].decode()
            pos += 4 + n
            pos += -(pos - 4) % 4
            fld = "agents"
            (count,) = u32.unpack_from(data, pos)
            pos += 4
            if count * 60 > n_data - pos:  # an agent takes at least 60 bytes
                raise ValueError(f"sequence length {count} does not fit the message")
            stamp = sec * 1_000_000_000 + nsec
            ids, xs, ys, vxs, vys = out.agent_id, out.x, out.y, out.vx, out.vy
            lanes, types = out.lane, out.agent_type
            for k in range(count):
                fld = f"agents[{k}].id"
                (n,) = u32.unpack_from(data, pos)
                if pos + 4 + n > n_data:
                    raise ValueError("bad string length")
                ids.append(data[pos + 4 : pos + 3 + n].decode())
                pos += 4 + n
                pos += -(pos - 4) % 8
                fld = f"agents[{k}].x"
                x, y, vx, vy, _h = five.unpack_from(data, pos)
                xs.append(x)
                ys.append(y)
                vxs.append(vx)
                vys.append(vy)
                pos += 40
                fld = f"agents[{k}].lane"
                (lane,) = i16.unpack_from(data, pos)
                lanes.append(lane)
                pos += 2
                pos += -(pos - 4) % 4
                fld = f"agents[{k}].agent_type"
                (n,) = u32.unpack_from(data, pos)
                if pos + 4 + n > n_data:
                    raise ValueError("bad string length")
                types.append(data[pos + 4 : pos + 3 + n].decode())
                pos += 4 + n
                pos += -(pos - 4) % 4
                fld = f"agents[{k}].label"
                (n,) = u32.unpack_from(data, pos)
                if pos + 4 + n > n_data:
                    raise ValueError("bad string length")
                pos += 4 + n
                pos += -(pos - 4) % 4
        except (struct.error, UnicodeDecodeError, ValueError) as exc:
            # keep the columns aligned: drop what this message appended
            _truncate(out, len(out.msg_index))
            raise ValueError(f"field {fld}: {type(exc).__name__}: {exc}") from exc
        added = len(ids) - len(out.msg_index)
        out.stamp_ns.extend([stamp] * added)
        out.msg_index.extend([msg_index] * added)
        out.frame_id.extend([None] * added)
        return stamp, frame_id, episode_id


def _truncate(out: Observations, n: int) -> None:
    for name in ("agent_id", "x", "y", "vx", "vy", "lane", "agent_type"):
        del getattr(out, name)[n:]
