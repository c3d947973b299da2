"""The tracks schema: columns and types, episode metadata, the drop report, casting."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import polars as pl

from stylepredict.errors import TracksError

DEFAULT_RATE_HZ = 10.0  # [Hz] the episode grid (SPEC §1)
DEFAULT_MAX_GAP_S = 0.5  # [s] never interpolate across a longer gap (SPEC §1)
METADATA_KEY = "stylepredict.episodes"

TRACKS_SCHEMA: dict[str, pl.DataType] = {
    "episode_id": pl.String(),
    "frame": pl.Int32(),
    "t": pl.Float64(),
    "agent_id": pl.String(),
    "x": pl.Float64(),
    "y": pl.Float64(),
    "vx": pl.Float64(),
    "vy": pl.Float64(),
    "agent_type": pl.String(),
    "lane": pl.Int16(),
}
TRACK_COLUMNS: tuple[str, ...] = tuple(TRACKS_SCHEMA)
REQUIRED_COLUMNS: tuple[str, ...] = ("episode_id", "frame", "t", "agent_id", "x", "y")
OPTIONAL_COLUMNS: tuple[str, ...] = ("vx", "vy", "agent_type", "lane")
AGENT_TYPES = ("car", "truck", "bus", "motorcycle", "bicycle", "pedestrian", "unknown")

#: Raw (asynchronous) observations: the input of ``resample``. ``t`` is any clock in seconds.
RAW_SCHEMA: dict[str, pl.DataType] = {
    "episode_id": pl.String(),
    "agent_id": pl.String(),
    "t": pl.Float64(),
    "x": pl.Float64(),
    "y": pl.Float64(),
    "vx": pl.Float64(),
    "vy": pl.Float64(),
    "agent_type": pl.String(),
    "lane": pl.Int16(),
}

OnInvalid = Literal["raise", "drop"]


@dataclass
class EpisodeMeta:
    """What travels with an episode besides its rows.

    Attributes:
        episode_id: the episode.
        rate_hz: the grid rate [Hz].
        source_file: the file it was read from ("" when generated in memory).
        topic: the topic or table it came from ("" when not applicable).
        content_hash: sha256 of the source file's bytes (or of the raw table); for an
            indexed MCAP, ingest's framing hash that skips the chunk payloads (kind in
            ``extra["content_hash_kind"]``, see docs/INGEST.md).
        extra: anything else a reader wants to keep (JSON-serialisable).
    """

    episode_id: str
    rate_hz: float = DEFAULT_RATE_HZ
    source_file: str = ""
    topic: str = ""
    content_hash: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class DropReport:
    """What validation or resampling removed, counted by reason (nothing is dropped silently)."""

    counts: dict[str, int] = field(default_factory=dict)
    details: list[str] = field(default_factory=list)

    def add(self, reason: str, n: int, detail: str | None = None) -> None:
        if n <= 0:
            return
        self.counts[reason] = self.counts.get(reason, 0) + n
        if detail:
            self.details.append(detail)

    def merge(self, other: DropReport) -> None:
        for reason, n in other.counts.items():
            self.add(reason, n)
        self.details.extend(other.details)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def summary(self) -> str:
        if not self.counts:
            return "nothing dropped"
        return ", ".join(f"{n} {reason}" for reason, n in sorted(self.counts.items()))


def empty_tracks() -> pl.DataFrame:
    """An empty table with the tracks schema."""
    return pl.DataFrame(schema=TRACKS_SCHEMA)


def _conform(
    df: pl.DataFrame, schema: Mapping[str, pl.DataType], source: str | None
) -> pl.DataFrame:
    """Cast to ``schema``, adding missing nullable columns; columns outside it are dropped."""
    exprs = []
    for name, dtype in schema.items():
        if name in df.columns:
            try:
                exprs.append(pl.col(name).cast(dtype, strict=True))
            except Exception as exc:  # pragma: no cover - cast errors surface at collect
                raise TracksError(
                    f"cannot cast to {dtype}: {exc}", source=source, field=name
                ) from exc
        else:
            exprs.append(pl.lit(None, dtype=dtype).alias(name))
    try:
        return df.select(exprs)
    except pl.exceptions.PolarsError as exc:
        raise TracksError(
            f"column types do not fit the schema: {_first_line(exc)}", source=source
        ) from exc


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def conform_tracks(df: pl.DataFrame, source: str | None = None) -> pl.DataFrame:
    """Cast a table to the tracks schema (missing optional columns become null).

    Raises:
        TracksError: a required column is missing or a column cannot be cast.
    """
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise TracksError(f"missing required column(s) {missing}", source=source, field=missing[0])
    return _conform(df, TRACKS_SCHEMA, source)
