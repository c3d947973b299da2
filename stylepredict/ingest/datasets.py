"""Readers for public trajectory datasets → raw observations → the tracks table.

Each reader is chosen by the CSV's header (docs/INGEST.md lists the columns it expects):

* **Argoverse 1 motion forecasting** (``<seq>.csv``): ``TIMESTAMP`` [s], ``TRACK_ID``,
  ``OBJECT_TYPE`` (AV / AGENT / OTHERS), ``X``, ``Y`` [m, city frame], ``CITY_NAME``.
  Episode: the file stem (the sequence id). Types: AV and AGENT are vehicles (``car``),
  OTHERS ``unknown`` (the forecasting set has no classes).
* **Argoverse 1 tracking, as CSV** (one row per annotated object per sweep, city frame):
  ``TIMESTAMP`` [ns], ``TRACK_UUID`` (or ``TRACK_ID``), ``X``, ``Y`` [m], optional
  ``LABEL_CLASS``/``OBJECT_CLASS``. Episode: the file stem.
* **INTERACTION** (``vehicle_tracks_NNN.csv``, ``pedestrian_tracks_NNN.csv``): ``track_id``,
  ``frame_id``, ``timestamp_ms``, ``agent_type``, ``x``, ``y`` [m], optional ``vx``, ``vy``
  [m/s]. Episode: ``<scenario folder>_<stem>`` (every scenario has a ``vehicle_tracks_000``);
  in the prediction files (``<scenario>_train.csv``, ``_val.csv``), whose cases each number
  their tracks from 1 and their clock from 100 ms again, ``<folder>_<stem>_case<case_id>``.
* **highD** (``NN_tracks.csv`` with ``NN_tracksMeta.csv`` and ``NN_recordingMeta.csv`` beside
  it): ``frame``, ``id``, ``x``, ``y`` (the bounding box's upper-left corner [m]), ``width``,
  ``height`` [m], ``xVelocity``, ``yVelocity`` [m/s], ``laneId``. Positions become the box
  centre (x + width/2, y + height/2), mirrored into a right-handed frame: highD's image axes
  put y downward, so y and yVelocity are negated (else every left would read right: a
  vehicle driving toward +x turns left toward smaller image y); t = frame / ``frameRate`` of
  the recording meta (25 Hz when the meta file is absent, with a warning); class from
  ``tracksMeta.class``.
  Episode: ``highD_NN``.
* **NGSIM** (US-101, I-80, Lankershim, Peachtree trajectory tables; CSV with a header, or the
  original whitespace-separated ``.txt`` without one): ``Vehicle_ID``, ``Frame_ID``,
  ``Global_Time`` [ms], ``Local_X``, ``Local_Y`` [ft], ``v_Class`` (1 motorcycle, 2 auto,
  3 truck), ``Lane_ID`` (the ``.txt``'s fields separated by any run of blanks). Feet become
  metres (× 0.3048); ``v_Vel`` is a speed without direction, so velocities are left to be
  derived from positions. Episode: the stem, one per
  ``Location`` when the table has that column. Column names in any case: data.transportation.gov's
  API exports the table as ``vehicle_id, frame_id, ..., location``.
* anything else: the generic tracks CSV of ``stylepredict.tracks.read_csv_raw``.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import polars as pl

from stylepredict.errors import TracksError
from stylepredict.ingest.errors import DatasetFormatError, InvalidTracksError
from stylepredict.ingest.results import IngestResult
from stylepredict.tracks import (
    DEFAULT_MAX_GAP_S,
    DEFAULT_RATE_HZ,
    DropReport,
    EpisodeMeta,
    OnInvalid,
    content_hash,
    dataset_layout,
    drop_repeated_rows,
    read_csv_raw,
    resample_with_origins,
    row_too_long,
    row_too_short,
    validate_tracks,
)
from stylepredict.tracks.csv_rows import MORE_FIELDS

FEET = 0.3048  # [m/ft]
HIGHD_DEFAULT_RATE = 25.0  # [Hz] highD's recording rate (its paper, Krajewski et al. 2018)
NGSIM_COLUMNS = (
    "Vehicle_ID",
    "Frame_ID",
    "Total_Frames",
    "Global_Time",
    "Local_X",
    "Local_Y",
    "Global_X",
    "Global_Y",
    "v_Length",
    "v_Width",
    "v_Class",
    "v_Vel",
    "v_Acc",
    "Lane_ID",
    "Preceding",
    "Following",
    "Space_Headway",
    "Time_Headway",
)
NGSIM_CLASSES = {1: "motorcycle", 2: "car", 3: "truck"}
NGSIM_FRAME_MS = 100.0  # [ms] NGSIM's frames: 10 Hz from each recording period's start
NGSIM_PERIOD_GAP_S = 60.0  # [s] frame clocks this far apart are two recording periods
# the fields read as integers (ids, the clock in ms, codes): a fraction or an infinity is an error
_NGSIM_INTEGERS = frozenset({"Vehicle_ID", "Frame_ID", "Global_Time", "v_Class", "Lane_ID"})


@dataclass
class DatasetTable:
    """Raw observations of one dataset file: RAW_SCHEMA columns, one or more episodes."""

    raw: pl.DataFrame
    kind: str
    warnings: list[str]


_BOM = b"\xef\xbb\xbf"  # UTF-8's byte-order mark, as some editors start a file with
GZIP_MAGIC = b"\x1f\x8b"  # the first bytes of a gzip file (RFC 1952)


def gzip_error(path: Path) -> DatasetFormatError:
    """The error for a gzip-compressed table: the readers take the text (``gunzip`` it)."""
    how = (
        f"gunzip -k {path.name}"
        if path.suffix.lower() == ".gz"
        else f"gzip -dc {path.name} > {path.stem}_text{path.suffix}"
    )
    what = (
        "logs and tables are read uncompressed"
        if ".csv" not in path.name.lower()
        else ("tables are read as text")
    )
    return DatasetFormatError(
        f"the file is gzip-compressed, and {what}: decompress it first ({how})",
        file=str(path),
    )


def _header(path: Path, skip_blank: bool = False) -> list[str]:
    """The first line's fields (``skip_blank``: the first line that is not blank)."""
    with open(path, "rb") as fh:
        first, line_no = fh.readline(1 << 16), 1
        while skip_blank and first and not first.removeprefix(_BOM).strip():
            first, line_no = fh.readline(1 << 16), line_no + 1
    if line_no == 1 and first.startswith(GZIP_MAGIC):
        raise gzip_error(path)
    try:
        line = first.removeprefix(_BOM).decode("utf-8").strip()
    except UnicodeDecodeError as exc:
        raise DatasetFormatError(
            f"not a text table (bad UTF-8 in line {line_no})", file=str(path)
        ) from exc
    if "," in line:  # (a header quoted by R's write.csv and the like: polars unquotes it too)
        return [c.strip().strip('"').strip() for c in line.split(",")]
    return line.split()


def _read(path: Path, **kw: object) -> pl.DataFrame:
    """A dataset's CSV, each column's type inferred from its first 10,000 rows, or from all of
    them where those do not hold (a column written ``0`` for its first 10,000 rows and
    ``45.27`` later is a number column, not a parse error), and
    blanks around the header's names dropped (``Vehicle_ID, Frame_ID``, as the layout test
    reads them)."""
    try:
        try:  # the first 10,000 rows' types, and all rows' where those do not hold (5-8x slower)
            df = pl.read_csv(path, infer_schema_length=10000, **kw)  # type: ignore[arg-type]
        except pl.exceptions.ComputeError as exc:
            if MORE_FIELDS in str(exc):
                raise  # a row longer than the header: no type inference reads it
            df = pl.read_csv(path, infer_schema_length=None, **kw)  # type: ignore[arg-type]
    except (pl.exceptions.PolarsError, OSError, UnicodeDecodeError) as exc:
        # polars' error for a row with more fields than the header names no row
        if (long := row_too_long(exc, path)) is not None:
            raise DatasetFormatError(long.reason, file=str(path), message_index=long.row) from exc
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DatasetFormatError(f"cannot read the table: {msg}", file=str(path)) from exc
    # a row with fewer fields, which polars pads with nulls: a cut last row, or one inside
    if (short := row_too_short(path, df, df.width)) is not None:
        raise DatasetFormatError(
            short.reason, file=str(path), message_index=short.row, field=short.field
        )
    stripped = [c.strip() for c in df.columns]
    if twice := sorted(n for n, k in Counter(stripped).items() if k > 1):
        raise DatasetFormatError(f"column {twice[0]!r} is in the header twice", file=str(path))
    names = {c: n for c, n in zip(df.columns, stripped, strict=True) if c != n}
    return df.rename(names) if names else df


def _numeric(df: pl.DataFrame, cols: Mapping[str, pl.DataType], path: Path) -> pl.DataFrame:
    """Cast columns, naming the first row and column that is not a number."""
    for col, dtype in cols.items():
        if col not in df.columns:
            raise DatasetFormatError(f"missing column {col!r}", file=str(path), field=col)
        src = df[col]
        if src.dtype == pl.String:  # a number column with a bad cell, or blanks around cells
            src = src.str.strip_chars()
            if dtype.is_integer():  # (so that "5.0" reads as a number does)
                src = src.cast(pl.Float64, strict=False)
        cast = src.cast(dtype, strict=False)
        bad = cast.is_null() & df[col].is_not_null()
        if dtype.is_integer() and src.dtype.is_float():  # 5.7 is no id (the cast truncates)
            bad = bad | (src != src.round()).fill_null(False)
        if bad.any():
            row = int(bad.arg_max() or 0)
            units = row == 0 and not any(ch.isdigit() for ch in str(df[col][row]))
            raise DatasetFormatError(
                f"value {df[col][row]!r} is not "
                + ("an integer" if dtype.is_integer() else "a number")
                + (" (a row of units under the header? remove it)" if units else ""),
                file=str(path),
                message_index=row,
                field=col,
            )
        df = df.with_columns(cast.alias(col))
    return df


def _require(df: pl.DataFrame, cols: tuple[str, ...], path: Path) -> None:
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise DatasetFormatError(f"missing column(s) {missing}", file=str(path), field=missing[0])


def read_argoverse_forecasting(path: Path) -> DatasetTable:
    """Argoverse 1 motion-forecasting sequence CSV (see the module docstring)."""
    df = _read(path, schema_overrides={"TRACK_ID": pl.String})
    _require(df, ("TIMESTAMP", "TRACK_ID", "OBJECT_TYPE", "X", "Y"), path)
    df = _numeric(df, {"TIMESTAMP": pl.Float64(), "X": pl.Float64(), "Y": pl.Float64()}, path)
    raw = df.select(
        pl.lit(path.stem).alias("episode_id"),
        pl.col("TRACK_ID").alias("agent_id"),
        pl.col("TIMESTAMP").alias("t"),
        pl.col("X").alias("x"),
        pl.col("Y").alias("y"),
        pl.when(pl.col("OBJECT_TYPE").is_in(["AV", "AGENT"]))
        .then(pl.lit("car"))
        .otherwise(pl.lit("unknown"))
        .alias("agent_type"),
    )
    return DatasetTable(raw, "argoverse1_forecasting", [])


def read_argoverse_tracking(path: Path) -> DatasetTable:
    """Argoverse 1 tracking annotations exported as CSV (see the module docstring)."""
    from stylepredict.ingest.adapters import normalise_agent_type

    df = _read(path, schema_overrides={"TRACK_UUID": pl.String, "TRACK_ID": pl.String})
    id_col = "TRACK_UUID" if "TRACK_UUID" in df.columns else "TRACK_ID"
    _require(df, ("TIMESTAMP", id_col, "X", "Y"), path)
    df = _numeric(df, {"TIMESTAMP": pl.Int64(), "X": pl.Float64(), "Y": pl.Float64()}, path)
    cls = next((c for c in ("LABEL_CLASS", "OBJECT_CLASS") if c in df.columns), None)
    types = (
        pl.col(cls).map_elements(normalise_agent_type, return_dtype=pl.String)
        if cls
        else pl.lit("unknown")
    )
    raw = df.select(
        pl.lit(path.stem).alias("episode_id"),
        pl.col(id_col).alias("agent_id"),
        ((pl.col("TIMESTAMP") - pl.col("TIMESTAMP").min()).cast(pl.Float64) / 1e9).alias("t"),
        pl.col("X").alias("x"),
        pl.col("Y").alias("y"),
        types.alias("agent_type"),
    )
    return DatasetTable(raw, "argoverse1_tracking", [])


def read_interaction(path: Path) -> DatasetTable:
    """INTERACTION ``vehicle_tracks_*.csv`` / ``pedestrian_tracks_*.csv``."""
    from stylepredict.ingest.adapters import normalise_agent_type

    df = _read(path, schema_overrides={"track_id": pl.String})
    _require(df, ("track_id", "frame_id", "timestamp_ms", "agent_type", "x", "y"), path)
    num: dict[str, pl.DataType] = {"timestamp_ms": pl.Int64(), "x": pl.Float64(), "y": pl.Float64()}
    for c in ("vx", "vy"):
        if c in df.columns:
            num[c] = pl.Float64()
    if "case_id" in df.columns:  # the prediction files' cases, written 1.0, 2.0, ...
        num["case_id"] = pl.Int64()
    df = _numeric(df, num, path)
    name = f"{path.parent.name}_{path.stem}" if path.parent.name else path.stem
    episode = pl.lit(name)
    if "case_id" in df.columns:
        # each case numbers its tracks from 1 and its clock from 100 ms again: one episode each
        blank_line = df.select(pl.all_horizontal(pl.all().is_null())).to_series()
        if (blank := df["case_id"].is_null() & ~blank_line).any():  # (a blank line: all null)
            raise DatasetFormatError(
                "case_id is empty: the row's case cannot be told",
                file=str(path),
                message_index=int(blank.arg_max() or 0),
                field="case_id",
            )
        episode = pl.concat_str([pl.lit(f"{name}_case"), pl.col("case_id").cast(pl.String)])
    raw = df.select(
        episode.alias("episode_id"),
        pl.col("track_id").alias("agent_id"),
        (pl.col("timestamp_ms").cast(pl.Float64) / 1000.0).alias("t"),
        pl.col("x"),
        pl.col("y"),
        *(pl.col(c) for c in ("vx", "vy") if c in df.columns),
        pl.col("agent_type")
        .cast(pl.String)
        .map_elements(normalise_agent_type, return_dtype=pl.String)
        .alias("agent_type"),
    )
    return DatasetTable(raw, "interaction", [])


_HIGHD_STEM = re.compile(r"^(\d+)_tracks$")


def read_highd(path: Path) -> DatasetTable:
    """highD ``NN_tracks.csv`` with its meta files (see the module docstring)."""
    m = _HIGHD_STEM.match(path.stem)
    prefix = m.group(1) if m else path.stem.split("_")[0]
    warnings: list[str] = []
    df = _read(path)
    _require(df, ("frame", "id", "x", "y", "width", "height", "laneId"), path)
    num: dict[str, pl.DataType] = {c: pl.Float64() for c in ("x", "y", "width", "height")}
    num.update({"frame": pl.Int64(), "id": pl.Int64(), "laneId": pl.Int64()})
    for c in ("xVelocity", "yVelocity"):
        if c in df.columns:
            num[c] = pl.Float64()
    df = _numeric(df, num, path)
    rate = HIGHD_DEFAULT_RATE
    rec = path.with_name(f"{prefix}_recordingMeta.csv")
    if rec.exists():
        meta = _numeric(_read(rec), {"frameRate": pl.Float64()}, rec)
        rate = float(meta["frameRate"][0])
        if not rate > 0:
            raise DatasetFormatError(
                f"frameRate {rate} is not positive", file=str(rec), field="frameRate"
            )
    else:
        warnings.append(f"{path}: no {rec.name} beside it; assuming {HIGHD_DEFAULT_RATE} Hz")
    classes = None
    tmeta = path.with_name(f"{prefix}_tracksMeta.csv")
    if tmeta.exists():
        tm = _read(tmeta)
        _require(tm, ("id", "class"), tmeta)
        tm = _numeric(tm, {"id": pl.Int64()}, tmeta)
        classes = tm.select(
            pl.col("id"),
            pl.col("class").cast(pl.String).str.to_lowercase().alias("agent_type"),
        )
    out = df.select(
        pl.lit(f"highD_{prefix}").alias("episode_id"),
        pl.col("id"),
        (pl.col("frame").cast(pl.Float64) / rate).alias("t"),
        (pl.col("x") + pl.col("width") / 2).alias("x"),
        # the image frame's y points down: mirrored, so that left is left (module docstring)
        (-(pl.col("y") + pl.col("height") / 2)).alias("y"),
        *(
            (sign * pl.col(src)).alias(dst)
            for src, dst, sign in (("xVelocity", "vx", 1.0), ("yVelocity", "vy", -1.0))
            if src in df.columns
        ),
        pl.col("laneId").cast(pl.Int16).alias("lane"),
    )
    if classes is not None:
        out = out.join(classes, on="id", how="left").with_columns(
            pl.when(pl.col("agent_type").is_in(["car", "truck", "bus"]))
            .then(pl.col("agent_type"))
            .otherwise(pl.lit("unknown"))
            .alias("agent_type")
        )
    out = out.with_columns(pl.col("id").cast(pl.String).alias("agent_id")).drop("id")
    return DatasetTable(out, "highd", warnings)


def _read_ngsim_txt(path: Path) -> pl.DataFrame:
    """NGSIM's original headerless ``.txt``: fields separated by runs of blanks (spaces or tabs,
    as many as its right-aligned columns leave), the first 18 of every non-blank line as
    numbers; a line with fewer fields, or a field that is not a number, is an error naming it."""
    try:
        lines = pl.read_csv(
            path,
            has_header=False,
            separator="\x1f",  # a byte no text table holds: one field per line
            quote_char=None,
            new_columns=["line"],
            schema_overrides={"line": pl.String},
        )
    except (pl.exceptions.PolarsError, OSError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DatasetFormatError(f"cannot read the NGSIM table: {msg}", file=str(path)) from exc
    fields = (
        lines.with_row_index("line_no", offset=1)
        .with_columns(
            pl.col("line")
            .str.replace_all(r"[\t\r\f\v]", " ")  # every blank a space (a CRLF line's \r too)
            .str.split(" ")
            .list.eval(pl.element().filter(pl.element() != ""))
        )
        .filter(pl.col("line").list.len() > 0)
    )
    if fields.height == 0:
        raise DatasetFormatError("the NGSIM table has no rows", file=str(path))
    line_no = fields["line_no"]
    n = fields["line"].list.len()
    if (short := n < len(NGSIM_COLUMNS)).any():
        k = int(short.arg_max() or 0)
        raise DatasetFormatError(
            f"line {line_no[k]} has {n[k]} fields; the NGSIM table has {len(NGSIM_COLUMNS)}",
            file=str(path),
        )
    text = fields.select(pl.col("line").list.get(i).alias(c) for i, c in enumerate(NGSIM_COLUMNS))
    df = text.select(pl.all().cast(pl.Float64, strict=False))  # as a CSV's inferred numbers
    for c in NGSIM_COLUMNS:
        bad, kind = df[c].is_null(), "a number"
        if c in _NGSIM_INTEGERS and not bad.any():
            v = df[c]
            bad, kind = ~v.is_finite() | (v != v.round()) | (v.abs() >= 2.0**63), "an integer"
        if bad.any():
            k = int(bad.arg_max() or 0)
            raise DatasetFormatError(
                f"line {line_no[k]}: value {text[c][k]!r} is not {kind}",
                file=str(path),
                field=c,
            )
    return df


def _ngsim_periods(df: pl.DataFrame, path: Path) -> pl.DataFrame:
    """Number the recording periods of each ``_location`` (``_period`` from 1, ``_periods``).

    NGSIM's frames count at 10 Hz from the start of each recording period, so within one
    period ``Global_Time − 100 ms · Frame_ID`` is one constant, and a file that holds several
    periods of one location (data.transportation.gov's export holds US-101's three, each with
    vehicle ids from 1 again) has one such constant per period. Constants less than
    ``NGSIM_PERIOD_GAP_S`` apart are one period (a clock that wanders by a few seconds). A row
    without a ``Frame_ID`` or ``Global_Time`` belongs to its location's period when it has
    one; where it has several, its period cannot be told, and it is an error naming the row.

    Raises:
        DatasetFormatError: a row without a frame or time in a location of several periods.
    """
    offset = (
        ((pl.col("Global_Time").cast(pl.Float64) - NGSIM_FRAME_MS * pl.col("Frame_ID")) / 1000.0)
        .round(0)
        .alias("_offset")
    )
    df = df.with_columns(offset)
    periods = (
        df.select("_location", "_offset")
        .drop_nulls()
        .unique()
        .sort("_location", "_offset")
        .with_columns(
            (pl.col("_offset").diff().over("_location").fill_null(math.inf) > NGSIM_PERIOD_GAP_S)
            .cum_sum()
            .over("_location")
            .cast(pl.Int64)
            .alias("_period")
        )
        .with_columns(pl.col("_period").max().over("_location").alias("_periods"))
    )
    out = df.join(periods, on=["_location", "_offset"], how="left", maintain_order="left")
    unknown = out["_period"].is_null()
    if unknown.any():
        counts = periods.group_by("_location").agg(pl.col("_periods").first())
        out = out.drop("_periods").join(counts, on="_location", how="left", maintain_order="left")
        several = (unknown & (out["_periods"] > 1).fill_null(False)).to_numpy()
        if several.any():
            row = int(several.argmax())
            field = "Frame_ID" if out["Frame_ID"][row] is None else "Global_Time"
            raise DatasetFormatError(
                f"{field} is empty, and the file holds several recording periods of "
                f"{out['_location'][row]}: the row's period cannot be told",
                file=str(path),
                message_index=row,
                field=field,
            )
        out = out.with_columns(pl.col("_period").fill_null(1), pl.col("_periods").fill_null(1))
    return out


def read_ngsim(path: Path) -> DatasetTable:
    """NGSIM trajectory table, CSV with header or the original headerless ``.txt``."""
    head = _header(path)
    if "vehicle_id" in {c.lower() for c in head}:
        df = _read(path)
        names = {c.lower(): c for c in (*NGSIM_COLUMNS, "Location")}
        spelled: dict[str, list[str]] = {}
        for c in df.columns:
            if c.lower() in names:
                spelled.setdefault(names[c.lower()], []).append(c)
        for field, found in spelled.items():
            if len(found) > 1:
                raise DatasetFormatError(
                    f"columns {', '.join(map(repr, found))} are one NGSIM field in different "
                    "case: keep one",
                    file=str(path),
                    field=field,
                )
        df = df.rename({found[0]: field for field, found in spelled.items()})
    else:
        df = _read_ngsim_txt(path)
    _require(df, ("Vehicle_ID", "Frame_ID", "Global_Time", "Local_X", "Local_Y"), path)
    num: dict[str, pl.DataType] = {
        "Vehicle_ID": pl.Int64(),
        "Frame_ID": pl.Float64(),
        "Global_Time": pl.Int64(),
        "Local_X": pl.Float64(),
        "Local_Y": pl.Float64(),
    }
    for c in ("v_Class", "Lane_ID"):
        if c in df.columns:
            num[c] = pl.Int64()
    df = _numeric(df, num, path)
    location = (
        pl.concat_str([pl.lit(path.stem + "_"), pl.col("Location").cast(pl.String)])
        if "Location" in df.columns
        else pl.lit(path.stem)
    )
    df = _ngsim_periods(df.with_columns(location.alias("_location")), path)
    episode = (
        pl.when(pl.col("_periods") > 1)
        .then(pl.concat_str([pl.col("_location"), pl.lit("_p"), pl.col("_period").cast(pl.String)]))
        .otherwise(pl.col("_location"))
    )
    cls = (
        pl.col("v_Class").replace_strict(NGSIM_CLASSES, default="unknown", return_dtype=pl.String)
        if "v_Class" in df.columns
        else pl.lit("unknown")
    )
    lane = (
        pl.when(pl.col("Lane_ID") > 0).then(pl.col("Lane_ID")).otherwise(None).cast(pl.Int16)
        if "Lane_ID" in df.columns
        else pl.lit(None, dtype=pl.Int16)
    )
    raw = df.select(
        episode.alias("episode_id"),
        pl.col("Vehicle_ID").cast(pl.String).alias("agent_id"),
        ((pl.col("Global_Time") - pl.col("Global_Time").min()).cast(pl.Float64) / 1000.0).alias(
            "t"
        ),
        (pl.col("Local_X") * FEET).alias("x"),
        (pl.col("Local_Y") * FEET).alias("y"),
        cls.alias("agent_type"),
        lane.alias("lane"),
    )
    return DatasetTable(raw, "ngsim", [])


def detect(path: Path) -> str:
    """Which reader fits the file's header: a kind name, ``generic`` for anything else."""
    head = _header(path)
    if (kind := dataset_layout(head)) is not None:
        return kind
    if path.suffix.lower() == ".txt":  # NGSIM's own .txt: no header, blank lines allowed
        row = head or _header(path, skip_blank=True)
        if len(row) >= len(NGSIM_COLUMNS) and all(_is_number(p) for p in row):
            return "ngsim"
    return "generic"


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


READERS = {
    "argoverse1_forecasting": read_argoverse_forecasting,
    "argoverse1_tracking": read_argoverse_tracking,
    "interaction": read_interaction,
    "highd": read_highd,
    "ngsim": read_ngsim,
}


def ingest_dataset(
    path: Path,
    *,
    rate: float = DEFAULT_RATE_HZ,
    max_gap: float = DEFAULT_MAX_GAP_S,
    on_invalid: OnInvalid = "raise",
    min_agents: int = 2,
) -> IngestResult:
    """Read a dataset file into an ``IngestResult`` (see ``ingest_file``).

    Raises:
        DatasetFormatError: missing columns or non-numeric values (row and column named).
        InvalidTracksError: the observations break the tracks rules.
    """
    kind = detect(path)
    file = str(path)
    if kind == "highd_meta":
        raise DatasetFormatError(
            "this is a highD meta file; ingest the NN_tracks.csv beside it", file=file
        )
    report = DropReport()
    warnings: list[str] = []
    try:
        if kind == "generic":
            raw = read_csv_raw(path, rate=rate)
        else:
            table = READERS[kind](path)
            raw, warnings = table.raw, table.warnings
        if raw.height == 0:
            raise DatasetFormatError("the table has no rows", file=file)
        # a table's row order carries no meaning (as for the generic CSV): sort it, stably;
        # a row repeated whole says nothing new and is dropped, counted (rows of one agent
        # and time that differ are still an error)
        raw = drop_repeated_rows(raw, file, report)
        warnings = [*warnings, *report.details]
        raw = raw.sort("episode_id", "agent_id", "t", maintain_order=True, nulls_last=True)
        from stylepredict.tracks.plausibility import check_observations

        checked = check_observations(raw, file=file, topic=kind)
        raw = checked.frame
        report.add("implausible samples", checked.dropped, checked.warning or None)
        warnings = [*warnings, checked.warning] if checked.warning else warnings
        # and where each episode's t = 0 lies on the reader's clock
        tracks, rep, first = resample_with_origins(
            raw, rate=rate, max_gap=max_gap, source=file, on_invalid=on_invalid
        )
        report.merge(rep)
        tracks, rep = validate_tracks(
            tracks, source=file, on_invalid=on_invalid, min_agents=min_agents
        )
        report.merge(rep)
    except TracksError as exc:
        raise InvalidTracksError(str(exc)) from exc
    digest = content_hash(path)
    episodes = [
        EpisodeMeta(
            episode_id=ep,
            rate_hz=rate,
            source_file=file,
            topic=kind,
            content_hash=digest,
            extra={"dataset": kind, "t0_s": first.get(ep, 0.0)},
        )
        for ep in tracks["episode_id"].unique(maintain_order=True).to_list()
    ]
    return IngestResult(tracks, episodes, report, warnings)
