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
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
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


class BatchDecodeError(ValueError):
    """A payload of a batch does not fit the ``TrackedAgentArray`` layout.

    Attributes:
        position: the payload's index within the batch.
    """

    def __init__(self, position: int, text: str) -> None:
        super().__init__(text)
        self.position = position


@dataclass
class AgentColumns:
    """The agents of a batch of ``TrackedAgentArray`` payloads, as columns.

    Attributes:
        n_agents: per message, how many agents it holds (int64).
        stamp_ns: per message, the header stamp [ns] (int64; 0 when unset).
        frame_id, episode_id: per message, the header frame and the episode field.
        agent_id, agent_type: per agent, Arrow large-string arrays (UTF-8 checked).
        x, y, vx, vy: per agent (float64; NaN velocity means unknown).
        lane: per agent (int16; -1 means unknown).
    """

    n_agents: np.ndarray
    stamp_ns: np.ndarray
    frame_id: list[str]
    episode_id: list[str]
    agent_id: pa.Array
    agent_type: pa.Array
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    lane: np.ndarray


def _aligned_buffer(payloads: Sequence[bytes]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The payloads end to end, each starting at an offset ≡ 4 (mod 8) of an 8-aligned buffer."""
    lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=len(payloads))
    padded = lengths + (-lengths % 8)
    starts = np.empty(len(payloads), dtype=np.int64)
    if len(payloads):
        starts[0] = 4
        np.cumsum(padded[:-1], out=starts[1:])
        starts[1:] += 4
    total = int(4 + padded.sum())
    buf = np.zeros(total + (-total % 8), dtype=np.uint8)  # numpy data is 16-byte aligned
    view = memoryview(buf)  # type: ignore[arg-type]
    for s, p in zip(starts.tolist(), payloads, strict=True):
        view[s : s + len(p)] = p
    return buf, starts, lengths


def _strings(buf: np.ndarray, spans: np.ndarray, n: int, empty: bytes = b"") -> pa.Array:
    """The ``n`` strings at ``spans`` of ``buf`` as an Arrow array; ``empty`` stands in for an
    empty string."""
    from stylepredict.ingest._cdr_kernels import gather_strings

    lengths = spans[:n, 1]
    size = int(lengths.sum()) + len(empty) * int(np.count_nonzero(lengths == 0))
    data = np.empty(size, dtype=np.uint8)
    offsets = np.empty(n + 1, dtype=np.int64)
    gather_strings(buf, spans, n, data, offsets, np.frombuffer(empty, dtype=np.uint8))
    arr = pa.LargeStringArray.from_buffers(n, pa.py_buffer(offsets), pa.py_buffer(data))
    arr.validate(full=True)  # UTF-8
    return arr


def decode_tracked_agent_batch(payloads: Sequence[bytes], empty_type: str = "") -> AgentColumns:
    """Decode many ``TrackedAgentArray`` CDR payloads at once into columns (numba kernel).

    Same layout and checks as ``FastTrackedAgentArray.decode_into``, which stays the
    per-message reference; big-endian payloads and payloads that fail a check are decoded
    with it, so the error text is the same on either path.

    Args:
        payloads: CDR payloads (encapsulation header included).
        empty_type: what an empty ``agent_type`` becomes.

    Returns:
        The agents as columns.

    Raises:
        BatchDecodeError: a payload does not fit (``position`` says which; the text names the
            field, e.g. ``field agents[2].x: ...``).
    """
    if not all(p[:2] in CDR_LITTLE for p in payloads):
        return _decode_batch_reference(payloads, empty_type)
    from stylepredict.ingest._cdr_kernels import AGENT_MIN_BYTES, decode_tracked_agent_arrays

    buf, starts, lengths = _aligned_buffer(payloads)
    n_msgs = len(payloads)
    cap = int(lengths.sum()) // AGENT_MIN_BYTES + 1
    n_agents = np.zeros(n_msgs, dtype=np.int64)
    stamps = np.zeros(n_msgs, dtype=np.int64)
    meta = np.zeros((n_msgs, 4), dtype=np.int64)
    x, y, vx, vy = (np.empty(cap, dtype=np.float64) for _ in range(4))
    lane = np.empty(cap, dtype=np.int16)
    id_spans = np.empty((cap, 2), dtype=np.int64)
    type_spans = np.empty((cap, 2), dtype=np.int64)
    status = np.zeros(3, dtype=np.int64)
    k = decode_tracked_agent_arrays(
        buf,
        buf.view(np.float64),
        starts,
        lengths,
        n_agents,
        stamps,
        meta,
        x,
        y,
        vx,
        vy,
        lane,
        id_spans,
        type_spans,
        status,
    )
    if status[1] != 0:
        _raise_reference(payloads, int(status[0]))
    view = memoryview(buf)  # type: ignore[arg-type]
    spans = meta.tolist()
    try:
        frame_id = [str(view[s : s + n], "utf-8") for s, n, _s2, _n2 in spans]
        episode_id = [str(view[s : s + n], "utf-8") for _s1, _n1, s, n in spans]
        ids = _strings(buf, id_spans, k)
        types = _strings(buf, type_spans, k, empty_type.encode())
    except (UnicodeDecodeError, pa.ArrowInvalid):
        for m in range(n_msgs):  # find the message, for the reference's error text
            _raise_reference(payloads, m)
        raise
    return AgentColumns(
        n_agents, stamps, frame_id, episode_id, ids, types, x[:k], y[:k], vx[:k], vy[:k], lane[:k]
    )


def _raise_reference(payloads: Sequence[bytes], m: int) -> None:
    """Decode payload ``m`` with the reference decoder; raise its error as a BatchDecodeError."""
    try:
        FastTrackedAgentArray.decode_into(bytes(payloads[m]), Observations(), m)
    except ValueError as exc:
        raise BatchDecodeError(m, str(exc)) from exc


def _decode_batch_reference(payloads: Sequence[bytes], empty_type: str = "") -> AgentColumns:
    """The per-message reference decoder, gathered into columns (big-endian payloads)."""
    out = Observations()
    n_agents = np.zeros(len(payloads), dtype=np.int64)
    stamps = np.zeros(len(payloads), dtype=np.int64)
    frames: list[str] = []
    episodes: list[str] = []
    for m, p in enumerate(payloads):
        before = len(out)
        try:
            stamp, frame, ep = FastTrackedAgentArray.decode_into(bytes(p), out, m)
        except ValueError as exc:
            raise BatchDecodeError(m, str(exc)) from exc
        n_agents[m] = len(out) - before
        stamps[m] = stamp
        frames.append(frame)
        episodes.append(ep)
    return AgentColumns(
        n_agents,
        stamps,
        frames,
        episodes,
        pa.array(out.agent_id, type=pa.large_string()),
        pa.array([t or empty_type for t in out.agent_type], type=pa.large_string()),
        np.asarray(out.x, dtype=np.float64),
        np.asarray(out.y, dtype=np.float64),
        np.asarray(out.vx, dtype=np.float64),
        np.asarray(out.vy, dtype=np.float64),
        np.asarray(out.lane, dtype=np.int16),
    )
