"""User mapping files: read any message type by naming its fields (YAML or TOML).

Example (YAML; TOML has the same keys)::

    topic: /perception/things        # the topic (or give `type` and let ingest find it)
    type: my_msgs/msg/ThingArray     # optional: the message type, to find the topic
    array: things                    # path to the list of objects; omit: one object per message
    id: track_id                     # path to the object's id (int or string)
    x: pose.position.x               # [m]
    y: pose.position.y               # [m]
    vx: velocity.x                   # optional [m/s]
    vy: velocity.y                   # optional [m/s]
    class: label                     # optional, normalised to car/truck/bus/...
    stamp: header.stamp              # optional: a time {sec,nanosec}, float seconds; else log time
    frame_id: header.frame_id        # optional: the frame of x, y (moved into a fixed frame)

Paths are dotted field names with optional ``[i]`` indices (``results[0].pose.x``); paths of
object fields are relative to the object, paths of ``stamp``/``frame_id`` are tried relative
to the object first, then to the message.
"""

from __future__ import annotations

import re
from collections.abc import Mapping as AbcMapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stylepredict.ingest import adapters as ad
from stylepredict.ingest.errors import AmbiguousTopicError, MappingError, NoTopicError
from stylepredict.ingest.observations import Observations

_STEP = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")
REQUIRED_KEYS = ("id", "x", "y")
OPTIONAL_KEYS = ("topic", "type", "array", "vx", "vy", "class", "stamp", "frame_id")


def _parse_path(path: str, key: str, source: str) -> list[str | int]:
    steps: list[str | int] = []
    for part in path.split("."):
        m = _STEP.match(part.strip())
        if not m:
            raise MappingError(f"bad field path {path!r}", file=source, field=key)
        steps.append(m.group(1))
        steps += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return steps


def resolve(obj: Any, steps: list[str | int], label: str) -> Any:
    """Follow a parsed path; ``ad.FieldMissing`` naming ``label`` if any step is absent."""
    cur = obj
    done = ""
    for s in steps:
        if isinstance(s, int):
            done += f"[{s}]"
            try:
                cur = cur[s]
            except (IndexError, KeyError, TypeError):
                raise ad.FieldMissing(f"{label}{done}", "index out of range") from None
        else:
            done += ("." if done else "") + s
            cur = ad.field(cur, s, f"{label}{done}")
    return cur


@dataclass
class Mapping:
    """A loaded mapping file (see the module docstring). ``adapter`` is an ingest adapter."""

    source: str
    topic: str | None
    type: str | None
    array: list[str | int] | None
    paths: dict[str, list[str | int]]
    text: dict[str, str]

    def _num(self, obj: Any, key: str, label: str) -> float:
        v = resolve(obj, self.paths[key], label)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ad.FieldMissing(
                label + self.text[key], f"expected a number, got {type(v).__name__}"
            )
        return float(v)

    def adapter(self, msg: Any, out: Observations, i: int) -> None:
        """Read one message with the mapped field paths."""
        if self.array is not None:
            arr = resolve(msg, self.array, "")
            if isinstance(arr, str | bytes | AbcMapping) or not hasattr(arr, "__len__"):
                raise ad.FieldMissing(self.text["array"], "expected a list")
            items = [(f"{self.text['array']}[{k}].", o) for k, o in enumerate(arr)]
        else:
            items = [("", msg)]
        for label, o in items:
            stamp = None
            frame = None
            if "stamp" in self.paths:
                stamp = ad.stamp_ns(
                    self._either(o, msg, "stamp", label), label + self.text["stamp"]
                )
            if "frame_id" in self.paths:
                f = self._either(o, msg, "frame_id", label)
                if not isinstance(f, str):
                    raise ad.FieldMissing(label + self.text["frame_id"], "expected a string")
                frame = f
            kind = None
            if "class" in self.paths:
                kind = ad.normalise_agent_type(resolve(o, self.paths["class"], label))
            out.add(
                i,
                stamp,
                resolve(o, self.paths["id"], label),
                self._num(o, "x", label),
                self._num(o, "y", label),
                self._num(o, "vx", label) if "vx" in self.paths else ad.NAN,
                self._num(o, "vy", label) if "vy" in self.paths else ad.NAN,
                kind or "unknown",
                None,
                frame,
            )

    def _either(self, obj: Any, msg: Any, key: str, label: str) -> Any:
        try:
            return resolve(obj, self.paths[key], label)
        except ad.FieldMissing:
            if obj is msg:
                raise
            return resolve(msg, self.paths[key], "")


def load_mapping(path: str | Path) -> Mapping:
    """Load a mapping file (``.yaml``/``.yml`` or ``.toml``).

    Raises:
        MappingError: unreadable file, unknown or missing keys, bad paths.
    """
    path = Path(path)
    src = str(path)
    try:
        raw_text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise MappingError(f"cannot read the mapping file: {exc}", file=src) from exc
    try:
        if path.suffix.lower() == ".toml":
            import tomllib

            data: Any = tomllib.loads(raw_text)
        else:
            import yaml

            data = yaml.safe_load(raw_text)
    except Exception as exc:  # yaml.YAMLError, tomllib.TOMLDecodeError
        raise MappingError(
            f"not valid {path.suffix or 'YAML'}: {exc}".splitlines()[0], file=src
        ) from exc
    if not isinstance(data, dict):
        raise MappingError("the mapping must be a table of keys", file=src)
    unknown = sorted(set(data) - set(REQUIRED_KEYS) - set(OPTIONAL_KEYS))
    if unknown:
        raise MappingError(f"unknown key(s) {unknown}", file=src, field=unknown[0])
    for key in REQUIRED_KEYS:
        if not isinstance(data.get(key), str) or not data[key].strip():
            raise MappingError(f"needs a field path for {key!r}", file=src, field=key)
    if not (data.get("topic") or data.get("type")):
        raise MappingError("needs a 'topic' or a 'type'", file=src, field="topic")
    for key, v in data.items():
        if not isinstance(v, str):
            raise MappingError(f"{key!r} must be a string", file=src, field=key)
    paths = {
        k: _parse_path(v, k, src) for k, v in data.items() if k not in ("topic", "type", "array")
    }
    array = _parse_path(data["array"], "array", src) if data.get("array") else None
    return Mapping(src, data.get("topic"), data.get("type"), array, paths, dict(data))


def select_mapping_topic(
    mapping: Mapping, types: dict[str, tuple[str, str]], wanted: list[str], file: str
) -> str:
    """The topic a mapping reads: ``--topic``, else the mapping's topic, else by its type."""
    if wanted:
        if len(wanted) != 1:
            raise AmbiguousTopicError("a mapping reads exactly one topic", file=file)
        topic = wanted[0]
    elif mapping.topic:
        topic = mapping.topic
    else:
        from stylepredict.ingest.cdr import normalise_type_name

        want = normalise_type_name(mapping.type or "")
        hits = [
            t for t, (n, _e) in types.items() if normalise_type_name(n) == want or n == mapping.type
        ]
        if not hits:
            raise NoTopicError(f"no topic has the mapping's type {mapping.type!r}", file=file)
        if len(hits) > 1:
            raise AmbiguousTopicError(
                f"several topics have type {mapping.type!r}: {sorted(hits)}; choose with --topic",
                file=file,
            )
        topic = hits[0]
    if topic not in types:
        raise NoTopicError(
            f"topic {topic!r} is not in the log (topics: {sorted(types)})", file=file, topic=topic
        )
    return topic
