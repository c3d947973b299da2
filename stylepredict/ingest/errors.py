"""Exception classes of the ingest area, all subclasses of ``stylepredict.errors.IngestError``.

Each names the file, topic, message index and field as far as they are known (the base class
formats them into the one-line message), so a caller can tell a truncated log from an unknown
schema from a message that lacks a field.
"""

from __future__ import annotations

from stylepredict.errors import IngestError

__all__ = [
    "AmbiguousTopicError",
    "CorruptLogError",
    "CrcMismatchError",
    "DatasetFormatError",
    "IdTypeChangedError",
    "IngestError",
    "InvalidTracksError",
    "MappingError",
    "MissingEgoPoseError",
    "MissingFieldError",
    "NoTopicError",
    "RepeatedIdError",
    "StampClockError",
    "TruncatedLogError",
    "UnknownFormatError",
    "UnknownSchemaError",
]


class CorruptLogError(IngestError):
    """The container is damaged: bad magic, garbage record, impossible length, bad compression."""


class CrcMismatchError(CorruptLogError):
    """A chunk, summary or data-section CRC does not match the bytes (the bytes are wrong)."""


class TruncatedLogError(IngestError):
    """The file ends in the middle of a record.

    Attributes:
        recovered_messages: how many complete messages of the selected topics were recovered
            by the linear scan before the cut.
        offset: the byte offset at which the incomplete record starts.
    """

    def __init__(
        self,
        message: str,
        *,
        recovered_messages: int = 0,
        offset: int | None = None,
        file: str | None = None,
        topic: str | None = None,
    ) -> None:
        self.recovered_messages = recovered_messages
        self.offset = offset
        super().__init__(message, file=file, topic=topic)


class UnknownSchemaError(IngestError):
    """A message's schema or encoding cannot be decoded, or no adapter knows its type."""


class UnknownFormatError(IngestError):
    """The input is none of the formats ingest reads (MCAP, ROS 1 bag, ROS 2 bag, dataset CSV)."""


class MissingFieldError(IngestError):
    """A message (or table row) lacks a field the adapter needs, or the field has a wrong type."""


class IdTypeChangedError(IngestError):
    """An agent id field changes type within a topic (e.g. integer, then string)."""


class RepeatedIdError(IngestError):
    """One message lists the same agent id twice (an id names one object within a message)."""


class StampClockError(IngestError):
    """A topic's header stamps do not advance with its messages' record times (log times):
    stuck, in a wrong unit, or jumping."""


class NoTopicError(IngestError):
    """No topic of the log fits an adapter (or the requested topic does not exist)."""


class AmbiguousTopicError(IngestError):
    """Several topics fit an adapter and none was chosen with ``topic=``."""


class MissingEgoPoseError(IngestError):
    """Objects are reported in a moving frame and the log has no pose for that frame."""


class MappingError(IngestError):
    """A user mapping file (YAML/TOML) is unreadable or incomplete."""


class DatasetFormatError(IngestError):
    """A dataset file (Argoverse, INTERACTION, highD, NGSIM) lacks columns or has bad values.

    ``message_index`` is the 0-based data row, and the message names the file's line, as an
    editor numbers it: ``line message_index + 2`` (the header is line 1, and polars keeps a
    blank line as a row, so rows and lines stay in step; a quoted field that spans lines
    would put the line later than named). Before, it read ``message 6`` for line 8.
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        topic: str | None = None,
        message_index: int | None = None,
        field: str | None = None,
    ) -> None:
        where = f"line {message_index + 2}: " if message_index is not None else ""
        super().__init__(message, file=file, topic=topic, field=field)
        self.message_index = message_index
        if where:
            head = ": ".join(str(p) for p in (file, f"topic {topic}" if topic else None) if p)
            tail = f"field {field}: " if field else ""
            self.args = ((f"{head}: " if head else "") + where + tail + message,)


class InvalidTracksError(IngestError):
    """The decoded observations break the tracks rules (NaN positions, one agent, empty...)."""
