"""Live detections of a whole tracks table, and how much later they come than the offline ones.

``replay_events`` replays a tracks table through a ``Session`` frame by frame (every episode,
the CLI's defaults) and returns its events as an events table with the frame time each was
decided at (``t_fired``). ``lag_table`` pairs those with another detector's events (the offline,
centred detector): per agent and style, nearest first, one to one, within ``max_lag_s``;
``lag`` = t_causal − t_offline (the placement: positive when the causal event is placed later)
and ``delay`` = t_fired − t_causal (how long after the moment it is placed at the live
detector knows it). Scoring against reference events is ``stylepredict.detection.scoring``'s.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import polars as pl

from stylepredict.detection.schema import EVENT_STYLES, EVENTS_SCHEMA
from stylepredict.live.behavior import Detector, Event
from stylepredict.live.engine import LiveParams, Session
from stylepredict.live.replay import tracks_frames
from stylepredict.tracks import DEFAULT_RATE_HZ

DEFAULT_MAX_LAG_S = 3.0  # [s] a causal and an offline event further apart are not the same one
LAG_SCHEMA: dict[str, pl.DataType] = {
    "episode_id": pl.String(),
    "agent_id": pl.String(),
    "style": pl.String(),
    "t_offline": pl.Float64(),
    "t_causal": pl.Float64(),
    "lag": pl.Float64(),
    "delay": pl.Float64(),
}


def events_table(events: Sequence[Event]) -> pl.DataFrame:
    """Live events as an events table (``stylepredict.detection.schema``) plus ``t_fired``."""
    rows = [
        {
            "episode_id": e.episode_id, "agent_id": e.agent_id, "style": e.style, "t": e.t,
            "t_start": e.t_start, "t_end": e.t_end, "score": e.score,
            "direction": e.direction or None, "detector": e.detector,
            "other_agent_id": e.other_agent_id or None, "t_fired": e.t_fired,
        }
        for e in events
    ]  # fmt: skip
    schema = {**EVENTS_SCHEMA, "t_fired": pl.Float64()}
    return pl.DataFrame(rows, schema=schema).sort(
        "episode_id", "agent_id", "t", maintain_order=True
    )


def replay_events(
    tracks: pl.DataFrame,
    detectors: Callable[[], list[Detector]],
    params: LiveParams | None = None,
) -> pl.DataFrame:
    """Replay ``tracks`` through a live session; every event it decides, with ``t_fired``.

    Args:
        tracks: a tracks table (any number of episodes; each resets the session).
        detectors: makes the session's detectors.
        params: the session's parameters (default ``LiveParams()`` at the tracks' 10 Hz).

    Returns:
        ``events_table`` of every event, the ones still open at the end included.
    """
    session = Session(params or LiveParams(rate=DEFAULT_RATE_HZ), detectors())
    out: list[Event] = []
    for frame in tracks_frames(tracks):
        session.push(frame)
        out += session.last_events
    out += session.finish()
    return events_table(out)


def lag_table(
    causal: pl.DataFrame, offline: pl.DataFrame, max_lag_s: float = DEFAULT_MAX_LAG_S
) -> pl.DataFrame:
    """Pair causal with offline events (see the module docstring).

    Args:
        causal: an events table with ``t_fired`` (``replay_events``) or without it.
        offline: an events table.
        max_lag_s: the largest |t_causal − t_offline| of a pair [s].

    Returns:
        ``LAG_SCHEMA`` rows, one per pair (``delay`` null without ``t_fired``).
    """
    has_fired = "t_fired" in causal.columns
    rows = []
    groups = offline.partition_by(["episode_id", "agent_id", "style"], as_dict=True)
    for key, c in causal.partition_by(["episode_id", "agent_id", "style"], as_dict=True).items():
        o = groups.get(key)
        if o is None:
            continue
        tc, to = c["t"].to_numpy(), o["t"].to_numpy()
        fired = c["t_fired"].to_numpy() if has_fired else np.full(len(tc), np.nan)
        d = np.abs(tc[:, None] - to[None, :])
        used_c, used_o = set(), set()
        for flat in np.argsort(d, axis=None, kind="stable").tolist():
            i, j = divmod(flat, len(to))
            if d[i, j] > max_lag_s:
                break
            if i in used_c or j in used_o:
                continue
            used_c.add(i)
            used_o.add(j)
            rows.append(
                (*key, float(to[j]), float(tc[i]), float(tc[i] - to[j]), float(fired[i] - tc[i]))
            )
    table = pl.DataFrame(rows, schema=LAG_SCHEMA, orient="row")
    return table.with_columns(pl.col("delay").fill_nan(None)).sort(
        "episode_id", "agent_id", "t_causal"
    )


def lag_summary(
    lags: pl.DataFrame,
    causal: pl.DataFrame,
    offline: pl.DataFrame,
    styles: tuple[str, ...] = EVENT_STYLES,
) -> list[dict[str, float | int | str]]:
    """Per style: events of each detector, pairs, median signed lag and median delay [s]."""
    out: list[dict[str, float | int | str]] = []
    for style in styles:
        sub = lags.filter(pl.col("style") == style)
        fired = causal.filter(pl.col("style") == style)
        delay_all: np.ndarray = (
            (fired["t_fired"] - fired["t"]).to_numpy()
            if "t_fired" in fired.columns
            else np.zeros(0)
        )
        out.append(
            {
                "style": style,
                "causal": fired.height,
                "offline": offline.filter(pl.col("style") == style).height,
                "pairs": sub.height,
                "median_lag_s": float(np.median(sub["lag"])) if sub.height else float("nan"),
                "median_delay_s": float(np.median(delay_all)) if len(delay_all) else float("nan"),
            }
        )
    return out
