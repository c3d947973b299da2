"""Log readers behind one small interface: MCAP files (our own container reader) and ROS 1 /
ROS 2 bags (rosbags' readers, through ``stylepredict.ingest.bags``). Each lists its topics and
yields raw payloads of the selected topics with a decoder per topic, so the ingest loop is the
same for every container.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stylepredict.ingest.cdr import FastTrackedAgentArray, RosTypes, normalise_type_name
from stylepredict.ingest.errors import (
    CorruptLogError,
    IngestError,
    UnknownFormatError,
    UnknownSchemaError,
)
from stylepredict.ingest.mcap_container import McapFile
from stylepredict.ingest.mcap_records import ChannelRecord

TRACKED_AGENT_ARRAY = "stylepredict_msgs/msg/TrackedAgentArray"


@dataclass
class TopicInfo:
    """One topic of a log, as ``inspect_log`` reports it.

    Attributes:
        topic: the topic name.
        type: the message type (schema name), "" when the channel has no schema.
        encoding: ``<schema encoding>/<message encoding>``, e.g. ``ros2msg/cdr``.
        message_count: messages on the topic.
        adapter: the name of the adapter that reads it, or None.
        problem: why the topic cannot be read (a bag connection whose definition disagrees
            with its type hash, a metadata.yaml that disagrees with the storage, an MCAP
            topic whose channels carry different message types), or None.
    """

    topic: str
    type: str
    encoding: str
    message_count: int
    adapter: str | None
    problem: str | None = None


@dataclass
class LogInspection:
    """What ``inspect_report`` finds in a log.

    Attributes:
        topics: one ``TopicInfo`` per topic.
        truncated_at: the byte offset of the incomplete record of a truncated MCAP (the
            counts are of the complete records before it), or None.
        warnings: the reader's warnings (the truncation among them).
    """

    topics: list[TopicInfo]
    truncated_at: int | None = None
    warnings: list[str] = field(default_factory=list)


class ChannelRefused(Exception):
    """A message on a channel its topic cannot read (an MCAP topic whose channels carry
    different message types, or a channel whose schema gives no decoder): the ingest loop
    raises it as ``UnknownSchemaError`` naming the message."""


@dataclass
class Decoder:
    """How to turn one payload of a topic into a message object.

    ``fast`` is True when the payload is a ``TrackedAgentArray`` in the exact layout the
    fixed-layout CDR decoder reads (then ``decode`` is not used by the ingest loop).

    ``channels`` is None where one decoder reads every channel of the topic. An MCAP topic
    whose channels (publishers) carry different schemas has one decoder per channel id
    there (``for_channel``), or, for a channel the topic cannot read (another message type,
    a schema that gives no decoder) that holds no message as far as the file tells, why not:
    its first message is refused. ``fast`` is then True only where every channel the topic
    reads has the batch decoder's layout.
    """

    decode: Callable[[bytes], Any]
    fast: bool = False
    channels: dict[int, Callable[[bytes], Any] | str] | None = None

    def for_channel(self, channel: int) -> Callable[[bytes], Any]:
        """The decoder of one channel's payloads.

        Raises:
            ChannelRefused: the topic cannot read the channel (its reason).
            ValueError: a channel not declared when the decoders were built.
        """
        if self.channels is None:
            return self.decode
        dec = self.channels.get(channel)
        if isinstance(dec, str):
            raise ChannelRefused(dec)
        if dec is None:
            raise ValueError(
                f"message on channel {channel}, which the topic's decoders do not know"
            )
        return dec


class LogReader:
    """Interface of a log container (see ``McapLog`` and ``BagLog``)."""

    path: Path
    warnings: list[str]
    metadata: dict[str, dict[str, str]]
    truncated_at: int | None = None

    def topic_types(self) -> dict[str, tuple[str, str]]:
        """topic → (type name, encoding), without reading messages."""
        raise NotImplementedError

    def message_counts(self) -> dict[str, int]:
        """topic → message count (may scan the log)."""
        raise NotImplementedError

    def topic_problems(self) -> dict[str, str]:
        """topic → why it cannot be read (a bad connection of a bag, an MCAP topic whose
        channels carry different message types); {} when none. Each is in a warning too."""
        return {}

    def decoder(self, topic: str) -> Decoder:
        """The decoder for a topic's payloads."""
        raise NotImplementedError

    def iter(self, topics: set[str]) -> Iterator[tuple[str, int, bytes, int]]:
        """Yield (topic, log_time_ns, payload, channel) of the selected topics in file order
        (``channel``: the MCAP channel or bag connection id, for ``Decoder.for_channel``)."""
        raise NotImplementedError

    def fingerprint(self) -> str | None:
        """A content hash cheaper than hashing every byte, or None (then hash the file)."""
        return None

    def read_stats(self) -> dict[str, int]:
        """What the reader did (chunks read whole or in part, bytes read); {} if not known."""
        return {}

    def close(self) -> None:
        """Release the file(s)."""


def _protobuf_decoder(name: str, data: bytes) -> Callable[[bytes], Any]:
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from google.protobuf.message import DecodeError

    fds = descriptor_pb2.FileDescriptorSet.FromString(data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(name))

    def decode(payload: bytes) -> Any:
        try:
            return cls.FromString(payload)
        except (DecodeError, RuntimeWarning, ValueError) as exc:
            raise ValueError(f"protobuf {name} does not parse: {exc}") from exc

    return decode


def _lazy_cdr_decoder(name: str, text: str) -> Callable[[bytes], Any]:
    """``RosTypes(name, text).decode_cdr``, with the typestore built at the first call."""
    built: list[RosTypes] = []

    def decode(payload: bytes) -> Any:
        if not built:
            built.append(RosTypes(name, text))
        return built[0].decode_cdr(payload)

    return decode


def _json_decode(payload: bytes) -> Any:
    try:
        return json.loads(payload)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"not valid JSON: {exc}") from exc
    except RecursionError as exc:
        raise ValueError("JSON nested too deeply") from exc


def _type_kind(name: str) -> str:
    """What reads a message type: its adapter's name, else the normalised type name (two
    types of one kind are read alike: ``pkg/Type`` and ``pkg/msg/Type``, the two autoware
    ``TrackedObjects``)."""
    from stylepredict.ingest.adapters import find_adapter

    adapter = find_adapter(name)
    return adapter.name if adapter is not None else normalise_type_name(name)


class McapLog(LogReader):
    """An MCAP file: ``ros2msg``/``cdr``, ``ros1msg``/``ros1``, ``protobuf`` and JSON channels.

    A topic may have several channels (publishers), each with its own schema: each channel's
    messages are decoded with its own schema (``decoder``). A topic whose channels that hold
    messages carry different message types (another adapter, or none) is named in a warning
    and in ``topic_problems``; reading it raises.
    """

    def __init__(self, path: Path, verify_crcs: bool = True) -> None:
        self.path = path
        self.file = McapFile(path, verify_crcs=verify_crcs)
        self.warnings = self.file.warnings
        self._decoders: dict[str, Decoder] = {}
        # channels (and schemas) of a file without a summary, or whose summary does not
        # repeat them (scan_channels tells)
        self.file.scan_channels()
        self.metadata = self.file.metadata
        self._held = self.file.channels_with_messages()
        self._topic_channels: dict[str, list[ChannelRecord]] = {}
        for ch in self.file.channels.values():
            self._topic_channels.setdefault(ch.topic, []).append(ch)
        if self._held is None and self._mixed_types(every=True):
            # a topic's channels carry different types and the file does not say which of
            # them hold messages (no statistics, no message indexes): count them (this reads
            # every chunk), so that a channel declared and never written refuses nothing
            with contextlib.suppress(IngestError):  # damage: reading a topic reports it
                self._held = {cid for cid, n in self.file.message_counts().items() if n}
        self._problems = self._mixed_types()
        for topic, problem in sorted(self._problems.items()):
            self.warnings.append(f"WARNING {path}: topic {topic}: {problem}; the topic is not read")

    @property
    def truncated_at(self) -> int | None:  # type: ignore[override]
        return self.file.truncated_at

    def _type_of(self, ch: ChannelRecord) -> str:
        schema = self.file.schemas.get(ch.schema_id)
        return schema.name if schema else ""

    def _holds_messages(self, ch: ChannelRecord) -> bool:
        """The file tells that the channel holds messages (``McapFile.channels_with_messages``)."""
        return self._held is not None and ch.id in self._held

    def _primary(self, topic: str) -> ChannelRecord:
        """The channel that gives a topic its type: the first that holds messages (the first
        of all where none does, or the file does not tell)."""
        chans = self._topic_channels[topic]
        return next((c for c in chans if self._holds_messages(c)), chans[0])

    def _mixed_types(self, every: bool = False) -> dict[str, str]:
        """topic → why it cannot be read, for the topics whose channels that hold messages
        (``every``: whose channels) carry message types of different kinds (a channel
        without a schema is no evidence: its decoder says what it reads)."""
        out: dict[str, str] = {}
        for topic, chans in self._topic_channels.items():
            by_kind: dict[str, dict[str, list[int]]] = {}
            for ch in chans:
                name = self._type_of(ch)
                if name and (every or self._holds_messages(ch)):
                    by_kind.setdefault(_type_kind(name), {}).setdefault(name, []).append(ch.id)
            if len(by_kind) < 2:
                continue
            named = {n: ids for kind in by_kind.values() for n, ids in kind.items()}
            what = "; ".join(
                f"{n} on channel{'s' if len(ids) > 1 else ''} {', '.join(map(str, ids))}"
                for n, ids in named.items()
            )
            n_chans = sum(len(ids) for ids in named.values())
            out[topic] = (
                f"its {n_chans} channels carry different message types ({what}); one topic is "
                "read with one adapter, so record them on separate topics"
            )
        return out

    def topic_types(self) -> dict[str, tuple[str, str]]:
        out: dict[str, tuple[str, str]] = {}
        for topic in self._topic_channels:
            ch = self._primary(topic)
            schema = self.file.schemas.get(ch.schema_id)
            name = schema.name if schema else ""
            enc = f"{schema.encoding if schema else 'none'}/{ch.message_encoding}"
            out[topic] = (name, enc)
        return out

    def message_counts(self) -> dict[str, int]:
        by_id = self.file.message_counts()
        out: dict[str, int] = {}
        for cid, n in by_id.items():
            ch = self.file.channels.get(cid)
            if ch is not None:
                out[ch.topic] = out.get(ch.topic, 0) + n
        return out

    def topic_problems(self) -> dict[str, str]:
        return dict(self._problems)

    def decoder(self, topic: str) -> Decoder:
        if topic in self._decoders:
            return self._decoders[topic]
        chans = self._topic_channels.get(topic)
        if not chans:
            raise UnknownSchemaError("no such topic", file=str(self.path), topic=topic)
        where: dict[str, Any] = {"file": str(self.path), "topic": topic}
        if topic in self._problems:
            raise UnknownSchemaError(self._problems[topic], **where)
        dec = (
            self._channel_decoder(chans[0], where, "")
            if len(chans) == 1
            else self._topic_decoder(topic, chans, where)
        )
        self._decoders[topic] = dec
        return dec

    def _topic_decoder(
        self, topic: str, chans: list[ChannelRecord], where: dict[str, Any]
    ) -> Decoder:
        """The decoder of a topic with several channels: one per distinct schema.

        Channels with the same schema (name, encoding and text) share one decoder, so two
        publishers of one message are read as one channel is. A channel of another message
        type than the topic's, or whose schema gives no decoder, refuses the topic here where
        the file tells that it holds messages, else at its first message (so a channel
        declared and never written refuses nothing).
        """
        primary = self._primary(topic)
        kind = _type_kind(self._type_of(primary)) if self._type_of(primary) else None
        built: dict[tuple[Any, ...], Decoder] = {}
        per: dict[int, Decoder | str] = {}
        for ch in chans:
            schema = self.file.schemas.get(ch.schema_id)
            name = schema.name if schema else ""
            if kind is not None and name and _type_kind(name) != kind:
                # holds no message as far as the file tells (else _mixed_types refused it)
                per[ch.id] = (
                    f"channel {ch.id} carries {name}, the topic's type is "
                    f"{self._type_of(primary)} (channel {primary.id}); one topic is read with "
                    "one adapter, so record them on separate topics"
                )
                continue
            key: tuple[Any, ...] = (ch.message_encoding,) + (
                (schema.name, schema.encoding, schema.data) if schema is not None else ()
            )
            if key not in built:
                try:
                    built[key] = self._channel_decoder(ch, where, f"channel {ch.id}: ")
                except UnknownSchemaError as exc:
                    if ch is primary or self._holds_messages(ch):
                        raise
                    per[ch.id] = exc.reason
                    continue
            per[ch.id] = built[key]
        decoders = list(built.values())
        refused = any(isinstance(d, str) for d in per.values())
        if len(decoders) == 1 and not refused:
            return decoders[0]
        fast = all(d.fast for d in decoders)
        if fast and not refused:
            return decoders[0]  # one layout, which the batch decoder reads on every channel
        return Decoder(
            decoders[0].decode,
            fast=fast,
            channels={cid: d if isinstance(d, str) else d.decode for cid, d in per.items()},
        )

    def _channel_decoder(self, ch: ChannelRecord, where: dict[str, Any], which: str) -> Decoder:
        """The decoder of one channel's payloads (``which`` begins its errors' reasons)."""
        schema = self.file.schemas.get(ch.schema_id)
        menc = ch.message_encoding
        try:
            if schema is None:
                if menc == "json":
                    return Decoder(_json_decode)
                raise UnknownSchemaError(
                    f"{which}channel has no schema and message encoding {menc!r}", **where
                )
            if schema.encoding == "ros2msg" and menc == "cdr":
                text = schema.data.decode("utf-8")
                fast = normalise_type_name(
                    schema.name
                ) == TRACKED_AGENT_ARRAY and FastTrackedAgentArray.matches(text)
                if fast:  # the layout is checked; rosbags' typestore only if ever asked for
                    return Decoder(_lazy_cdr_decoder(schema.name, text), fast=True)
                return Decoder(RosTypes(schema.name, text).decode_cdr)
            if schema.encoding == "ros1msg" and menc == "ros1":
                return Decoder(RosTypes(schema.name, schema.data.decode("utf-8")).decode_ros1)
            if schema.encoding == "protobuf" and menc == "protobuf":
                return Decoder(_protobuf_decoder(schema.name, schema.data))
            if schema.encoding in ("jsonschema", "") and menc == "json":
                return Decoder(_json_decode)
            raise UnknownSchemaError(
                f"{which}cannot decode schema encoding {schema.encoding!r} with message "
                f"encoding {menc!r}",
                **where,
            )
        except UnknownSchemaError:
            raise
        except Exception as exc:  # protobuf/rosbags raise many kinds on a bad schema
            name = schema.name if schema else "?"
            raise UnknownSchemaError(
                f"{which}cannot build a decoder for schema {name!r}: {type(exc).__name__}: {exc}",
                **where,
            ) from exc

    def iter(self, topics: set[str]) -> Iterator[tuple[str, int, bytes, int]]:
        channels = self.file.channels
        for cid, log_time, data in self.file.iter_messages(topics):
            yield channels[cid].topic, log_time, data, cid

    def fingerprint(self) -> str | None:
        return self.file.fingerprint()

    def read_stats(self) -> dict[str, int]:
        f = self.file
        return {
            "chunks_read": f.chunks_read,
            "chunks_read_in_part": f.chunks_read_in_part,
            "chunk_bytes_read": f.bytes_read,
        }

    def close(self) -> None:
        self.file.close()


class BagLog(LogReader):
    """A ROS 1 bag (a ``.bag`` file, or any file that starts as one) or a ROS 2 bag (folder,
    bare ``.db3``) through rosbags' readers.

    Bags that carry no message definitions (older sqlite3 bags) are decoded with rosbags'
    latest ROS 2 type store. A connection whose definition disagrees with its declared type
    hash, or whose metadata.yaml entry disagrees with the storage (``stylepredict.ingest.bags``),
    is named in a warning and in ``topic_problems``; reading its topic raises.
    """

    def __init__(self, path: Path) -> None:
        from rosbags.typesys import Stores, get_typestore

        from stylepredict.ingest.bags import RosBag

        self.path = path
        self.warnings = []
        self.metadata = {}
        if path.is_dir() and not (path / "metadata.yaml").is_file():
            inside = sorted(p.name for p in path.iterdir() if p.is_file())[:3]
            raise UnknownFormatError(
                "a folder is read as a ROS 2 bag, and this one has no metadata.yaml: pass the "
                "log or dataset file itself"
                + (f" (it holds {', '.join(inside)}, …)" if inside else " (it is empty)"),
                file=str(path),
            )
        self.bag = RosBag(path, default_typestore=get_typestore(Stores.LATEST))
        self._conns = {c.id: c for c in self.bag.connections}
        self._problems = self.bag.topic_problems()
        for topic, problem in sorted(self._problems.items()):
            self.warnings.append(
                f"WARNING {path}: topic {topic}: {problem.text}; the topic is not read"
            )

    def topic_types(self) -> dict[str, tuple[str, str]]:
        out: dict[str, tuple[str, str]] = {}
        fmt = "cdr" if self.bag.is2 else "ros1"
        for c in self._conns.values():
            out.setdefault(c.topic, (normalise_type_name(c.msgtype), f"rosbag/{fmt}"))
        return out

    def message_counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for c in self._conns.values():
            out[c.topic] = out.get(c.topic, 0) + c.msgcount
        return out

    def topic_problems(self) -> dict[str, str]:
        return {t: p.text for t, p in self._problems.items()}

    def _check_topic(self, topic: str) -> None:
        """Raise the problem of a topic that has a bad connection (its messages would be lost)."""
        problem = self._problems.get(topic)
        if problem is not None:
            raise problem.error(problem.text, file=str(self.path), topic=topic)

    def decoder(self, topic: str) -> Decoder:
        conns = [c for c in self._conns.values() if c.topic == topic]
        if not conns:
            raise UnknownSchemaError("no such topic", file=str(self.path), topic=topic)
        self._check_topic(topic)
        typ = conns[0].msgtype
        store = self.bag.typestore(conns[0])
        deserialize = store.deserialize_cdr if self.bag.is2 else store.deserialize_ros1

        def decode(payload: bytes) -> Any:
            try:
                return deserialize(payload, typ)
            except Exception as exc:  # SerdeError, struct.error, KeyError
                raise ValueError(f"bytes do not fit {typ}: {type(exc).__name__}: {exc}") from exc

        text = getattr(conns[0].msgdef, "data", "") or ""
        fast = (
            self.bag.is2
            and normalise_type_name(typ) == TRACKED_AGENT_ARRAY
            and FastTrackedAgentArray.matches(text)
        )
        return Decoder(decode, fast=fast)

    def iter(self, topics: set[str]) -> Iterator[tuple[str, int, bytes, int]]:
        for topic in sorted(topics):
            self._check_topic(topic)
        conns = [c for c in self._conns.values() if c.topic in topics]
        try:
            for conn, timestamp, raw in self.bag.messages(conns):
                yield conn.topic, timestamp, raw, conn.id
        except Exception as exc:
            # the reader's own checks (e.g. a record's time differing from its index entry)
            # are bare assertions: say what they mean
            reason = str(exc) or "a record does not match the bag's index (corrupt bag)"
            raise CorruptLogError(
                f"cannot read the bag's messages: {type(exc).__name__}: {reason}",
                file=str(self.path),
            ) from exc

    def close(self) -> None:
        with contextlib.suppress(Exception):  # closing a half-open reader
            self.bag.close()


def _single_mcap_of_bag(folder: Path) -> Path | None:
    """The one MCAP file of a ROS 2 bag folder with mcap storage, else None.

    Such a bag is read by the project's MCAP reader, so its chunk CRCs are checked as for any
    MCAP file (rosbags' reader does not check them); split bags and sqlite3 bags go through
    rosbags.
    """
    import yaml

    meta = folder / "metadata.yaml"
    if not meta.is_file():
        return None
    try:
        info = yaml.safe_load(meta.read_text()).get("rosbag2_bagfile_information", {})
    except (yaml.YAMLError, AttributeError, OSError, UnicodeDecodeError):
        return None  # rosbags reports the damaged metadata
    files = info.get("relative_file_paths") or []
    if info.get("storage_identifier") != "mcap" or len(files) != 1:
        return None
    inner = folder / str(files[0])
    return inner if inner.is_file() else None


MCAP_MAGIC_PREFIX = b"\x89MCAP"


def has_log_magic(path: Path) -> bool:
    """A regular file whose first bytes are an MCAP file's or a ROS 1 bag's, whatever its name
    (a log named ``.csv``, ``.log`` or nothing is read as the log it is)."""
    from stylepredict.ingest.bags import ROSBAG1_MAGIC_PREFIX

    try:
        if not path.is_file():
            return False
        with open(path, "rb") as fh:
            head = fh.read(16)
    except OSError:  # unreadable: the reader its name picks says so, as before
        return False
    return head.startswith((MCAP_MAGIC_PREFIX, ROSBAG1_MAGIC_PREFIX))


def open_log(path: Path, verify_crcs: bool = True) -> LogReader:
    """Open an MCAP file, a ROS 1 bag or a ROS 2 bag by its magic bytes or suffix.

    ``verify_crcs`` makes an MCAP reader read every selected chunk whole, so that its CRC is
    checked, instead of only the part that holds the selected messages.

    Raises:
        CorruptLogError: the file is damaged.
        UnknownSchemaError: never here (decoders are built per topic).
    """
    if path.is_dir():
        inner = _single_mcap_of_bag(path)
        return McapLog(inner, verify_crcs) if inner is not None else BagLog(path)
    if path.suffix.lower() == ".db3":
        return BagLog(path)
    from stylepredict.ingest.bags import ROSBAG1_MAGIC_PREFIX

    with open(path, "rb") as fh:
        head = fh.read(16)
    if head.startswith(MCAP_MAGIC_PREFIX):
        return McapLog(path, verify_crcs)
    if head.startswith(ROSBAG1_MAGIC_PREFIX) or path.suffix.lower() == ".bag":
        return BagLog(path)  # a ROS 1 bag by its content whatever its name (bags.is_ros1_bag)
    return McapLog(path, verify_crcs)  # raises CorruptLogError naming the bad magic
