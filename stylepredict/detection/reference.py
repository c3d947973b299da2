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
- ``lane_column_references``: from any tracks with lane ids (NGSIM ``Lane_ID``, highD
  ``laneId``): every change of lane id, a flicker on the line one change, and one that ends
  where it began (jitter) ambiguous.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import polars as pl

from stylepredict.detection.schema import (
    DIRECTIONS,
    EVENT_STYLES,
    LANE_CHANGE,
    OVERSPEEDING,
    OVERTAKING,
    WEAVING,
    shift_by_origin,
)
from stylepredict.detection.scoring import DEFAULT_PAD_S, REFERENCE_SCHEMA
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


#: Column aliases of ``read_references`` (names compared in lower case). Where several
#: aliases of one field are present, the field's own names (``REFERENCE_NAMES``) win; any
#: other choice is refused as ambiguous.
REFERENCE_ALIASES: dict[str, tuple[str, ...]] = {
    "episode_id": CSV_ALIASES["episode_id"],
    "agent_id": CSV_ALIASES["agent_id"],
    "t_ref": ("t_cross", "t_ref", "t", "time", "timestamp"),
    "t_start": ("t_start", "start_t", "start"),
    "t_end": ("t_end", "end_t", "end"),
    "style": ("style", "maneuver", "event"),
    "confirmed": ("confirmed",),
    "direction": ("direction", "side"),
}
REFERENCE_NAMES: dict[str, tuple[str, ...]] = {
    "episode_id": ("episode_id",),
    "agent_id": ("agent_id",),
    "t_ref": ("t_cross", "t_ref"),
    "t_start": ("t_start",),
    "t_end": ("t_end",),
    "style": ("style",),
    "confirmed": ("confirmed",),
    "direction": ("direction",),
}
TRUE_WORDS = ("true", "1", "yes", "y", "t")
FALSE_WORDS = ("false", "0", "no", "n", "f")


def _read_table(path: Path, n_rows: int | None = None) -> pl.DataFrame:
    """A CSV (every column as text) or Parquet file, with a one-line error naming it."""
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            return pl.read_parquet(path, n_rows=n_rows)
        return pl.read_csv(path, n_rows=n_rows, infer_schema=False)
    except (OSError, pl.exceptions.PolarsError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read reference events: {_first_line(exc)}") from exc


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _reference_columns(path: Path, columns: list[str]) -> dict[str, str]:
    """Which column of the file gives each field (see ``REFERENCE_ALIASES``)."""
    lower: dict[str, str] = {}
    for c in columns:
        key = c.lower().strip()
        if key in lower:
            raise ConfigError(
                f"{path}: columns {lower[key]!r} and {c!r} differ only in case: rename one"
            )
        lower[key] = c
    found: dict[str, str] = {}
    for field, aliases in REFERENCE_ALIASES.items():
        present = [a for a in aliases if a in lower]
        own = [a for a in present if a in REFERENCE_NAMES[field]]
        if len(present) == 1 or len(own) == 1:
            found[field] = lower[(own or present)[0]]
        elif present:
            names = " and ".join(repr(lower[a]) for a in present)
            raise ConfigError(
                f"{path}: columns {names} could each be the {field}: keep one, or name it "
                f"{REFERENCE_NAMES[field][0]}"
            )
    for need in ("agent_id", "t_ref"):
        if need not in found:
            names = ", ".join(REFERENCE_ALIASES[need])
            raise ConfigError(f"{path}: reference events lack a column {need} (one of {names})")
    return found


def read_references(
    path: str | Path, *, default_episode: str | None = None, with_rows: bool = False
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """Reference events to score detections against, from a user's CSV or Parquet file.

    One row per reference event. Columns (names in any case; ``REFERENCE_ALIASES``; other
    columns are ignored):

    - ``episode_id`` and ``agent_id``, as in the tracks (ids as written: ``007`` stays
      ``007``); without an episode column every row is of ``default_episode``;
    - the event's moment: ``t_cross`` (a lane-boundary crossing), ``t_ref`` or ``t`` [s], on
      the clock of the events that ``stylepredict detect`` writes for the same input (the
      input's own ``t`` for a tracks CSV or Parquet);
    - optional ``t_start`` and ``t_end`` [s]: the event's span (default, and where a cell is
      empty: the moment itself); the scoring window is the span ± 2 s
      (``scoring.DEFAULT_PAD_S``);
    - optional ``style``: one of ``EVENT_STYLES`` (default, and where a cell is empty:
      ``lane_change``);
    - optional ``confirmed``: true/false (default true); unconfirmed rows are *ambiguous*,
      neither a miss nor a false alarm (``score_events(ambiguous=...)``);
    - optional ``direction``: ``left`` or ``right`` (or empty), scored as the direction
      agreement of the matched detections.

    Rows whose every field above is empty (a trailing blank line) are skipped.

    Args:
        path: the file (``.parquet``/``.pq`` read as Parquet, anything else as CSV).
        default_episode: the episode of every row of a file without an episode column.
        with_rows: add a column ``row``, each event's 1-based data row in the file (for
            messages).

    Returns:
        ``(confirmed, ambiguous)``, both ``REFERENCE_SCHEMA`` tables with ``direction``
        (null where not given) and, with ``with_rows``, ``row``.

    Raises:
        ConfigError: an unreadable file, a missing or ambiguous column, or a bad value (the
            message names the file, the row and the field).
    """
    path = Path(path)
    raw = _read_table(path)
    found = _reference_columns(path, raw.columns)
    if "episode_id" not in found and default_episode is None:
        raise ConfigError(
            f"{path}: reference events lack an episode_id column, and the tracks hold more "
            "than one episode"
        )
    try:
        raw = raw.select(pl.col(c).cast(pl.String) for c in found.values())
    except pl.exceptions.PolarsError as exc:
        raise ConfigError(
            f"{path}: reference columns must be text or numbers: {_first_line(exc)}"
        ) from exc
    cells = {
        f: [("" if v is None else v.strip()) for v in raw[c].to_list()] for f, c in found.items()
    }
    filled = [i for i in range(raw.height) if any(col[i] for col in cells.values())]
    rows = np.asarray(filled, dtype=np.int64)

    def text(field: str, default: str) -> list[str]:
        col = cells.get(field)
        return [default] * rows.size if col is None else [col[i] or default for i in filled]

    def number(field: str, fallback: np.ndarray | None) -> np.ndarray:
        col = cells.get(field)
        if col is None:
            assert fallback is not None
            return fallback.copy()
        out = np.empty(rows.size)
        for k, i in enumerate(filled):
            v = col[i]
            if not v and fallback is not None:
                out[k] = fallback[k]
                continue
            try:
                out[k] = float(v) if v else math.nan
            except ValueError:
                out[k] = math.nan
            if not math.isfinite(out[k]):
                raise ConfigError(
                    f"{path}: row {i + 1}: field {found[field]!r} must be a finite time in "
                    f"seconds, got {v!r}"
                )
        return out

    episodes = text("episode_id", default_episode or "")
    agents = text("agent_id", "")
    for k, (ep, ag) in enumerate(zip(episodes, agents, strict=True)):
        if not ep or not ag:
            field = found["episode_id" if not ep else "agent_id"]
            raise ConfigError(f"{path}: row {rows[k] + 1}: field {field!r} is empty")
    t_ref = number("t_ref", None)
    t_start = number("t_start", t_ref)
    t_end = number("t_end", t_ref)
    for k in np.flatnonzero(t_start > t_end)[:1]:
        raise ConfigError(
            f"{path}: row {rows[k] + 1}: t_start {t_start[k]:g} s lies after t_end {t_end[k]:g} s"
        )
    styles = [s.lower() for s in text("style", LANE_CHANGE)]
    for k, style in enumerate(styles):
        if style not in EVENT_STYLES:
            raise ConfigError(
                f"{path}: row {rows[k] + 1}: field {found['style']!r}: unknown style "
                f"{style!r} (one of {', '.join(EVENT_STYLES)})"
            )
    confirmed = np.ones(rows.size, dtype=bool)
    for k, v in enumerate(text("confirmed", "true")):
        if v.lower() in TRUE_WORDS:
            continue
        if v.lower() in FALSE_WORDS:
            confirmed[k] = False
            continue
        raise ConfigError(
            f"{path}: row {rows[k] + 1}: field {found['confirmed']!r} must be true or "
            f"false, got {v!r}"
        )
    directions = [d.lower() or None for d in text("direction", "")]
    for k, d in enumerate(directions):
        if d is not None and d not in DIRECTIONS:
            raise ConfigError(
                f"{path}: row {rows[k] + 1}: field {found['direction']!r} must be left or "
                f"right, got {d!r}"
            )
    refs = pl.DataFrame(
        {
            "episode_id": episodes,
            "agent_id": agents,
            "style": styles,
            "t_ref": t_ref,
            "t_start": t_start,
            "t_end": t_end,
            "direction": directions,
        },
        schema={**REFERENCE_SCHEMA, "direction": pl.String()},
    )
    if with_rows:
        refs = refs.with_columns(pl.Series("row", rows + 1, dtype=pl.Int64))
    keep = pl.Series(confirmed)
    return refs.filter(keep), refs.filter(~keep)


def unmatched_references(references: pl.DataFrame, tracks: pl.DataFrame) -> pl.DataFrame:
    """The reference rows whose (episode, agent) has no track in ``tracks``."""
    present = tracks.select(
        pl.col("episode_id").cast(pl.String), pl.col("agent_id").cast(pl.String)
    ).unique()
    return references.join(present, on=["episode_id", "agent_id"], how="anti")


def references_off_their_tracks(
    references: pl.DataFrame, tracks: pl.DataFrame, pad_s: float = DEFAULT_PAD_S
) -> pl.DataFrame:
    """The reference rows whose scoring window (``[t_start − pad_s, t_end + pad_s]``) holds no
    frame of their agent's track: times on another clock, or in another unit."""
    spans = tracks.group_by(
        pl.col("episode_id").cast(pl.String), pl.col("agent_id").cast(pl.String)
    ).agg(pl.col("t").min().alias("_first"), pl.col("t").max().alias("_last"))
    joined = references.join(spans, on=["episode_id", "agent_id"], how="left")
    off = (pl.col("t_end") + pad_s < pl.col("_first")) | (
        pl.col("t_start") - pad_s > pl.col("_last")
    )
    return joined.filter(off.fill_null(False)).drop("_first", "_last")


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
        ``overspeeding``) with ``direction``: a lane change's side (``_side``), null for the
        other styles.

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
                    "direction": _side(tr["x"].to_numpy(), tr["y"].to_numpy(), k),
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
    schema = {**REFERENCE_SCHEMA, "direction": pl.String()}
    return pl.DataFrame(rows, schema=schema)


LANE_HOLD_S = 1.0  # [s] a lane-id change undone sooner is jitter, as in the dev set's rules
SIDE_SPAN_S = 3.0  # [s] a lane-id change's side is read from the path's turn over ± this
SIDE_MIN_RAD = 0.01  # [rad] a path that turns less at the change states no side


def lane_column_references(
    tracks: pl.DataFrame, hold_s: float = LANE_HOLD_S
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """Lane changes read off the tracks' own lane ids (NGSIM's ``Lane_ID``, highD's
    ``laneId``, a simulator's lane index): the freeway definition of a lane change.

    A change of lane id between two consecutive frames of a track happens at the middle of
    the two frames. Changes of one track less than ``hold_s`` apart form a run (an id that
    flickers while the vehicle is on the line, the dev set's 1 s rule); runs of one change
    are the usual case. A run that ends in another lane than it began in is one reference,
    timed at the middle of its first and last change (``t_start = t_end = t_ref``: a window
    of ± 2 s). Ambiguous, neither a miss nor a false alarm:

    - every change of a run that ends in the lane it began in (jitter across a line);
    - a run with a change across missing frames or missing lane ids (its moment is not
      known), as one ambiguous reference.

    The side (``direction``) is the way the path turns at the change against its heading
    before and after (``_lane_change_side``: left for a move to the left of the direction of
    travel, as the detectors state it). No lane numbering is assumed.

    Args:
        tracks: tracks with a ``lane`` column (nulls allowed: frames without a lane id).
        hold_s: shortest stay in a lane [s] for the change into it to count.

    Returns:
        ``(confirmed, ambiguous)``, both ``REFERENCE_SCHEMA`` tables with ``direction``, on
        the tracks' clock.

    Raises:
        ConfigError: the tracks have no lane ids.
    """
    if "lane" not in tracks.columns or tracks["lane"].null_count() == tracks.height:
        raise ConfigError(
            "the tracks have no lane column to take lane changes from (NGSIM's Lane_ID, "
            "highD's laneId, or a lane column of the generic CSV)"
        )
    df = (
        tracks.select(
            pl.col("episode_id").cast(pl.String),
            pl.col("agent_id").cast(pl.String),
            "frame",
            "t",
            "x",
            "y",
            "lane",
        )
        .sort("episode_id", "agent_id", "frame")
        .with_columns(pl.struct("episode_id", "agent_id").rle_id().alias("track"))
    )
    track = df["track"].to_numpy()
    frame = df["frame"].to_numpy()
    t = df["t"].to_numpy()
    xy = np.column_stack([df["x"].to_numpy(), df["y"].to_numpy()])
    lane = df["lane"].fill_null(0).to_numpy().astype(np.int64)
    # the rows with a lane id: a change lies between two of them on one track
    have = np.flatnonzero(~df["lane"].is_null().to_numpy())
    a, b = have[:-1], have[1:]
    change = np.flatnonzero((track[a] == track[b]) & (lane[a] != lane[b]))
    i0, i1 = a[change], b[change]  # the rows before and after each change
    t_change = 0.5 * (t[i0] + t[i1])
    unknown = (frame[i1] - frame[i0]) != 1
    # runs: a track's changes less than hold_s apart
    starts = np.ones(len(change), dtype=bool)
    starts[1:] = (track[i0[1:]] != track[i0[:-1]]) | (t_change[1:] - t_change[:-1] >= hold_s - 1e-9)
    run = np.cumsum(starts) - 1
    first = np.flatnonzero(starts)
    last = np.r_[first[1:], len(change)] - 1
    returns = lane[i0[first]] == lane[i1[last]]
    run_unknown = np.zeros(len(first), dtype=bool)
    np.logical_or.at(run_unknown, run, unknown)
    t_run = 0.5 * (t_change[first] + t_change[last])
    jitter = np.flatnonzero(returns[run])  # every change of a run that returns
    kept = np.flatnonzero(~returns)  # runs that end in another lane
    rows = [(int(i0[first[r]]), float(t_run[r]), not bool(run_unknown[r])) for r in kept] + [
        (int(i0[j]), float(t_change[j]), False) for j in jitter
    ]
    sides = [_lane_change_side(track, t, xy, row, when) if ok else None for row, when, ok in rows]
    refs = pl.DataFrame(
        {
            "episode_id": df["episode_id"].gather([r[0] for r in rows]),
            "agent_id": df["agent_id"].gather([r[0] for r in rows]),
            "style": [LANE_CHANGE] * len(rows),
            "t_ref": [r[1] for r in rows],
            "t_start": [r[1] for r in rows],
            "t_end": [r[1] for r in rows],
            "direction": sides,
        },
        schema={**REFERENCE_SCHEMA, "direction": pl.String()},
    )
    confirmed = pl.Series([r[2] for r in rows], dtype=pl.Boolean)
    order = ["episode_id", "agent_id", "t_ref"]
    return refs.filter(confirmed).sort(order), refs.filter(~confirmed).sort(order)


def _lane_change_side(
    track: np.ndarray, t: np.ndarray, xy: np.ndarray, row: int, when: float
) -> str | None:
    """The side of a lane change at time ``when`` of the track holding ``row`` (rows sorted
    by track and time): how far the path's heading at the change (its chord over ± m / 6)
    has turned from the heading before (over [−m, −2m/3]) minus how far the heading after
    (over [2m/3, m]) turns back from it, with m = ``SIDE_SPAN_S`` or the track's margin on
    its shorter side. A move to the left turns left, then back right; a bend of the road
    adds the same turn to both terms, which the difference cancels. None where the margin
    is under a second, a position is missing, or the turn is under ``SIDE_MIN_RAD``."""
    start = int(np.searchsorted(track, track[row], "left"))
    end = int(np.searchsorted(track, track[row], "right"))
    tt = t[start:end]
    m = min(SIDE_SPAN_S, when - tt[0], tt[-1] - when)
    if m < 1.0:
        return None
    at = when + m * np.array([-1.0, -2 / 3, -1 / 6, 1 / 6, 2 / 3, 1.0])
    x = np.interp(at, tt, xy[start:end, 0])
    y = np.interp(at, tt, xy[start:end, 1])
    chords = np.column_stack([x[1::2] - x[::2], y[1::2] - y[::2]])  # before, at, after
    norm = np.hypot(chords[:, 0], chords[:, 1])
    if not (np.isfinite(norm).all() and (norm > 0).all()):
        return None
    u = chords / norm[:, None]

    def turn(p: np.ndarray, q: np.ndarray) -> float:
        return float(p[0] * q[1] - p[1] * q[0])  # sin of the angle from p to q (left +)

    swing = turn(u[0], u[1]) - turn(u[1], u[2])
    if abs(swing) < SIDE_MIN_RAD:
        return None
    return "left" if swing > 0 else "right"


def _side(x: np.ndarray, y: np.ndarray, k: int) -> str | None:
    """The side of the lane change whose lane index flips between frames ``k − 1`` and ``k``,
    read across those two frames (a wider span would take in the swing back of the
    simulator's chatter, which can follow within a second): the simulator's roads run along
    x, so a move to +y while driving to +x (or to −y driving to −x) is to the left, the left
    normal of the direction of travel, as the detectors' ``direction``."""
    lateral = float(np.sign(x[k] - x[k - 1]) * (y[k] - y[k - 1]))
    return None if lateral == 0 else ("left" if lateral > 0 else "right")
