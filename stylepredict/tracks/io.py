"""Tracks on disk: Parquet with episode metadata, the generic CSV, content hashes."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from dataclasses import asdict
from pathlib import Path

import numpy as np
import polars as pl

from stylepredict.errors import TracksError
from stylepredict.tracks.csv_rows import row_too_long, row_too_short
from stylepredict.tracks.resample import episode_rates, resample_with_origins
from stylepredict.tracks.schema import (
    DEFAULT_MAX_GAP_S,
    DEFAULT_RATE_HZ,
    METADATA_KEY,
    TRACK_COLUMNS,
    DropReport,
    EpisodeMeta,
    OnInvalid,
    _first_line,
    conform_tracks,
)
from stylepredict.tracks.validate import validate_tracks


def content_hash(data: bytes | Path | str) -> str:
    """sha256 of bytes, of a file's bytes (streamed), or of a folder (a ROS 2 bag): every file
    below it, by relative path and content, in sorted order."""
    h = hashlib.sha256()
    if isinstance(data, bytes):
        h.update(data)
        return h.hexdigest()
    if Path(data).is_dir():
        root = Path(data)
        for f in sorted(q for q in root.rglob("*") if q.is_file()):
            h.update(str(f.relative_to(root)).encode())
            h.update(bytes.fromhex(content_hash(f)))
        return h.hexdigest()
    with open(data, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def frame_hash(tracks: pl.DataFrame) -> str:
    """A stable content hash of a tracks table (schema order, sorted rows)."""
    df = conform_tracks(tracks).sort("episode_id", "frame", "agent_id")
    h = hashlib.sha256()
    for col in TRACK_COLUMNS:
        h.update(col.encode())
        h.update(df[col].hash(seed=0).to_numpy().tobytes())
    return h.hexdigest()


def write_tracks(
    tracks: pl.DataFrame,
    path: str | Path,
    episodes: Iterable[EpisodeMeta] | None = None,
    inputs: Iterable[str | Path] = (),
) -> Path:
    """Write a tracks table as Parquet with its episode metadata (JSON in the footer).

    The file is written through ``stylepredict.safeio`` (never over one of ``inputs``, never
    left half-written; OS errors raise ``OutputError``).
    """
    from stylepredict.safeio import write_parquet

    path = Path(path)
    meta = [asdict(e) for e in (episodes or [])]
    known = {m["episode_id"] for m in meta}
    rates = episode_rates(tracks) if tracks.height else {}
    for ep, rate in rates.items():
        if ep not in known:
            meta.append(asdict(EpisodeMeta(episode_id=ep, rate_hz=rate)))
    write_parquet(conform_tracks(tracks), path, inputs, metadata={METADATA_KEY: json.dumps(meta)})
    return path


def read_episode_metadata(path: str | Path) -> list[EpisodeMeta]:
    """The episode metadata stored by ``write_tracks`` ([] for Parquet written elsewhere)."""
    meta = pl.read_parquet_metadata(path)
    raw = meta.get(METADATA_KEY)
    if not raw:
        return []
    return [EpisodeMeta(**m) for m in json.loads(raw)]


#: Column aliases accepted by the generic CSV reader (first match wins), lower-cased.
CSV_ALIASES: dict[str, tuple[str, ...]] = {
    "episode_id": (
        "episode_id",
        "episode",
        "scene_id",
        "scene",
        "case_id",
        "sequence_id",
        "recording_id",
    ),
    "agent_id": ("agent_id", "track_id", "trackid", "id", "object_id", "vehicle_id", "actor_id"),
    "t": ("t", "time", "timestamp", "time_s", "timestamp_s"),
    "frame": ("frame", "frame_id", "frame_idx", "frameid"),
    "x": ("x", "pos_x", "position_x", "local_x"),
    "y": ("y", "pos_y", "position_y", "local_y"),
    "vx": ("vx", "v_x", "velocity_x", "xvelocity", "speed_x"),
    "vy": ("vy", "v_y", "velocity_y", "yvelocity", "speed_y"),
    "agent_type": ("agent_type", "type", "class", "object_type", "agent_class", "category"),
    "lane": ("lane", "lane_id", "lane_index", "laneid"),
}


# The public datasets whose own column layouts are not the generic CSV: their readers
# (``stylepredict.ingest.datasets``) convert units, time stamps and reference points.
DATASET_LAYOUTS: dict[str, str] = {
    "argoverse1_forecasting": "Argoverse 1 forecasting",
    "argoverse1_tracking": "Argoverse 1 tracking",
    "interaction": "INTERACTION",
    "highd": "highD tracks",
    "highd_meta": "highD meta",
    "ngsim": "NGSIM",
}


def dataset_layout(columns: Iterable[str]) -> str | None:
    """Which public dataset's column layout a CSV header is (a ``DATASET_LAYOUTS`` key), if any.

    Args:
        columns: the header's column names.

    Returns:
        The dataset's key, or ``None`` for any other header (the generic CSV).
    """
    cols = {c.strip() for c in columns}
    if {"TIMESTAMP", "TRACK_ID", "OBJECT_TYPE", "X", "Y"} <= cols:
        return "argoverse1_forecasting"
    if {"TIMESTAMP", "X", "Y"} <= cols and ({"TRACK_UUID"} & cols or {"LABEL_CLASS"} & cols):
        return "argoverse1_tracking"
    if {"track_id", "frame_id", "timestamp_ms", "x", "y"} <= cols:
        return "interaction"
    if {"frame", "id", "x", "y", "width", "height", "laneId"} <= cols:
        return "highd"
    if {"frameRate", "numVehicles"} & cols or ({"initialFrame", "finalFrame"} <= cols):
        return "highd_meta"
    if {"Vehicle_ID", "Frame_ID", "Global_Time"} <= cols:
        return "ngsim"
    # as data.transportation.gov's API exports it (``vehicle_id``, …): the same table in feet;
    # in another case the positions must be there too (a generic CSV may use a few such names)
    if {"vehicle_id", "frame_id", "global_time", "local_x", "local_y"} <= {c.lower() for c in cols}:
        return "ngsim"
    return None


# fields only NGSIM's table has (lower case; the generic CSV's aliases are not among them)
_NGSIM_MARKS = frozenset(
    {
        "global_time",
        "global_x",
        "global_y",
        "v_vel",
        "v_acc",
        "v_length",
        "v_width",
        "v_class",
        "total_frames",
        "space_headway",
        "time_headway",
    }
)
# fields only highD's tracks have (as it spells them)
_HIGHD_MARKS = frozenset(
    {
        "xAcceleration",
        "yAcceleration",
        "frontSightDistance",
        "backSightDistance",
        "dhw",
        "thw",
        "ttc",
        "precedingXVelocity",
        "precedingId",
        "followingId",
    }
)


def partial_dataset_layout(columns: Iterable[str]) -> str | None:
    """A header that is part of a public dataset's layout (some of its own fields, not all
    that its reader needs), said in one sentence; ``None`` otherwise. NGSIM's: one of its own
    fields (``v_Vel``, ``Global_X``, ...) beside its ``Vehicle_ID`` or ``Frame_ID`` and its
    ``Local_X``/``Local_Y``; highD's: one of its own fields (``xAcceleration``, ``dhw``, ...)
    beside ``frame``, ``x`` and ``y``. A header with a time column (``t``, ``time``, ...:
    neither dataset has one) is the generic CSV's, whatever else it holds (``id, frame, t,
    x, y, ttc`` from a simulator, ``agent_id, t, local_x, local_y, v_vel`` in metres).

    Read as the generic CSV such a file would pass with the wrong units or clock: NGSIM's
    ``Local_X``/``Local_Y`` are feet, and highD's ``frame`` counts 25 Hz frames in image axes.
    """
    cols = [c.strip() for c in columns]
    lower = {c.lower() for c in cols}
    if dataset_layout(cols) is not None or lower & set(CSV_ALIASES["t"]):
        return None  # neither dataset has a time column in seconds: a CSV with one is generic
    marks = sorted(c for c in cols if c.lower() in _NGSIM_MARKS)
    ngsim_ids = {"vehicle_id", "frame_id"} & lower
    if marks and ngsim_ids and {"local_x", "local_y"} & lower:  # positions in NGSIM's feet
        needed = ("Vehicle_ID", "Frame_ID", "Global_Time", "Local_X", "Local_Y")
        missing = [c for c in needed if c.lower() not in lower]
        return (
            f"the header has NGSIM's {', '.join(marks[:3])} but lacks {', '.join(missing)}: read "
            "as the generic tracks CSV its positions would be taken in feet as metres; give "
            f"the NGSIM table its {', '.join(missing)} column(s) (the NGSIM reader converts it), "
            "or write x, y in metres and t in seconds"
        )
    marks = sorted(c for c in cols if c in _HIGHD_MARKS)
    if marks and {"frame", "x", "y"} <= set(cols):  # 25 Hz frames, image axes
        need = ("frame", "id", "x", "y", "width", "height", "laneId")
        missing = [c for c in need if c not in cols]
        return (
            f"the header has highD's {', '.join(marks[:3])} but lacks {', '.join(missing)}: read "
            "as the generic tracks CSV its 25 Hz frames and image axes would be taken as the "
            f"grid's; give the highD tracks file its {', '.join(missing)} column(s) (the highD "
            "reader converts it), or write x, y in metres and t in seconds"
        )
    return None


def read_csv_raw(path: str | Path, rate: float = DEFAULT_RATE_HZ) -> pl.DataFrame:
    """Read the generic CSV into raw observations (columns renamed by ``CSV_ALIASES``).

    The CSV needs an agent id column, ``x``, ``y`` and ``t`` (seconds) and/or ``frame``; when
    only ``frame`` is given, ``t = frame / rate``. ``episode_id`` defaults to the file's stem.
    A public dataset's own layout (``dataset_layout``: NGSIM in feet, highD at 25 Hz, ...) is
    refused: its columns would pass under their aliases with the wrong units or clock.

    Raises:
        TracksError: unreadable file, missing columns, or a dataset's own layout.
    """
    path = Path(path)
    try:
        header = pl.read_csv(path, n_rows=0).columns
        if len(header) == 1 and (seps := [c for c in ";\t|" if c in header[0]]):
            raise TracksError(
                f"one column only: the header looks separated by {seps[0]!r}, and the generic "
                "tracks CSV is comma-separated",
                source=str(path),
            )
        if (kind := dataset_layout(header)) is not None:
            # read as the generic CSV it would pass with the wrong units (NGSIM feet) or
            # clock (highD's 25 Hz frames taken at the grid rate): refuse, and name the reader
            # (on the header: a large recording is not read only to be refused)
            raise TracksError(
                f"the header is the {DATASET_LAYOUTS[kind]} layout, not the generic tracks "
                "CSV: read it with `stylepredict ingest` (stylepredict.ingest.ingest_file), "
                "which converts it",
                source=str(path),
            )
        if (partial := partial_dataset_layout(header)) is not None:
            raise TracksError(partial, source=str(path))
        # ids as written: "007" stays "007" (inferred as an integer it would come back as "7")
        ids = {*CSV_ALIASES["agent_id"], *CSV_ALIASES["episode_id"]}
        as_text = {c: pl.String for c in header if c.lower().strip() in ids}
        df = pl.read_csv(path, infer_schema_length=10000, schema_overrides=as_text)
    except pl.exceptions.PolarsError as exc:
        # a row with more fields than the header: polars' error names no row
        if (long := row_too_long(exc, path)) is not None:
            raise TracksError(f"line {long.line}: {long.reason}", source=str(path)) from exc
        raise TracksError(f"cannot read CSV: {_first_line(exc)}", source=str(path)) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise TracksError(f"cannot read CSV: {_first_line(exc)}", source=str(path)) from exc
    # a row with fewer fields, which polars pads with nulls: a cut last row, or one inside
    if (short := row_too_short(path, df, len(header))) is not None:
        raise TracksError(f"line {short.line}: {short.reason}", source=str(path), field=short.field)
    lower = {c.lower().strip(): c for c in df.columns}
    renames: dict[str, str] = {}
    for canon, aliases in CSV_ALIASES.items():
        for alias in aliases:
            if alias in lower and lower[alias] not in renames:
                renames[lower[alias]] = canon
                break
    df = df.rename(renames).select(sorted(set(renames.values())))
    if "agent_id" not in df.columns:
        raise TracksError(
            f"no agent id column (one of {list(CSV_ALIASES['agent_id'])})",
            source=str(path),
            field="agent_id",
        )
    for col in ("x", "y"):
        if col not in df.columns:
            raise TracksError(f"no {col!r} column", source=str(path), field=col)
    for col in ("t", "frame", "x", "y", "vx", "vy"):
        if col not in df.columns or df.schema[col].is_numeric() or df.schema[col] == pl.Null:
            continue
        number = pl.col(col).cast(pl.Float64, strict=False)
        bad = df.with_row_index("_row").filter(pl.col(col).is_not_null() & number.is_null())
        if bad.height:
            row = bad.row(0, named=True)
            raise TracksError(
                f"column {col!r} is not numeric: line {row['_row'] + 2} holds {row[col]!r}",
                source=str(path),
                field=col,
            )
        df = df.with_columns(number)
    # a blank line (one at the end, an empty line between blocks) is a row of nulls to polars:
    # no sample, so no "null agent id" dropped as implausible
    df = df.filter(~pl.all_horizontal(pl.all().is_null()))
    if "t" not in df.columns:
        if "frame" not in df.columns:
            raise TracksError(
                "needs a time column 't' (seconds) or a 'frame' column", source=str(path), field="t"
            )
        df = df.with_columns((pl.col("frame").cast(pl.Float64) / rate).alias("t"))
    if "episode_id" not in df.columns:
        df = df.with_columns(pl.lit(path.stem).alias("episode_id"))
    df = df.with_columns(pl.col("agent_id").cast(pl.String), pl.col("episode_id").cast(pl.String))
    from stylepredict.tracks.plausibility import check_time_unit

    check_time_unit(df, file=str(path))
    # a table's row order carries no meaning (unlike a log's message order): sort it, stably
    return df.sort("episode_id", "agent_id", "t", maintain_order=True, nulls_last=True)


def drop_repeated_rows(raw: pl.DataFrame, source: str, report: DropReport) -> pl.DataFrame:
    """``raw`` without the rows that repeat an earlier row whole, counted in ``report``.

    A table (unlike a log) may list a row twice by an export's mistake; the copy says nothing
    new. Rows of one agent and time that differ in any column are kept: the validation names
    them as an error.
    """
    unique = raw.unique(maintain_order=True)
    if (repeats := raw.height - unique.height) > 0:
        report.add("rows repeated whole", repeats, f"{source}: {repeats} row(s) repeated whole")
    return unique


def _t_is_frame_over_rate(raw: pl.DataFrame, rate: float) -> bool:
    t = raw.get_column("t").to_numpy()
    f = raw.get_column("frame").to_numpy().astype(float)
    return bool(np.allclose(t, f / rate, rtol=0, atol=1e-9))


def _plausible(df: pl.DataFrame, source: str, report: DropReport) -> pl.DataFrame:
    """Drop (and report) physically implausible samples (``tracks.plausibility``)."""
    from stylepredict.tracks.plausibility import check_observations

    checked = check_observations(df, file=source)
    report.add("implausible samples", checked.dropped, checked.warning or None)
    return checked.frame


def read_tracks(
    path: str | Path,
    rate: float = DEFAULT_RATE_HZ,
    max_gap: float = DEFAULT_MAX_GAP_S,
    on_invalid: OnInvalid = "raise",
    min_agents: int = 2,
) -> tuple[pl.DataFrame, DropReport]:
    """Read tracks from Parquet (tracks schema) or the generic CSV (resampled onto the grid).

    Args:
        path: ``.parquet`` or ``.csv``.
        rate: grid rate for CSV input [Hz].
        max_gap: interpolation gap limit for CSV input [s].
        on_invalid: ``"raise"`` or ``"drop"`` (count and remove bad rows/episodes).
        min_agents: episodes with fewer agents are an error (or dropped).

    Returns:
        The validated tracks table and what was dropped.

    Raises:
        TracksError: unreadable, malformed or unusable input.
    """
    df, report, _ = read_tracks_with_origins(path, rate, max_gap, on_invalid, min_agents)
    return df, report


def read_tracks_with_origins(
    path: str | Path,
    rate: float = DEFAULT_RATE_HZ,
    max_gap: float = DEFAULT_MAX_GAP_S,
    on_invalid: OnInvalid = "raise",
    min_agents: int = 2,
) -> tuple[pl.DataFrame, DropReport, dict[str, float]]:
    """``read_tracks``, and where each episode's ``t = 0`` lies on the input's own time axis.

    The tracks table counts an episode's time from its first frame (SPEC §1), so a CSV whose
    episode starts at t = 350 s gives rows from t = 0; ``origins[episode] = 350.0`` maps the
    table's times back (``t_input = t + origin``). A tracks Parquet gives the origins its
    episode metadata holds (``extra["t0_s"]``, written by ``ingest`` of a dataset).

    Returns:
        The validated tracks table, what was dropped, and the origins [s] of the episodes
        that were re-based (those that start at 0 have none).
    """
    origins: dict[str, float] = {}
    path = Path(path)
    if not path.exists():
        raise TracksError("no such file", source=str(path))
    from stylepredict.safeio import require_regular_file

    require_regular_file(path)
    suffix = path.suffix.lower()
    report = DropReport()
    implausible = DropReport()
    if suffix in (".parquet", ".pq"):
        try:
            df = pl.read_parquet(path)
        except (pl.exceptions.PolarsError, OSError) as exc:
            raise TracksError(f"cannot read Parquet: {_first_line(exc)}", source=str(path)) from exc
        if "t" not in df.columns and "frame" in df.columns:
            df = df.with_columns((pl.col("frame").cast(pl.Float64) / rate).alias("t"))
        df = _plausible(df, str(path), implausible)
        if "frame" in df.columns:  # a tracks table: its origins travel in its metadata
            origins = {
                m.episode_id: float(m.extra["t0_s"])
                for m in read_episode_metadata(path)
                if m.extra.get("t0_s")
            }
        else:
            from stylepredict.tracks.plausibility import check_time_unit

            check_time_unit(df, file=str(path))  # raw stamps: seconds, not ms/µs/ns
            df, origins = _resample_from_first_stamps(
                df, rate, max_gap, str(path), on_invalid, report
            )
    elif suffix == ".csv":
        raw = drop_repeated_rows(read_csv_raw(path, rate=rate), str(path), report)
        raw = _plausible(raw, str(path), implausible)
        if (
            raw.get_column("t").dtype == pl.Float64
            and "frame" in raw.columns
            and raw.get_column("frame").dtype.is_integer()
            and _t_is_frame_over_rate(raw, rate)
        ):
            # only a frame column was given: keep the source grid, re-based to start at 0
            origins = {
                str(ep): f0 / rate
                for ep, f0 in raw.group_by("episode_id").agg(pl.col("frame").min()).iter_rows()
                if f0
            }
            df = raw.with_columns(
                (pl.col("frame") - pl.col("frame").min().over("episode_id")).alias("frame")
            ).with_columns((pl.col("frame").cast(pl.Float64) / rate).alias("t"))
        else:
            df, origins = _resample_from_first_stamps(
                raw, rate, max_gap, str(path), on_invalid, report
            )
    else:
        raise TracksError(
            f"unknown tracks format {suffix!r} (expected .parquet or .csv)", source=str(path)
        )
    report.merge(implausible)
    df, more = validate_tracks(df, source=str(path), min_agents=min_agents, on_invalid=on_invalid)
    report.merge(more)
    return df, report, origins


def _resample_from_first_stamps(
    raw: pl.DataFrame,
    rate: float,
    max_gap: float,
    source: str,
    on_invalid: OnInvalid,
    report: DropReport,
) -> tuple[pl.DataFrame, dict[str, float]]:
    """``resample``, with the non-zero origins it used (each episode's first valid stamp: the
    origins of ``read_tracks_with_origins``); drops go to ``report``."""
    df, resampled, first = resample_with_origins(
        raw, rate=rate, max_gap=max_gap, source=source, on_invalid=on_invalid
    )
    report.merge(resampled)
    return df, {ep: t0 for ep, t0 in first.items() if t0 != 0}
