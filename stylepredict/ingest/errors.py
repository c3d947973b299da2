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
    """A dataset file (Argoverse, INTERACTION, highD, NGSIM) lacks columns or has bad values."""


class InvalidTracksError(IngestError):
    """The decoded observations break the tracks rules (NaN positions, one agent, empty...)."""
