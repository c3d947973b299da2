"""What ingest returns: one file's tracks with episode metadata, or a batch with its failures."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import polars as pl

from stylepredict.errors import IngestError
from stylepredict.tracks import (
    DropReport,
    EpisodeMeta,
)


@dataclass
class IngestResult:
    """What ``ingest_file`` returns.

    Attributes:
        tracks: the tracks table (schema of ``stylepredict.tracks``), resampled and validated.
        episodes: one ``EpisodeMeta`` per episode (rate, source file, topic, content hash).
        report: rows/observations dropped, by reason.
        warnings: non-fatal findings (truncated file accepted, frames, ...).
    """

    tracks: pl.DataFrame
    episodes: list[EpisodeMeta]
    report: DropReport
    warnings: list[str] = field(default_factory=list)


@dataclass
class BatchResult:
    """What ``ingest_files`` returns: the successes concatenated, the failures listed."""

    tracks: pl.DataFrame
    episodes: list[EpisodeMeta]
    report: DropReport
    warnings: list[str] = field(default_factory=list)
    failures: list[tuple[Path, IngestError]] = field(default_factory=list)


# -- topic selection --------------------------------------------------------------------------
