"""ROS 1 and ROS 2 bags opened connection by connection, so that one bad connection is named
and set aside instead of refusing the whole bag.

rosbags' ``AnyReader.open`` merges the message definitions of every connection into one type
store and checks every connection's declared type hash (ROS 1 md5sum, ROS 2 RIHS01) against
it: one connection whose definition disagrees with its hash, on a topic nobody reads, made
the bag unreadable (and ``AnyReader`` has no option to skip the check). ``RosBag`` uses the
public lower-level readers (``rosbags.rosbag1.Reader``, ``rosbags.rosbag2.Reader``) and the
public typesys functions instead: one type store per message definition, the hash checked per
connection, and what is wrong with a connection kept as its ``problems`` entry. A ROS 2 bag
folder's topic that metadata.yaml and the storage file describe differently (another type,
say), which rosbags reads as a topic without messages, is such a problem too.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from stylepredict.ingest.errors import CorruptLogError, UnknownSchemaError

if TYPE_CHECKING:
    from rosbags.interfaces import Connection
    from rosbags.interfaces.typing import Typesdict
    from rosbags.typesys.store import Typestore

IDL_SEPARATOR = "=" * 80 + "\n"  # between the IDL files of one ROS 2 definition (rosbag2)
#: The first bytes of every ROS 1 bag (``#ROSBAG V2.0\n`` for the version rosbags reads; an
#: older version is still a ROS 1 bag, whose reader then names the version it does not read).
ROSBAG1_MAGIC_PREFIX = b"#ROSBAG V"


def is_ros1_bag(path: Path) -> bool:
    """A ROS 1 bag: a file named ``.bag``, or any file whose first bytes are a ROS 1 bag's.

    rosbags' ``AnyReader`` takes anything not named ``.bag`` for a ROS 2 bag, so a ROS 1 bag
    named ``run.log`` (or with no suffix) failed as "Unrecognized storage format '.log'". A
    ROS 2 bag is a folder with metadata.yaml or a bare ``.db3``/``.mcap``, none of which
    starts with these bytes.
    """
    if path.suffix.lower() == ".bag":
        return True  # a damaged one is then refused by the ROS 1 reader, naming its magic
    try:
        if not path.is_file():
            return False
        with open(path, "rb") as fh:
            return fh.read(len(ROSBAG1_MAGIC_PREFIX)) == ROSBAG1_MAGIC_PREFIX
    except OSError:  # unreadable: the ROS 2 reader's error says so, as before
        return False


@dataclass(frozen=True)
class ConnectionProblem:
    """Why a connection of a bag cannot be read.

    Attributes:
        error: the ``IngestError`` class to raise when the connection's topic is read.
        text: what is wrong, one line (the file and topic are added by the error).
    """

    error: type[UnknownSchemaError] | type[CorruptLogError]
    text: str


MAX_REASON_CHARS = 300  # an exception's text kept in a problem line


def _one_line(exc: Exception) -> str:
    """An exception's text on one line, at most ``MAX_REASON_CHARS`` long.

    rosbags' parse error quotes the whole definition (``Could not parse:``, its repr, the
    character position, the text from there on): that becomes the position and the line there.
    """
    lines = str(exc).splitlines()
    if len(lines) >= 4 and lines[0].endswith(":") and lines[2].strip().isdigit():
        return f"{lines[0][:-1]} at character {lines[2].strip()}: {lines[3].strip()!r}"
    text = " ".join(str(exc).split())
    return text if len(text) <= MAX_REASON_CHARS else text[: MAX_REASON_CHARS - 1] + "…"


def _types_of_definition(msgtype: str, fmt: object, data: str) -> Typesdict:
    """The types a connection's message definition declares (rosbags' parsers)."""
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import get_types_from_idl, get_types_from_msg

    if fmt == MessageDefinitionFormat.MSG:
        return get_types_from_msg(data, msgtype)
    typs: Typesdict = {}
    if data.startswith(f"{IDL_SEPARATOR}IDL: "):  # several IDL files, each after a header
        for part in data.split(IDL_SEPARATOR)[1:]:
            header, idl = part.split("\n", 1)
            if not header.startswith("IDL: "):
                raise ValueError(f"IDL part header {header[:40]!r} does not start with 'IDL: '")
            typs.update(get_types_from_idl(idl))
    else:
        typs.update(get_types_from_idl(data))
    return typs


class RosBag:
    """A ROS 1 ``.bag`` file or a ROS 2 bag (folder, bare ``.db3``/``.mcap``), open.

    Attributes:
        is2: True for a ROS 2 bag (CDR payloads), False for ROS 1.
        connections: every connection of the bag, good or bad.
        problems: connection id → what is wrong with it, for the bad ones.

    Args:
        path: the bag.
        default_typestore: the types of connections that carry no message definition (older
            sqlite3 bags).

    Raises:
        CorruptLogError: the bag itself cannot be opened (damaged file, unreadable metadata).
    """

    def __init__(self, path: Path, default_typestore: Typestore) -> None:
        from rosbags.rosbag1 import Reader as Reader1
        from rosbags.rosbag2 import Reader as Reader2

        self.path = path
        self.is2 = not is_ros1_bag(path)  # by content: AnyReader's rule is the name alone
        self.default_typestore = default_typestore
        self.reader: Reader1 | Reader2
        try:
            self.reader = Reader2(path) if self.is2 else Reader1(path)
            self.reader.open()
        except Exception as exc:  # rosbags raises ReaderError, KeyError, FileNotFoundError...
            unknown = _undefined_types(path) if self.is2 and isinstance(exc, KeyError) else {}
            if unknown:
                encodings = ", ".join(repr(e) for e in sorted(set(unknown.values())))
                raise CorruptLogError(
                    "cannot open the bag: its storage lists no message definition for "
                    f"{', '.join(sorted(unknown))} (message_definitions.encoding {encodings}: "
                    "rosbag2 writes that when it could not find a type's definition while "
                    "recording), which rosbags cannot open; on a copy, UPDATE "
                    "message_definitions SET encoding = 'ros2msg' WHERE encoding = 'unknown' "
                    "lets the other topics be read",
                    file=str(path),
                ) from exc
            raise CorruptLogError(
                f"cannot open the bag: {type(exc).__name__}: {exc}", file=str(path)
            ) from exc
        self.connections: list[Connection] = list(self.reader.connections)
        self._stores: dict[tuple[str, object, str], Typestore] = {}
        self._store_of: dict[int, Typestore] = {}
        self.problems: dict[int, ConnectionProblem] = {}
        for conn in self.connections:
            problem = self._check_definition(conn) or self._check_storage_match(conn)
            if problem is not None:
                self.problems[conn.id] = problem

    def _check_definition(self, conn: Connection) -> ConnectionProblem | None:
        """Build the connection's type store; check its declared hash against the definition."""
        from rosbags.interfaces import MessageDefinitionFormat
        from rosbags.typesys import Stores, get_typestore

        msgdef = conn.msgdef
        if msgdef.format == MessageDefinitionFormat.NONE:
            self._store_of[conn.id] = self.default_typestore
            return None  # nothing to check the hash against (AnyReader does not either)
        key = (conn.msgtype, msgdef.format, msgdef.data)
        store = self._stores.get(key)
        if store is None:
            try:
                store = get_typestore(Stores.EMPTY)
                store.register(_types_of_definition(*key))
            except Exception as exc:  # TypesysError, ValueError, KeyError on a bad text
                return ConnectionProblem(
                    UnknownSchemaError,
                    f"the message definition of {conn.msgtype} does not parse: "
                    f"{type(exc).__name__}: {_one_line(exc)}",
                )
            self._stores[key] = store
        if conn.digest:
            kind = "type hash (RIHS01)" if self.is2 else "md5sum"
            try:
                have = (
                    store.hash_rihs01(conn.msgtype)
                    if self.is2
                    else store.generate_msgdef(conn.msgtype)[1]
                )
            except Exception as exc:  # the definition lacks the type itself or a field's type
                return ConnectionProblem(
                    UnknownSchemaError,
                    f"the {kind} of {conn.msgtype} cannot be computed from its message "
                    f"definition: {type(exc).__name__}: {_one_line(exc)}",
                )
            if have != conn.digest:
                return ConnectionProblem(
                    UnknownSchemaError,
                    f"{kind} mismatch: the connection declares {conn.digest} for "
                    f"{conn.msgtype}, its message definition hashes to {have}",
                )
        self._store_of[conn.id] = store
        return None

    def _check_storage_match(self, conn: Connection) -> ConnectionProblem | None:
        """A ROS 2 bag folder's topic (from metadata.yaml) that no storage connection matches.

        rosbags' directory reader takes the topics from metadata.yaml and reads, per storage
        file, the storage connections of the same topic, type, serialization format and QoS
        (and type hash, where both have one): where none matches, the topic reads as empty.
        This repeats that match to say which of them disagrees. (``Reader.storage`` and
        ``DirectoryReader.storages`` are plain attributes of rosbags 0.11, not documented API:
        where they are gone the check is skipped, and the bag is read as before.)
        """
        try:
            from rosbags.rosbag2.reader import DirectoryReader
        except ImportError:
            return None
        storage = getattr(self.reader, "storage", None)
        if not isinstance(storage, DirectoryReader):
            return None  # a ROS 1 bag or a bare storage file: its connections are its own
        n_with_topic = 0
        for file in getattr(storage, "storages", []):
            same = [s for s in file.connections if s.topic == conn.topic]
            n_with_topic += len(same)
            if not same or any(
                s.msgtype == conn.msgtype
                and s.ext == conn.ext
                and (not s.digest or not conn.digest or s.digest == conn.digest)
                for s in same
            ):
                continue
            name = Path(str(getattr(file, "path", "?"))).name
            s = same[0]
            if s.msgtype != conn.msgtype:
                what = (
                    f"type {conn.msgtype} in metadata.yaml, {s.msgtype} in the storage file {name}"
                )
            elif s.ext != conn.ext:
                what = (
                    "serialization format or offered QoS profiles differ between "
                    f"metadata.yaml and the storage file {name}"
                )
            else:
                what = (
                    f"type hash {conn.digest} in metadata.yaml, {s.digest} in the storage "
                    f"file {name}"
                )
            return ConnectionProblem(
                CorruptLogError, f"metadata.yaml and the bag's storage disagree: {what}"
            )
        if n_with_topic == 0 and conn.msgcount:
            return ConnectionProblem(
                CorruptLogError,
                f"metadata.yaml lists {conn.msgcount} message(s) on the topic, the bag's "
                "storage has no such topic",
            )
        return None

    def topic_problems(self) -> dict[str, ConnectionProblem]:
        """topic → the problem of its first bad connection, for topics with one; or, for a
        topic whose good connections carry different types or field layouts, that (its
        messages are decoded with one type store, which would misread the others' bytes).

        Definitions are compared by the fields their type stores hold (names, types, array
        lengths, nested types resolved), not by their text: two publishers built from the
        same message with a comment or blank line apart give the same md5sum and decode
        alike, and were refused as "different message definitions" until 2026-12-25.
        """
        out: dict[str, ConnectionProblem] = {}
        layouts: dict[str, dict[tuple[str, FieldLayout | None], None]] = {}
        n_good: dict[str, int] = {}
        cache: dict[tuple[int, str], FieldLayout | None] = {}
        for conn in self.connections:
            if conn.id in self.problems:
                out.setdefault(conn.topic, self.problems[conn.id])
                continue
            n_good[conn.topic] = n_good.get(conn.topic, 0) + 1
            store = self._store_of[conn.id]  # shared by the connections of one definition
            key = (id(store), conn.msgtype)
            if key not in cache:
                cache[key] = field_layout(store, conn.msgtype)
            layout = cache[key]
            layouts.setdefault(conn.topic, {})[(conn.msgtype, layout)] = None
        for topic, seen in layouts.items():
            # a layout that cannot be computed is no evidence of a difference: its type store
            # then cannot decode the type either, and its messages fail naming the message
            kinds = [(t, layout) for t, layout in seen if layout is not None]
            if len(kinds) < 2 or topic in out:
                continue
            types = sorted({t for t, _layout in kinds})
            if len(types) == 1:
                what = f"{types[0]}: {_first_difference(kinds[0][1], kinds[1][1])}"
            else:
                what = ", ".join(types)
            out[topic] = ConnectionProblem(
                UnknownSchemaError,
                f"its {n_good[topic]} connections carry different message definitions "
                f"({what}); one topic is decoded with one definition, so record them on "
                "separate topics",
            )
        return out

    def typestore(self, conn: Connection) -> Typestore:
        """The type store that decodes a good connection's payloads."""
        return self._store_of[conn.id]

    def messages(self, conns: Sequence[Connection]) -> Iterator[tuple[Connection, int, bytes]]:
        """(connection, timestamp [ns], raw payload) of the given connections, in time order."""
        if not conns:  # rosbags reads every connection for an empty list
            return
        for conn, timestamp, raw in self.reader.messages(connections=conns):
            yield conn, int(timestamp), bytes(raw)

    def close(self) -> None:
        """Close the bag."""
        self.reader.close()


#: A message type's fields as its type store holds them, flattened: (path, type) in order,
#: e.g. ``("agents[].x", "float64")``; nested types are resolved, so their names do not count.
FieldLayout = tuple[tuple[str, str], ...]
MAX_NESTING = 64  # nested message levels that field_layout follows (ROS types do not recurse)


def field_layout(store: Typestore, msgtype: str) -> FieldLayout | None:
    """The flattened fields of ``msgtype`` in ``store`` (None where the store lacks a type).

    What decides how a payload decodes and what the adapters find in it: field names and
    base types, fixed array lengths, nested types' fields. Not in it, as they do not change
    the bytes or the decoded fields: comments, blank lines, constants, default values, string
    and sequence bounds, nested types' names.
    """
    from rosbags.interfaces import Nodetype

    out: list[tuple[str, str]] = []

    def walk(typename: str, prefix: str, depth: int) -> None:
        if depth > MAX_NESTING:
            raise ValueError(f"{typename} nests deeper than {MAX_NESTING} levels")
        _consts, fields = store.fielddefs[typename]
        if not fields:
            out.append((prefix.removesuffix(".") or "<message>", "{}"))  # an empty message
        for name, desc in fields:
            node(desc, prefix + name, depth)

    def node(desc: tuple[Any, Any], path: str, depth: int) -> None:
        nodetype, detail = desc
        if nodetype == Nodetype.BASE:
            out.append((path, str(detail[0])))
        elif nodetype == Nodetype.NAME:
            walk(str(detail), path + ".", depth + 1)
        elif nodetype == Nodetype.ARRAY:
            node(detail[0], f"{path}[{int(detail[1])}]", depth)
        elif nodetype == Nodetype.SEQUENCE:
            node(detail[0], f"{path}[]", depth)
        else:
            raise ValueError(f"field {path}: node type {nodetype!r}")

    try:
        walk(msgtype, "", 0)
    except Exception:  # KeyError: a type the store lacks; ValueError: see above
        return None
    return tuple(out)


def _first_difference(a: FieldLayout, b: FieldLayout) -> str:
    """Where two field layouts first differ, in words."""
    for (path_a, type_a), (path_b, type_b) in zip(a, b, strict=False):
        if path_a == path_b and type_a != type_b:
            return f"field {path_a} is {type_a} in one, {type_b} in another"
        if path_a != path_b:
            return f"field {path_a} in one where another has {path_b}"
    longer = a if len(a) > len(b) else b
    return f"field {longer[min(len(a), len(b))][0]} in one only"


def _undefined_types(path: Path) -> dict[str, str]:
    """type → encoding of the rows of a sqlite3 bag's ``message_definitions`` whose encoding
    rosbags cannot read (rosbag2 writes ``unknown`` with an empty definition where it found
    none): rosbags' reader fails on them with a bare ``KeyError``.

    ``path``: a bag folder (its ``.db3`` files) or a bare storage file, which ``BagLog`` reads
    as well (the folder alone was looked into until 2026-12-25, so a bare ``.db3`` gave the
    bare ``KeyError: 'unknown'``).
    """
    import sqlite3

    out: dict[str, str] = {}
    files = sorted(path.glob("*.db3")) if path.is_dir() else [path] if path.is_file() else []
    for db3 in files:
        try:
            # as a URI (read-only): percent-encoded, so a '?' or '#' in the name is no query
            con = sqlite3.connect(f"{db3.resolve().as_uri()}?mode=ro", uri=True)
            try:
                rows = con.execute(
                    "SELECT topic_type, encoding FROM message_definitions "
                    "WHERE encoding NOT IN ('ros2msg', 'ros2idl')"
                ).fetchall()
            finally:
                con.close()
        except sqlite3.Error:  # no such table (an older schema), or not a database
            continue
        out.update({str(t): str(e) for t, e in rows})
    return out
