"""Reference events to score detections against: real lane-boundary crossings and simulator truth.

- ``read_references``: a user's reference events (CSV or Parquet: ``episode_id, agent_id,
  t_cross`` and optionally ``t_start, t_end, style, confirmed``), as ``stylepredict detect
  --references`` reads them;
- ``crossing_references``: the ``lane_changes.csv`` of a data set derived from lane geometry
  (columns ``episode_id, agent_id, t_cross, t_start, t_end, confirmed``): confirmed lane changes are
  the references (``t_ref`` = the crossing), unconfirmed lateral switches the ambiguous ones;
  its times are on the input's own axis (``references_on_tracks_axis`` moves them onto the
  tracks', whose episodes start at 0).
- ``simulator_references``: from a simulated episode's tracks (with their ``lane`` column) and its
  ground-truth maneuvers table (``stylepredict.sim.maneuvers``): every lane change at its
  lane-index flip (the middle of the two frames the index changes between), and every overtake at
  its passing moment (where x_i − x_j changes sign, interpolated); every weaving run at the middle
  of its interval and every overspeeding stretch at its onset (both as the detectors time them).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import polars as pl

from stylepredict.detection.schema import (
    EVENT_STYLES,
    LANE_CHANGE,
    OVERSPEEDING,
    OVERTAKING,
    WEAVING,
    shift_by_origin,
)
from stylepredict.detection.scoring import REFERENCE_SCHEMA, empty_references
from stylepredict.errors import ConfigError
from stylepredict.tracks.io import CSV_ALIASES

CROSSING_COLUMNS = ("episode_id", "agent_id", "t_cross", "t_start", "t_end", "confirmed")


def crossing_references(path: str | Path) -> tuple[pl.DataFrame, pl.DataFrame]:
    """Confirmed and ambiguous lane-change references from a ``lane_changes.csv``.

    The strict form of ``read_references``: every column of ``CROSSING_COLUMNS`` is required.

    Args:
        path: the CSV.

    Returns:
        ``(confirmed, ambiguous)``, both ``REFERENCE_SCHEMA`` tables of style ``lane_change``.

    Raises:
        ConfigError: the file cannot be read, lacks a column or holds a bad value.
    """
    path = Path(path)
    columns = [c.lower().strip() for c in _read_table(path, n_rows=0).columns]
    missing = [c for c in CROSSING_COLUMNS if c not in columns]
    if missing:
        raise ConfigError(f"{path}: lane changes lack column(s) {', '.join(missing)}")
    return read_references(path)


#: Column aliases of ``read_references`` (lower-cased, first match wins); ids as the tracks'.
REFERENCE_ALIASES: dict[str, tuple[str, ...]] = {
    "episode_id": CSV_ALIASES["episode_id"],
    "agent_id": CSV_ALIASES["agent_id"],
    "t_ref": ("t_cross", "t_ref", "t", "time", "timestamp"),
    "t_start": ("t_start", "start_t", "start"),
    "t_end": ("t_end", "end_t", "end"),
    "style": ("style", "maneuver", "event"),
    "confirmed": ("confirmed",),
}
TRUE_WORDS = ("true", "1", "yes", "y", "t")
FALSE_WORDS = ("false", "0", "no", "n", "f")


def _read_table(path: Path, n_rows: int | None = None) -> pl.DataFrame:
    """A CSV (every column as text) or Parquet file, with a one-line error naming it."""
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            df = pl.read_parquet(path, n_rows=n_rows)
            return df.with_columns(pl.all().cast(pl.String))
        return pl.read_csv(path, n_rows=n_rows, infer_schema=False)
    except (OSError, pl.exceptions.PolarsError, UnicodeDecodeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{path}: cannot read reference events: {first}") from exc


def read_references(
    path: str | Path, *, default_episode: str | None = None
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """Reference events to score detections against, from a user's CSV or Parquet file.

    One row per reference event. Columns (names in any case; ``REFERENCE_ALIASES``):

    - ``episode_id`` and ``agent_id``, as in the tracks (ids as written: ``007`` stays
      ``007``); without an episode column every row is of ``default_episode``;
    - the event's moment: ``t_cross`` (a lane-boundary crossing), ``t_ref`` or ``t`` [s], on
      the clock of the tracks file the events are detected on;
    - optional ``t_start`` and ``t_end`` [s]: the event's span (default: the moment itself);
      the scoring window is the span ± 2 s (``scoring.DEFAULT_PAD_S``);
    - optional ``style``: one of ``EVENT_STYLES`` (default ``lane_change``);
    - optional ``confirmed``: true/false (default true); unconfirmed rows are *ambiguous*,
      neither a miss nor a false alarm (``score_events(ambiguous=...)``).

    Args:
        path: the file (``.parquet``/``.pq`` read as Parquet, anything else as CSV).
        default_episode: the episode of every row of a file without an episode column.

    Returns:
        ``(confirmed, ambiguous)``, both ``REFERENCE_SCHEMA`` tables.

    Raises:
        ConfigError: an unreadable file, a missing column, or a bad value (the message names
            the file, the row and the field).
    """
    path = Path(path)
    raw = _read_table(path)
    lower = {c.lower().strip(): c for c in raw.columns}
    found: dict[str, str] = {}
    for canon, aliases in REFERENCE_ALIASES.items():
        for alias in aliases:
            if alias in lower and lower[alias] not in found.values():
                found[canon] = lower[alias]
                break
    for need in ("agent_id", "t_ref"):
        if need not in found:
            names = ", ".join(REFERENCE_ALIASES[need])
            raise ConfigError(f"{path}: reference events lack a column {need} (one of {names})")
    if "episode_id" not in found and default_episode is None:
        raise ConfigError(
            f"{path}: reference events lack an episode_id column, and the tracks hold more "
            "than one episode"
        )
    n = raw.height

    def text(canon: str, default: str) -> list[str]:
        col = found.get(canon)
        if col is None:
            return [default] * n
        return [("" if v is None else v.strip()) for v in raw[col].to_list()]

    def number(canon: str, fallback: np.ndarray | None) -> np.ndarray:
        col = found.get(canon)
        if col is None:
            assert fallback is not None
            return fallback.copy()
        out = np.empty(n)
        for i, value in enumerate(raw[col].to_list()):
            v = "" if value is None else value.strip()
            try:
                out[i] = float(v) if v else math.nan
            except ValueError:
                out[i] = math.nan
            if not math.isfinite(out[i]):
                raise ConfigError(
                    f"{path}: row {i + 1}: field {col!r} must be a finite time in seconds, "
                    f"got {v!r}"
                )
        return out

    episodes = text("episode_id", default_episode or "")
    agents = text("agent_id", "")
    for i, (ep, ag) in enumerate(zip(episodes, agents, strict=True)):
        if not ep or not ag:
            field = found["episode_id" if not ep else "agent_id"]
            raise ConfigError(f"{path}: row {i + 1}: field {field!r} is empty")
    t_ref = number("t_ref", None)
    t_start = number("t_start", t_ref)
    t_end = number("t_end", t_ref)
    for i in np.flatnonzero(t_start > t_end)[:1]:
        raise ConfigError(
            f"{path}: row {i + 1}: t_start {t_start[i]:g} s lies after t_end {t_end[i]:g} s"
        )
    styles = [s.lower() or LANE_CHANGE for s in text("style", LANE_CHANGE)]
    for i, s in enumerate(styles):
        if s not in EVENT_STYLES:
            raise ConfigError(
                f"{path}: row {i + 1}: field {found['style']!r}: unknown style {s!r} "
                f"(one of {', '.join(EVENT_STYLES)})"
            )
    confirmed = np.ones(n, dtype=bool)
    for i, v in enumerate(text("confirmed", "true")):
        if v.lower() in TRUE_WORDS:
            continue
        if v.lower() in FALSE_WORDS:
            confirmed[i] = False
            continue
        raise ConfigError(
            f"{path}: row {i + 1}: field {found['confirmed']!r} must be true or false, got {v!r}"
        )
    refs = pl.DataFrame(
        {
            "episode_id": episodes,
            "agent_id": agents,
            "style": styles,
            "t_ref": t_ref,
            "t_start": t_start,
            "t_end": t_end,
        },
        schema=REFERENCE_SCHEMA,
    )
    keep = pl.Series(confirmed)
    return refs.filter(keep), refs.filter(~keep)


def unmatched_references(references: pl.DataFrame, tracks: pl.DataFrame) -> pl.DataFrame:
    """The reference rows whose (episode, agent) has no track in ``tracks``."""
    present = tracks.select(
        pl.col("episode_id").cast(pl.String), pl.col("agent_id").cast(pl.String)
    ).unique()
    return references.join(present, on=["episode_id", "agent_id"], how="anti")


def references_on_tracks_axis(
    references: pl.DataFrame, origins: Mapping[str, float]
) -> pl.DataFrame:
    """References moved from the input's own time axis onto the tracks' (the reverse of
    ``on_input_axis``): ``t_ref``, ``t_start`` and ``t_end`` minus each episode's origin.

    A ``lane_changes.csv`` gives its times on the axis of the tracks file it describes; the
    tracks table counts each episode from its first frame (SPEC §1), and ``origins`` (from
    ``stylepredict.ingest.read_input``) says where that frame lies. Episodes without an origin
    are unchanged.
    """
    return shift_by_origin(references, origins, ("t_ref", "t_start", "t_end"), -1.0)


def simulator_references(tracks: pl.DataFrame, maneuvers: pl.DataFrame) -> pl.DataFrame:
    """Lane-change and overtaking references of simulated episodes.

    Args:
        tracks: the simulated tracks with their ``lane`` column.
        maneuvers: the ground-truth table (``stylepredict.sim.maneuvers.MANEUVERS_SCHEMA``).

    Returns:
        A ``REFERENCE_SCHEMA`` table (styles ``lane_change``, ``overtaking``, ``weaving``,
        ``overspeeding``).

    Raises:
        ConfigError: the tracks have no lane column.
    """
    if "lane" not in tracks.columns or tracks["lane"].null_count() == tracks.height:
        raise ConfigError("simulator references need the tracks' lane column")
    series: dict[tuple[str, str], pl.DataFrame] = {
        (str(k[0]), str(k[1])): part
        for k, part in tracks.sort("frame").group_by(["episode_id", "agent_id"])
    }
    rows: list[dict[str, object]] = []
    for m in maneuvers.iter_rows(named=True):
        key = (m["episode_id"], m["agent_id"])
        if key not in series:
            continue
        tr = series[key]
        frame = tr["frame"].to_numpy()
        t = tr["t"].to_numpy()
        inside = (frame >= m["start_frame"]) & (frame <= m["end_frame"])
        if m["style"] == "sudden_lane_change":
            lane = tr["lane"].to_numpy()
            flips = np.flatnonzero((lane[1:] != lane[:-1]) & inside[1:]) + 1
            if flips.size == 0:
                continue
            k = int(flips[0])
            rows.append(
                {
                    "episode_id": key[0],
                    "agent_id": key[1],
                    "style": LANE_CHANGE,
                    "t_ref": 0.5 * (t[k - 1] + t[k]),
                    "t_start": m["start_t"],
                    "t_end": m["end_t"],
                }
            )
        elif m["style"] in (WEAVING, OVERSPEEDING):
            t_ref = 0.5 * (m["start_t"] + m["end_t"]) if m["style"] == WEAVING else m["start_t"]
            rows.append(
                {
                    "episode_id": key[0],
                    "agent_id": key[1],
                    "style": m["style"],
                    "t_ref": t_ref,
                    "t_start": m["start_t"],
                    "t_end": m["start_t"] if m["style"] == OVERSPEEDING else m["end_t"],
                }
            )
        elif m["style"] == "overtaking" and m["other_agent_id"] is not None:
            other = series.get((m["episode_id"], m["other_agent_id"]))
            if other is None:
                continue
            joined = tr.select("frame", "t", "x").join(
                other.select("frame", pl.col("x").alias("x_other")), on="frame"
            )
            joined = joined.filter(
                (pl.col("frame") >= m["start_frame"]) & (pl.col("frame") <= m["end_frame"])
            )
            rel = (joined["x"] - joined["x_other"]).to_numpy()
            tt = joined["t"].to_numpy()
            up = np.flatnonzero((rel[:-1] <= 0) & (rel[1:] > 0))
            if up.size == 0:
                continue
            k = int(up[0])
            w = rel[k] / (rel[k] - rel[k + 1]) if rel[k] != rel[k + 1] else 0.0
            rows.append(
                {
                    "episode_id": key[0],
                    "agent_id": key[1],
                    "style": OVERTAKING,
                    "t_ref": float(tt[k] + w * (tt[k + 1] - tt[k])),
                    "t_start": m["start_t"],
                    "t_end": m["end_t"],
                }
            )
    if not rows:
        return empty_references()
    return pl.DataFrame(rows, schema=REFERENCE_SCHEMA)
