"""Message encodings of the live outputs.

- ``/stylepredict/behavior``: ``stylepredict_msgs/msg/BehaviorArray`` (ROS 2 CDR, the definition
  in ``schemas/msg``, the same type ``stylepredict annotate`` writes), one per frame with every
  agent of the frame.
- ``/stylepredict/agents``: the input's tracked objects as ``stylepredict_msgs/msg/
  TrackedAgentArray`` (ROS 2 CDR), the type ``ingest`` reads back.
- ``/stylepredict/events``: the detectors' events of the frame (JSON).
- ``/stylepredict/scene``: a ``foxglove.SceneUpdate`` (built in ``live.outputs``).
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Sequence

from stylepredict.live.behavior import AgentBehavior, Event
from stylepredict.live.frames import Frame

BEHAVIOR_ARRAY = "stylepredict_msgs/msg/BehaviorArray"
TRACKED_AGENT_ARRAY = "stylepredict_msgs/msg/TrackedAgentArray"
BEHAVIOR_TOPIC = "/stylepredict/behavior"
AGENTS_TOPIC = "/stylepredict/agents"
EVENTS_TOPIC = "/stylepredict/events"
SCENE_TOPIC = "/stylepredict/scene"
PREDICTOR = "rule:live-running-sle-v1"
EVENT_NUMBERS = ("t", "t_fired", "score", "t_start", "t_end")  # the events' numeric fields
# one JSON type per field: Foxglove's JSON-schema reader takes `type` as one string (a list
# such as ["number", "null"] fails the whole channel there); an event's NaN or None field
# (an event without a span) is left out of its object instead
EVENTS_SCHEMA = {
    "type": "object",
    "properties": {
        "t": {"type": "number"},
        "events": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    k: {"type": "number" if k in EVENT_NUMBERS else "string"}
                    for k in ("agent_id", "style", "t", "t_fired", "score", "direction",
                              "detector", "t_start", "t_end", "other_agent_id", "episode_id")
                },
            },
        },
    },
}  # fmt: skip


def behavior_array_schema() -> str:
    """The ROS 2 schema text of ``BehaviorArray`` (``ingest.writer.behavior_array_schema``)."""
    from stylepredict.ingest.writer import behavior_array_schema as schema

    return schema()


def tracked_agent_array_schema() -> str:
    """The ROS 2 schema text of ``TrackedAgentArray`` (as ``ingest`` writes it)."""
    from stylepredict.ingest.writer import tracked_agent_array_schema as schema

    return schema()


class _Cdr:
    """A little-endian plain CDR writer (XCDR1): every primitive aligned to its size relative
    to the end of the 4-byte encapsulation header; a string is a uint32 length counting the
    terminating NUL, then the bytes."""

    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")

    def align(self, size: int) -> None:
        pad = -(len(self.buf) - 4) % size
        if pad:
            self.buf += bytes(pad)

    def u32(self, value: int) -> None:
        self.align(4)
        self.buf += _U32.pack(value)

    def string(self, text: str) -> None:
        self.align(4)
        self.buf += _encoded(text)

    def doubles(self, fmt: struct.Struct, *values: float) -> None:
        self.align(8)
        self.buf += fmt.pack(*values)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        self.align(4)
        self.buf += _TIME.pack(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        self.string(frame_id)


_U32 = struct.Struct("<I")
_STRINGS: dict[str, bytes] = {}  # length-prefixed encodings of recent strings (agent ids)
MAX_CACHED_STRINGS = 10_000  # the cache is emptied past this many


def _encoded(text: str) -> bytes:
    out = _STRINGS.get(text)
    if out is None:
        raw = text.encode()
        out = _U32.pack(len(raw) + 1) + raw + b"\x00"
        if len(_STRINGS) >= MAX_CACHED_STRINGS:
            _STRINGS.clear()
        _STRINGS[text] = out
    return out


_I16 = struct.Struct("<h")
_TIME = struct.Struct("<iI")
_BEHAVIOR_NUMBERS = struct.Struct("<14d")  # x … sie_weaving, in AgentBehavior.msg order
_TWO = struct.Struct("<2d")
_ZEROS = [bytes(k) for k in range(8)]
_FIVE = struct.Struct("<5d")


class Encoders:
    """CDR encoders of the output messages, written field by field for the exact definitions
    in ``schemas/msg`` (tests/live/test_messages.py checks them against rosbags' decoder and
    mcap_ros2's encoder).

    Args:
        frame_id: the fixed frame the positions are in.
    """

    def __init__(self, frame_id: str = "map") -> None:
        self.frame_id = frame_id

    def behavior(self, behaviors: Sequence[AgentBehavior], episode_id: str, stamp_ns: int) -> bytes:
        """One ``BehaviorArray``."""
        w = _Cdr()
        w.header(stamp_ns, self.frame_id)
        w.string(episode_id)
        w.string(PREDICTOR)
        w.u32(len(behaviors))
        buf = w.buf
        zeros = _ZEROS
        pack14, pack2 = _BEHAVIOR_NUMBERS.pack, _TWO.pack
        for b in behaviors:
            # the alignment rules of _Cdr, inlined (this loop runs for every agent and frame)
            pad = -len(buf) % 4  # the header is 4 bytes: offsets mod 4 and mod 8 shift by it
            if pad:
                buf += zeros[pad]
            buf += _encoded(b.agent_id)
            pad = (4 - len(buf)) % 8
            if pad:
                buf += zeros[pad]
            sle, sie = b.sle, b.sie
            buf += pack14(
                b.x, b.y, b.closeness, b.degree, b.closeness_fit, b.degree_fit,
                sle["overspeeding"], sie["overspeeding"], sle["overtaking"], sie["overtaking"],
                sle["sudden_lane_change"], sie["sudden_lane_change"], sle["weaving"],
                sie["weaving"],
            )  # fmt: skip
            p = b.p_aggressive
            kind = ("aggressive" if p >= 0.5 else "conservative") if math.isfinite(p) else ""
            buf += _encoded(kind)  # 4-aligned after the doubles
            pad = (4 - len(buf)) % 8
            if pad:
                buf += zeros[pad]
            p = p if math.isfinite(p) else 0.0
            buf += pack2(p, 1.0 - p)
            buf += _encoded(b.dominant_style)
        return bytes(w.buf)

    def agents(self, frame: Frame, stamp_ns: int) -> bytes:
        """The frame's tracked objects as one ``TrackedAgentArray``."""
        w = _Cdr()
        w.header(stamp_ns, self.frame_id)
        w.string(frame.episode_id)
        w.u32(len(frame.agent_id))
        x, y, vx, vy = (a.tolist() for a in (frame.x, frame.y, frame.vx, frame.vy))
        buf = w.buf
        zeros = _ZEROS
        pack5, lane = _FIVE.pack, _I16.pack(-1)
        tail = _encoded("unknown") + _encoded("")  # agent_type (2-aligned lane → pad 2), label
        for k, a in enumerate(frame.agent_id):
            pad = -len(buf) % 4
            if pad:
                buf += zeros[pad]
            buf += _encoded(a)
            pad = (4 - len(buf)) % 8
            if pad:
                buf += zeros[pad]
            buf += pack5(x[k], y[k], vx[k], vy[k], math.nan)
            buf += lane  # lane unknown; the next string's length is 4-aligned after 2 bytes
            buf += zeros[2]
            buf += tail
        return bytes(w.buf)


def events_json(events: Sequence[Event], t: float) -> bytes:
    """The events of one frame as JSON."""
    rows = [
        {
            k: v
            for k, v in vars(e).items()
            if v is not None and not (isinstance(v, float) and not math.isfinite(v))
        }
        for e in events
    ]  # JSON has no NaN: an unknown span is left out (see EVENTS_SCHEMA)
    return json.dumps({"t": t, "events": rows}).encode()
