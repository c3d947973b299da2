"""Topic selection: which topics of a log hold tracked agents, odometry and transforms,
and their adapters."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from stylepredict.ingest import adapters as ad
from stylepredict.ingest.cdr import (
    normalise_type_name,
)
from stylepredict.ingest.errors import (
    AmbiguousTopicError,
    IngestError,
    NoTopicError,
    UnknownSchemaError,
)
from stylepredict.ingest.observations import Observations
from stylepredict.ingest.sources import LogReader

#: Topics the project writes as drawings for Foxglove (``foxglove.SceneUpdate`` of the agents,
#: lanes and events: ``annotate``, ``live --record``, ``detect --markers``). They fit the
#: ``scene_update`` adapter, so among several fitting topics they are not chosen; ``--topic``
#: still reads them.
DRAWN_TOPICS = frozenset(
    {
        "/stylepredict/scene",
        "/stylepredict/lanes",
        "/stylepredict/events",
        "/stylepredict/detected_events",
    }
)

#: What to do with a message type no adapter reads: only ``ingest`` takes a mapping, and every
#: other command reads the tracks Parquet it writes.
MAPPING_HINT = (
    "describe it with a mapping file: stylepredict ingest LOG --mapping FILE -o tracks.parquet, "
    "then give tracks.parquet to the other commands"
)


@dataclass
class _Selection:
    objects: list[tuple[str, Callable[[Any, Observations, int], None], str]]  # topic, fn, name
    poses: list[tuple[str, str]]  # topic, "tf" | "odom"
    warnings: list[str] = field(default_factory=list)  # topics the choice set aside, and why


def _adapter_name(type_name: str) -> str | None:
    a = ad.find_adapter(type_name)
    if a is not None:
        return a.name
    if normalise_type_name(type_name) in ad.ODOMETRY_TYPES:
        return "odometry"
    if normalise_type_name(type_name) in ad.TF_TYPES:
        return "tf (ego pose)"
    return None


def _select(
    log: LogReader, topic: str | Sequence[str] | None, mapping: Any | None, file: str
) -> _Selection:
    types = log.topic_types()
    odom = [t for t, (n, _e) in types.items() if normalise_type_name(n) in ad.ODOMETRY_TYPES]
    tf = [t for t, (n, _e) in types.items() if normalise_type_name(n) in ad.TF_TYPES]
    wanted: list[str]
    if isinstance(topic, str):
        wanted = [t.strip() for t in topic.split(",") if t.strip()]
    elif topic is not None:
        wanted = list(topic)
    else:
        wanted = []
    if mapping is not None:
        from stylepredict.ingest.mapping import select_mapping_topic

        mtopic = select_mapping_topic(mapping, types, wanted, file)
        return _Selection(
            [(mtopic, mapping.adapter, "mapping")],
            [(t, "tf") for t in tf] + [(t, "odom") for t in odom if t != mtopic],
        )
    if wanted:
        missing = [t for t in wanted if t not in types]
        if missing:
            raise NoTopicError(
                f"topic {missing[0]!r} is not in the log (topics: {sorted(types)})",
                file=file,
                topic=missing[0],
            )
        objects: list[tuple[str, Callable[[Any, Observations, int], None], str]] = []
        for t in wanted:
            name = types[t][0]
            a = ad.find_adapter(name)
            if a is not None:
                objects.append((t, a.fn, a.name))
            elif t in odom:
                objects.append((t, ad.make_odometry_adapter(t), "odometry"))
            else:
                raise UnknownSchemaError(
                    f"no adapter for message type {name!r}; {MAPPING_HINT}",
                    file=file,
                    topic=t,
                )
        poses = [(t, "tf") for t in tf if t not in wanted]
        poses += [(t, "odom") for t in odom if t not in wanted]
        return _Selection(objects, poses)
    fits = [(t, ad.find_adapter(n)) for t, (n, _e) in sorted(types.items())]
    arrays = [(t, a) for t, a in fits if a is not None]
    warnings: list[str] = []
    if len(arrays) > 1:
        # a topic declared but never written holds nothing to choose; an annotated log's or
        # a live recording's drawings are not its tracks: both set aside, then counted once
        counts = _message_counts(log)
        held = [(t, a) for t, a in arrays if counts is None or counts.get(t)]
        own = [(t, a) for t, a in held if t not in DRAWN_TOPICS]
        if len(own) == 1:
            arrays = own
        elif len(held) == 1:
            arrays = held
        else:
            arrays, warnings = _set_aside_unreadable(log, own or held or arrays, arrays, file)
    if len(arrays) > 1:
        raise AmbiguousTopicError(
            f"several topics fit an adapter: {[t for t, _ in arrays]}; choose one with --topic",
            file=file,
        )
    if len(arrays) == 1:
        t, a = arrays[0]
        assert a is not None
        return _Selection(
            [(t, a.fn, a.name)], [(x, "tf") for x in tf] + [(x, "odom") for x in odom], warnings
        )
    if odom:
        # no object-array topic: every odometry topic is one agent
        return _Selection(
            [(t, ad.make_odometry_adapter(t), "odometry") for t in odom], [(x, "tf") for x in tf]
        )
    raise NoTopicError(
        "no topic fits an adapter (types: "
        + ", ".join(sorted({n or "<no schema>" for n, _ in types.values()}))
        + f"); choose a topic and {MAPPING_HINT}",
        file=file,
    )


def _set_aside_unreadable(
    log: LogReader,
    level: list[tuple[str, ad.Adapter]],
    arrays: list[tuple[str, ad.Adapter]],
    file: str,
) -> tuple[list[tuple[str, ad.Adapter]], list[str]]:
    """Where several topics are left to choose from (``level``: those with messages that are
    not drawings, else those with messages, else all), the ones whose decoder cannot be built
    (a bag's bad connection, an MCAP schema that does not parse) are set aside.

    Only the topics the rules would choose among are looked at, so a bad topic never lets a
    topic the rules set aside (an empty one, a drawing) be chosen in its place: where the bad
    topic is the one the rules choose, the log fails on it as before.

    Returns:
        ``arrays`` and no warning where no topic of ``level`` is unreadable; else the one
        readable topic and a warning naming the ones set aside (the reason is given for those
        the reader has not named in a warning of its own already).

    Raises:
        AmbiguousTopicError: several readable topics are left (the unreadable ones named).
        IngestError: every topic of ``level`` is unreadable: the first one's error (class,
            file, topic), with the others and their reasons.
    """
    bad: dict[str, IngestError] = {}
    for t, _a in level:
        try:
            log.decoder(t)
        except IngestError as exc:
            bad[t] = exc
    if not bad:
        return arrays, []
    readable = [t for t, _a in level if t not in bad]
    if not readable:
        (first, error), *others = sorted(bad.items())
        raise type(error)(
            f"{error.reason}; no other topic an adapter fits can be read either: "
            + "; ".join(f"{t}: {' '.join(e.reason.split())}" for t, e in others),
            file=error.file,
            topic=first,
        ) from error
    if len(readable) > 1:
        raise AmbiguousTopicError(
            f"several topics fit an adapter: {[t for t, _a in arrays if t not in bad]} (set "
            f"aside as unreadable: {', '.join(sorted(bad))}); choose one with --topic",
            file=file,
        )
    warned = log.topic_problems()
    why = ", ".join(
        t if t in warned else f"{t} ({' '.join(e.reason.split())})" for t, e in sorted(bad.items())
    )
    chosen = readable[0]
    return [(t, a) for t, a in level if t == chosen], [
        f"WARNING {file}: topic {chosen} is read, the one readable topic of those an adapter "
        f"fits; set aside as unreadable: {why}"
    ]


def _message_counts(log: LogReader) -> dict[str, int] | None:
    """topic → message count, or None where the log cannot say (then nothing is chosen)."""
    try:
        return log.message_counts()
    except Exception:  # a log too damaged to count is reported when it is read
        return None


# -- decoding loop ----------------------------------------------------------------------------
