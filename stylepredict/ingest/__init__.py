"""Log and dataset ingestion: MCAP (ROS 2 CDR, protobuf, JSON), ROS 1/ROS 2 bags and public
trajectory datasets → the tracks table of ``stylepredict.tracks`` (see docs/INGEST.md).

Public API:

* ``ingest_file(path, *, topic=None, mapping=None, rate=10.0, max_gap=0.5,
  accept_partial=False, on_invalid="raise", min_agents=2) -> IngestResult``
* ``ingest_files(paths, **same) -> BatchResult`` (failures collected, never raised)
* ``inspect_log(path) -> list[TopicInfo]``; ``inspect_report(path) -> LogInspection`` (the
  topics, and where a truncated MCAP ends)
* ``read_input(path, *, topic=None, rate=10.0, max_gap=0.5, on_invalid="raise", min_agents=2) ->
  InputTracks(tracks, report, origins)``: any input of a command (tracks Parquet, generic
  CSV, log, dataset), with where each episode's ``t = 0`` lies on the input's own time axis
* ``write_tracks_mcap`` (the project's own ``TrackedAgentArray`` MCAP writer)
* the ``IngestError`` subclasses below.
"""

from __future__ import annotations

from stylepredict.errors import IngestError
from stylepredict.ingest.core import (
    InputTracks,
    ingest_file,
    ingest_files,
    inspect_log,
    inspect_report,
    read_input,
)
from stylepredict.ingest.errors import (
    AmbiguousTopicError,
    CorruptLogError,
    CrcMismatchError,
    DatasetFormatError,
    IdTypeChangedError,
    InvalidTracksError,
    MappingError,
    MissingEgoPoseError,
    MissingFieldError,
    NoTopicError,
    RepeatedIdError,
    StampClockError,
    TruncatedLogError,
    UnknownFormatError,
    UnknownSchemaError,
)
from stylepredict.ingest.results import BatchResult, IngestResult
from stylepredict.ingest.sources import LogInspection, TopicInfo
from stylepredict.ingest.writer import write_tracks_mcap

CRCError = CrcMismatchError  # the short name: a chunk or file CRC did not match

__all__ = [
    "AmbiguousTopicError",
    "BatchResult",
    "CRCError",
    "CorruptLogError",
    "CrcMismatchError",
    "DatasetFormatError",
    "IdTypeChangedError",
    "IngestError",
    "IngestResult",
    "InputTracks",
    "InvalidTracksError",
    "LogInspection",
    "MappingError",
    "MissingEgoPoseError",
    "MissingFieldError",
    "NoTopicError",
    "RepeatedIdError",
    "StampClockError",
    "TopicInfo",
    "TruncatedLogError",
    "UnknownFormatError",
    "UnknownSchemaError",
    "ingest_file",
    "ingest_files",
    "inspect_log",
    "inspect_report",
    "read_input",
    "write_tracks_mcap",
]
