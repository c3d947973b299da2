"""The canonical tracks table (SPEC §1), one row per (episode, frame, agent).

    episode_id str · frame int32 · t float64 [s] · agent_id str · x, y float64 [m]
    vx, vy float64 [m/s] (nullable) · agent_type str (nullable) · lane int16 (nullable)

- ``schema``: columns, types, episode metadata, the drop report, casting to the schema.
- ``validate``: checks of raw observations and of gridded tracks.
- ``resample``: asynchronous stamps onto each episode's fixed grid (default 10 Hz) by linear
  interpolation, never across a gap longer than ``max_gap`` (default 0.5 s), never
  extrapolating; velocities by finite differences where the source has none.
- ``io``: Parquet with the episode metadata (rate, source file, topic, content hash) in the
  file's key-value metadata under ``stylepredict.episodes``; the generic CSV; content hashes.
- ``csv_rows``: a text table's rows with fewer or more fields than its header (a cut last
  row, a short or long row inside), named by line for the CSV and dataset readers.
"""

from __future__ import annotations

from stylepredict.tracks.csv_rows import (
    RowMisfit,
    cut_last_row,
    long_row,
    row_too_long,
    row_too_short,
    short_row,
)
from stylepredict.tracks.io import (
    DATASET_LAYOUTS,
    content_hash,
    dataset_layout,
    drop_repeated_rows,
    frame_hash,
    read_csv_raw,
    read_episode_metadata,
    read_tracks,
    read_tracks_with_origins,
    write_tracks,
)
from stylepredict.tracks.resample import (
    derive_velocities,
    episode_rates,
    resample,
    resample_with_origins,
)
from stylepredict.tracks.schema import (
    AGENT_TYPES,
    DEFAULT_MAX_GAP_S,
    DEFAULT_RATE_HZ,
    METADATA_KEY,
    OPTIONAL_COLUMNS,
    RAW_SCHEMA,
    REQUIRED_COLUMNS,
    TRACK_COLUMNS,
    TRACKS_SCHEMA,
    DropReport,
    EpisodeMeta,
    OnInvalid,
    conform_tracks,
    empty_tracks,
)
from stylepredict.tracks.validate import check_agent_counts, validate_raw, validate_tracks

__all__ = [
    "AGENT_TYPES",
    "DATASET_LAYOUTS",
    "DEFAULT_MAX_GAP_S",
    "DEFAULT_RATE_HZ",
    "METADATA_KEY",
    "OPTIONAL_COLUMNS",
    "RAW_SCHEMA",
    "REQUIRED_COLUMNS",
    "TRACKS_SCHEMA",
    "TRACK_COLUMNS",
    "DropReport",
    "EpisodeMeta",
    "OnInvalid",
    "RowMisfit",
    "check_agent_counts",
    "conform_tracks",
    "content_hash",
    "cut_last_row",
    "dataset_layout",
    "derive_velocities",
    "drop_repeated_rows",
    "empty_tracks",
    "episode_rates",
    "frame_hash",
    "long_row",
    "read_csv_raw",
    "read_episode_metadata",
    "read_tracks",
    "read_tracks_with_origins",
    "resample",
    "resample_with_origins",
    "row_too_long",
    "row_too_short",
    "short_row",
    "validate_raw",
    "validate_tracks",
    "write_tracks",
]
