"""Reference events to score detections against: real lane-boundary crossings and simulator truth.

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

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import polars as pl

from stylepredict.detection.schema import (
    LANE_CHANGE,
    OVERSPEEDING,
    OVERTAKING,
    WEAVING,
    shift_by_origin,
)
from stylepredict.detection.scoring import REFERENCE_SCHEMA, empty_references
from stylepredict.errors import ConfigError

CROSSING_COLUMNS = ("episode_id", "agent_id", "t_cross", "t_start", "t_end", "confirmed")


def crossing_references(path: str | Path) -> tuple[pl.DataFrame, pl.DataFrame]:
    """Confirmed and ambiguous lane-change references from a ``lane_changes.csv``.

    Args:
        path: the CSV.

    Returns:
        ``(confirmed, ambiguous)``, both ``REFERENCE_SCHEMA`` tables of style ``lane_change``.

    Raises:
        ConfigError: the file cannot be read or lacks a column.
    """
    path = Path(path)
    try:
        df = pl.read_csv(path, schema_overrides={"episode_id": pl.String, "agent_id": pl.String})
    except (OSError, pl.exceptions.PolarsError) as exc:
        raise ConfigError(f"{path}: cannot read lane changes: {exc}") from exc
    missing = [c for c in CROSSING_COLUMNS if c not in df.columns]
    if missing:
        raise ConfigError(f"{path}: lane changes lack column(s) {', '.join(missing)}")
    confirmed = df["confirmed"].cast(pl.String).str.to_lowercase().is_in(["true", "1"])
    refs = df.select(
        pl.col("episode_id").cast(pl.String),
        pl.col("agent_id").cast(pl.String),
        pl.lit(LANE_CHANGE).alias("style"),
        pl.col("t_cross").cast(pl.Float64).alias("t_ref"),
        pl.col("t_start").cast(pl.Float64),
        pl.col("t_end").cast(pl.Float64),
    )
    return refs.filter(confirmed), refs.filter(~confirmed)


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
